# Paper Sec. V-C: Clelia curve (31) at 1 m/s under blade flapping, induced drag and Brownian
# wind; ideal full state, controller (damping term included) at the integrator rate, Table I.
# Paper: 4.3 cm steady-state mean position error (t >= 30 s) at h_p = 2.5, h_v = 1.5.
description: "Sec. V-C simulation: Clelia at 1 m/s, aero + Brownian wind, ideal state"
paper_ss_mean_err_cm: 4.3
trajectory:
  type: clelia
  speed: 1.0
airframe:
  aero:
    enabled: true
  wind:
    enabled: true
  board:
    enabled: false
sim:
  duration: 60.0
  control_rate: 0.0                   # every integrator step (the paper's simulation)
  sensing: ideal
  initial_position: [1.0, 1.0, -0.5]
controller:
  gains:
    damping: controller               # the law as printed
  gnn:                                # geometric NN: its own damping, Lee's gains (design.md s. 6)
    gains: {damping: controller, k_R: 0.21, k_Omega: 0.07, c1: 0.5}
