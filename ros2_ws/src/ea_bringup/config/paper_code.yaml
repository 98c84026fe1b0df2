# Preset "paper_code": the setting of the paper's public MATLAB code. The whole state is measured
# every step (position, body velocity, attitude, body rates) with
#   V = diag(1e-6 I3, 5e-6 I3, 5e-6 I3, 1e-7 I3) / 100   (variances),
# the process noise is W = diag(1e-6 I3, 1e-6 I3, 1e-6 I3, 5e-5 I3) / 100 per step, the virtual
# input is the LQR law, and the lemniscate amplitudes are (5, 2, 0.75) m. The accelerometer is
# not part of that measurement and is marked "not provided".
# Standard ROS 2 params file: every node reads the parameters it declares from the /** section.
/**:
  ros__parameters:
    seed: 0                        # every random stream derives from this
    dt: 0.001                      # solution interval [s] (Table t:params)

    vehicle:                       # Table t:params + reference-code drag and limit constants
      mass: 0.9689
      gravity: 9.81
      inertia: [0.0159, 0.0140, 0.0279]
      arm_length: 0.15
      thrust_constant: 6.01e-6
      torque_constant: 6.33e-8
      max_rotor_speed_rpm: 8000.0
      air_density: 1.225
      drag_area_xy: 0.010
      drag_area_z: 0.055
      induced_drag_coefficient: 0.0
      actuator_time_constant: 0.005

    sim:
      duration_s: 20.0
      # Per-step disturbance of the true state in error coordinates (position [m], velocity
      # [m/s], attitude [rad], rates [rad/s]), one std per group. The velocity and rate parts are
      # white force and torque noise: sigma_F = m sigma_v / dt, sigma_tau = J sigma_omega / dt.
      process_noise_std: [1.0e-4, 1.0e-4, 1.0e-4, 7.0710678118654755e-4]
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
        accel_enabled: false
        gyro_noise_density: 1.0e-6     # sample sigma 3.162e-5 rad/s = sqrt(1e-7/100)
        accel_noise_density: 0.002     # m/s^2/sqrt(Hz)
        gyro_bias_walk: 0.0            # rad/s^2/sqrt(Hz) (0 = no bias)
        accel_bias_walk: 0.0           # m/s^3/sqrt(Hz)
      attitude:
        enabled: true
        rate_hz: 1000.0
        outages: ""                    # "start:end[,start:end]" [s]: no samples inside
        noise_std: 2.23606797749979e-4  # rad = sqrt(5e-6/100)
      position:
        enabled: true
        rate_hz: 1000.0
        outages: ""                    # "start:end[,start:end]" [s]: no samples inside
        noise_std: 1.0e-4              # m = sqrt(1e-6/100)
      velocity:
        enabled: true
        rate_hz: 1000.0
        outages: ""                    # "start:end[,start:end]" [s]: no samples inside
        noise_std: 2.23606797749979e-4 # m/s = sqrt(5e-6/100), body frame

    estimator:
      # Q per step (same groups as sim.process_noise_std); matched to the plant by default.
      process_noise_std: [1.0e-4, 1.0e-4, 1.0e-4, 7.0710678118654755e-4]
      initial_std: [0.05, 0.02, 0.005, 0.005]
      gating_enabled: true
      gate_probability: 0.9999         # chi-square innovation gate per sensor

    reference:
      kind: lemniscate                 # lemniscate | hover | lateral_step
      period_s: 20.0
      mean_speed_mps: 0.0              # > 0 overrides period_s
      amplitude: [5.0, 2.0, 0.75]      # public code's f_Trajectory.m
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
      virtual_input: lqr               # lqr | flatness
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
