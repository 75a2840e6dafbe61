# The experimental path with the model-based estimator and gains tuned by quadnn tune for
# integral action (ia), with the NN's budget (params/profiles/tuned_45hz.yaml; README "Tuning"): the
# comparison of the three laws is fair only with the same estimator and the same tuning.
# An overlay for --controller ia only (it sets only these keys).
# From: quadnn tune --scenario clelia_mass_wind --controller ia --set sim.estimator.kind=kalman
#   --set ia.B=6.0 --param ia.k_I=1:200:log --param gains.K_p=2:16 --param gains.K_v=1.5:12
#   --seeds 4 --trials 200 --ask 50 --workers 2 (the trials flown with the filter, batched;
#   best trial 173: ia.k_I 117.09, gains.K_p 15.93, gains.K_v 11.95; 3.79 cm on training
#   seeds 0-3, 3.84 cm on held-out seeds 10-14; rounded to 4 digits here).
/**/quadnn_controller:
  ros__parameters:
    estimator: {kind: kalman}
    ia: {B: 6.0, k_I: 117.1}
    gains:
      K_p: [15.93, 15.93, 15.93]
      K_v: [11.95, 11.95, 11.95]
/**/quadnn_sim:
  ros__parameters:
    sim:
      estimator: {kind: kalman}
