"""Stopping policies: one interface, the same objects in evaluation and in the ROS node."""
from metareason_ros.core.policies.base import EpisodeContext, Policy
from metareason_ros.core.policies.registry import load_policy_for

__all__ = ["EpisodeContext", "Policy", "load_policy_for"]
