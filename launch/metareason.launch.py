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
``managed:=true`` both nodes start unconfigured (autostart false) and one nav2_lifecycle_manager
brings up map_server (with map:=), planner_node and metareasoner_node in that order: a manager
of their own, not Nav2's lifecycle_manager_navigation, with bond_timeout 0.0 where the bond
interface is not built (then these nodes send no heartbeats; see docs/ros.md). With
``costmap:=true`` both nodes read Nav2's global costmap: ``map`` remapped onto
``global_costmap/costmap`` and ``map_kind: costmap``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def _nodes(context):
    params_file = LaunchConfiguration("params_file").perform(context)
    namespace = LaunchConfiguration("namespace").perform(context)
    log_level = LaunchConfiguration("log_level").perform(context)
    overrides_planner, overrides_mr = {}, {}
    for name, target in (("w", overrides_mr), ("policy", overrides_mr),
                         ("planner", overrides_planner)):
        value = LaunchConfiguration(name).perform(context)
        if value:
            target[name] = float(value) if name == "w" else value
    if "planner" in overrides_planner:
        overrides_mr["planner"] = overrides_planner["planner"]
    footprint = LaunchConfiguration("footprint").perform(context)
    if footprint:  # one footprint for both nodes: "x0 y0 x1 y1 ..." (commas and brackets allowed)
        values = footprint.replace(",", " ").replace("[", " ").replace("]", " ").split()
        overrides_planner["footprint"] = overrides_mr["footprint"] = [float(v) for v in values]
    managed = LaunchConfiguration("managed").perform(context).lower() in ("true", "1")
    with_map = bool(LaunchConfiguration("map").perform(context))
    if managed:
        overrides_planner["autostart"] = overrides_mr["autostart"] = False
    costmap = LaunchConfiguration("costmap").perform(context).lower() in ("true", "1")
    remappings = []
    if costmap:
        overrides_planner["map_kind"] = overrides_mr["map_kind"] = "costmap"
        remappings = [("map", "global_costmap/costmap")]
    common = dict(namespace=namespace, output="screen", emulate_tty=True,
                  remappings=remappings, arguments=["--ros-args", "--log-level", log_level])
    nodes = [
        Node(package="metareason_ros", executable="planner_node", name="planner_node",
             parameters=[params_file, overrides_planner], **common),
        Node(package="metareason_ros", executable="metareasoner_node",
             name="metareasoner_node", parameters=[params_file, overrides_mr], **common),
    ]
    if managed or with_map:
        names = (["map_server"] if with_map else []) + \
            (["planner_node", "metareasoner_node"] if managed else [])
        nodes.append(Node(package="nav2_lifecycle_manager", executable="lifecycle_manager",
                          name="lifecycle_manager_metareason", namespace=namespace,
                          output="screen",
                          parameters=[{"autostart": True, "node_names": names,
                                       "bond_timeout": _bond_timeout()}]))
    return nodes


def _bond_timeout() -> float:
    """Nav2's default (4 s) where these nodes send bond heartbeats, else 0.0 (bonds off on this
    manager only)."""
    try:
        import bond.msg  # noqa: F401
        return 4.0
    except ImportError:
        return 0.0


def generate_launch_description():
    share = get_package_share_directory("metareason_ros")
    map_yaml = LaunchConfiguration("map")
    with_map = IfCondition(PythonExpression(["'", map_yaml, "' != ''"]))
    return LaunchDescription([
        DeclareLaunchArgument("params_file",
                              default_value=os.path.join(share, "config", "metareason.yaml"),
                              description="parameters of both nodes"),
        DeclareLaunchArgument("namespace", default_value="", description="robot namespace"),
        DeclareLaunchArgument("map", default_value="",
                              description="map_server YAML to publish on map (needs "
                                          "nav2_map_server); empty: use the robot's map"),
        DeclareLaunchArgument("w", default_value="", description="override w"),
        DeclareLaunchArgument("policy", default_value="", description="override the policy"),
        DeclareLaunchArgument("planner", default_value="", description="override the planner"),
        DeclareLaunchArgument("footprint", default_value="",
                              description="robot footprint for both nodes, 'x0 y0 x1 y1 ...' "
                                          "in metres (default: the params file's)"),
        DeclareLaunchArgument("log_level", default_value="info"),
        DeclareLaunchArgument("managed", default_value="false",
                              description="true: a nav2_lifecycle_manager of their own brings "
                                          "the nodes up (autostart false)"),
        DeclareLaunchArgument("costmap", default_value="false",
                              description="true: plan on Nav2's global_costmap/costmap "
                                          "(map_kind costmap)"),
        OpaqueFunction(function=_nodes),
        Node(package="nav2_map_server", executable="map_server", name="map_server",
             namespace=LaunchConfiguration("namespace"), output="screen",
             parameters=[{"yaml_filename": map_yaml}], condition=with_map),
    ])
