# Preset "paper_code_literal": the paper's public MATLAB code (ansfl/Estimation-Aware-Control, code/*.m) as
# literally as this stack allows. On top of paper_code's sensing and noise (every state measured at 1 kHz with
# the code's V, process noise W per step, LQR virtual input, lemniscate amplitudes (5, 2, 0.75) m) it takes the
# code's numerics:
#   * estimator.covariance_propagation: continuous_jacobian   P = F P F^T + W with the continuous Jacobian
#     (S_Solve.m line 27) — reproduces the code, it is not a recommended filter;
#   * estimator.gating_enabled: false, estimator.initial_std = sqrt(0.1) on every group (P0 = 0.1 I, S_Init.m 49);
#   * sim.initial_error_std: 0 (truth and estimate start on the reference), sim.initial_command: zero (the flight
#     starts in free fall while the thrust builds up, S_Init.m 31);
#   * vehicle.saturation: wrench_box (u_sat.m): thrust in [0.5, 2 m g] = [0.5, 19.0098] N,
#     |tau_x|, |tau_y| <= (T_max - 0.5)(l/2) sin(pi/4) = 0.98163 N m, |tau_z| <= 0.15 of it = 0.14724 N m;
#   * vehicle.actuator_lag: euler (S_Solve.m 20: u <- u + (dt/tau)(u_cmd - u), then held over the step);
#   * vehicle.rotational_damping_law: speed_scaled (f_x_u.m 19: M_drag = c_W |v| omega);
#   * the code's inertia J = diag(0.01587, 0.01405, 0.02790) (sys_params.m 11) and k_T = (m g / 4) / Omega_max^2
#     = 3.3857e-6 (sys_params.m 15-19; only the rotor limits would use it, and the box replaces them);
#   * sim.divergence_bound_m: 1e6 (the code's divergence guard never fires);
#   * reference.construction: paper_code   f_Trajectory.m's reference: roll/pitch from the yaw-frame acceleration
#     (not ZYX-exact: up to 0.49 deg off the thrust direction at T = 10 s), Euler rates by gradient(., dt);
#   * estimator.first_update_step: 1   the code's first measurement update is at sample 1 (t = dt);
#   * estimator.attitude_residual: paper_code_unwrapped_yaw   the code's yaw residual is not wrapped (S_Solve.m 34):
#     a quirk reproduced, not a recommended filter.
# What stays different (test_paper_code_literal.py, test_paper_code_as_published.py): our filter is a quaternion
# error-state EKF with sequential Joseph updates (the code: a linear 12-state Euler-angle KF whose update
# KF_update.m is not in the repository; a standard K = P (P + V)^-1, P <- (I - K) P is assumed), and the process
# and attitude noise act on the body-frame rotation vector (the code adds them to the Euler angles), so the
# covariances differ: noise-free, EA flies 0.6 um (T = 20 s) and 1.7 mm RMS (five T = 10 s cycles) off the code,
# the baseline agrees to rounding. What a 2 pi yaw residual does to the other states follows those covariances.
# Standard ROS 2 params file: every node reads the parameters it declares from the /** section.
/**:
  ros__parameters:
    seed: 0                        # every random stream derives from this
    dt: 0.001                      # solution interval [s] (Table t:params)

    vehicle:                       # Table t:params + reference-code drag and limit constants
      mass: 0.9689
      gravity: 9.81
      inertia: [0.01587, 0.01405, 0.0279]
      arm_length: 0.15
      thrust_constant: 3.385717840872806e-6
      torque_constant: 6.33e-8
      max_rotor_speed_rpm: 8000.0
      air_density: 1.225
      drag_area_xy: 0.010
      drag_area_z: 0.055
      induced_drag_coefficient: 0.0
      actuator_time_constant: 0.005
      actuator_lag: euler
      saturation: wrench_box
      box_thrust_range: [0.5, 19.009818]
      box_torque_limit: [0.9816313369746612, 0.9816313369746612, 0.14724470054619918]
      rotational_damping_law: speed_scaled

    sim:
      duration_s: 20.0
      # Per-step disturbance of the true state in error coordinates (position [m], velocity
      # [m/s], attitude [rad], rates [rad/s]), one std per group. The velocity and rate parts are
      # white force and torque noise: sigma_F = m sigma_v / dt, sigma_tau = J sigma_omega / dt.
      process_noise_std: [1.0e-4, 1.0e-4, 1.0e-4, 7.0710678118654755e-4]
      # The true start deviates from the nominal start by N(0, diag(std^2)) (same groups).
      initial_error_std: [0.0, 0.0, 0.0, 0.0]   # truth and estimate start on the reference (S_Init.m 36-39)
      divergence_bound_m: 1.0e+6         # the code's guard never fires (S_Solve.m 45 reads an unwritten column)
      # Sensor faults, comma-separated KIND:START-END[:ARG] (see ea_model/faults.py; '' = none):
      # position_outage | imu_dropout | attitude_dropout, position_outlier:S-E:METRES,
      # noise_scale:S-E:FACTOR, sensor_delay:S-E:SECONDS:imu|attitude|position|velocity
      faults: ""
      initial_command: zero              # u_out(:,1) = 0 (S_Init.m 31): free fall until the thrust builds up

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
      initial_std: [0.31622776601683794, 0.31622776601683794, 0.31622776601683794, 0.31622776601683794]  # P0 = 0.1 I
      gating_enabled: false              # the code fuses every measurement
      covariance_propagation: continuous_jacobian   # P = F P F^T + W (S_Solve.m 27)
      first_update_step: 1               # S_Solve.m's loop starts at sample 2 (t = dt): no update at t = 0
      attitude_residual: paper_code_unwrapped_yaw   # the code's yaw residual is not wrapped (S_Solve.m 34)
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
      construction: paper_code         # f_Trajectory.m: its roll/pitch split, numerical Euler rates
      gradient_step_s: 0.001           # its gradient(., dt) spacing: the code's dt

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
