"""The coil driver node alone (capsule_coil's coil_node, /coil/driver), a lifecycle node: left
unconfigured for your lifecycle manager, or configured and activated by launch_ros's lifecycle
events with `activate:=true`.

    ros2 launch capsule_bringup coil.launch.py driver:=rl_coil activate:=true
    ros2 launch capsule_bringup coil.launch.py driver:=serial_coil params_file:=my_amp.yaml
    ros2 lifecycle set /coil/driver configure        # without activate:=true

Arguments: driver (a name of the capsule_coil.drivers registry), activate, params_file (node
`driver` or /**; the other arguments win over it), use_sim_time (tick on /clock). The launch
ends when the node exits.
"""
import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown, matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

ARGUMENTS = {
    "driver": ("sim", "coil driver from the registry (entry points capsule_coil.drivers): sim, rl_coil, serial_coil, ..."),
    "activate": ("false", "configure and activate the driver (launch_ros lifecycle events)"),
    "params_file": ("", "a ROS parameter file for the driver node (node driver or /**)"),
    "use_sim_time": ("false", "tick on /clock (model time) instead of the monotonic clock"),
}


def _nodes(context):
    get = {k: LaunchConfiguration(k).perform(context) for k in ARGUMENTS}
    params = {"driver": get["driver"], "use_sim_time": yaml.safe_load(get["use_sim_time"])}
    node = LifecycleNode(package="capsule_coil", executable="coil_node", name="driver", namespace="coil",
                         exec_name="coil", output="screen",
                         parameters=[*([get["params_file"]] if get["params_file"] else []), params],
                         # its drain at exit (/coil/applied and /coil/status acknowledged, 10 s)
                         sigterm_timeout="15")
    out = [RegisterEventHandler(OnProcessExit(target_action=node, on_exit=lambda event, context: (
        # its exit ends the launch, once: a second Shutdown event (after a Ctrl-C) makes launch_ros
        # shut its ROS adapter down twice and exit 1
        None if context.is_shutdown else [EmitEvent(event=Shutdown(reason="the coil driver node exited"))]))), node]
    if get["activate"].lower() in ("true", "1", "yes"):
        def change(transition: int) -> EmitEvent:
            return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                               transition_id=transition))
        # configure now (launch_ros waits for the node's change_state service), activate once
        # configuring has led to inactive
        out += [RegisterEventHandler(OnStateTransition(
                    target_lifecycle_node=node, start_state="configuring", goal_state="inactive",
                    entities=[change(Transition.TRANSITION_ACTIVATE)])),
                change(Transition.TRANSITION_CONFIGURE)]
    return out


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([*(DeclareLaunchArgument(k, default_value=d, description=t)
                                for k, (d, t) in ARGUMENTS.items()), OpaqueFunction(function=_nodes)])
