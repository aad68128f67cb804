"""Which action type the planner serves, and Nav2's error codes for this package's failures.

``nav2_msgs/action/ComputePathToPose`` where Nav2 is installed (an apt ROS install), else the
same-shaped ``metareason_msgs/action/ComputePathToPose`` built at set-up; None where neither
is importable (then only ``make_plan`` serves).
"""
from __future__ import annotations

# Nav2's ComputePathToPose result codes (nav2_msgs Jazzy).
NAV2_ERROR_CODES = {
    "NONE": 0, "UNKNOWN": 200, "INVALID_PLANNER": 201, "TF_ERROR": 202,
    "START_OUTSIDE_MAP": 203, "GOAL_OUTSIDE_MAP": 204, "START_OCCUPIED": 205,
    "GOAL_OCCUPIED": 206, "TIMEOUT": 207, "NO_VALID_PATH": 208,
}
# This package's codes that Nav2 has no number for go out as UNKNOWN, the name in error_msg.
_ALIASES = {"WRONG_FRAME": "TF_ERROR", "INVALID_PLANNER_PARAM": "INVALID_PLANNER"}


def nav2_error_code(code: str) -> int:
    """Nav2's number for one of this package's failure codes (UNKNOWN where it has none)."""
    return NAV2_ERROR_CODES.get(_ALIASES.get(code, code), NAV2_ERROR_CODES["UNKNOWN"])


def compute_path_to_pose():
    """(action type, the package it came from) or (None, None)."""
    try:
        from nav2_msgs.action import ComputePathToPose
        return ComputePathToPose, "nav2_msgs"
    except ImportError:
        pass
    try:
        from metareason_msgs.action import ComputePathToPose
        return ComputePathToPose, "metareason_msgs"
    except ImportError:
        return None, None
