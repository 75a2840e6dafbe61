"""ROS-free tools over the core: the ``quadnn`` CLI, comparisons, sweeps, bags, plots."""
