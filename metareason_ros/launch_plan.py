"""What `launch/metareason.launch.py` starts, for each value of its arguments, as plain data.

The launch file turns these specs into ``launch_ros`` Nodes; keeping the decisions here (which
nodes, which parameter overrides, which remappings) lets them be tested where ``launch`` and
``launch_ros`` cannot be installed (they have no PyPI wheels), and the launch file stays a thin
shell. No ROS import here.
"""
from __future__ import annotations

# (name, default, description) of every launch argument; params_file's default (the installed
# config/metareason.yaml) is filled in by the launch file, which knows the share directory.
LAUNCH_ARGUMENTS = (
    ("params_file", None, "parameters of both nodes"),
    ("namespace", "", "robot namespace"),
    ("map", "", "map_server YAML to publish on map (needs nav2_map_server); empty: use the "
                "robot's map"),
    ("w", "", "override w"),
    ("policy", "", "override the policy"),
    ("planner", "", "override the planner"),
    ("footprint", "", "robot footprint for both nodes, 'x0 y0 x1 y1 ...' in metres (default: "
                      "the params file's)"),
    ("log_level", "info", "log level of both nodes"),
    ("managed", "false", "true: a nav2_lifecycle_manager of their own brings the nodes up "
                         "(autostart_node false)"),
    ("costmap", "false", "true: plan on Nav2's global_costmap/costmap and its "
                         "costmap_updates (map_kind costmap)"),
    ("planner_server", "false", "true: run planner_node as Nav2's planner_server "
                                "(planner_server_mode: Nav2's names and nav2_msgs types)"),
)


def renamed_params(path: str, old: str, new: str) -> str:
    """A copy of the params file ``path`` in which every section of node ``old`` (``old``,
    ``/**/old``, ``/<ns>/old``) stands under ``new`` as well, as Nav2's RewrittenYaml does for
    a renamed node: run as planner_server, planner_node's section still reaches it. Written
    beside the system's temporary files; the original is left alone."""
    import tempfile

    import yaml

    with open(path, encoding="utf-8") as f:
        doc = yaml.safe_load(f) or {}
    out = {}
    for key, value in doc.items():
        out[key] = value
        parts = str(key).rsplit("/", 1)
        if parts[-1] == old:
            out[(parts[0] + "/" if len(parts) == 2 else "") + new] = value
    fd, tmp = tempfile.mkstemp(prefix=f"metareason_{new}_", suffix=".yaml")
    with open(fd, "w", encoding="utf-8") as f:
        yaml.safe_dump(out, f, sort_keys=False)
    return tmp


def _true(value: str) -> bool:
    return str(value).strip().lower() in ("true", "1")


def parse_footprint(text: str) -> list:
    """'x0 y0 x1 y1 ...' (commas and brackets allowed) -> [x0, y0, x1, y1, ...]."""
    values = text.replace(",", " ").replace("[", " ").replace("]", " ").split()
    try:
        return [float(v) for v in values]
    except ValueError as exc:
        raise ValueError(f"footprint: {text!r} is not a list of numbers x0 y0 x1 y1 ...") \
            from exc


def node_specs(args: dict, *, bond_available: bool) -> list:
    """The nodes to start for the launch arguments ``args`` (name -> string, as the launch
    system gives them), each a dict of launch_ros ``Node`` keywords: package, executable, name,
    namespace, parameters (the params file, then the overrides), remappings, arguments.

    ``bond_available``: whether bond/msg/Status imports, so that these nodes send bond
    heartbeats and their lifecycle manager may keep Nav2's default bond_timeout (4 s); else
    0.0 turns bonds off on that manager only."""
    a = {name: (default if default is not None else "") for name, default, _ in LAUNCH_ARGUMENTS}
    unknown = set(args) - set(a)
    if unknown:
        raise ValueError(f"unknown launch arguments: {sorted(unknown)}")
    a.update({k: ("" if v is None else str(v)) for k, v in args.items()})
    planner, mr = {}, {}
    if a["w"]:
        mr["w"] = float(a["w"])
    if a["policy"]:
        mr["policy"] = a["policy"]
    if a["planner"]:
        planner["planner"] = mr["planner"] = a["planner"]
    if a["footprint"]:
        planner["footprint"] = mr["footprint"] = parse_footprint(a["footprint"])
    managed, with_map = _true(a["managed"]), bool(a["map"])
    # Nav2's autostart_node: standalone nodes bring themselves up; managed ones wait
    planner["autostart_node"] = mr["autostart_node"] = not managed
    remappings = []
    if _true(a["costmap"]):
        planner["map_kind"] = mr["map_kind"] = "costmap"
        remappings = [("map", "global_costmap/costmap"),
                      ("map_updates", "global_costmap/costmap_updates")]
    common = {"namespace": a["namespace"], "remappings": remappings,
              "arguments": ["--ros-args", "--log-level", a["log_level"]]}
    planner_name, planner_file = "planner_node", a["params_file"]
    if _true(a["planner_server"]):
        planner_name, planner["planner_server_mode"] = "planner_server", True
        if planner_file:  # the file's planner_node section must reach the renamed node
            planner_file = renamed_params(planner_file, "planner_node", "planner_server")
    specs = [
        {"package": "metareason_ros", "executable": "planner_node", "name": planner_name,
         "parameters": [planner_file, planner], **common},
        {"package": "metareason_ros", "executable": "metareasoner_node",
         "name": "metareasoner_node", "parameters": [a["params_file"], mr], **common},
    ]
    if with_map:
        specs.append({"package": "nav2_map_server", "executable": "map_server",
                      "name": "map_server", "namespace": a["namespace"],
                      "parameters": [{"yaml_filename": a["map"]}], "remappings": [],
                      "arguments": []})
    if managed or with_map:
        names = (["map_server"] if with_map else []) + \
            ([planner_name, "metareasoner_node"] if managed else [])
        specs.append({"package": "nav2_lifecycle_manager", "executable": "lifecycle_manager",
                      "name": "lifecycle_manager_metareason", "namespace": a["namespace"],
                      "parameters": [{"autostart": True, "node_names": names,
                                      "bond_timeout": 4.0 if bond_available else 0.0}],
                      "remappings": [], "arguments": []})
    return specs
