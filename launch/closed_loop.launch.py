"""The ROS closed loop with ``ros2 launch quadnn_ros closed_loop.launch.py``.

Starts the controller, the recorder and the sim (lockstep, it publishes ``/clock``) with the
given params files; the launch shuts down when the sim exits at the end of ``sim.duration``.
``python -m quadnn_ros.closed_loop --out DIR`` writes scenario-resolved params files into DIR
(``controller.yaml``, ``sim.yaml``) that can be passed here:

    ros2 launch quadnn_ros closed_loop.launch.py \\
        controller_params:=DIR/controller.yaml sim_params:=DIR/sim.yaml bag:=DIR/flight.mcap
"""

from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.launch_description import LaunchDescription
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from msg_bridge.interfaces import CONTROLLER_NODE, CONTROLLER_OUTPUTS, RECORDER_NODE, SIM_NODE


def generate_launch_description() -> LaunchDescription:
    params = PathJoinSubstitution([FindPackageShare("quadnn_ros"), "params"])
    controller_params = LaunchConfiguration("controller_params")
    sim_params = LaunchConfiguration("sim_params")
    bag = LaunchConfiguration("bag")

    controller = Node(
        package="quadnn_ros", executable="controller", name=CONTROLLER_NODE,
        parameters=[controller_params, {"use_sim_time": True}], output="screen",
    )
    recorder = Node(
        package="quadnn_ros", executable="recorder", name=RECORDER_NODE,
        # as quadnn_ros.closed_loop: sim-time receive times, the sim's topics subscribed once
        # the controller's are matched and its parameters stored (quadnn replay --check)
        parameters=[{"output": bag, "use_sim_time": True, "wait_for_parameters": True,
                     "wait_for_publishers": [t.name for t in CONTROLLER_OUTPUTS]}],
        output="screen",
    )
    sim = Node(
        package="quadnn_ros", executable="sim", name=SIM_NODE,
        # wait for the controller and the recorder on /mocap/pose and /clock, and for the
        # recorder on the ground truth, before the first tick
        parameters=[sim_params, {"mode": "lockstep", "startup.pose_subscribers": 2,
                                 "startup.clock_subscribers": 2,
                                 "startup.truth_subscribers": 1}],
        output="screen",
    )
    return LaunchDescription([
        DeclareLaunchArgument("controller_params",
                              default_value=PathJoinSubstitution([params, "controller.yaml"]),
                              description="controller params file (use_sim_time is added)"),
        DeclareLaunchArgument("sim_params",
                              default_value=PathJoinSubstitution([params, "sim.yaml"]),
                              description="sim params file (airframe.*, sim.*, mode, seed)"),
        DeclareLaunchArgument("bag", default_value="flight.mcap",
                              description="MCAP file the recorder writes"),
        controller,
        recorder,
        sim,
        RegisterEventHandler(OnProcessExit(
            target_action=sim, on_exit=[EmitEvent(event=Shutdown(reason="sim finished"))])),
    ])
