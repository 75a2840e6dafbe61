# clelia_mass plus the Brownian wind of Sec. V-B, as a stand-in for the unmodelled dynamics of
# the paper's 3D-printed vehicle (README, "The paper's experiments in simulation").
# Paper Sec. V-E in simulation: the controller believes m = 0.1976 kg (true 0.247, a 20 % error),
# poses from 100 Hz motion capture with finite-differenced velocities and body rates, commands at
# 45 Hz (zero-order hold), blade flapping and induced drag on, and here the Brownian wind too.
# The body-rate damping of eq. (12) runs on the vehicle's flight board from its gyro at 1 kHz
# (docs/design.md section 3; README "The 45 Hz problem").
# Paper (real flight): NN 5.0 +- 1.7 cm, IA 7.3 +- 2.6, geometric NN 5.3 +- 1.8; NN off 30.5 cm
# in the x-y plane.
description: "Sec. V-E + Sec. V-B wind: Clelia, 20 % mass error, Brownian wind, experimental path"
trajectory:
  type: clelia
  speed: 1.0
airframe:
  aero:
    enabled: true
  wind:
    enabled: true
  board:
    enabled: true
sim:
  duration: 60.0
  control_rate: 45.0
  sensing: mocap
  initial_position: [1.0, 1.0, -0.5]
controller:
  network:
    # The experimental path uses the text's n = 512 (Sec. V-C; Table I says 1024): at 45 Hz
    # Table I's adaptation gain K_theta sum(W^2) ~ 28 1/s leaves a lightly damped ~0.9 Hz
    # mode that makes the hover wander by ~10 cm; n = 512 halves it (README, "NN adaptation
    # gain on the experimental path"; bench/nn_gain_study.py).
    n: 512
  model:
    mass: 0.1976
  gains:
    damping: onboard
  gnn:                                # geometric NN: roll/pitch damping on the board too
    gains: {damping: onboard}
