# Paper Sec. V-G in simulation: a reference that descends from 1 m to 5 cm above the floor, holds,
# and climbs away; ground effect (bounded form, z0 = 0.5 m) and blade flapping on. Experimental
# path: 100 Hz mocap + finite differences, 45 Hz commands, damping on the flight board.
# Paper: NN on 5.3 cm mean steady-state error; NN off flies noticeably high near the floor.
description: "Sec. V-G: descend to 5 cm above the floor and climb, ground effect, experimental path"
trajectory:
  type: descend_climb
  h_high: 1.0
  h_low: 0.05
airframe:
  aero:
    enabled: true
  ground:
    enabled: true
    form: bounded       # the paper's force (Sec. V-G reproduction), not the thrust-scaled one
  wind:
    enabled: false
  board:
    enabled: true
sim:
  duration: 35.0
  control_rate: 45.0
  sensing: mocap
  initial_position: [0.0, 0.0, -1.0]
controller:
  network:
    # The experimental path uses the text's n = 512 (Sec. V-C; Table I says 1024): at 45 Hz
    # Table I's adaptation gain K_theta sum(W^2) ~ 28 1/s leaves a lightly damped ~0.9 Hz
    # mode that makes the hover wander by ~10 cm; n = 512 halves it (README, "NN adaptation
    # gain on the experimental path"; bench/nn_gain_study.py).
    n: 512
  gains:
    damping: onboard
  gnn:                                # geometric NN: roll/pitch damping on the board too
    gains: {damping: onboard}
metrics:
  ss_start: 5.0
  windows:
    near_floor: [13.0, 19.0]
  altitude_bias_window: [14.0, 19.0]
