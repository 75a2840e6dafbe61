# Figure-8 at 1.5 m, aero + Brownian wind, ideal state at the integrator rate.
description: "Figure-8 (8 s period), aero + Brownian wind, ideal state"
trajectory:
  type: figure8
airframe:
  wind:
    enabled: true
  board:
    enabled: false
sim:
  duration: 60.0
  control_rate: 0.0
  sensing: ideal
  initial_position: [0.0, 0.0, -1.5]
controller:
  gains:
    damping: controller
  gnn:                                # geometric NN: its own damping, Lee's gains (design.md s. 6)
    gains: {damping: controller, k_R: 0.21, k_Omega: 0.07, c1: 0.5}
