# The experimental path with the model-based estimator and gains tuned by quadnn tune for
# the geometric NN (gnn), with the NN's budget (params/profiles/tuned_45hz.yaml; README "Tuning"): the
# comparison of the three laws is fair only with the same estimator and the same tuning.
# An overlay for --controller gnn only (it sets only these keys).
# From: quadnn tune --scenario clelia_mass_wind --controller gnn --set sim.estimator.kind=kalman
#   --param gnn.gains.k_x=0.4:3.2 --param gnn.gains.k_v=0.3:2.4
#   --param gnn.force_network.gamma_W=0.05:10:log --seeds 4 --trials 200 --ask 10 --workers 2
#   (200 trials, flown run by run: the law is not batched; best trial 173: 4.48 cm on training
#   seeds 0-3, 4.26 cm on held-out seeds 10-14; not rounded: the held-out number is the tune's
#   own flight)
/**/quadnn_controller:
  ros__parameters:
    estimator: {kind: kalman}
    gnn:
      gains: {k_x: 3.180464224095444, k_v: 2.3858589340303014}    # N/m, N s/m (1.48, 0.99)
      force_network: {gamma_W: 1.9087263538187396}                 # N/m (0.5)
/**/quadnn_sim:
  ros__parameters:
    sim:
      estimator: {kind: kalman}
