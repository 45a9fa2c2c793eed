"""Simulator + classifier on a real ROS 2 install: ``ros2 launch activeclass_ros surveillance.launch.py``.

Arguments (``name:=value``, ``ros2 launch ... --show-args`` lists them): ``namespace`` (both nodes
and their relative topics: ``namespace:=r1`` gives ``/r1/activeclass/...``), ``params_file`` (a
params file for both nodes, ``/**/simulator`` and ``/**/classifier`` sections, on top of the
package's ``config/params/{simulator,classifier}.yaml``), ``use_sim_time`` (follow ``/clock``,
e.g. ``bag_player --clock``), ``log_level``, ``autostart`` (configure and activate the managed
nodes at start; ``false``: leave them unconfigured for ``ros2 lifecycle set``), ``scenario``
(intruder | wildlife | medical), ``planner`` (exact | ams | mcts | heuristic), ``n_targets``,
``auto_episodes`` (episodes the simulator plays by itself; 0: only through
``activeclass/reset_episode``).  ``test/test_ros_conventions.py`` checks that every argument
and every parameter set here exists.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = "activeclass_ros"

#: ``(name, default, description)`` of every launch argument.
ARGUMENTS = (
    ("namespace", "", "namespace of both nodes and their topics (r1: /r1/activeclass/...)"),
    ("params_file", "", "params file for both nodes, on top of the package's (empty: none)"),
    ("use_sim_time", "false", "follow /clock (bag_player --clock)"),
    ("log_level", "info", "debug | info | warn | error | fatal"),
    ("autostart", "true", "configure and activate the managed nodes at start"),
    ("scenario", "intruder", "intruder | wildlife | medical"),
    ("planner", "mcts", "exact | ams | mcts | heuristic"),
    ("n_targets", "1", "simulated targets"),
    ("auto_episodes", "10", "episodes played without reset calls"),
)


def surveillance_nodes(context, *args, **kwargs) -> list[Node]:
    """The two nodes, with the package's params file, ``params_file`` if given, and the arguments."""
    params = os.path.join(get_package_share_directory(PACKAGE), "config", "params")
    extra = LaunchConfiguration("params_file").perform(context)
    common = {name: LaunchConfiguration(name) for name in ("scenario", "use_sim_time", "autostart")}
    own = {"simulator": {"n_targets": LaunchConfiguration("n_targets"),
                         "auto_episodes": LaunchConfiguration("auto_episodes")},
           "classifier": {"planner": LaunchConfiguration("planner")}}
    return [Node(package=PACKAGE, executable=name, name=name, namespace=LaunchConfiguration("namespace"),
                 output="screen", arguments=["--ros-args", "--log-level", LaunchConfiguration("log_level")],
                 parameters=[os.path.join(params, f"{name}.yaml"), *([extra] if extra else []),
                             {**common, **own[name]}])
            for name in ("simulator", "classifier")]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default, description=description)
                              for name, default, description in ARGUMENTS]
                             + [OpaqueFunction(function=surveillance_nodes)])
