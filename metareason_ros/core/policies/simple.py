"""The oracle and the baselines a user would otherwise pick.

- :class:`OraclePolicy`: stops at argmax_j U(q_j, t_j) of the whole profile (upper bound). It is
  primed with the profile's true quality levels before each episode (``prime``).
- :class:`FixedTimePolicy` (the paper's fixed time: the mean of the training oracle's stop steps)
  and :class:`BestFixedTimePolicy` (the step that maximises mean training utility).
- :class:`FixedQualityPolicy` (the paper's fixed quality: stop when Q q reaches the mean of the
  training oracle's stop qualities, Q q in [0, Q]).
- :class:`CostConvergencePolicy`: OMPL's ``CostConvergenceTerminationCondition`` (MoveIt's
  ``CostConvergence[window,epsilon]``) replayed on the sampled profile, defaults (10, 0.1) or tuned.
- :class:`RandomStopPolicy`: stops at a uniformly random step (a floor for the tests).

Per-w parameters are kept in a table over the trade-offs they were fitted for; ``reset`` takes
the nearest one (best fixed time needs no table: it keeps the mean training quality per step).
"""
from __future__ import annotations

import math

import numpy as np

from metareason_ros.core.planning.profile import normalised_time, oracle_stop
from metareason_ros.core.policies.base import EpisodeContext, Policy, quality_level

W_GRID = tuple(round(0.05 * k, 2) for k in range(1, 20))  # 0.05 .. 0.95


def nearest(ws, w: float) -> int:
    ws = np.asarray(ws, dtype=float)
    return int(np.argmin(np.abs(ws - w)))


def fit_grid(ws) -> np.ndarray:
    """The trade-offs a per-w table is fitted for: the requested ones plus the 0.05 grid."""
    return np.unique(np.round(np.concatenate([np.asarray(ws, float), W_GRID]), 6))


class OraclePolicy(Policy):
    """Sees the whole profile: ``prime(true_levels)`` before ``reset``; stops at the best step."""

    name = "oracle"

    def __init__(self):
        self._levels = None
        self._target = 0

    def prime(self, levels_true) -> None:
        self._levels = np.asarray(levels_true)

    def reset(self, context: EpisodeContext) -> None:
        if self._levels is None:
            raise ValueError("oracle: prime(levels) with the whole profile before reset")
        q = self._levels / context.levels
        self._target = int(oracle_stop(q, context.w))
        self._levels = None

    def decide(self, step: int, cost: float) -> bool:
        return step >= self._target

    def stop_steps(self, costs, contexts, levels_true=None) -> np.ndarray:
        if levels_true is None:
            raise ValueError("oracle: stop_steps needs levels_true (the whole true profiles)")
        Q = contexts[0].levels
        w = np.array([c.w for c in contexts])
        q = np.asarray(levels_true) / Q
        t = normalised_time(q.shape[1] - 1)
        u = w[:, None] * q - (1 - w[:, None]) * t[None, :]
        return np.argmax(u, axis=1)


class _TablePolicy(Policy):
    """A per-w parameter picked at reset from a (w, value) table."""

    def __init__(self, ws, values):
        self.ws = np.asarray(ws, dtype=float)
        self.values = np.asarray(values)
        self.value = self.values[0] if len(self.values) else 0

    def reset(self, context: EpisodeContext) -> None:
        self.value = self.values[nearest(self.ws, context.w)]

    def params(self) -> dict:
        return {}

    def arrays(self) -> dict:
        return {"ws": self.ws, "values": self.values}

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict):
        return cls(arrays["ws"], arrays["values"])

    def describe(self) -> dict:
        return {"name": self.name, "table": dict(zip(self.ws.round(3).tolist(),
                                                     np.asarray(self.values).tolist()))}


def rescaled_step(step: int, trained_steps: int | None, steps: int) -> int:
    """A stop step learned at T = ``trained_steps`` as the same share of the running time at
    T = ``steps`` (unchanged when T is the same or unknown: files made before T was stored)."""
    if not trained_steps or steps == trained_steps:
        return int(step)
    return int(round(step * steps / trained_steps))


class FixedTimePolicy(_TablePolicy):
    """The paper's fixed time: stop at round(mean training oracle stop step); the step is kept
    with its T, so an episode at another T stops at the same share of its running time."""

    name = "fixed_time"

    def __init__(self, ws, values, steps: int | None = None):
        super().__init__(ws, values)
        self.steps = int(steps) if steps else None

    def reset(self, context: EpisodeContext) -> None:
        super().reset(context)
        self.value = rescaled_step(self.value, self.steps, context.steps)

    def decide(self, step: int, cost: float) -> bool:
        return step >= self.value

    def params(self) -> dict:
        return {"steps": self.steps} if self.steps else {}

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict):
        return cls(arrays["ws"], arrays["values"], params.get("steps"))

    @classmethod
    def fit(cls, train, ws):
        ws = fit_grid(ws)
        return cls(ws, np.array([int(round(train.oracle_steps(w).mean())) for w in ws]),
                   train.steps)


class FixedQualityPolicy(_TablePolicy):
    """The paper's fixed quality: stop once Q q >= round(mean of Q q at the training oracle's
    stops) (q as the policy sees it, floored to the Q + 1 levels). The threshold is kept with its
    Q, so an episode with another Q stops at the same quality (a level count alone would never
    be reached with fewer levels)."""

    name = "fixed_quality"

    def __init__(self, ws, values, levels: int | None = None):
        super().__init__(ws, values)
        self.levels = int(levels) if levels else None

    def reset(self, context: EpisodeContext) -> None:
        super().reset(context)
        self._ctx = context
        if self.levels and context.levels != self.levels:
            self.value = math.ceil(self.value * context.levels / self.levels - 1e-9)

    def decide(self, step: int, cost: float) -> bool:
        c = self._ctx
        return quality_level(cost, c.first_cost, c.predicted_optimum, c.levels) >= self.value

    def params(self) -> dict:
        return {"levels": self.levels} if self.levels else {}

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict):
        return cls(arrays["ws"], arrays["values"], params.get("levels"))

    @classmethod
    def fit(cls, train, ws):
        ws = fit_grid(ws)
        lv = train.levels_seen  # the levels the policy will compare with (its normaliser's q)
        vals = []
        for w in ws:
            s = train.oracle_steps(w)
            vals.append(int(round(lv[np.arange(len(lv)), s].mean())))
        return cls(ws, np.array(vals), train.levels)


class BestFixedTimePolicy(Policy):
    """Stop at argmax_i mean training U(q_i, t_i): keeps the mean training quality per step, so
    the best step for any w is computed at reset."""

    name = "best_fixed_time"

    def __init__(self, mean_q):
        self.mean_q = np.asarray(mean_q, dtype=float)
        self.target = 0

    def reset(self, context: EpisodeContext) -> None:
        trained = len(self.mean_q) - 1
        t = normalised_time(trained)
        best = int(np.argmax(context.w * self.mean_q - (1 - context.w) * t))
        self.target = rescaled_step(best, trained, context.steps)

    def decide(self, step: int, cost: float) -> bool:
        return step >= self.target

    @classmethod
    def fit(cls, train, ws=None):
        return cls(train.q_true.mean(axis=0))

    def params(self) -> dict:
        return {}

    def arrays(self) -> dict:
        return {"mean_q": self.mean_q}

    @classmethod
    def from_arrays(cls, params, arrays):
        return cls(arrays["mean_q"])


class CostConvergencePolicy(Policy):
    """OMPL's CostConvergenceTerminationCondition on the sampled profile.

    OMPL (``ompl/base/terminationconditions/CostConvergenceTerminationCondition.cpp``) counts the
    solutions reported through the ProblemDefinition's intermediate-solution callback (the first
    solution included) and keeps a cumulative moving average A of their costs over at most
    ``window`` of them: with n = min(solutions, window), A' = ((n - 1) A + c) / n. It terminates at
    the report where n == window and (1 - eps) A < A' < (1 + eps) A. On a sampled profile a
    "report" is a step whose cost decreased (step 0, the first solution, is the first report);
    several improvements within one step are seen as one. Because costs only decrease, the upper
    bound always holds and the lower one reads A - c < window * eps * A, which for the defaults
    (10, 0.1) always holds: the condition fires at the 10th report whatever the costs.
    Parameters are per w (a table: the defaults for every w, or tuned on training data).
    """

    name = "cost_convergence"

    def __init__(self, ws, windows, epsilons, name: str | None = None):
        self.ws = np.asarray(ws, dtype=float)
        self.windows = np.asarray(windows, dtype=np.int64)
        self.epsilons = np.asarray(epsilons, dtype=float)
        if name:
            self.name = name
        self.window, self.eps = 10, 0.1

    @classmethod
    def defaults(cls, window: int = 10, eps: float = 0.1):
        return cls([0.5], [window], [eps], name="cost_convergence_default")

    def reset(self, context: EpisodeContext) -> None:
        k = nearest(self.ws, context.w)
        self.window, self.eps = int(self.windows[k]), float(self.epsilons[k])
        self._solutions = 0
        self._avg = 0.0
        self._last = float("inf")

    def decide(self, step: int, cost: float) -> bool:
        if not cost < self._last:
            return False
        self._last = cost
        self._solutions += 1
        n = min(self._solutions, self.window)
        new = ((n - 1) * self._avg + cost) / n
        lower, upper = (1.0 - self.eps) * self._avg, (1.0 + self.eps) * self._avg
        self._avg = new
        return n == self.window and lower < new < upper

    # -- tuning on training data: mean true utility over a (window, eps) grid, per w
    @staticmethod
    def _stops(costs, window: int, eps: float) -> np.ndarray:
        T = costs.shape[1] - 1
        out = np.full(len(costs), T, dtype=np.int64)
        for n_i, row in enumerate(costs):
            steps = np.flatnonzero(np.concatenate([[True], row[1:] < row[:-1]]))
            sol, avg = 0, 0.0
            for s in steps:
                c = row[s]
                sol += 1
                n = min(sol, window)
                new = ((n - 1) * avg + c) / n
                lo, hi = (1.0 - eps) * avg, (1.0 + eps) * avg
                avg = new
                if n == window and lo < new < hi:
                    out[n_i] = s
                    break
        return out

    @classmethod
    def fit(cls, train, ws, windows=(1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 30),
            epsilons=(0.0003, 0.001, 0.003, 0.01, 0.03, 0.1, 1.0)):
        ws = fit_grid(ws)
        rows = np.arange(len(train))
        stops = {(k, e): cls._stops(train.costs, k, e) for k in windows for e in epsilons}
        best_k, best_e = [], []
        for w in ws:
            U = train.utilities(w)
            score = {key: U[rows, s].mean() for key, s in stops.items()}
            k, e = max(score, key=score.get)
            best_k.append(k)
            best_e.append(e)
        return cls(ws, best_k, best_e, name="cost_convergence_tuned")

    def params(self) -> dict:
        return {"name": self.name}

    def arrays(self) -> dict:
        return {"ws": self.ws, "windows": self.windows, "epsilons": self.epsilons}

    @classmethod
    def from_arrays(cls, params, arrays):
        return cls(arrays["ws"], arrays["windows"], arrays["epsilons"], params.get("name"))

    def describe(self) -> dict:
        return {"name": self.name, "window_eps": {round(float(w), 3): (int(k), float(e)) for w, k, e
                                                  in zip(self.ws, self.windows, self.epsilons)}}


class RandomStopPolicy(Policy):
    """Stops at a step drawn uniformly from 0..T at reset (seeded)."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)
        self.target = 0

    def reset(self, context: EpisodeContext) -> None:
        self.target = int(self.rng.integers(0, context.steps + 1))

    def decide(self, step: int, cost: float) -> bool:
        return step >= self.target
