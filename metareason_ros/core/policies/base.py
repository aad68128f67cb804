"""The stopping-policy interface.

A policy is reset at the start of an episode with the episode's context, then asked at every
decision step whether to stop, given only the newest profile sample. It keeps whatever summary
of the history it needs itself, so each decision costs constant time. Evaluation replays
recorded profiles through exactly these calls; the meta-reasoner node makes them on live samples.

Beyond the two abstract calls, every policy has ``run_episode`` (one recorded profile through
reset/decide) and ``stop_steps`` (many profiles at once). The default ``stop_steps`` is the plain
loop over reset/decide; policies whose per-step work is heavy (the neural ones) override it with a
batched computation of the same decisions, and the tests check that both agree.
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

from metareason_ros.core.planning.profile import quality


@dataclass(frozen=True)
class EpisodeContext:
    """What is known when an episode starts (phase 2 begins at the first solution).

    w: utility trade-off; predicted_optimum: the normaliser's predicted optimal cost (same unit
    as the profile's costs); first_cost: the first feasible cost (the "worst" of q); steps: T;
    levels: Q (quality is floored to multiples of 1 / Q); running_time: seconds of phase 2.
    """

    w: float
    predicted_optimum: float
    first_cost: float
    steps: int = 200
    levels: int = 30
    running_time: float = 2.0


def quality_level(cost: float, worst: float, optimal: float, levels: int) -> int:
    """Q * q for one sample, exactly as :func:`metareason_ros.core.planning.profile.quality` floors it.

    The scalar twin of the vectorised function, for the per-step path (a numpy call per step
    costs more than the whole decision); ``test_policies`` checks that the two agree.
    """
    span = worst - optimal
    if not span > 1e-12:
        return levels
    q = (worst - cost) / span
    if q != q:  # NaN cost: nothing is known; treat as the first solution's quality
        return 0
    q = 0.0 if q < 0.0 else (1.0 if q > 1.0 else q)
    return int(math.floor(q * levels + 1e-9))


def gain_ratio(context: EpisodeContext) -> float:
    """What the normaliser says is still to gain: (first - predicted optimum) / first, in [0, 1]."""
    if not (context.first_cost > 0 and math.isfinite(context.first_cost)):
        return 0.0
    r = (context.first_cost - context.predicted_optimum) / context.first_cost
    return 0.0 if not r > 0 else (1.0 if r > 1 else float(r))


class HistoryTracker:
    """The incremental history summary every learned policy reads, in O(1) per step.

    After ``update(step, cost)``: ``level`` = Q q_i, ``prev_level`` = Q q_{i-1} (q_{-1} := q_0),
    ``flatness`` = previous consecutive steps with the same quality, ``jump`` = level - prev_level
    (so slope = jump / Q * T), ``improvements`` = steps whose quality rose, ``t`` = i / T, ``q``.
    Matches :func:`metareason_ros.core.planning.profile.features` (tested).
    """

    __slots__ = ("worst", "optimal", "levels", "steps", "level", "prev_level", "flatness",
                 "jump", "improvements", "t", "q", "step", "since_improvement")

    def __init__(self, context: EpisodeContext):
        self.worst = float(context.first_cost)
        self.optimal = float(context.predicted_optimum)
        self.levels = int(context.levels)
        self.steps = int(context.steps)
        self.step = -1
        self.level = 0
        self.prev_level = 0
        self.flatness = 0
        self.jump = 0
        self.improvements = 0
        self.since_improvement = 0
        self.t = 0.0
        self.q = 0.0

    def update(self, step: int, cost: float) -> None:
        lv = quality_level(cost, self.worst, self.optimal, self.levels)
        if self.step < 0:
            self.prev_level = lv
            self.flatness = 0
            self.jump = 0
            self.since_improvement = 0
        else:
            self.prev_level = self.level
            if lv < self.level:  # costs never rise; guard against a noisy normaliser anyway
                lv = self.level
            if lv == self.level:
                self.flatness += 1
                self.jump = 0
                self.since_improvement += 1
            else:
                self.flatness = 0
                self.jump = lv - self.level
                self.improvements += 1
                self.since_improvement = 0
        self.level = lv
        self.step = int(step)
        self.t = step / self.steps
        self.q = lv / self.levels


class Policy(abc.ABC):
    """reset(context) once per episode, then decide(step, cost) -> True to stop, at each step."""

    name: str = "policy"

    @abc.abstractmethod
    def reset(self, context: EpisodeContext) -> None:
        """Start a new episode; forget everything about the previous one."""

    @abc.abstractmethod
    def decide(self, step: int, cost: float) -> bool:
        """The sample of decision step ``step`` (0..T) is ``cost``; True means stop now."""

    # -- replaying recorded profiles
    def run_episode(self, costs, context: EpisodeContext) -> int:
        """The step at which this policy stops on one recorded profile (T if it never does)."""
        self.reset(context)
        last = len(costs) - 1
        for i in range(last + 1):
            if self.decide(i, float(costs[i])):
                return i
        return last

    def stop_steps(self, costs, contexts) -> np.ndarray:
        """Stop steps for many profiles: costs (N, T + 1), one context each."""
        costs = np.asarray(costs, dtype=float)
        return np.array([self.run_episode(c, ctx) for c, ctx in zip(costs, contexts)],
                        dtype=np.int64)

    def describe(self) -> dict:
        """A small JSON-able description (name and parameters) for reports."""
        return {"name": self.name}


def levels_of(costs, contexts) -> np.ndarray:
    """Q q for many profiles as the policies see them (predicted optimum of each context)."""
    costs = np.asarray(costs, dtype=float)
    worst = np.array([c.first_cost for c in contexts], dtype=float)
    opt = np.array([c.predicted_optimum for c in contexts], dtype=float)
    Q = contexts[0].levels if len(contexts) else 30
    q = quality(costs, worst, opt, Q)
    lv = np.rint(np.nan_to_num(q, nan=0.0) * Q).astype(np.int64)
    return np.maximum.accumulate(lv, axis=-1)
