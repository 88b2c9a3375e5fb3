"""The simulator alone (capsule_sim's sim_node), e.g. to drive it from your own controller.

    ros2 launch capsule_bringup sim.launch.py fold:=case3 duration:=20.0
    ros2 launch capsule_bringup sim.launch.py params_file:=config/sim/rl_coil.yaml fast:=true

Arguments: fold, duration (0: until stopped), fast, real_time_factor, params_file (a ROS
parameter file, e.g. from config/sim/; the other arguments win over it), use_sim_time. The
launch ends when the simulator exits.
"""
import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    "fold": ("none", "fold preset (none, case1..case5, paper-fig2), preset@x_b, or a fold YAML file"),
    "duration": ("0.0", "model time to run [s], then exit; 0: until stopped"),
    "fast": ("false", "as fast as the lossless subscribers allow"),
    "real_time_factor": ("1.0", "model seconds per wall second (real-time mode)"),
    "params_file": ("", "a ROS parameter file for the simulator (node capsule_sim or /**)"),
    "use_sim_time": ("false", "the node's clock from /clock"),
}


def _nodes(context):
    get = {k: LaunchConfiguration(k).perform(context) for k in ARGUMENTS}
    # typed as rcl reads `-p NAME:=VALUE` (YAML): launch arguments are text
    params = {k: yaml.safe_load(get[k]) for k in ("fold", "duration", "fast", "real_time_factor", "use_sim_time")}
    sim = Node(package="capsule_sim", executable="sim_node", exec_name="sim", output="screen",
               parameters=[*([get["params_file"]] if get["params_file"] else []), params],
               sigterm_timeout="15")   # its drain at exit (drain_timeout, 10 s) before SIGTERM
    return [RegisterEventHandler(OnProcessExit(target_action=sim, on_exit=lambda event, context: (
        # its exit ends the launch, once: a second Shutdown event (after a Ctrl-C) makes launch_ros
        # shut its ROS adapter down twice and exit 1
        None if context.is_shutdown else [EmitEvent(event=Shutdown(reason="the simulator exited"))]))), sim]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([*(DeclareLaunchArgument(k, default_value=d, description=t)
                                for k, (d, t) in ARGUMENTS.items()), OpaqueFunction(function=_nodes)])
