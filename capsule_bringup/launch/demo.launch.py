"""The whole suite, as `./capsule demo` runs it: recorder first, the simulator and the controller
waiting for it (a coil driver node and the live view when asked), a fold ahead of the capsule.

    ros2 launch capsule_bringup demo.launch.py fold:=case3 duration:=6.0
    ros2 launch capsule_bringup demo.launch.py fold_train:=config/sim/fold_train.yaml fast:=true
    ros2 launch capsule_bringup demo.launch.py external_coil:=rl_coil coil_params:='coil.rl_coil.inductance:=0.02'
    ros2 launch capsule_bringup demo.launch.py --show-args        # every argument

The run ends when the simulator has run its duration, or when any required node exits (named
in the closing line); the recorder closes the bag last; the last line is `run OK: ...` or
`run FAILED: ...` (launch then exits 1). The children and the rules: capsule_bringup/plan.py.
"""
from launch import LaunchDescription

from capsule_bringup.launching import demo_description_entities


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(demo_description_entities())
