# The experimental path (100 Hz mocap, 45 Hz commands, body-rate damping on the flight board)
# with the model-based estimator and gains tuned by quadnn tune for the NN law (README,
# "Tuning"). An overlay: it sets only these keys; Table I (params/controller.yaml) stays the
# paper's profile. Simulation: quadnn sim --scenario clelia_mass_wind --overlay THIS; ROS: a
# second --params-file after the complete controller and sim files.
# From: quadnn tune --scenario clelia_mass_wind --controller nn --set sim.estimator.kind=kalman
#   --set adaptation.max_disturbance=6.0 --param adaptation.K_theta=0.01:2.0:log
#   --param gains.K_p=2:16 --param gains.K_v=1.5:12 --seeds 4 --trials 200 --ask 50
#   --workers 2 (the trials flown with the filter, batched; best trial 100: K_theta 0.8502,
#   K_p 15.737, K_v 11.717; 1.48 cm on training seeds 0-3, 1.54 cm on held-out seeds 10-14;
#   rounded here). IA and the geometric NN: tuned_45hz_ia.yaml, tuned_45hz_gnn.yaml.
/**/quadnn_controller:
  ros__parameters:
    estimator:
      kind: kalman                    # the node's estimator (quadnn_core/kalman.py)
    gains:
      K_p: [15.74, 15.74, 15.74]      # 1/s^2 (Table I 3.8)
      K_v: [11.72, 11.72, 11.72]      # 1/s (Table I 2.5)
    adaptation:
      K_theta: 0.850                  # (Table I 0.15)
      max_disturbance: 6.0            # m/s^2 per axis: a 20 % mass error (2.45) plus a +20 %
                                      #   payload step (4.9 in all) with margin
/**/quadnn_sim:
  ros__parameters:
    sim:
      estimator:
        kind: kalman                  # simulate()'s estimator, the node's own
