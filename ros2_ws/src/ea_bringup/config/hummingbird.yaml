# Preset "hummingbird": a second airframe, the AscTec Hummingbird with RotorPy 3.0.0's published parameters
# (rotorpy/vehicles/hummingbird_params.py, which cites the UNM thesis
# https://digitalrepository.unm.edu/cgi/viewcontent.cgi?article=1189&context=ece_etds and IEEE 7991501),
# with the sensing, estimator, reference and controller of paper_text. How each value maps onto this schema:
#   mass, inertia (Ixx, Iyy, Izz), arm length d = 0.17 m (X configuration, as ours), k_eta -> thrust_constant,
#   k_m -> torque_constant, rotor_speed_max 1500 rad/s -> 14323.94 rpm, tau_m -> actuator_time_constant;
#   RotorPy's parasitic drag c_D [N/(m/s)^2] -> our 0.5 rho A: A_xy = 2 c_Dx / rho, A_z = 2 c_Dz / (1.5 rho);
#   RotorPy's rotor drag, inflow and translational lift (k_d, k_z, k_h) have no counterpart here (not modelled).
# Standard ROS 2 params file: every node reads the parameters it declares from the /** section.
/**:
  ros__parameters:
    seed: 0                        # every random stream derives from this
    dt: 0.001                      # solution interval [s]

    vehicle:                       # AscTec Hummingbird (RotorPy 3.0.0 hummingbird_params.py)
      mass: 0.500
      gravity: 9.81
      inertia: [3.65e-3, 3.68e-3, 7.03e-3]
      arm_length: 0.17
      thrust_constant: 5.57e-6
      torque_constant: 1.36e-7
      max_rotor_speed_rpm: 14323.944878270580  # 1500 rad/s
      air_density: 1.225
      drag_area_xy: 0.0081632653061224490     # 2 c_Dx / rho with c_Dx = 0.5e-2 N/(m/s)^2
      drag_area_z: 0.010884353741496599       # 2 c_Dz / (1.5 rho) with c_Dz = 1e-2 N/(m/s)^2
      induced_drag_coefficient: 0.0
      actuator_time_constant: 0.005           # tau_m

    sim:
      duration_s: 20.0
      # Per-step disturbance of the true state in error coordinates (position [m], velocity
      # [m/s], attitude [rad], rates [rad/s]), one std per group. The velocity and rate parts are
      # white force and torque noise: sigma_F = m sigma_v / dt, sigma_tau = J sigma_omega / dt.
      process_noise_std: [1.0e-6, 1.0e-4, 1.0e-6, 1.0e-4]
      # The true start deviates from the nominal start by N(0, diag(std^2)) (same groups).
      initial_error_std: [0.05, 0.02, 0.005, 0.005]
      divergence_bound_m: 10.0
      # Sensor faults, comma-separated KIND:START-END[:ARG] (see ea_model/faults.py; '' = none):
      # position_outage | imu_dropout | attitude_dropout, position_outlier:S-E:METRES,
      # noise_scale:S-E:FACTOR, sensor_delay:S-E:SECONDS:imu|attitude|position|velocity
      faults: ""

    sensors:
      imu:
        rate_hz: 1000.0
        outages: ""                    # "start:end[,start:end]" [s]: no samples inside
        gyro_enabled: true
        accel_enabled: true
        gyro_noise_density: 0.001      # rad/s/sqrt(Hz); sample sigma = density sqrt(rate)
        accel_noise_density: 0.002     # m/s^2/sqrt(Hz)
        gyro_bias_walk: 0.0            # rad/s^2/sqrt(Hz) (0 = no bias)
        accel_bias_walk: 0.0           # m/s^3/sqrt(Hz)
      attitude:
        enabled: true
        rate_hz: 1000.0
        outages: ""                    # "start:end[,start:end]" [s]: no samples inside
        noise_std: 0.001               # rad, per axis
      position:
        enabled: true
        rate_hz: 10.0
        outages: ""                    # "start:end[,start:end]" [s]: no samples inside
        noise_std: 1.5                 # m, per axis
      velocity:
        enabled: false
        rate_hz: 1000.0
        outages: ""                    # "start:end[,start:end]" [s]: no samples inside
        noise_std: 0.01                # m/s, per axis (body frame)

    estimator:
      # Q per step (same groups as sim.process_noise_std); matched to the plant by default.
      process_noise_std: [1.0e-6, 1.0e-4, 1.0e-6, 1.0e-4]
      initial_std: [0.05, 0.02, 0.005, 0.005]
      gating_enabled: true
      gate_probability: 0.9999         # chi-square innovation gate per sensor

    reference:
      kind: lemniscate                 # lemniscate | hover | lateral_step
      period_s: 20.0
      mean_speed_mps: 0.0              # > 0 overrides period_s
      amplitude: [5.0, 2.5, 2.5]       # 2R x R x R box with R = 5 m
      center: [0.0, 0.0, 0.0]
      start: on_reference              # on_reference | from_hover
      ramp_duration_s: 5.0             # from_hover: C^4 time-scaling ramp length
      step_velocity_mps: 5.0           # lateral_step: v_ref,y
      step_start_s: 2.0
      step_duration_s: 2.0
      step_rise_s: 0.5                 # C^4 smoothing of each velocity edge [s] (a true step is not flyable)
      yaw_mode: tangent                # lemniscate yaw: tangent (to the horizontal velocity) | zero

    controller:
      mode: baseline                   # baseline | ea (settable in flight)
      virtual_input: flatness          # lqr | flatness
      lqr:                             # Bryson weights of the public code
        position_tolerance: 0.75
        velocity_tolerance: 0.75
        angle_tolerance: 0.05
        rate_tolerance: 0.05
        linear_acceleration_budget: 25.0
        angular_acceleration_budget: [10.0, 10.0, 150.0]
      flatness:
        position_gain: [3.0, 3.0, 3.0]       # 1/s^2 (omega_n 1.73 rad/s with velocity_gain)
        velocity_gain: [3.0, 3.0, 3.0]       # 1/s   (zeta 0.87)
        attitude_gain: [200.0, 200.0, 25.0]  # 1/s^2 (roll/pitch omega_n 14.1 rad/s, 8x position)
        rate_gain: [25.0, 25.0, 10.0]        # 1/s   (roll/pitch zeta 0.88; yaw omega_n 5, zeta 1)
        max_thrust_fraction: 0.9             # |f_des| cap (altitude first), rest is torque headroom
