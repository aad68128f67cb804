"""Performance profiles and the paper's maths on them, vectorised over many profiles.

A profile is the best path cost at T + 1 evenly spaced decision steps, step 0 being the first
feasible solution (time 0) and step T the running time. Normalised time t_i = i / T. Normalised
quality q = (worst - cost) / (worst - optimal), worst = the first feasible cost and optimal from a
normaliser, clipped to [0, 1] and floored to one of Q + 1 levels (flooring never credits a run
with quality it has not reached). U(q, t) = w q - (1 - w) t.

After a stop at step k, steps k+1..T were never observed: their costs and times are NaN.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Profile:
    """One run's performance profile: costs and steady-clock times at the T + 1 decision steps."""

    costs: np.ndarray  # (T + 1,) best path length at each step; NaN after a stop
    times: np.ndarray  # (T + 1,) seconds since the first solution when sampled; NaN after a stop
    running_time: float  # seconds of phase 2
    first_solution_time: float  # seconds of phase 1
    stop_step: int  # last observed step (T when the run used its whole running time)
    planner: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.costs) - 1

    @property
    def first_cost(self) -> float:
        return float(self.costs[0])

    @property
    def final_cost(self) -> float:
        return float(self.costs[self.stop_step])

    def nominal_times(self) -> np.ndarray:
        return np.linspace(0.0, self.running_time, self.steps + 1)

    def to_dict(self) -> dict:
        return {"costs": [None if not np.isfinite(c) else float(c) for c in self.costs],
                "times": [None if not np.isfinite(t) else float(t) for t in self.times],
                "running_time": self.running_time,
                "first_solution_time": self.first_solution_time,
                "stop_step": int(self.stop_step), "planner": self.planner, "meta": self.meta}


def profile_from_events(times, costs, running_time: float, steps: int) -> np.ndarray:
    """The T + 1 costs a run would have recorded with budget ``running_time`` and ``steps``,
    from its improvement events (``PlanResult.events``: the first solution at time 0, then each
    new best cost with the time of the observation before it, so that the sample at step i
    holds exactly the events with time < i x dt).

    On the work clock and the same seed this equals the direct run of that budget: exactly for
    RRT*, Lazy PRM* and the other planners that run in one ``solve()``, and for PRM* (run in
    slices) when both budgets' steps R / T are multiples of planning.SLICE (5 ms), as the
    1, 2 and 5 s budgets at T = 200 are. The caller checks that the events cover
    ``running_time`` (the recording's budget).
    """
    times = np.asarray(times, dtype=float)
    costs = np.asarray(costs, dtype=float)
    if len(times) == 0 or times[0] != 0.0:
        raise ValueError("events: the first event must be the first solution, at time 0")
    t = np.arange(steps + 1, dtype=float) * (running_time / steps)
    idx = np.searchsorted(times, t, side="left") - 1
    idx[0] = 0
    return costs[np.maximum(idx, 0)]


def normalised_time(steps: int) -> np.ndarray:
    """t_i = i / T for i = 0..T."""
    return np.arange(steps + 1, dtype=float) / steps


def quality(costs, worst, optimal, levels: int | None = 30) -> np.ndarray:
    """Normalised quality per step; ``levels`` = Q floors it to multiples of 1 / Q (None: exact).

    costs (..., T + 1); worst and optimal broadcast against the leading axes. A degenerate run
    whose first cost already equals the optimum has q = 1 throughout.
    """
    costs = np.asarray(costs, dtype=float)
    worst = np.asarray(worst, dtype=float)[..., None]
    optimal = np.asarray(optimal, dtype=float)[..., None]
    span = worst - optimal
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(span > 1e-12, (worst - costs) / np.where(span > 1e-12, span, 1.0), 1.0)
    q = np.clip(q, 0.0, 1.0)
    q = np.where(np.isnan(costs), np.nan, q)
    if levels is not None:
        q = np.floor(q * levels + 1e-9) / levels
    return q


def utility(q, t, w) -> np.ndarray:
    """U(q, t) = w q - (1 - w) t."""
    return np.asarray(w) * np.asarray(q) - (1.0 - np.asarray(w)) * np.asarray(t)


def oracle_stop(q, w) -> np.ndarray:
    """The step maximising U(q_j, t_j) per profile (the first one on ties); q (..., T + 1)."""
    q = np.asarray(q, dtype=float)
    u = utility(q, normalised_time(q.shape[-1] - 1), w)
    return np.argmax(np.where(np.isnan(u), -np.inf, u), axis=-1)


def features(q) -> dict:
    """The paper's history features at every step, for profiles q (..., T + 1).

    q_prev: q_{i-1} (q_{-1} := q_0); slope: (q_i - q_{i-1}) / (t_i - t_{i-1}) (0 at step 0);
    flatness: how many previous consecutive steps had quality equal to q_i.
    """
    q = np.asarray(q, dtype=float)
    steps = q.shape[-1] - 1
    q_prev = np.concatenate([q[..., :1], q[..., :-1]], axis=-1)
    slope = (q - q_prev) * steps
    same = np.concatenate([np.zeros_like(q[..., :1], dtype=bool), q[..., 1:] == q[..., :-1]],
                          axis=-1)
    # flatness_i = flatness_{i-1} + 1 where q_i == q_{i-1}, else 0: a run-length count.
    idx = np.arange(q.shape[-1])
    last_change = np.maximum.accumulate(np.where(same, 0, idx), axis=-1)
    flatness = idx - last_change
    t = np.broadcast_to(normalised_time(steps), q.shape)
    return {"q": q, "q_prev": q_prev, "t": t, "slope": slope, "flatness": flatness}
