"""Model-based meta-reasoning: a categorical transition model P(q_{i+1} | features of H_i),
estimated by counting with Laplace smoothing, and the optimal stopping policy for it by value
iteration, for any w given at run time.

Features (any subset, in the paper's Table II): ``t`` (the step, optionally binned), ``q``
(Q q_i), ``q_prev`` (Q q_{i-1}), ``slope`` (the last one-step jump Q (q_i - q_{i-1}), binned into
:data:`SLOPE_EDGES` levels: slope = jump T / Q) and ``flatness`` (previous consecutive steps at
q_i, binned into :data:`FLAT_EDGES` levels). The target is the next level Q q_{i+1}: with ``q`` in
the features its support is the Q + 1 - Q q_i levels >= q_i (the paper's simplex), without it all
Q + 1 levels.

Estimation is vectorised: every transition (n, i) of the training profiles gets a mixed-radix
key of its feature values; ``np.unique`` compresses the keys seen and one ``np.bincount`` over
``key_index * (Q + 1) + next_level`` gives all counts. Smoothing is applied when probabilities are
read: theta = (count + alpha) / (n + alpha K) over the K allowed levels, so one file serves every
alpha. A feature combination never seen in training has n = 0, i.e. the uniform distribution
over its allowed levels (that is what Laplace smoothing says; it is why a large alpha makes the
policy wait for jumps that rarely come).

Value iteration runs backwards over t on the exact Markov state (i, Q q_i, aux): aux is the
flatness f (exact up to the last flatness bin edge, 64, beyond which every value has the same bin
and successor) when the last step did not improve, or the jump size when it did (kept only when
q_prev or slope is a feature). The features of every state follow from it and the next state is
a deterministic function of it and q_{i+1}. V_T = U_T; V_i = max(U_i, sum_k theta_k V_{i+1}(k,
aux')); stop where U_i >= the continuation. Without ``q`` in the features, mass on levels below
q_i is read as "no improvement" (q_{i+1} = max(q_i, k)). ``value_iteration_many`` runs many
(alpha, w) at once, sharing the count look-ups (that is how training picks alpha per w).
The stop table is cached per w.
"""
from __future__ import annotations

import numpy as np

from metareason_ros.core.planning.profile import features as profile_features
from metareason_ros.core.planning.profile import normalised_time
from metareason_ros.core.policies.base import EpisodeContext, HistoryTracker, Policy
from metareason_ros.core.policies.simple import nearest
from metareason_ros.core.policies.base import levels_of

FEATURES = ("t", "q", "q_prev", "slope", "flatness")
FEATURE_SETS = {
    "none": (),
    "t": ("t",),
    "t,q": ("t", "q"),
    "t,q,q_prev": ("t", "q", "q_prev"),
    "t,q,slope": ("t", "q", "slope"),
    "t,q,slope,flatness": ("t", "q", "slope", "flatness"),
    "t,slope,flatness": ("t", "slope", "flatness"),
    "t,q,q_prev,slope,flatness": ("t", "q", "q_prev", "slope", "flatness"),
}
# Lower edges of the bins: jump sizes (in levels) and flatness (steps).
SLOPE_EDGES = np.array([0, 1, 2, 4, 8])
FLAT_EDGES = np.array([0, 1, 2, 4, 8, 16, 32, 64])


def parse_features(spec) -> tuple:
    if isinstance(spec, (tuple, list)):
        names = tuple(spec)
    else:
        spec = str(spec).strip().replace(" ", "")
        if spec in FEATURE_SETS:
            return FEATURE_SETS[spec]
        names = tuple(s for s in spec.split(",") if s)
    bad = [n for n in names if n not in FEATURES]
    if bad:
        raise ValueError(f"features: unknown {bad}; choose from {', '.join(FEATURES)} "
                         f"(or 'none')")
    return tuple(n for n in FEATURES if n in names)  # canonical order


def feature_name(feats) -> str:
    return ",".join(feats) if feats else "none"


class TransitionModel:
    """Counts of next quality levels per feature combination; see the module docstring."""

    def __init__(self, features, steps: int, levels: int, keys, counts_rows, counts_cols,
                 counts_vals, t_bins: int | None = None):
        self.features = parse_features(features)
        self.steps = int(steps)
        self.levels = int(levels)
        self.t_bins = int(t_bins or steps)
        self.keys = np.asarray(keys, dtype=np.int64)  # sorted unique keys seen
        self.rows = np.asarray(counts_rows, dtype=np.int64)
        self.cols = np.asarray(counts_cols, dtype=np.int64)
        self.vals = np.asarray(counts_vals, dtype=np.int64)
        self._dense = None

    # -- keys
    def radices(self) -> list:
        Q = self.levels
        size = {"t": self.t_bins, "q": Q + 1, "q_prev": Q + 1, "slope": len(SLOPE_EDGES),
                "flatness": len(FLAT_EDGES)}
        return [size[f] for f in self.features]

    def key_of(self, step, level, jump, flat) -> np.ndarray:
        """Keys for arrays of (step i, Q q_i, jump Q (q_i - q_{i-1}), flatness)."""
        step = np.asarray(step, dtype=np.int64)
        level = np.asarray(level, dtype=np.int64)
        jump = np.asarray(jump, dtype=np.int64)
        flat = np.asarray(flat, dtype=np.int64)
        vals = {"t": np.minimum(step * self.t_bins // self.steps, self.t_bins - 1),
                "q": level, "q_prev": level - jump,
                "slope": np.searchsorted(SLOPE_EDGES, jump, side="right") - 1,
                "flatness": np.searchsorted(FLAT_EDGES, flat, side="right") - 1}
        key = np.zeros(np.broadcast(step, level, jump, flat).shape, dtype=np.int64)
        for f, r in zip(self.features, self.radices()):
            key = key * r + vals[f]
        return key

    @staticmethod
    def transitions(levels_seen):
        """(step, level, jump, flat, next_level) of every transition i -> i + 1, flattened."""
        lv = np.asarray(levels_seen, dtype=np.int64)
        Q = int(lv.max()) if lv.size else 1
        f = profile_features(lv.astype(float))
        jump = (lv - f["q_prev"].astype(np.int64))
        flat = f["flatness"].astype(np.int64)
        N, T1 = lv.shape
        step = np.broadcast_to(np.arange(T1), lv.shape)
        sl = np.s_[:, :-1]
        del Q
        return (step[sl].ravel(), lv[sl].ravel(), jump[sl].ravel(), flat[sl].ravel(),
                lv[:, 1:].ravel())

    # -- estimation
    @classmethod
    def estimate(cls, levels_seen, features, steps: int, levels: int,
                 t_bins: int | None = None) -> "TransitionModel":
        model = cls(features, steps, levels, [], [], [], [], t_bins)
        step, lv, jump, flat, nxt = cls.transitions(levels_seen)
        key = model.key_of(step, lv, jump, flat)
        uniq, inv = np.unique(key, return_inverse=True)
        K = levels + 1
        flat_counts = np.bincount(inv * K + nxt, minlength=len(uniq) * K)
        nz = np.flatnonzero(flat_counts)
        model.keys = uniq
        model.rows = nz // K
        model.cols = nz % K
        model.vals = flat_counts[nz]
        return model

    def dense_counts(self) -> np.ndarray:
        if self._dense is None:
            d = np.zeros((len(self.keys), self.levels + 1), dtype=np.float64)
            d[self.rows, self.cols] = self.vals
            self._dense = d
        return self._dense

    def probabilities(self, key, level, alpha: float) -> np.ndarray:
        """theta (..., Q + 1) for keys (with the current levels, for the allowed support)."""
        key = np.asarray(key, dtype=np.int64)
        level = np.broadcast_to(np.asarray(level, dtype=np.int64), key.shape)
        K = self.levels + 1
        dense = self.dense_counts()
        pos = np.searchsorted(self.keys, key)
        pos_c = np.minimum(pos, max(len(self.keys) - 1, 0))
        seen = (pos < len(self.keys)) & (self.keys[pos_c] == key) if len(self.keys) else \
            np.zeros(key.shape, dtype=bool)
        counts = np.where(seen[..., None], dense[pos_c] if len(self.keys) else 0.0, 0.0)
        ks = np.arange(K)
        if "q" in self.features:
            allowed = ks >= level[..., None]
        else:
            allowed = np.ones(key.shape + (K,), dtype=bool)
        num = np.where(allowed, counts + alpha, 0.0)
        tot = num.sum(axis=-1, keepdims=True)
        uniform = allowed / allowed.sum(axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            theta = np.where(tot > 0, num / np.where(tot > 0, tot, 1.0), uniform)
        return theta

    def nll(self, levels_seen, alpha: float) -> dict:
        """Held-out negative log-likelihood, the paper's equation (3): sum over test transitions
        of -log theta_d; also its mean per transition (the scale of the paper's Table II)."""
        step, lv, jump, flat, nxt = self.transitions(levels_seen)
        key = self.key_of(step, lv, jump, flat)
        total, n = 0.0, 0
        for s in range(0, len(key), 200_000):  # bounded memory
            sl = slice(s, s + 200_000)
            theta = self.probabilities(key[sl], lv[sl], alpha)
            p = theta[np.arange(len(theta)), nxt[sl]]
            if "q" not in self.features:  # mass below q_i reads as staying at q_i
                stay = nxt[sl] == lv[sl]
                below = np.where(np.arange(self.levels + 1)[None, :] < lv[sl, None], theta, 0)
                p = np.where(stay, p + below.sum(axis=1), p)
            total += float(-np.log(np.maximum(p, 1e-300)).sum())
            n += len(p)
        return {"nll_sum": total, "nll_mean": total / max(n, 1), "transitions": n}

    # -- value iteration
    def aux_layout(self) -> tuple:
        """(FL, J): flatness states 0..FL-1 (the last one means >= FL - 1) and jump states
        FL..FL+J-1 (jump 1..J). Only what the features can tell apart is kept: flatness is
        exact up to the last bin edge (beyond it every value has the same bin and successor
        bin), jumps only when q_prev or slope is a feature."""
        FL = int(FLAT_EDGES[-1]) + 1 if "flatness" in self.features else 1
        J = self.levels if ("q_prev" in self.features or "slope" in self.features) else 0
        return FL, J

    def aux_size(self) -> int:
        FL, J = self.aux_layout()
        return FL + J

    def aux_index(self, jump, flat):
        """The value-iteration state's aux index from (jump, flatness), arrays or scalars."""
        FL, J = self.aux_layout()
        jump = np.asarray(jump)
        flat = np.minimum(np.asarray(flat), FL - 1)
        if J:
            return np.where(jump > 0, FL - 1 + jump, flat)
        return np.where(jump > 0, 0, flat)

    def value_iteration(self, w: float, alpha: float):
        """(stop table (T + 1, Q + 1, A) bool, V_0 (Q + 1, A)) for trade-off w."""
        stops, V = self.value_iteration_many([w], [alpha])
        return stops[0, 0], V[0, 0]

    def value_iteration_many(self, ws, alphas):
        """Stop tables (n_alpha, n_w, T + 1, Q + 1, A) and V_0 (n_alpha, n_w, Q + 1, A) for every
        (alpha, w) at once: the counts are looked up once per step, shared by all of them."""
        T, Q = self.steps, self.levels
        K = Q + 1
        FL, J = self.aux_layout()
        A = FL + J
        ws = np.asarray(ws, dtype=float)
        al = np.asarray(alphas, dtype=float)
        aux = np.arange(A)
        f_of = np.where(aux < FL, aux, 0)
        d_of = np.where(aux >= FL, aux - FL + 1, 0)
        qs = np.arange(K)
        t = normalised_time(T)
        # U[w, i, q]
        U = ws[:, None, None] * (qs / Q)[None, None, :] - (1 - ws)[:, None, None] * t[None, :,
                                                                                       None]
        nA, nW = len(al), len(ws)
        stop = np.zeros((nA, nW, T + 1, K, A), dtype=bool)
        V = np.broadcast_to(U[None, :, T, :, None], (nA, nW, K, A)).copy()
        stop[:, :, T] = True
        valid = qs[:, None] - d_of[None, :] >= 0  # q_prev = q - d must be a level
        f_next = np.minimum(f_of + 1, FL - 1)  # staying: flatness + 1 (capped)
        stay_aux = np.where(aux < FL, f_next, 1 if FL > 1 else 0)  # after a jump: flatness 1
        if FL == 1:
            stay_aux = np.zeros(A, dtype=np.int64)
        kq = qs[None, :] - qs[:, None]  # (q, k) -> k - q
        upper = kq > 0  # k > q: an improvement
        if J:
            jump_aux = np.where(upper, FL - 1 + np.clip(kq, 1, J), 0)  # (q, k)
        else:
            jump_aux = np.zeros((K, K), dtype=np.int64)
        kk = np.broadcast_to(qs[None, :], (K, K))
        upper_f = upper.astype(float)
        if "q" in self.features:  # allowed next levels: k >= q (counts elsewhere are 0)
            n_allowed = (K - qs).astype(float)
        else:
            n_allowed = np.full(K, float(K))
        dense = np.vstack([self.dense_counts(), np.zeros((1, K))])  # last row: unseen keys
        theta_parts = None
        for i in range(T - 1, -1, -1):
            if theta_parts is None or "t" in self.features:  # else: the same for every i
                key = self.key_of(i, qs[:, None], d_of[None, :], f_of[None, :])  # (K, A)
                counts = dense[self._rows_of(key)]  # (K, A, K)
                c_tot = counts.sum(-1)  # (K, A)
                c_jump = counts * upper_f[:, None, :]
                cj_sum = c_jump.sum(-1)
                # per alpha: theta_k = (c_k + alpha) / (n + alpha n_allowed)
                tot = c_tot[None] + al[:, None, None] * n_allowed[None, :, None]  # (nA, K, A)
                safe = np.where(tot > 0, tot, 1.0)
                jsum = cj_sum[None] + al[:, None, None] * upper.sum(1)[None, :, None]
                # no data and alpha = 0: uniform over the allowed levels
                uni = tot <= 0
                p_stay = np.where(uni, 1.0 - upper.sum(1)[None, :, None] / n_allowed[None, :,
                                                                                    None],
                                  1.0 - jsum / safe)
                inv = np.where(uni, 1.0 / n_allowed[None, :, None], 1.0 / safe)
                # the pseudo-count per level: alpha, or 1 where the uniform stands in
                eff = np.where(uni, 1.0, al[:, None, None])
                theta_parts = (c_jump, inv, p_stay, eff)
            c_jump, inv, p_stay, eff = theta_parts
            Vn = V  # (nA, nW, K, A): V_{i+1}
            Jv = Vn[:, :, kk, jump_aux] * upper_f  # (nA, nW, q, k)
            # sum_k (c_k + alpha) [k > q] V(k) / tot
            jump_num = np.einsum("qak,xwqk->xwqa", c_jump, Jv) \
                + eff[:, None] * Jv.sum(-1)[..., None]
            cont = jump_num * inv[:, None] + p_stay[:, None] * Vn[:, :, :, stay_aux]
            Ui = U[:, i, :, None][None]  # (1, nW, K, 1)
            s = (Ui >= cont - 1e-12) | ~valid[None, None]
            stop[:, :, i] = s
            V = np.where(s, Ui, cont)
        return stop, V

    def _rows_of(self, key):
        """Row of each key in dense_counts(); len(keys) (a zero row) for keys never seen."""
        if not len(self.keys):
            return np.zeros(np.shape(key), dtype=np.int64)
        pos = np.searchsorted(self.keys, key)
        pos_c = np.minimum(pos, len(self.keys) - 1)
        return np.where(self.keys[pos_c] == key, pos_c, len(self.keys))

    # -- files
    def arrays(self, prefix: str = "tm_") -> dict:
        return {prefix + "keys": self.keys, prefix + "rows": self.rows.astype(np.int32),
                prefix + "cols": self.cols.astype(np.uint8),
                prefix + "vals": self.vals.astype(np.int32)}

    def params(self) -> dict:
        return {"features": list(self.features), "steps": self.steps, "levels": self.levels,
                "t_bins": self.t_bins}

    @classmethod
    def from_arrays(cls, params, arrays, prefix: str = "tm_"):
        return cls(params["features"], params["steps"], params["levels"],
                   arrays[prefix + "keys"], arrays[prefix + "rows"], arrays[prefix + "cols"],
                   arrays[prefix + "vals"], params.get("t_bins"))


class ModelBasedPolicy(Policy):
    """Optimal stopping for a TransitionModel; alpha per w (chosen on validation data)."""

    name = "model_based"

    def __init__(self, model: TransitionModel, ws=(0.5,), alphas=(0.01,), name=None):
        self.model = model
        self.ws = np.asarray(ws, dtype=float)
        self.alphas = np.asarray(alphas, dtype=float)
        if name:
            self.name = name
        self._tables = {}
        self.table = None

    def alpha_for(self, w: float) -> float:
        return float(self.alphas[nearest(self.ws, w)])

    def stop_table(self, w: float) -> np.ndarray:
        key = (round(float(w), 9), self.alpha_for(w))
        if key not in self._tables:
            if len(self._tables) > 8:
                self._tables.clear()
            self._tables[key] = self.model.value_iteration(float(w), key[1])[0]
        return self._tables[key]

    def _check(self, context: EpisodeContext) -> None:
        if context.steps != self.model.steps or context.levels != self.model.levels:
            raise ValueError(f"{self.name}: model is for T={self.model.steps}, "
                             f"Q={self.model.levels}; episode has T={context.steps}, "
                             f"Q={context.levels}")

    def reset(self, context: EpisodeContext) -> None:
        self._check(context)
        self.table = self.stop_table(context.w)
        self.h = HistoryTracker(context)
        FL, J = self.model.aux_layout()
        if J:
            self._aux = lambda j, f: FL - 1 + j if j > 0 else (f if f < FL else FL - 1)
        else:
            self._aux = lambda j, f: 0 if j > 0 else (f if f < FL else FL - 1)

    def decide(self, step: int, cost: float) -> bool:
        h = self.h
        h.update(step, cost)
        return bool(self.table[step, h.level, self._aux(h.jump, h.flatness)])

    def stop_steps(self, costs, contexts) -> np.ndarray:
        if not len(contexts):
            return np.zeros(0, dtype=np.int64)
        for c in contexts[:1]:
            self._check(c)
        lv = levels_of(costs, contexts)
        ws = np.array([c.w for c in contexts])
        out = np.empty(len(lv), dtype=np.int64)
        for w in np.unique(ws):
            rows = np.flatnonzero(ws == w)
            out[rows] = replay_stop_table(self.stop_table(w), lv[rows], self.model)
        return out

    def params(self) -> dict:
        return {"name": self.name, **self.model.params()}

    def arrays(self) -> dict:
        return {"ws": self.ws, "alphas": self.alphas, **self.model.arrays()}

    @classmethod
    def from_arrays(cls, params, arrays):
        return cls(TransitionModel.from_arrays(params, arrays), arrays["ws"], arrays["alphas"],
                   params.get("name"))

    def describe(self) -> dict:
        return {"name": self.name, "features": feature_name(self.model.features),
                "t_bins": self.model.t_bins,
                "alpha": dict(zip(self.ws.round(3).tolist(), self.alphas.tolist()))}


def replay_stop_table(table, levels, model: TransitionModel) -> np.ndarray:
    """First step where a (T + 1, Q + 1, A) stop table says stop, for level profiles (N, T + 1)."""
    lv = np.asarray(levels, dtype=np.int64)
    T = lv.shape[1] - 1
    f = profile_features(lv.astype(float))
    jump = lv - f["q_prev"].astype(np.int64)
    a = model.aux_index(jump, f["flatness"].astype(np.int64))
    s = table[np.arange(T + 1)[None, :], lv, a]
    s[:, T] = True
    return np.argmax(s, axis=1)
