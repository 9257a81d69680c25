"""The drop bench: encoder, force bridge, condition and analysis nodes.

    ros2 launch legdrop_daq bench.launch.py
    ros2 launch legdrop_daq bench.launch.py namespace:=bench2 params_file:=/path/bench.yaml

All four nodes read the parameter file (default: config/bench.yaml as
installed with legdrop_daq), one section per node. Set the force sensor's
calibration (force_bridge_node newtons_per_volt) there first. To run the
analysis on a workstation instead of the Pi, start this launch file with
analysis:=false on the Pi and the analysis node on the workstation, in the
same ROS_DOMAIN_ID and namespace.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    params = LaunchConfiguration("params_file")
    namespace = LaunchConfiguration("namespace")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "params_file",
                default_value=PathJoinSubstitution(
                    [FindPackageShare("legdrop_daq"), "config", "bench.yaml"]
                ),
                description="ROS 2 parameter file, one section per node",
            ),
            DeclareLaunchArgument("namespace", default_value="", description="one per bench"),
            DeclareLaunchArgument(
                "analysis", default_value="true", description="run the analysis node here"
            ),
            Node(
                package="legdrop_daq",
                executable="encoder_node",
                name="encoder_node",
                namespace=namespace,
                parameters=[params],
                output="screen",
            ),
            Node(
                package="legdrop_daq",
                executable="force_bridge_node",
                name="force_bridge_node",
                namespace=namespace,
                parameters=[params],
                output="screen",
            ),
            Node(
                package="legdrop_daq",
                executable="condition_node",
                name="condition_node",
                namespace=namespace,
                parameters=[params],
                output="screen",
            ),
            Node(
                package="legdrop_analysis",
                executable="analysis_node",
                name="analysis_node",
                namespace=namespace,
                parameters=[params],
                output="screen",
                condition=IfCondition(LaunchConfiguration("analysis")),
            ),
        ]
    )
