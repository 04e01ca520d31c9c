"""The loop for your own controller: plant and trajectory (and the recorder if `record:=...`) of a
paper scenario, no controller_node. Your controller reads `joint_states`, `joint_accelerations` and
`joint_setpoint` and answers each sample on `joint_commands` (JointState effort, stamped with the
sample's stamp). Takes the launch arguments of scenario.launch.py (`controller` then picks no node,
only the controller layer, which the plant and the trajectory ignore).

    ros2 launch rrr3_bringup own_controller.launch.py path:=triangle disturbance:=constant
"""

from __future__ import annotations

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource


def generate_launch_description() -> LaunchDescription:
    scenario = Path(get_package_share_directory("rrr3_bringup")) / "launch" / "scenario.launch.py"
    return LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(str(scenario)),
                                 launch_arguments={"controller_node": "false"}.items()),
    ])
