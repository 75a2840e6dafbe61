# clelia_mass, controller nn, seed 0: Sec. V-E: Clelia, 20 % mass error, 100 Hz mocap + finite differences, 45 Hz commands
# (params/ merged with params/scenarios/clelia_mass.yaml), written by
#   python -m quadnn_ros.closed_loop --scenario clelia_mass --write-params DIR
# startup: waits for the controller and a recorder (2 pose and clock subscriptions, 1 ground-truth).
/**/quadnn_sim:
  ros__parameters:
    airframe:
      mass: 0.247
      inertia:
      - 0.0007
      - 0.0007
      - 0.0013
      gravity: 9.81
      rotors:
        arm_length: 0.1
        thrust_max: 1.363
        yaw_moment_coeff: 0.016
        time_constant: 0.0
        efficiency:
        - 1.0
        - 1.0
        - 1.0
        - 1.0
      aero:
        enabled: true
        c_a: 0.015
        c_b: 0.005
        c_dx: 0.01
        c_dy: 0.01
      ground:
        enabled: true
        c_g: 0.0026
        z0: 0.5
        p_z_min: 0.02
        form: bounded
      wind:
        enabled: false
        rate:
        - 1.65
        - 1.5
        - 1.9
        gain:
        - 80.0
        - 75.0
        - 24.0
        noise_power: 0.001
        sample_time: 0.01
        drag:
        - 0.0035
        - 0.0035
        - 0.0246
        signed_square: true
        mean:
        - 0.0
        - 0.0
        - 0.0
        in_rotor_airspeed: true
        fan_mean:
        - 0.0
        - 0.0
        - 0.0
        fan_gain:
        - 0.0
        - 0.0
        - 0.0
        fan_on: 1000000000.0
        fan_off: 1000000000.0
      board:
        enabled: true
        rate_damping:
        - 0.098
        - 0.0952
        - 0.0
        rate_limit: 10.0
        rate: 1000.0
      floor: true
      contact:
        stiffness: 5000.0
        damping: 70.0
        friction: 0.5
        slip_speed: 0.01
        foot_radius: 0.1
        angular_damping: 0.01
        max_penetration: 0.01
      integrator_rate: 1000.0
    sim:
      duration: 60.0
      control_rate: 45.0
      initial_position:
      - 1.0
      - 1.0
      - -0.5
      initial_velocity:
      - 0.0
      - 0.0
      - 0.0
      divergence_error: 10.0
      sensing: mocap
      mocap:
        rate: 100.0
        position_noise: 0.0002
        attitude_noise: 0.1
        latency: 0.0
        jitter: 0.0
        dropout_prob: 0.0
        outlier_prob: 0.0
        outlier_magnitude: 1.0
      estimator:
        max_dt: 0.1
        min_dt: 0.0001
        max_speed: 20.0
        max_rate: 35.0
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
    mode: lockstep
    seed: 0
    nominal:
      mass: 0.1976
      inertia:
      - 0.0007
      - 0.0007
      - 0.0013
      gravity: 9.81
      delta: -0.005
    startup:
      pose_subscribers: 2
      clock_subscribers: 2
      command_publishers: 1
      truth_subscribers: 1
