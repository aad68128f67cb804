"""Which Nav2-shaped interface types the planner serves, and Nav2's error codes for its failures.

Each type comes from ``nav2_msgs`` where Nav2 is installed (an apt ROS install), else from the
same-shaped ``metareason_msgs`` built at set-up; (None, None) where neither has it (then the
matching endpoint is not served). The accessors return ``(type, package it came from)``.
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


def _nav2_or_ours(kind: str, name: str):
    """(type, package) for `<package>.<kind>.<name>`, nav2_msgs first; (None, None) if absent."""
    for package in ("nav2_msgs", "metareason_msgs"):
        try:
            return getattr(importlib.import_module(f"{package}.{kind}"), name), package
        except (ImportError, AttributeError):  # not installed, or a release without the type
            continue
    return None, None


def compute_path_to_pose():
    """(ComputePathToPose action type, the package it came from) or (None, None)."""
    return _nav2_or_ours("action", "ComputePathToPose")


def compute_path_through_poses():
    """(ComputePathThroughPoses action type, the package it came from) or (None, None)."""
    return _nav2_or_ours("action", "ComputePathThroughPoses")


def is_path_valid():
    """(IsPathValid service type, the package it came from) or (None, None)."""
    return _nav2_or_ours("srv", "IsPathValid")
