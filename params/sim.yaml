# quadnn sim node / simulator parameters (ROS 2 --params-file format). NED inertial, FRD body.
# Keyed "/**/quadnn_sim": the node of that name in any namespace.
/**/quadnn_sim:
  ros__parameters:
    airframe:
      mass: 0.247                     # kg (true vehicle)
      inertia: [7.0e-4, 7.0e-4, 1.3e-3]  # kg m^2
      gravity: 9.81                   # m/s^2
      floor: true                     # a floor at z = 0 (NED)
      contact:                        # the floor (quadnn_core/airframe/contact.py): 0.5 mm deep at rest
        stiffness: 5000.0             # N/m
        damping: 70.0                 # N s/m (critical for the mass)
        friction: 0.5                 # Coulomb mu (x/y and yaw)
        slip_speed: 0.01              # m/s, friction regularised below it
        foot_radius: 0.1              # m, levels a tilted vehicle, yaw friction arm
        angular_damping: 0.01         # m s, roll/pitch damping per N of normal force
        max_penetration: 0.01         # m, backstop clamp
      integrator_rate: 1000.0         # Hz, fixed-step RK4
      rotors:
        arm_length: 0.1               # m, X layout
        thrust_max: 1.363             # N per rotor (4 x 1.363 N = 2.25 x hover weight)
        yaw_moment_coeff: 0.016       # m, rotor drag torque per unit thrust
        time_constant: 0.0            # s, first-order motor lag (0 = none)
      aero:                           # blade flapping + induced drag (Sec. V-A)
        enabled: true
        c_a: 0.015                    # s/m per unit thrust
        c_b: 0.005
        c_dx: 0.01
        c_dy: 0.01
      ground:                         # ground effect (Sec. V-A, bounded form, docs/design.md 4)
        enabled: true
        c_g: 2.6e-3                   # N m^2
        z0: 0.5                       # m
        p_z_min: 0.02                 # m
        form: bounded                 # bounded | printed | thrust_scaled (x T/(m g)): missions, profiles
      board:                          # the vehicle's flight-board rate loop (gyro damping)
        enabled: true
        rate_damping: [0.098, 0.0952, 0.0]  # N m s = [j1 K_d[1], j2 K_d[0], 0] / |delta|
        rate_limit: 10.0              # rad/s
        rate: 1000.0                  # Hz
      wind:                           # Brownian wind (Sec. V-B)
        enabled: false
        rate: [1.65, 1.5, 1.9]        # 1/s
        gain: [80.0, 75.0, 24.0]
        noise_power: 1.0e-3
        sample_time: 0.01             # s
        drag: [0.0035, 0.0035, 0.0246]  # N s^2/m^2
        signed_square: true
        mean: [0.0, 0.0, 0.0]         # m/s
        in_rotor_airspeed: true
        fan_mean: [0.0, 0.0, 0.0]     # m/s, extra mean wind while the fan blows (Sec. V-F)
        fan_gain: [0.0, 0.0, 0.0]     # gust gain while the fan blows
        fan_on: 1.0e+9                # s
        fan_off: 1.0e+9               # s
    sim:
      duration: 60.0                  # s
      control_rate: 45.0              # Hz (the paper's RF link); 0 = every integrator step
      initial_position: [1.0, 1.0, -0.5]  # m, NED (Table I)
      initial_velocity: [0.0, 0.0, 0.0]   # m/s
      divergence_error: 10.0          # m
      sensing: mocap                  # ideal | mocap (100 Hz poses + finite differences)
      mocap:
        rate: 100.0                   # Hz
        position_noise: 0.0002        # m
        attitude_noise: 0.1           # deg
        latency: 0.0                  # s
        jitter: 0.0                   # s
        dropout_prob: 0.0
        outlier_prob: 0.0
        outlier_magnitude: 1.0        # m
      estimator:
        max_dt: 0.1                   # s, a longer gap restarts the differencing
        min_dt: 1.0e-4                # s
        max_speed: 20.0               # m/s, outlier gate
        max_rate: 35.0                # rad/s, outlier gate
        max_quat_norm_error: 0.01
        velocity_filter: 1.0          # 1 = raw first difference (the paper)
        kind: differences                # differences (the paper) | kalman (quadnn_core/kalman.py)
        latency: 0.0                     # s: kalman, capture = stamp - latency
        position_noise: 0.0002           # m: kalman, the mocap's noise (std per axis)
        attitude_noise: 0.1              # deg: kalman
        stamp_jitter: 0.0                # s: kalman, std of the stamps' error
        accel_noise: 0.1                 # m/s^2/sqrt(Hz): kalman, unmodelled acceleration
        disturbance_noise: 2.0           # m/s^3/sqrt(Hz): kalman, disturbance random walk
        angular_accel_noise: 5.0         # rad/s^2/sqrt(Hz): kalman
        angular_disturbance_noise: 50.0  # rad/s^3/sqrt(Hz): kalman
