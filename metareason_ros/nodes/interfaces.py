"""Which Nav2-shaped interface types the planner serves, and Nav2's error codes for its failures.

Under the project's own names (``metareason/compute_path_to_pose``, ...) the types come from
``metareason_msgs`` (Nav2's definitions plus per-step feedback), else from ``nav2_msgs``; in
planner_server mode (Nav2's names, for bt_navigator) only from ``nav2_msgs``: the real package
where Nav2 is installed, else the stand-in built from Jazzy's definitions by
scripts/build_msgs.py (the same type hashes). (None, None) where none has it (then the matching
endpoint is not served). The accessors return ``(type, package it came from)``.
"""
from __future__ import annotations

import importlib

# Nav2's ComputePathToPose result codes (nav2_msgs Jazzy).
NAV2_ERROR_CODES = {
    "NONE": 0, "UNKNOWN": 200, "INVALID_PLANNER": 201, "TF_ERROR": 202,
    "START_OUTSIDE_MAP": 203, "GOAL_OUTSIDE_MAP": 204, "START_OCCUPIED": 205,
    "GOAL_OCCUPIED": 206, "TIMEOUT": 207, "NO_VALID_PATH": 208,
}
# Nav2's ComputePathThroughPoses result codes (nav2_msgs Jazzy): the same failures in the 300s,
# and NO_VIAPOINTS_GIVEN for an empty goals list.
NAV2_THROUGH_POSES_ERROR_CODES = {
    "NONE": 0, "UNKNOWN": 300, "INVALID_PLANNER": 301, "TF_ERROR": 302,
    "START_OUTSIDE_MAP": 303, "GOAL_OUTSIDE_MAP": 304, "START_OCCUPIED": 305,
    "GOAL_OCCUPIED": 306, "TIMEOUT": 307, "NO_VALID_PATH": 308, "NO_VIAPOINTS_GIVEN": 309,
}
# This package's codes that Nav2 has no number for go out as UNKNOWN, the name in error_msg.
_ALIASES = {"WRONG_FRAME": "TF_ERROR", "INVALID_PLANNER_PARAM": "INVALID_PLANNER"}


def _code(table: dict[str, int], code: str) -> int:
    return table.get(_ALIASES.get(code, code), table["UNKNOWN"])


def nav2_error_code(code: str) -> int:
    """Nav2's ComputePathToPose number for one of this package's failure codes (UNKNOWN where
    it has none)."""
    return _code(NAV2_ERROR_CODES, code)


def nav2_through_poses_error_code(code: str) -> int:
    """Nav2's ComputePathThroughPoses number for one of this package's failure codes (UNKNOWN
    where it has none)."""
    return _code(NAV2_THROUGH_POSES_ERROR_CODES, code)


def _nav2_or_ours(kind: str, name: str, nav2_only: bool = False):
    """(type, package) for `<package>.<kind>.<name>`: metareason_msgs first (nav2_msgs only with
    ``nav2_only``); (None, None) if absent."""
    for package in ("nav2_msgs",) if nav2_only else ("metareason_msgs", "nav2_msgs"):
        try:
            return getattr(importlib.import_module(f"{package}.{kind}"), name), package
        except (ImportError, AttributeError):  # not installed, or a release without the type
            continue
    return None, None


def compute_path_to_pose(nav2_only: bool = False):
    """(ComputePathToPose action type, the package it came from) or (None, None)."""
    return _nav2_or_ours("action", "ComputePathToPose", nav2_only)


def compute_path_through_poses(nav2_only: bool = False):
    """(ComputePathThroughPoses action type, the package it came from) or (None, None)."""
    return _nav2_or_ours("action", "ComputePathThroughPoses", nav2_only)


def is_path_valid(nav2_only: bool = False):
    """(IsPathValid service type, the package it came from) or (None, None)."""
    return _nav2_or_ours("srv", "IsPathValid", nav2_only)


def occupancy_grid_update():
    """map_msgs/OccupancyGridUpdate (Nav2's ``<costmap>_updates``: the real map_msgs, or the
    stand-in scripts/build_msgs.py builds where no wheel exists), or None."""
    try:
        from map_msgs.msg import OccupancyGridUpdate  # optional: built by scripts/build_msgs.py
    except ImportError:
        return None
    return OccupancyGridUpdate
