# Hover at 1.5 m from a 0.5 m offset, no aerodynamics, no wind, ideal state at the integrator
# rate: the law's nominal behaviour (README, "Known behaviour": Table I's n = 1024 does not
# settle here).
description: "Hover set point, no disturbances, ideal state"
trajectory:
  type: hover
  position: [0.0, 0.0, -1.5]
airframe:
  aero:
    enabled: false
  ground:
    enabled: false
  wind:
    enabled: false
  board:
    enabled: false
sim:
  duration: 20.0
  control_rate: 0.0
  sensing: ideal
  initial_position: [0.5, -0.5, -1.0]
controller:
  gains:
    damping: controller
  gnn:                                # geometric NN: its own damping, Lee's gains (design.md s. 6)
    gains: {damping: controller, k_R: 0.21, k_Omega: 0.07, c1: 0.5}
