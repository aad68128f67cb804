"""planner_node + metareasoner_node (and, given a map, nav2's map_server to publish it).

    ros2 launch metareason_ros metareason.launch.py
    ros2 launch metareason_ros metareason.launch.py map:=/path/to/map.yaml w:=0.6
    ros2 launch metareason_ros metareason.launch.py \
        map:=$(ros2 pkg prefix metareason_ros)/share/metareason_ros/maps/two_passages.yaml
    ros2 launch metareason_ros metareason.launch.py params_file:=my_params.yaml namespace:=robot1
    ros2 launch metareason_ros metareason.launch.py footprint:="-0.25 -0.2 0.25 -0.2 0.25 0.2 -0.25 0.2"
    ros2 launch metareason_ros metareason.launch.py managed:=true map:=/path/to/map.yaml
    ros2 launch metareason_ros metareason.launch.py costmap:=true managed:=true

Parameters come from config/metareason.yaml (installed under share/metareason_ros/config) or
``params_file``; ``w``, ``policy``, ``planner`` and ``footprint`` (both nodes) given here
override it. With ``map:=FILE`` a
nav2_map_server map_server (and its lifecycle manager) publishes FILE on ``map``; without it the
nodes wait for the robot's own map on ``map`` (or an image on ``map_image``). With
``managed:=true`` both nodes start unconfigured (autostart_node false) and one nav2_lifecycle_manager
brings up map_server (with map:=), planner_node and metareasoner_node in that order: a manager
of their own, not Nav2's lifecycle_manager_navigation, with bond_timeout 0.0 where the bond
interface is not built (then these nodes send no heartbeats; see docs/ros.md). With
``costmap:=true`` both nodes read Nav2's global costmap: ``map`` remapped onto
``global_costmap/costmap`` (``map_updates`` onto its ``costmap_updates``) and ``map_kind:
costmap``. With ``planner_server:=true`` the planner runs as Nav2's planner_server
(planner_server_mode: Nav2's names and nav2_msgs' types; docs/ros.md).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from metareason_ros.launch_plan import LAUNCH_ARGUMENTS, node_specs


def _bond_available() -> bool:
    try:
        import bond.msg  # noqa: F401
        return True
    except ImportError:
        return False


def _nodes(context):
    """The nodes for the arguments' values: metareason_ros.launch_plan decides (tested)."""
    args = {name: LaunchConfiguration(name).perform(context) for name, _, _ in LAUNCH_ARGUMENTS}
    return [Node(output="screen", emulate_tty=spec["executable"] != "lifecycle_manager", **spec)
            for spec in node_specs(args, bond_available=_bond_available())]


def generate_launch_description():
    share = get_package_share_directory("metareason_ros")
    defaults = {"params_file": os.path.join(share, "config", "metareason.yaml")}
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=defaults.get(name, default),
                               description=description)
         for name, default, description in LAUNCH_ARGUMENTS]
        + [OpaqueFunction(function=_nodes)])
