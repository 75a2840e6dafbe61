# quadnn controller node parameters (ROS 2 --params-file format). Paper Table I values.
# Doubles are written with a decimal point (rclpy refuses an int for a double parameter).
# Frames: NED inertial, FRD body (the node converts from REP-103 ENU/FLU at its edge).
# Keyed "/**/quadnn_controller": the node of that name in any namespace (-r __ns:=/uav1);
# "/**" would apply to every node, "quadnn_controller" only to the one in the root namespace.
/**/quadnn_controller:
  ros__parameters:
    controller: nn                    # nn | nn_off | ia | gnn
    control_rate: 45.0                # Hz, command timer on the node clock (use_sim_time aware)
    mocap_is_ned: false               # true: the mocap streams NED/FRD poses, not ENU/FLU
    max_stamp_offset: 0.5             # s, |pose stamp - node clock| beyond this -> rejected
    trigger: timer                    # timer (deterministic; lockstep sim) | pose (real vehicle:
                                      #   compute on the first pose after a tick is due)
    pose_wait: 0.015                  # s, trigger pose: fall back to the timer after this
    frame_id: world                   # poses in another frame are rejected (frame_id); '' = any
    failsafe:                         # quadnn_core.failsafe (NOMINAL / HOLD / DISARMED)
      stale_timeout: 0.1              # s, newest accepted pose older than this -> HOLD
      disarm_timeout: 2.0             # s, older than this -> DISARMED (zero thrust until ~/reset)
      descent_fraction: 0.03          # HOLD thrust = (1 - this) x recent hover thrust
      hover_time_constant: 1.0        # s, low-pass of the law's thrust used in HOLD
      recover_frames: 3               # fresh poses in a row that end HOLD
      hold_attitude: level            # HOLD torque: level = PD toward roll = pitch = 0 (last yaw)
                                      #   on the attitude dead-reckoned from the last estimate;
                                      #   rate_damp = zero torque (the board holds any attitude)
      k_R: 0.5                        # N m/rad, level hold: gain on the predicted attitude error
      k_Omega: 0.02                   # N m s/rad, level hold: gain on the predicted body rate
                                      #   (the flight board's damping adds to it)
    limits:                           # quadnn_core.guards.OutputLimits (X layout, 1.363 N rotors)
      thrust_max: 5.4519075           # N, T clamped to [0, thrust_max]
      torque_max: [0.19275403818258985, 0.19275403818258985, 0.04361526]  # N m, |tau_i| <= this
    topics:                           # read-only; relative: under the node's namespace
      pose: mocap/pose                # geometry_msgs/PoseStamped in (sensor-data QoS)
      wrench: cmd/wrench              # geometry_msgs/WrenchStamped out (FLU; reliable, keep-last 1)
      reference: quadnn/reference     # geometry_msgs/PoseStamped out (ENU)
      disturbance: quadnn/disturbance_estimate  # Vector3Stamped, d_hat, ENU, m/s^2
      status: quadnn/status           # diagnostic_msgs/DiagnosticArray, 2 Hz
    reference:                        # t_ref = node clock - stamp of the first accepted pose
      type: hover                     # clelia | hover | figure8 | descend_climb
      # Flat union of every trajectory's fields; only those of `type` are used. NED, SI.
      position: [0.0, 0.0, -1.0]      # hover: m (z = -height)
      r: 1.3                          # clelia: m
      z_c: -2.2                       # clelia: m
      speed: 1.0                      # clelia: m/s
      rho0: 0.0                       # clelia: rad
      freq_ratio: 0.25                # clelia
      A: 1.0                          # figure8: m
      B: 1.0                          # figure8: m
      period: 8.0                     # figure8: s
      centre: [0.0, 0.0, -1.5]        # figure8: m
      x0: 0.0                         # descend_climb: m
      y0: 0.0                         # descend_climb: m
      h_high: 1.0                     # descend_climb: m
      h_low: 0.05                     # descend_climb: m
      t_hold0: 5.0                    # descend_climb: s
      t_down: 8.0                     # descend_climb: s
      t_low: 6.0                      # descend_climb: s
      t_up: 8.0                       # descend_climb: s
    estimator:
      max_dt: 0.1                     # s
      min_dt: 1.0e-4                  # s
      max_speed: 20.0                 # m/s
      max_rate: 35.0                  # rad/s
      max_quat_norm_error: 0.01
      velocity_filter: 1.0
      kind: differences                  # differences (the paper) | kalman (quadnn_core/kalman.py)
      latency: 0.0                       # s: kalman, capture = stamp - latency
      position_noise: 0.0002             # m: kalman, the mocap's noise (std per axis)
      attitude_noise: 0.1                # deg: kalman
      stamp_jitter: 0.0                  # s: kalman, std of the stamps' error
      accel_noise: 0.1                   # m/s^2/sqrt(Hz): kalman, unmodelled acceleration
      disturbance_noise: 2.0             # m/s^3/sqrt(Hz): kalman, disturbance random walk
      angular_accel_noise: 5.0           # rad/s^2/sqrt(Hz): kalman
      angular_disturbance_noise: 50.0    # rad/s^3/sqrt(Hz): kalman
    model:                            # what the controller believes about the vehicle
      mass: 0.247                     # kg
      inertia: [7.0e-4, 7.0e-4, 1.3e-3]  # kg m^2, diag(J)
      gravity: 9.81                   # m/s^2
      delta: -0.005                   # m, virtual point 5 mm above the CoM (NED z down)
    gains:
      K_p: [3.8, 3.8, 3.8]            # 1/s^2
      k_lambda: 0.11                  # 1/s
      K_v: [2.5, 2.5, 2.5]            # 1/s
      beta: 0.5                       # 1/s
      K_d: [0.68, 0.7, 1.2]           # m/s (K_d[2] only sets k_gamma below)
      # Where K_d S(e3) sat(Omega) of eq. (12) runs. "onboard": on the vehicle's flight board
      # from its gyro (the paper's Blade 200 QX board; our sim's airframe.board), required for
      # 45 Hz commands. "controller": in this law, as printed (needs >= 100 Hz; README,
      # "The 45 Hz problem"). A vehicle without a board rate loop MUST use "controller".
      damping: onboard
      Omega_max: 10.0                 # rad/s, sat(Omega)
      eps_tanh: 0.05                  # m/s, T(x) = diag(tanh(x/eps))
      k_gamma: 1.2                    # 1/s, yaw-rate damping (= K_d[2])
      yaw_hold: false
      k_yaw: 1.0                      # 1/s
    network:
      n: 1024                         # neurons
      sigma: 7.07                     # Gaussian width
      h_p: 2.5                        # m
      h_v: 1.5                        # m/s
      h_pz_factor: 2.5
      h_vq_factor: 2.5
      h_omega: 10.0                   # rad/s
    adaptation:
      enabled: true
      K_theta: 0.15
      K_psi: 0.01
      k1: 0.01
      k2: 0.01
      theta_B: 0.25                   # m/s^2, per column of theta_hat
      theta_eps1: 0.05
      theta_eps2: 1.0e-3
      psi_B: 2.0
      psi_eps1: 0.2
      psi_eps2: 1.0e-3
      max_disturbance: 0.0            # m/s^2 per axis the network must output; sets
                                      #   theta_B = this / ||W(0)|| (0: theta_B as given;
                                      #   README "The disturbance bound")
    ia:                               # integral action = the paper's "degenerate NN" (Sec. VI)
      k_I: 10.0                       # 1/s, dd_hat/dt = k_I Proj(beta z_p + z_v - k3 d_hat)
      k3: 0.01                        # 1/s, leakage
      B: 5.0                          # m/s^2, per-axis bound on d_hat
      eps1: 0.5                       # m/s^2
      eps2: 1.0e-3
    gnn:                              # geometric multilayer-NN controller (Bisheban & Lee 2021)
      # Gains for the experimental path (45 Hz commands, 100 Hz mocap, board damping), tuned on
      # clelia_mass / fan_hover / ground_effect (docstring of gnn_config). Lee's (docs/design.md 6)
      # starting gains k_R 0.21, k_Omega 0.07, c1 0.5 are the dataclass defaults, used by the
      # ideal-path scenarios (their controller: gnn: block) with damping: controller.
      gains:                          # Lee 2010 SE(3) gains, absolute (not per unit m or J)
        k_x: 1.48                     # N/m (6.0 m)
        k_v: 0.99                     # N s/m (4.0 m)
        k_R: 0.5                      # N m/rad (Lee 0.21: attitude pole k_R/D = 2 1/s)
        k_Omega: 0.02                 # N m s/rad; with damping: onboard on yaw only (Lee 0.07:
                                      # a 54 1/s yaw-rate loop, limit-cycles at 45 Hz)
        c1: 1.0                       # 1/s, e_v + c1 e_x (c1 < 2.40 here)
        c2: 2.0                       # 1/s, e_Omega + c2 e_R (c2 < 3.28 here)
        # Where the body-rate damping runs. "onboard": roll/pitch on the vehicle's flight board
        # (sim airframe.board) with D = board_damping, the law sends Lee's with k_Omega = D
        # there minus the board's -D Omega; yaw stays in the law (k_Omega). "controller": all
        # axes in the law, as printed. A vehicle without a board rate loop MUST use "controller".
        damping: onboard
        board_damping: [0.098, 0.0952, 0.0]  # N m s, = airframe.board.rate_damping (sim.yaml)
      force_network:                  # input [e_x, e_v, v, 1], output Delta_x (N, NED)
        hidden: 10                    # neurons (int)
        gamma_W: 0.5                  # N/m
        gamma_V: 0.5                  # (SI units of the inputs)
        W_bound: 1.0                  # N, ||W||_F
        V_bound: 4.0                  # 1, ||V||_F
        V_init_norm: 1.0              # 1, ||V(0)||_F
      moment_network:                 # input [R, Omega, 1], output Delta_R (N m, FRD)
        hidden: 10                    # neurons (int)
        gamma_W: 0.01                 # N m/rad
        gamma_V: 0.5                  # (SI units of the inputs)
        W_bound: 0.01                 # N m, ||W||_F
        V_bound: 4.0                  # 1, ||V||_F
        V_init_norm: 1.0              # 1, ||V(0)||_F
      adaptation:
        enabled: true                 # false = plain Lee control
        seed: 0                       # int, numpy default_rng seed of V(0)
        proj_margin: 0.1              # 1, boundary layer eps1 = proj_margin x bound
        proj_eps2: 1.0e-3             # projection smoothing eps2
