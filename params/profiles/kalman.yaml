# The model-based estimator (quadnn_core/kalman.py, docs/design.md section 11) with the
# scenario's own gains: what a commanded flight from the floor flies (make run). Raw finite
# differences of 100 Hz mocap move the torque by up to a third of its limit from one 45 Hz tick
# to the next (README, "Commanded flight from the floor"); filtered, every step of a mission
# stays within 20 %. An overlay: it sets only these keys. Simulation: quadnn sim --mission FILE
# --overlay THIS; ROS: python -m quadnn_ros.closed_loop --overlay THIS, or a second
# --params-file after the complete controller and sim files.
/**/quadnn_controller:
  ros__parameters:
    estimator:
      kind: kalman                    # the node's estimator
/**/quadnn_sim:
  ros__parameters:
    sim:
      estimator:
        kind: kalman                  # simulate()'s estimator, the node's own
