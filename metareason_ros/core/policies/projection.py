"""Online performance projection after Svegliato, Wray and Zilberstein (IJCAI 2018).

At each step the profile so far, (x_k, q_k) for k <= i with x = step / scale, is fitted by least
squares with q(x) = a atan(x + b) + c; the run stops when the projected utility
w q(x_j) - (1 - w) t_j (projected quality clipped to [q_i, 1]) of every later step j > i is no
better than the utility of stopping now: the projected best stopping step is now.

Constant time per step: for a fixed b the model is linear in (a, c), so the least-squares fit
needs only the running sums n, sum q, sum q^2 and, per b, sum g, sum g^2, sum g q with
g = atan(x + b). The policy keeps those sums for a grid of ``n_b`` values of b (inflection points
spread over the run) and takes the b with the smallest squared error; each step costs O(n_b)
for the fit plus O(T) vectorised for the projection, whatever the history's length. a is
constrained to be >= 0 (quality never falls). The time scale (steps per unit of x) is tuned on
the training data per w, from a small grid.
"""
from __future__ import annotations

import numpy as np

from metareason_ros.core.planning.profile import normalised_time
from metareason_ros.core.policies.base import EpisodeContext, Policy, quality_level
from metareason_ros.core.policies.simple import fit_grid, nearest
from metareason_ros.core.policies.base import levels_of


def _b_grid(steps: int, scale: float, n_b: int) -> np.ndarray:
    span = steps / scale
    return np.concatenate([[0.5, 0.0], -np.linspace(span / (n_b - 2), span, n_b - 2)])


def _solve(n, sy, syy, sg, sgg, sgy):
    """Least squares of y = a g + c per b (last axis), a >= 0: (a, c, sse)."""
    den = n * sgg - sg * sg
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(den > 1e-12, (n * sgy - sg * sy) / np.where(den > 1e-12, den, 1.0), 0.0)
    a = np.maximum(a, 0.0)
    c = (sy - a * sg) / n
    sse = syy + a * a * sgg + n * c * c - 2 * a * sgy - 2 * c * sy + 2 * a * c * sg
    return a, c, sse


class ProjectionPolicy(Policy):
    name = "projection"

    def __init__(self, ws=(0.5,), scales=(20.0,), n_b: int = 24, min_points=(3,)):
        self.ws = np.asarray(ws, dtype=float)
        self.scales = np.asarray(scales, dtype=float)
        self.n_b = int(n_b)
        self.min_points_ = np.broadcast_to(np.asarray(min_points, dtype=np.int64),
                                           self.ws.shape).copy()

    # -- online
    def reset(self, context: EpisodeContext) -> None:
        self.ctx = context
        k = nearest(self.ws, context.w)
        self.scale = float(self.scales[k])
        self.min_points = int(self.min_points_[k])
        T = context.steps
        self.bs = _b_grid(T, self.scale, self.n_b)
        x = np.arange(T + 1) / self.scale
        self.G = np.arctan(x[None, :] + self.bs[:, None])  # (n_b, T + 1)
        self.t = normalised_time(T)
        self.n = 0.0
        self.sy = self.syy = 0.0
        self.sg = np.zeros(self.n_b)
        self.sgg = np.zeros(self.n_b)
        self.sgy = np.zeros(self.n_b)
        self.level = 0

    def decide(self, step: int, cost: float) -> bool:
        c = self.ctx
        lv = max(quality_level(cost, c.first_cost, c.predicted_optimum, c.levels), self.level)
        self.level = lv
        y = lv / c.levels
        g = self.G[:, step]
        self.n += 1.0
        self.sy += y
        self.syy += y * y
        self.sg += g
        self.sgg += g * g
        self.sgy += g * y
        if step >= c.steps:
            return True
        if self.n < self.min_points:
            return False
        a, cc, sse = _solve(self.n, self.sy, self.syy, self.sg, self.sgg, self.sgy)
        k = int(np.argmin(sse))
        return bool(_stop_now(a[k], cc[k], self.G[k, step + 1:], y, self.t[step],
                              self.t[step + 1:], c.w))

    # -- batched (the same arithmetic, for tuning and evaluation)
    def stop_steps(self, costs, contexts) -> np.ndarray:
        costs = np.asarray(costs, dtype=float)
        if not len(costs):
            return np.zeros(0, dtype=np.int64)
        lv = levels_of(costs, contexts)
        Q, T = contexts[0].levels, contexts[0].steps
        ws = np.array([c.w for c in contexts])
        idx = np.array([nearest(self.ws, w) for w in ws])
        out = np.full(len(costs), T, dtype=np.int64)
        for k in np.unique(idx):
            rows = np.flatnonzero(idx == k)
            out[rows] = self._batch(lv[rows] / Q, ws[rows], float(self.scales[k]), T,
                                    int(self.min_points_[k]))
        return out

    def _batch(self, q, ws, scale, T, min_points):
        bs = _b_grid(T, scale, self.n_b)
        x = np.arange(T + 1) / scale
        G = np.arctan(x[None, :] + bs[:, None])  # (B, T+1)
        t = normalised_time(T)
        N = len(q)
        out = np.full(N, T, dtype=np.int64)
        alive = np.ones(N, dtype=bool)
        n = 0.0
        sy = np.zeros(N)
        syy = np.zeros(N)
        sg = np.zeros((N, len(bs)))
        sgg = np.zeros((N, len(bs)))
        sgy = np.zeros((N, len(bs)))
        for i in range(T):
            y = q[:, i]
            g = G[:, i]
            n += 1.0
            sy += y
            syy += y * y
            sg += g[None, :]
            sgg += (g * g)[None, :]
            sgy += g[None, :] * y[:, None]
            if n < min_points:
                continue
            rows = np.flatnonzero(alive)
            if not len(rows):
                break
            a, c, sse = _solve(n, sy[rows, None], syy[rows, None], sg[rows], sgg[rows],
                               sgy[rows])
            k = np.argmin(sse, axis=1)
            r = np.arange(len(rows))
            stop = _stop_now(a[r, k][:, None], c[r, k][:, None], G[k, i + 1:], y[rows, None],
                             t[i], t[None, i + 1:], ws[rows, None])
            out[rows[stop]] = i
            alive[rows[stop]] = False
        return out

    # -- tuning and files
    @classmethod
    def fit(cls, train, ws, scales=(5.0, 20.0, 100.0), min_points=(3, 10, 30, 60),
            max_profiles: int = 200, seed: int = 0, n_b: int = 24):
        """Time scale and minimum history per w, by mean training utility on a subsample
        (a short history on step-like profiles projects no gain and stops at once)."""
        ws = fit_grid(ws)
        rng = np.random.default_rng(seed)
        sub = train if len(train) <= max_profiles else train.subset(
            np.sort(rng.choice(len(train), max_profiles, replace=False)))
        rows = np.arange(len(sub))
        scores = {}
        grid = [(s, m) for s in scales for m in min_points]
        costs = np.concatenate([sub.costs] * len(ws))
        ctxs = [c for w in ws for c in sub.contexts(w)]
        for s, m in grid:
            st = cls([0.5], [s], n_b, [m]).stop_steps(costs, ctxs).reshape(len(ws), len(sub))
            for j, w in enumerate(ws):
                scores[(s, m, w)] = sub.utilities(w)[rows, st[j]].mean()
        best = [max(grid, key=lambda sm: scores[(sm[0], sm[1], w)]) for w in ws]
        return cls(ws, [b[0] for b in best], n_b, [b[1] for b in best])

    def params(self) -> dict:
        return {"n_b": self.n_b}

    def arrays(self) -> dict:
        return {"ws": self.ws, "scales": self.scales, "min_points": self.min_points_}

    @classmethod
    def from_arrays(cls, params, arrays):
        return cls(arrays["ws"], arrays["scales"], params.get("n_b", 24), arrays["min_points"])

    def describe(self) -> dict:
        return {"name": self.name, "scale_min_points": {
            round(float(w), 3): (float(s), int(m))
            for w, s, m in zip(self.ws, self.scales, self.min_points_)}}


def _stop_now(a, c, g_future, q_now, t_now, t_future, w):
    """True where no later step's projected utility beats stopping now."""
    proj = np.minimum(np.maximum(a * g_future + c, q_now), 1.0)
    u_future = w * proj - (1 - w) * t_future
    u_now = w * q_now - (1 - w) * t_now
    best = np.max(u_future, axis=-1)
    return best <= np.reshape(u_now, np.shape(best)) + 1e-12
