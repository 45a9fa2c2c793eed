"""Simulator + classifier on a real ROS 2 install: ``ros2 launch activeclass_ros surveillance.launch.py``.

Arguments (``name:=value``): ``scenario`` (intruder | wildlife | medical), ``planner``
(exact | ams | mcts), ``n_targets``, ``auto_episodes`` (episodes the simulator plays by
itself; 0: only through ``/activeclass/reset_episode``).  Everything else comes from
``config/params/{simulator,classifier}.yaml`` in the package's share directory.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = "activeclass_ros"


def generate_launch_description() -> LaunchDescription:
    params = os.path.join(get_package_share_directory(PACKAGE), "config", "params")
    scenario = LaunchConfiguration("scenario")
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="intruder", description="intruder | wildlife | medical"),
        DeclareLaunchArgument("planner", default_value="mcts", description="exact | ams | mcts"),
        DeclareLaunchArgument("n_targets", default_value="1", description="simulated targets"),
        DeclareLaunchArgument("auto_episodes", default_value="10", description="episodes played without reset calls"),
        Node(package=PACKAGE, executable="simulator", name="simulator", output="screen",
             parameters=[os.path.join(params, "simulator.yaml"),
                         {"scenario": scenario, "n_targets": LaunchConfiguration("n_targets"),
                          "auto_episodes": LaunchConfiguration("auto_episodes")}]),
        Node(package=PACKAGE, executable="classifier", name="classifier", output="screen",
             parameters=[os.path.join(params, "classifier.yaml"),
                         {"scenario": scenario, "planner": LaunchConfiguration("planner")}]),
    ])
