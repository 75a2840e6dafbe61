# The experimental path with the model-based estimator and gains tuned by quadnn tune for
# integral action (ia), with the NN's budget (params/profiles/tuned_45hz.yaml; README "Tuning"): the
# comparison of the three laws is fair only with the same estimator and the same tuning.
# An overlay for --controller ia only (it sets only these keys).
# From: quadnn tune --scenario clelia_mass_wind --controller ia --set sim.estimator.kind=kalman
#   --set ia.B=6.0 --param ia.k_I=1:200:log --param gains.K_p=2:16 --param gains.K_v=1.5:12
#   --seeds 4 --trials 200 --ask 50 --workers 2
#   (best trial 117: ia.k_I 83.96, gains.K_p 15.79, gains.K_v 11.62; 3.89 cm on training seeds
#   0-3, 3.99 cm on held-out seeds 10-14,
#   200 trials; rounded to 4 digits here). Like the NN's, this tune flew the finite differences
#   (simulate_batch ignored sim.estimator.kind until fe9ab50); with the filter these gains give
#   3.85 cm on seeds 10-14 (README, "Tuning").
/**/quadnn_controller:
  ros__parameters:
    estimator: {kind: kalman}
    ia: {B: 6.0, k_I: 83.96}
    gains:
      K_p: [15.79, 15.79, 15.79]
      K_v: [11.62, 11.62, 11.62]
/**/quadnn_sim:
  ros__parameters:
    sim:
      estimator: {kind: kalman}
