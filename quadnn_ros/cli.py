"""Console scripts ``quadnn`` and ``replay``: the ROS-free ``quadnn`` CLI with DDS playback.

The command line itself is :mod:`quadnn_tools.cli`; this layer only hands it the one action
that needs rclpy, publishing a bag (:func:`quadnn_ros.playback.play_bag`).
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """``quadnn ARGS``."""
    from quadnn_tools.cli import main as tools_main

    def player(*args: object, **kwargs: object) -> object:
        from quadnn_ros.playback import play_bag  # rclpy is imported only to play

        return play_bag(*args, **kwargs)  # type: ignore[arg-type]

    return tools_main(argv, player=player)


def replay_main(argv: list[str] | None = None) -> int:
    """Console script ``replay`` (``ros2 run quadnn_ros replay BAG [options]``): the same as
    ``quadnn replay``; ROS arguments after ``--ros-args`` are ignored (the player takes its
    domain from ``ROS_DOMAIN_ID``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in args:
        args = args[:args.index("--ros-args")]
    return main(["replay", *args])


if __name__ == "__main__":
    sys.exit(main())
