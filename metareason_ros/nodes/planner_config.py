"""planner_node's parameters: their table, their validation, and what a request plans with.

One place for what the parameters mean, so the node, ``metareason demo`` and the tests check
them alike. Nav2's planner ids: ``planner_plugins`` names the ids a client may send as
``planner_id`` (default ``["GridBased"]``, the id of every default Nav2 behavior tree), and
``<id>.plugin`` / ``<id>.planner_params`` say which OMPL planner each id runs (empty: the
``planner`` and ``planner_params`` parameters).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from rclpy.parameter import Parameter

from metareason_ros.core import defaults
from metareason_ros.core.planning.planner import (ANYTIME_PLANNERS, GUIDE_MODES, PlannerSpec,
                                                  PlanningError, RunConfig, guide_for)
from metareason_ros.nodes.map_input import (MAP_PARAMETERS, float_range, int_range,
                                            validate_map_values)

CLOCKS = ("wall", "work")

# Options both planner_node and `metareason demo` take: name -> (default, description, extra).
PLANNER_OPTIONS = {
    "planner": (defaults.PLANNER, "OMPL anytime planner", {
        "additional_constraints": "one of " + ", ".join(ANYTIME_PLANNERS)}),
    "planner_params": ("", "the planner's OMPL parameters as 'key=value' pairs separated by "
                       "spaces or commas, e.g. 'range=100 goal_bias=0.05' (RRT* family "
                       "default: range = 0.2 x the map's larger side)", {}),
    "running_time": (defaults.RUNNING_TIME, "seconds of phase 2 (improvement after the first solution)",
                     {"floating_point_range": float_range(0.01, 3600.0)}),
    "steps": (defaults.STEPS, "decision steps T; the profile has T + 1 samples",
              {"integer_range": int_range(1, 100000)}),
    "guide": (defaults.GUIDE, "guided sampling near the relaxed 2D route from start to goal "
              "(RRT*, PRM*, Lazy PRM*): on, off, or auto (on for maps of more than 512 x 512 "
              "cells; the paper's maps and the shipped models' profiles plan unguided)",
              {"additional_constraints": "auto, on or off (YAML's unquoted on / off, read as "
               "booleans, are taken as on / off)", "dynamic_typing": True}),
    "phase1_time": (defaults.PHASE1_TIME, "seconds allowed to find a first solution (then TIMEOUT)",
                    {"floating_point_range": float_range(0.01, 3600.0)}),
    "instances": (1, "planner instances per request, each a worker process of its own (one "
                  "per core) seeded seed + i; the profile is their best cost at each step, "
                  "one stop ends all, the best path returns; > 1 needs clock wall",
                  {"integer_range": int_range(1, 16), "read_only": True}),
}

# name -> (default, description, extra descriptor fields). A default of a Parameter.Type
# declares the parameter without a value (unset until given).
PARAMETERS = {
    **PLANNER_OPTIONS,
    "planner_plugins": (["GridBased"], "Nav2's planner ids this node answers as planner_id "
                        "(each runs <id>.plugin with <id>.planner_params; empty planner_id "
                        "with one id: that one)", {"read_only": True}),
    "goal_tolerance": (0.0, "goal tolerance in OMPL's SE(2) distance (m + 0.5 x rad) where a "
                       "path may end before its last stretch to the exact goal pose; 0: "
                       "min(1, 2 map cells)", {"floating_point_range": float_range(0.0, 1e6)}),
    "path_resolution": (0.0, "metres between consecutive poses of a returned path; 0: the "
                        "map's resolution", {"floating_point_range": float_range(0.0, 1e6)}),
    "clock": (defaults.CLOCK, "wall: steady clock; work: planner work (repeatable with a seed)",
              {"additional_constraints": "wall or work"}),
    "seed": (-1, "OMPL random seed; -1: not seeded",
             {"integer_range": int_range(-1, 2**31 - 1)}),
    "start": (Parameter.Type.DOUBLE_ARRAY, "[x, y, yaw] start for goal_pose requests when no "
              "initialpose has been received and TF has no robot pose (unset by default)", {}),
    "global_frame": ("map", "Nav2's global_frame: the frame plans are made in; the robot's "
                     "pose is looked up in TF from it", {"read_only": True}),
    "robot_base_frame": ("base_link", "Nav2's robot_base_frame: the robot's frame in TF "
                         "(the start of use_start false requests)", {"read_only": True}),
    "transform_tolerance": (0.3, "seconds a TF lookup waits for a transform to exist "
                            "(Nav2's transform_tolerance, the costmap's default); the latest "
                            "transform is used whatever its age, as in Nav2",
                            {"floating_point_range": float_range(0.0, 3600.0)}),
    "planner_server_mode": (False, "serve Nav2's planner_server interfaces under Nav2's names "
                            "(compute_path_to_pose, compute_path_through_poses, is_path_valid) "
                            "with nav2_msgs' types, for bt_navigator's stock behaviour trees; "
                            "run the node named planner_server (docs/ros.md). False: the "
                            "project's own metareason/ names", {"read_only": True}),
    "map_wait_time": (30.0, "seconds a request waits for the first map to be built",
                      {"floating_point_range": float_range(0.0, 3600.0)}),
    "timing_log": ("", "if set, append one JSON line of step timings per episode to this file "
                   "(used by `metareason bench ros`)", {}),
    **MAP_PARAMETERS,
}


def plugin_parameters(ids) -> dict:
    """The per-id parameters (``<id>.plugin``, ``<id>.planner_params``) of ``planner_plugins``."""
    out = {}
    for pid in ids:
        out[f"{pid}.plugin"] = ("", f"OMPL planner of planner id {pid!r} (one of "
                                f"{', '.join(ANYTIME_PLANNERS)}); empty: the planner "
                                "parameter", {})
        out[f"{pid}.planner_params"] = ("", f"OMPL parameters of planner id {pid!r} "
                                        "('key=value' pairs; with an empty plugin: the "
                                        "planner_params parameter)", {})
    return out


def parse_planner_params(text: str, field: str = "planner_params") -> dict:
    out = {}
    for item in text.replace(",", " ").split():
        if "=" not in item:
            raise ValueError(f"{field}: expected key=value, got {item!r}")
        k, v = item.split("=", 1)
        if not k.strip() or not v.strip():
            raise ValueError(f"{field}: expected key=value, got {item!r}")
        out[k.strip()] = v.strip()
    return out


_DUMMY_SI = None


def check_planner(name: str, params: dict, field: str = "planner_params") -> None:
    """Raise ValueError if OMPL's planner ``name`` does not take these parameters."""
    global _DUMMY_SI
    # lazy: without OMPL the node still starts far enough to say what to install (_runner.py)
    from metareason_ros.core.planning._ompl import ob, og  # lazy: pulls ompl

    spec = PlannerSpec(name, params)  # raises PlanningError (a ValueError) for a bad name
    if _DUMMY_SI is None:
        space = ob.SE2StateSpace()
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0.0)
        bounds.setHigh(1.0)
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(ob.StateValidityCheckerFn(lambda s: True))
        si.setup()
        _DUMMY_SI = (space, si)
    pl = getattr(og, name)(_DUMMY_SI[1])
    ps = pl.params()
    for key, value in spec.params.items():
        if not ps.hasParam(key):
            raise ValueError(f"{field}: {name} has no parameter {key!r}; it has "
                             f"{', '.join(sorted(ps.getParams().keys()))}")
        if not ps.setParam(key, str(value)):
            raise ValueError(f"{field}: {name} rejects {key}={value}")


def is_nav2_plugin(name: str) -> bool:
    """A Nav2 plugin class name (``nav2_navfn_planner::NavfnPlanner``, the older
    ``nav2_navfn_planner/NavfnPlanner``), as the stock nav2_params.yaml gives ``<id>.plugin``."""
    return "::" in name or "/" in name


def ompl_plugin(values: dict, pid: str) -> str:
    """``<id>.plugin`` when it names an OMPL planner; "" when it is empty or a Nav2 class (the
    node's ``planner`` runs instead)."""
    plugin = values.get(f"{pid}.plugin") or ""
    return "" if is_nav2_plugin(plugin) else plugin


def nav2_plugin_warnings(values: dict) -> list:
    """One line per planner id whose ``<id>.plugin`` is a Nav2 plugin class: what runs instead."""
    out = []
    for pid in values.get("planner_plugins") or ():
        plugin = values.get(f"{pid}.plugin") or ""
        if is_nav2_plugin(plugin):
            out.append(f"{pid}.plugin: {plugin!r} is a Nav2 planner plugin; planner id "
                       f"{pid!r} runs the OMPL planner {values['planner']} (the planner "
                       f"parameter) instead. Set {pid}.plugin to one of "
                       f"{', '.join(ANYTIME_PLANNERS)} to choose another")
    return out


def _check_ids(ids) -> str | None:
    ids = list(ids or [])
    for pid in ids:
        if not pid or any(c in pid for c in " ./"):
            return (f"planner_plugins: {pid!r} is not an id (non-empty, no spaces, dots or "
                    "slashes), e.g. [\"GridBased\"]")
    if len(set(ids)) != len(ids):
        return f"planner_plugins: ids must be unique, got {ids}"
    return None


def validate(values: dict) -> str | None:
    """The reason a full set of parameter values is invalid, or None (per-id parameters that
    are absent count as empty)."""
    try:
        if values["planner"] not in ANYTIME_PLANNERS:
            return (f"planner: {values['planner']!r} is not one of "
                    f"{', '.join(ANYTIME_PLANNERS)}")
        check_planner(values["planner"], parse_planner_params(values["planner_params"]))
        reason = _check_ids(values.get("planner_plugins"))
        if reason:
            return reason
        for pid in values.get("planner_plugins") or ():
            plugin = ompl_plugin(values, pid)
            if plugin and plugin not in ANYTIME_PLANNERS:
                return (f"{pid}.plugin: {plugin!r} is neither one of "
                        f"{', '.join(ANYTIME_PLANNERS)} nor a Nav2 plugin class (a name with "
                        "'::', whose place the planner parameter's OMPL planner takes)")
            if plugin:
                field = f"{pid}.planner_params"
                check_planner(plugin, parse_planner_params(values.get(field) or "", field),
                              field)
    except (ValueError, PlanningError) as exc:
        return getattr(exc, "message", None) or str(exc)
    guide = values.get("guide", defaults.GUIDE)
    if not isinstance(guide, bool) and guide not in GUIDE_MODES:
        return f"guide: must be auto, on or off, got {values['guide']!r}"
    if values["clock"] not in CLOCKS:
        return f"clock: must be wall or work, got {values['clock']!r}"
    if values.get("instances", 1) > 1 and values["clock"] != "wall":
        return (f"instances: {values['instances']} instances need clock wall (the steady "
                f"clock the worker processes share), not {values['clock']!r}")
    start = values.get("start")
    if start is not None and (len(start) != 3 or not all(math.isfinite(v) for v in start)):
        return f"start: expected three finite numbers [x, y, yaw], got {list(start)}"
    for name in ("global_frame", "robot_base_frame"):
        if name in values and not values[name]:
            return f"{name}: must not be empty"
    if values.get("global_frame", values["frame_id"]) != values["frame_id"]:
        return (f"global_frame: {values['global_frame']!r} differs from frame_id "
                f"{values['frame_id']!r} (the map's frame): plans are made in the map's frame, "
                "so set both to the same frame")
    return validate_map_values(values)


def resolve_planner(values: dict, planner_id: str = "") -> tuple[str, PlannerSpec]:
    """(the id used, the OMPL planner) for a request's ``planner_id``, as Nav2's planner server
    resolves it: an id of ``planner_plugins``; empty with one id: that one; an OMPL planner's
    own name also serves. PlanningError INVALID_PLANNER (Nav2's 201) otherwise."""
    ids = list(values.get("planner_plugins") or [])
    pid = planner_id
    if not pid and len(ids) == 1:
        pid = ids[0]
    if pid in ids:
        plugin = ompl_plugin(values, pid)
        if plugin:
            field = f"{pid}.planner_params"
            return pid, PlannerSpec(plugin, parse_planner_params(values.get(field) or "",
                                                                 field))
        return pid, PlannerSpec(values["planner"],
                                parse_planner_params(values["planner_params"]))
    if not pid:
        if not ids:
            return "", PlannerSpec(values["planner"],
                                   parse_planner_params(values["planner_params"]))
        raise PlanningError("INVALID_PLANNER", f"planner_id: empty, and planner_plugins has "
                            f"{len(ids)} ids ({', '.join(ids)}): name one")
    if pid in ANYTIME_PLANNERS:
        params = parse_planner_params(values["planner_params"]) \
            if pid == values["planner"] else {}
        return pid, PlannerSpec(pid, params)
    raise PlanningError("INVALID_PLANNER", f"planner_id: {pid!r} is not one of planner_plugins "
                        f"({', '.join(ids) or 'none'}) nor an OMPL planner "
                        f"({', '.join(ANYTIME_PLANNERS)})")


@dataclass(frozen=True)
class RequestPlan:
    """What one request plans with."""

    planner_id: str
    spec: PlannerSpec
    config: RunConfig


def run_config(values: dict, workspace, planner_id: str = "") -> RequestPlan:
    """The planner and run for a request on ``workspace``; defaults that depend on the map (goal
    tolerance, path resolution; the range: ``planner.default_params``) are scaled to it."""
    pid, spec = resolve_planner(values, planner_id)
    seed = values["seed"] if values["seed"] >= 0 else None
    tolerance = values["goal_tolerance"] or min(1.0, 2.0 * workspace.resolution)
    return RequestPlan(pid, spec, RunConfig(
        running_time=values["running_time"], steps=values["steps"],
        phase1_time=values["phase1_time"], goal_tolerance=tolerance, seed=seed,
        clock=values["clock"], path_resolution=values["path_resolution"] or workspace.resolution,
        exact_goal=True, guide=guide_for(values.get("guide", defaults.GUIDE), workspace)))


def footprint_fit_warning(robot, workspace, values: dict) -> str:
    """A warning when the robot cannot fit the map: its circumscribed radius exceeds a quarter
    of the map's shorter side (e.g. the default L footprint on a building map); "" otherwise."""
    shorter = min(workspace.size_m)
    radius = robot.circumscribed_radius
    if radius <= 0.25 * shorter:
        return ""
    given = "robot_radius" if (values.get("robot_radius") or 0) > 0 else "footprint"
    return (f"the robot cannot fit this map: its footprint's circumscribed radius "
            f"{radius:.3g} m exceeds a quarter of the map's shorter side ({shorter:.3g} m); "
            f"requests will fail with START_OCCUPIED / GOAL_OCCUPIED. Set footprint (a "
            f"polygon) or robot_radius to your robot's, in metres (now {given}: "
            f"{describe_robot(robot)})")


def describe_robot(robot) -> str:
    """The footprint in words, for error messages (the one the checks use, padding included)."""
    radii = (f"circumscribed radius {robot.circumscribed_radius:.3g} m, inscribed "
             f"{robot.inscribed_radius:.3g} m")
    if len(robot.footprint) > 8:  # a round robot's polygon: the radii say it
        return f"a {len(robot.footprint)}-gon, {radii}"
    pts = ", ".join(f"[{x:.3g}, {y:.3g}]" for x, y in robot.footprint)
    return f"[{pts}], {radii}"
