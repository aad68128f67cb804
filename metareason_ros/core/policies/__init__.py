"""Stopping policies: one interface, the same objects in evaluation and in the ROS node."""
from metareason_ros.core.policies.base import EpisodeContext, Policy


def load_policy_for(model_dir, method: str, planner: str, w: float | None = None) -> Policy:
    """See :func:`metareason_ros.core.policies.registry.load_policy_for` (imported lazily so that
    importing the interface does not import every policy module)."""
    from metareason_ros.core.policies.registry import load_policy_for as _load

    return _load(model_dir, method, planner, w)


__all__ = ["EpisodeContext", "Policy", "load_policy_for"]
