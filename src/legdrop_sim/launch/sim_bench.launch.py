"""The simulated bench: sim_node on the hardware topics and the analysis node.

    ros2 launch legdrop_sim sim_bench.launch.py
    ros2 launch legdrop_sim sim_bench.launch.py setup:=hydraulic_1214H mode:=slow trials:=5

Both nodes read the parameter file (default: config/sim.yaml as installed
with legdrop_sim); the launch arguments choose the campaign.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    params = LaunchConfiguration("params_file")
    namespace = LaunchConfiguration("namespace")
    campaign = {
        "setup": LaunchConfiguration("setup"),
        "mode": LaunchConfiguration("mode"),
        "trials": LaunchConfiguration("trials"),
    }
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "params_file",
                default_value=PathJoinSubstitution(
                    [FindPackageShare("legdrop_sim"), "config", "sim.yaml"]
                ),
                description="ROS 2 parameter file, one section per node",
            ),
            DeclareLaunchArgument("namespace", default_value=""),
            DeclareLaunchArgument("setup", default_value="spring_only"),
            DeclareLaunchArgument("mode", default_value="free"),
            DeclareLaunchArgument("trials", default_value="10"),
            Node(
                package="legdrop_sim",
                executable="sim_node",
                name="sim_node",
                namespace=namespace,
                parameters=[params, campaign],
                output="screen",
            ),
            Node(
                package="legdrop_analysis",
                executable="analysis_node",
                name="analysis_node",
                namespace=namespace,
                parameters=[params],
                output="screen",
            ),
        ]
    )
