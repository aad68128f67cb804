"""Built-in stopping policies that need no model file (the core's Policy interface).

- ``fraction``: stop at step round(fraction x T), a fixed share of the running time; what
  ``policy: auto`` runs (and logs) when no trained policy file is installed yet.
- ``none``: never stop; the planner runs to its running time.
"""
from __future__ import annotations

import math

from metareason_ros.core.policies.base import EpisodeContext, Policy


class FractionPolicy(Policy):
    """Stop at step round(fraction x T): a fixed share of the running time."""

    name = "fraction"

    def __init__(self, fraction: float = 0.3):
        if not (math.isfinite(fraction) and 0.0 <= fraction <= 1.0):
            raise ValueError(f"stop_fraction must be in [0, 1], got {fraction!r}")
        self.fraction = float(fraction)
        self.stop_step = 0

    def reset(self, context: EpisodeContext) -> None:
        self.stop_step = int(round(self.fraction * context.steps))

    def decide(self, step: int, cost: float) -> bool:
        return step >= self.stop_step


class NeverStopPolicy(Policy):
    name = "none"

    def reset(self, context: EpisodeContext) -> None:
        pass

    def decide(self, step: int, cost: float) -> bool:
        return False


BUILTIN_POLICIES = {"fraction": FractionPolicy, "none": NeverStopPolicy}
