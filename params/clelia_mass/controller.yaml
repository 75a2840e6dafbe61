# clelia_mass, controller nn, seed 0: Sec. V-E: Clelia, 20 % mass error, 100 Hz mocap + finite differences, 45 Hz commands
# (params/ merged with params/scenarios/clelia_mass.yaml), written by
#   python -m quadnn_ros.closed_loop --scenario clelia_mass --write-params DIR
# use_sim_time: the sim (lockstep or realtime) publishes /clock.
/**/quadnn_controller:
  ros__parameters:
    controller: nn
    control_rate: 45.0
    mocap_is_ned: false
    max_stamp_offset: 0.5
    trigger: timer
    pose_wait: 0.015
    frame_id: world
    failsafe:
      stale_timeout: 0.1
      disarm_timeout: 2.0
      descent_fraction: 0.03
      hover_time_constant: 1.0
      recover_frames: 3
      hold_attitude: level
      k_R: 0.5
      k_Omega: 0.02
    limits:
      thrust_max: 5.4519075
      torque_max:
      - 0.19275403818258985
      - 0.19275403818258985
      - 0.04361526
    topics:
      pose: mocap/pose
      wrench: cmd/wrench
      reference: quadnn/reference
      disturbance: quadnn/disturbance_estimate
      status: quadnn/status
    reference:
      type: clelia
      speed: 1.0
    estimator:
      max_dt: 0.1
      min_dt: 0.0001
      max_speed: 20.0
      max_rate: 35.0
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
    model:
      mass: 0.1976
      inertia:
      - 0.0007
      - 0.0007
      - 0.0013
      gravity: 9.81
      delta: -0.005
    gains:
      K_p:
      - 3.8
      - 3.8
      - 3.8
      k_lambda: 0.11
      K_v:
      - 2.5
      - 2.5
      - 2.5
      beta: 0.5
      K_d:
      - 0.68
      - 0.7
      - 1.2
      damping: onboard
      Omega_max: 10.0
      eps_tanh: 0.05
      k_gamma: 1.2
      yaw_hold: false
      k_yaw: 1.0
    network:
      n: 512
      sigma: 7.07
      h_p: 2.5
      h_v: 1.5
      h_pz_factor: 2.5
      h_vq_factor: 2.5
      h_omega: 10.0
    adaptation:
      enabled: true
      K_theta: 0.15
      K_psi: 0.01
      k1: 0.01
      k2: 0.01
      theta_B: 0.25
      theta_eps1: 0.05
      theta_eps2: 0.001
      psi_B: 2.0
      psi_eps1: 0.2
      psi_eps2: 0.001
      max_disturbance: 0.0
    ia:
      k_I: 10.0
      k3: 0.01
      B: 5.0
      eps1: 0.5
      eps2: 0.001
    gnn:
      gains:
        k_x: 1.48
        k_v: 0.99
        k_R: 0.5
        k_Omega: 0.02
        c1: 1.0
        c2: 2.0
        damping: onboard
        board_damping:
        - 0.098
        - 0.0952
        - 0.0
      force_network:
        hidden: 10
        gamma_W: 0.5
        gamma_V: 0.5
        W_bound: 1.0
        V_bound: 4.0
        V_init_norm: 1.0
      moment_network:
        hidden: 10
        gamma_W: 0.01
        gamma_V: 0.5
        W_bound: 0.01
        V_bound: 4.0
        V_init_norm: 1.0
      adaptation:
        enabled: true
        seed: 0
        proj_margin: 0.1
        proj_eps2: 0.001
    use_sim_time: true
