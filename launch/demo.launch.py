"""Native ROS 2 (colcon) launch of the live demo: sim_node playing a route + detector_node.

    ros2 launch vbi_ros demo.launch.py
    ros2 launch vbi_ros demo.launch.py namespace:=/bus042 references:=/path/to/references \
        scenario:=/path/to/route.yaml mode:=fast rate:=4.0

Defaults come from the installed share directory (share/vbi_ros/config: detector.yaml, sim.yaml,
demo_route.yaml). The references of the demo route are made by ``python bags/make_sample.py``
(``bags/references``); pass their directory with ``references:=``. With mode:=fast both nodes use
sim time from sim_node's /clock.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("vbi_ros")
    config = os.path.join(share, "config")
    args = [
        DeclareLaunchArgument("namespace", default_value="", description="vehicle namespace, e.g. /bus042"),
        DeclareLaunchArgument("scenario", default_value=os.path.join(config, "demo_route.yaml"),
                              description="route scenario YAML played by sim_node"),
        DeclareLaunchArgument("references", default_value=os.path.join(share, "bags", "references"),
                              description="reference signature directory (or file)"),
        DeclareLaunchArgument("mode", default_value="realtime", description="realtime | fast"),
        DeclareLaunchArgument("rate", default_value="1.0", description="simulated seconds per wall second"),
        DeclareLaunchArgument("sim", default_value="true", description="start sim_node (false: real sensors)"),
    ]
    fast = PythonExpression(["'", LaunchConfiguration("mode"), "' == 'fast'"])
    sim_node = Node(
        package="vbi_ros", executable="sim_node", name="sim_node", namespace=LaunchConfiguration("namespace"),
        parameters=[os.path.join(config, "sim.yaml"),
                    {"scenario": LaunchConfiguration("scenario"), "mode": LaunchConfiguration("mode"),
                     "rate": LaunchConfiguration("rate"), "wait_for_subscribers": 1}],
        condition=IfCondition(LaunchConfiguration("sim")), output="screen")
    detector = Node(
        package="vbi_ros", executable="detector_node", name="detector_node",
        namespace=LaunchConfiguration("namespace"),
        parameters=[os.path.join(config, "detector.yaml"),
                    {"references": [LaunchConfiguration("references")], "use_sim_time": fast}],
        output="screen")
    return LaunchDescription(args + [detector, sim_node])
