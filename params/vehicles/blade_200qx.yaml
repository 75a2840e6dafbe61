# Blade 200 QX, the paper's vehicle (params/sim.yaml's airframe; Table I gains with
# the experimental path's n = 512 and onboard damping; the model mass is the true one).
# Complete params file: --params-file for the controller node (quadnn_controller) and the
# sim node (quadnn_sim); quadnn_vehicle holds the flight stack's constants. quadnn sim
# --profile THIS flies it. NED inertial, FRD body, SI. Board damping
# airframe.board.rate_damping = gnn.gains.board_damping = [j1 K_d[1], j2 K_d[0], 0] / |delta|.
/**/quadnn_controller:
  ros__parameters:
    controller: nn
    control_rate: 45.0                       # Hz
    mocap_is_ned: false
    frame_id: world                   # poses in another frame are rejected (frame_id); '' = any
    max_stamp_offset: 0.5                    # s
    trigger: timer
    pose_wait: 0.015                         # s
    flight: fixed                            # or commanded: ~/arm, ~/takeoff, goals, ~/land
    failsafe:
      stale_timeout: 0.1                     # s
      disarm_timeout: 2.0                    # s
      descent_fraction: 0.03
      hover_time_constant: 1.0               # s
      recover_frames: 3
      hold_attitude: level
      k_R: 0.5                               # N m/rad
      k_Omega: 0.02                          # N m s/rad
    limits:
      thrust_max: 5.452                      # N
      torque_max: [0.19275730855145284, 0.19275730855145284, 0.043616] # N m
    phases:                                  # flight phases (flight: commanded), NED
      takeoff_height: 1.0                      # m
      max_speed: 1.5                           # m/s
      takeoff_speed: 0.5                       # m/s
      max_acc: 2.0                             # m/s^2
      land_speed: 0.2                          # m/s
      land_approach_height: 0.25               # m
      idle_thrust: 0.05
      spool_time: 0.6                          # s
      spooldown_time: 0.3                      # s
      liftoff_height: 0.03                     # m
      touchdown_height: 0.01                   # m
      touchdown_speed: 0.1                     # m/s
      touchdown_margin: 0.05                   # m
      touchdown_time: 0.1                      # s
      arm_max_speed: 0.1                       # m/s
      track_duration: 0.0                      # s
      fence_min: [-10.0, -10.0, -5.0]          # m
      fence_max: [10.0, 10.0, 0.5]             # m
    topics:
      pose: /mocap/pose
      wrench: /cmd/wrench
      reference: /quadnn/reference
      disturbance: /quadnn/disturbance_estimate
      status: /quadnn/status
    reference:
      type: clelia
      position: [0.0, 0.0, -1.0]             # m
      r: 1.3                                 # m
      z_c: -2.2                              # m
      speed: 1.0                             # m/s
      rho0: 0.0                              # rad
      freq_ratio: 0.25
      A: 1.0                                 # m
      B: 1.0                                 # m
      period: 8.0                            # s
      centre: [0.0, 0.0, -1.5]               # m
      x0: 0.0                                # m
      y0: 0.0                                # m
      h_high: 1.0                            # m
      h_low: 0.05                            # m
      t_hold0: 5.0                           # s
      t_down: 8.0                            # s
      t_low: 6.0                             # s
      t_up: 8.0                              # s
    estimator:
      max_dt: 0.1                            # s
      min_dt: 0.0001                         # s
      max_speed: 20.0                        # m/s
      max_rate: 35.0                         # rad/s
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
      mass: 0.247                            # kg
      inertia: [0.0007, 0.0007, 0.0013]      # kg m^2
      gravity: 9.81                          # m/s^2
      delta: -0.005                          # m
    gains:
      K_p: [3.8, 3.8, 3.8]                   # 1/s^2
      k_lambda: 0.11                         # 1/s
      K_v: [2.5, 2.5, 2.5]                   # 1/s
      beta: 0.5                              # 1/s
      K_d: [0.68, 0.7, 1.2]                  # m/s
      damping: onboard
      Omega_max: 10.0                        # rad/s
      eps_tanh: 0.05                         # m/s
      k_gamma: 1.2                           # 1/s
      yaw_hold: false
      k_yaw: 1.0                             # 1/s
    network:
      n: 512
      sigma: 7.07
      h_p: 2.5                               # m
      h_v: 1.5                               # m/s
      h_pz_factor: 2.5
      h_vq_factor: 2.5
      h_omega: 10.0                          # rad/s
      kind: rbf
    adaptation:
      enabled: true
      K_theta: 0.15
      K_psi: 0.01
      k1: 0.01
      k2: 0.01
      theta_B: 0.25                          # m/s^2
      theta_eps1: 0.05                       # m/s^2
      theta_eps2: 0.001
      psi_B: 2.0                             # m/s^2
      psi_eps1: 0.2                          # m/s^2
      psi_eps2: 0.001
      max_disturbance: 0.0
    ia:
      k_I: 10.0                              # 1/s
      k3: 0.01                               # 1/s
      B: 5.0                                 # m/s^2
      eps1: 0.5                              # m/s^2
      eps2: 0.001
    gnn:
      gains:
        k_x: 1.48                            # N/m
        k_v: 0.99                            # N s/m
        k_R: 0.5                             # N m/rad
        k_Omega: 0.02                        # N m s/rad
        c1: 1.0                              # 1/s
        c2: 2.0                              # 1/s
        damping: onboard
        board_damping: [0.09799999999999999, 0.0952, 0.0] # N m s
      force_network:
        hidden: 10
        gamma_W: 0.5                         # N/m
        gamma_V: 0.5
        W_bound: 1.0                         # N
        V_bound: 4.0
        V_init_norm: 1.0
      moment_network:
        hidden: 10
        gamma_W: 0.01                        # N m/rad
        gamma_V: 0.5
        W_bound: 0.01                        # N m
        V_bound: 4.0
        V_init_norm: 1.0
      adaptation:
        enabled: true
        seed: 0
        proj_margin: 0.1
        proj_eps2: 0.001
/**/quadnn_sim:
  ros__parameters:
    airframe:
      mass: 0.247                            # kg
      inertia: [0.0007, 0.0007, 0.0013]      # kg m^2
      gravity: 9.81                          # m/s^2
      floor: true
      contact:
        stiffness: 5000.0                    # N/m
        damping: 70.0                        # N s/m
        friction: 0.5
        slip_speed: 0.01                     # m/s
        foot_radius: 0.1                     # m
        angular_damping: 0.01                # m s
        max_penetration: 0.01                # m
      integrator_rate: 1000.0                # Hz
      rotors:
        arm_length: 0.1                      # m
        thrust_max: 1.363                    # N
        yaw_moment_coeff: 0.016              # m
        time_constant: 0.0                   # s
      aero:
        enabled: true
        c_a: 0.015                           # s/m
        c_b: 0.005                           # s/m
        c_dx: 0.01                           # s/m
        c_dy: 0.01                           # s/m
      ground:
        enabled: true
        c_g: 0.0026                          # N m^2
        z0: 0.5                              # m
        p_z_min: 0.02                        # m
        form: thrust_scaled
      board:
        enabled: true
        rate_damping: [0.09799999999999999, 0.0952, 0.0] # N m s
        rate_limit: 10.0                     # rad/s
        rate: 1000.0                         # Hz
      wind:
        enabled: false
        rate: [1.65, 1.5, 1.9]               # 1/s
        gain: [80.0, 75.0, 24.0]             # m/s
        noise_power: 0.001                   # 1/Hz
        sample_time: 0.01                    # s
        drag: [0.0035, 0.0035, 0.0246]       # N s^2/m^2
        signed_square: true
        mean: [0.0, 0.0, 0.0]                # m/s
        in_rotor_airspeed: true
        fan_mean: [0.0, 0.0, 0.0]            # m/s
        fan_gain: [0.0, 0.0, 0.0]
        fan_on: 1000000000.0                 # s
        fan_off: 1000000000.0                # s
    sim:
      duration: 60.0                         # s
      control_rate: 45.0                     # Hz
      initial_position: [1.0, 1.0, -0.5]     # m
      initial_velocity: [0.0, 0.0, 0.0]      # m/s
      divergence_error: 10.0                 # m
      sensing: mocap
      mocap:
        rate: 100.0                          # Hz
        position_noise: 0.0002               # m
        attitude_noise: 0.1                  # deg
        latency: 0.0                         # s
        jitter: 0.0                          # s
        dropout_prob: 0.0
        outlier_prob: 0.0
        outlier_magnitude: 1.0               # m
      estimator:
        max_dt: 0.1                          # s
        min_dt: 0.0001                       # s
        max_speed: 20.0                      # m/s
        max_rate: 35.0                       # rad/s
        max_quat_norm_error: 0.01
        velocity_filter: 1.0
        kind: differences                # differences (the paper) | kalman (quadnn_core/kalman.py)
        latency: 0.0                     # s: kalman, capture = stamp - latency
        position_noise: 0.0002           # m: kalman, the mocap's noise (std per axis)
        attitude_noise: 0.1              # deg: kalman
        stamp_jitter: 0.0                # s: kalman, std of the stamps' error
        accel_noise: 0.1                 # m/s^2/sqrt(Hz): kalman, unmodelled acceleration
        disturbance_noise: 2.0           # m/s^3/sqrt(Hz): kalman, disturbance random walk
        angular_accel_noise: 5.0         # rad/s^2/sqrt(Hz): kalman
        angular_disturbance_noise: 50.0  # rad/s^3/sqrt(Hz): kalman
      limits:
        thrust_max: 5.452                    # N
        torque_max: [0.19275730855145284, 0.19275730855145284, 0.043616] # N m
      failsafe:
        stale_timeout: 0.1                   # s
        disarm_timeout: 2.0                  # s
        descent_fraction: 0.03
        hover_time_constant: 1.0             # s
        recover_frames: 3
        hold_attitude: level
        k_R: 0.5                             # N m/rad
        k_Omega: 0.02                        # N m s/rad
quadnn_vehicle:                 # flight-stack constants (quadnn vehicle ...)
  ros__parameters:
    name: blade_200qx
    stack: none
