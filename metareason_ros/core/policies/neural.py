"""Neural stopping policies: the paper's two model-free methods and ours, with numpy inference.

Training (torch) is in :mod:`metareason_ros.offline.training.policy_training`; here the trained weights are plain
arrays and decisions are numpy arithmetic, so the ROS node needs no torch and a decision costs
tens of microseconds. Every policy has a per-step path (``decide``: one network step on the
newest sample, O(1) in the history) and a batched path (``stop_steps``: the same arithmetic over
many profiles at once, for evaluation); the tests check that the two agree.

- :class:`MLPPolicy` (paper, "classification"): one MLP (128, 64, 32, ReLU) per trained w on
  (q_i, q_{i-1}, t_i, slope, flatness), trained on the oracle's continue/stop labels; stops when
  the stop logit exceeds a threshold (0, i.e. P(stop) > 0.5, unless validation chose another).
- :class:`RNNPolicy` (paper, "RNN sequence-to-sequence"): one simple ReLU RNN (300 hidden) per
  trained w over the utility sequence U(q_i, t_i), two-class output per step, oracle labels;
  the logit-difference threshold is chosen on validation profiles as for the MLP.
- :class:`DOSPolicy` (ours, "deep optimal stopping"): one MLP for every w. Its inputs are the
  history summary, the episode context (what the normaliser says is left to gain) and w; it is
  trained by maximising the exact expected utility of its own soft stopping rule on the training
  profiles instead of imitating the oracle. See the class docstring.
"""
from __future__ import annotations

import math

import numpy as np

from metareason_ros.core.planning.profile import features as profile_features
from metareason_ros.core.policies.base import (EpisodeContext, HistoryTracker, Policy, gain_ratio,
                                               levels_of)
from metareason_ros.core.policies.simple import nearest

MLP_FEATURES = ("q", "q_prev", "t", "slope", "flatness")


# ----------------------------------------------------------------------------- features
def mlp_inputs(levels, Q: int, T: int) -> np.ndarray:
    """(N, T + 1, 5): q_i, q_{i-1}, t_i, slope, flatness (profile.features, raw units)."""
    f = profile_features(np.asarray(levels, dtype=float) / Q)
    return np.stack([f["q"], f["q_prev"], f["t"], f["slope"], f["flatness"].astype(float)], -1)


def mlp_input_step(h: HistoryTracker) -> np.ndarray:
    Q, T = h.levels, h.steps
    return np.array([h.q, h.prev_level / Q, h.t, h.jump / Q * T, float(h.flatness)])


DOS_INPUTS = ("q", "t", "jump", "flat_frac", "log_flat", "improvements", "gain", "w", "U")


def dos_inputs(levels, gain, w, Q: int, T: int) -> np.ndarray:
    """(N, T + 1, 9) inputs of the DOS network; ``gain`` and ``w`` are (N,)."""
    lv = np.asarray(levels, dtype=np.int64)
    f = profile_features(lv.astype(float))
    jump = (lv - f["q_prev"]).astype(float)
    flat = f["flatness"].astype(float)
    impr = np.cumsum(jump > 0, axis=1).astype(float)
    q = lv / Q
    t = np.broadcast_to(np.arange(T + 1) / T, q.shape)
    g = np.broadcast_to(np.asarray(gain, dtype=float)[:, None], q.shape)
    wv = np.broadcast_to(np.asarray(w, dtype=float)[:, None], q.shape)
    return np.stack([q, t, np.minimum(jump, 8.0) / 8.0, flat / T, np.log1p(flat) / math.log(T + 1),
                     np.minimum(impr, 20.0) / 20.0, g, wv, wv * q - (1 - wv) * t], -1)


def dos_input_step(h: HistoryTracker, gain: float, w: float) -> np.ndarray:
    T = h.steps
    return np.array([h.q, h.t, min(h.jump, 8) / 8.0, h.flatness / T,
                     math.log1p(h.flatness) / math.log(T + 1), min(h.improvements, 20) / 20.0,
                     gain, w, w * h.q - (1 - w) * h.t])


# ----------------------------------------------------------------------------- numpy nets
def _relu(x):
    return np.maximum(x, 0.0)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def mlp_forward(layers, x):
    """layers: [(W, b), ...] (torch Linear layout: W (out, in)); ReLU between layers."""
    for k, (W, b) in enumerate(layers):
        x = x @ W.T + b
        if k < len(layers) - 1:
            x = _relu(x)
    return x


def rnn_step(p, x, h):
    return _relu(x @ p["w_ih"].T + p["b_ih"] + h @ p["w_hh"].T + p["b_hh"])


def gru_step(p, x, h):
    gi = x @ p["w_ih"].T + p["b_ih"]
    gh = h @ p["w_hh"].T + p["b_hh"]
    H = h.shape[-1]
    r = _sigmoid(gi[..., :H] + gh[..., :H])
    z = _sigmoid(gi[..., H:2 * H] + gh[..., H:2 * H])
    n = np.tanh(gi[..., 2 * H:] + r * gh[..., 2 * H:])
    return (1.0 - z) * n + z * h


def _prefixed(arrays, prefix):
    return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}


def _layers(d: dict, n: int):
    return [(np.asarray(d[f"l{j}_w"], float), np.asarray(d[f"l{j}_b"], float)) for j in range(n)]


class _PerW(Policy):
    """One network per trained w; reset picks the nearest."""

    def __init__(self, ws, nets: list, params: dict | None = None):
        self.ws = np.asarray(ws, dtype=float)
        self.nets = nets
        self.params_ = dict(params or {})

    def params(self) -> dict:
        return dict(self.params_)

    def net_for(self, w: float):
        return self.nets[nearest(self.ws, w)]

    def describe(self) -> dict:
        return {"name": self.name, "ws": self.ws.round(3).tolist(), **self.params_}


class MLPPolicy(_PerW):
    name = "mlp"

    def reset(self, context: EpisodeContext) -> None:
        self.net = self.net_for(context.w)
        self.h = HistoryTracker(context)

    def decide(self, step: int, cost: float) -> bool:
        self.h.update(step, cost)
        if step >= self.h.steps:
            return True
        x = (mlp_input_step(self.h) - self.net["mean"]) / self.net["std"]
        return bool(mlp_forward(self.net["layers"], x[None, :])[0, 0] > self.net.get("thr", 0.0))

    def logits(self, net, levels, Q, T):
        x = (mlp_inputs(levels, Q, T) - net["mean"]) / net["std"]
        return mlp_forward(net["layers"], x)[..., 0]

    def stop_steps(self, costs, contexts) -> np.ndarray:
        lv = levels_of(costs, contexts)
        Q, T = contexts[0].levels, contexts[0].steps
        out = np.empty(len(lv), dtype=np.int64)
        idx = np.array([nearest(self.ws, c.w) for c in contexts])
        for k in np.unique(idx):
            rows = np.flatnonzero(idx == k)
            out[rows] = first_stop(self.logits(self.nets[k], lv[rows], Q, T)
                                   > self.nets[k].get("thr", 0.0))
        return out

    def arrays(self) -> dict:
        out = {"ws": self.ws}
        for k, net in enumerate(self.nets):
            out[f"n{k}_mean"] = net["mean"]
            out[f"n{k}_std"] = net["std"]
            out[f"n{k}_thr"] = np.array([float(net.get("thr", 0.0))])
            for j, (W, b) in enumerate(net["layers"]):
                out[f"n{k}_l{j}_w"] = W
                out[f"n{k}_l{j}_b"] = b
        return out

    @classmethod
    def from_arrays(cls, params, arrays):
        ws = arrays["ws"]
        nets = []
        for k in range(len(ws)):
            d = _prefixed(arrays, f"n{k}_")
            n = sum(1 for key in d if key.endswith("_w"))
            nets.append({"mean": d["mean"], "std": d["std"], "layers": _layers(d, n),
                         "thr": float(d["thr"][0]) if "thr" in d else 0.0})
        return cls(ws, nets, params)


class RNNPolicy(_PerW):
    name = "rnn"

    def reset(self, context: EpisodeContext) -> None:
        self.net = self.net_for(context.w)
        self.h = HistoryTracker(context)
        self.w = float(context.w)
        self.state = np.zeros((1, self.net["w_hh"].shape[0]))
        self._thr = float(np.asarray(self.net.get("thr", 0.0)).reshape(-1)[0])

    def decide(self, step: int, cost: float) -> bool:
        self.h.update(step, cost)
        u = self.w * self.h.q - (1 - self.w) * self.h.t
        self.state = rnn_step(self.net, np.array([[u]]), self.state)
        if step >= self.h.steps:
            return True
        z = self.state @ self.net["out_w"].T + self.net["out_b"]
        return bool(z[0, 1] - z[0, 0] > self._thr)

    def stop_steps(self, costs, contexts) -> np.ndarray:
        lv = levels_of(costs, contexts)
        Q, T = contexts[0].levels, contexts[0].steps
        out = np.empty(len(lv), dtype=np.int64)
        ws = np.array([c.w for c in contexts])
        idx = np.array([nearest(self.ws, w) for w in ws])
        t = np.arange(T + 1) / T
        for k in np.unique(idx):
            rows = np.flatnonzero(idx == k)
            net = self.nets[k]
            u = ws[rows, None] * (lv[rows] / Q) - (1 - ws[rows, None]) * t[None, :]
            h = np.zeros((len(rows), net["w_hh"].shape[0]))
            thr = float(np.asarray(net.get("thr", 0.0)).reshape(-1)[0])
            stop = np.zeros((len(rows), T + 1), dtype=bool)
            for i in range(T + 1):
                h = rnn_step(net, u[:, i:i + 1], h)
                z = h @ net["out_w"].T + net["out_b"]
                stop[:, i] = z[:, 1] - z[:, 0] > thr
            out[rows] = first_stop(stop)
        return out

    def arrays(self) -> dict:
        out = {"ws": self.ws}
        for k, net in enumerate(self.nets):
            for key in ("w_ih", "b_ih", "w_hh", "b_hh", "out_w", "out_b"):
                out[f"n{k}_{key}"] = net[key]
            out[f"n{k}_thr"] = np.asarray(net.get("thr", np.zeros(1)), float).reshape(1)
        return out

    @classmethod
    def from_arrays(cls, params, arrays):
        ws = arrays["ws"]
        nets = [{k: np.asarray(v, float) for k, v in _prefixed(arrays, f"n{j}_").items()}
                for j in range(len(ws))]
        return cls(ws, nets, params)


class DOSPolicy(Policy):
    """Ours: deep optimal stopping, one network for every w, trained on expected utility.

    Why it should beat the paper's methods:
    - It optimises what is scored. The classifiers imitate the oracle's labels, i.e. they ask
      "will a better step come?" (a prophet's question: it says continue whenever a lucky jump
      follows, however unlikely) and ignore how much is won or lost; model-based VI optimises the
      right objective but on a Markov model over a few discretised features, estimated by sparse
      counting. DOS maximises the expected utility of its own stopping rule,
      E[U] = sum_i p_i prod_{j<i} (1 - p_j) U_i with p_i = sigmoid(z_i), exactly, on the
      training profiles (Becker, Cheridito and Jentzen's deep optimal stopping, 2019).
    - It sees the episode context: the normaliser's predicted optimum against the first cost says
      how much there is to gain before any improvement is observed (a first solution already in
      the short homotopy class has little left); the paper's policies all see q_0 = 0 at t = 0.
    - It is conditioned on w (an input), so all trade-offs share one model and its data, and any
      w works at run time without a table.
    - Its inputs are the O(1) history summary (q, t, last jump, flatness, improvements so far),
      so a decision is one small MLP evaluation and training is parallel over all steps.
    At run time it stops when z_i > offset(w) (the soft rule's coin made deterministic), with a
    per-w offset calibrated on validation profiles (``offsets``, interpolated between them).
    Trained as a K-fold ensemble (``members``): K networks, each early-stopped and calibrated on
    its own fold of the training workspaces, voting by mean margin.
    """

    name = "dos"

    def __init__(self, net: dict, ws=(0.5,), offsets=(0.0,), params: dict | None = None,
                 members: list | None = None):
        """One network (``net``, ``ws``, ``offsets``) or, with ``members``, an ensemble: a list
        of (net, ws, offsets), one per cross-validation fold. The ensemble stops when the mean
        over members of (z_m - offset_m(w)) is positive: each member keeps the calibration of
        its own fold, and averaging their margins cuts the variance a small dataset leaves in
        any single network's stopping rule."""
        self.params_ = dict(params or {})
        self.members = [_DOSMember(n, w_, o) for n, w_, o in (members or [(net, ws, offsets)])]
        first = self.members[0]  # the single-network view (describe, old callers)
        self.net, self.ws, self.offsets = first.net, first.ws, first.offsets

    @classmethod
    def ensemble(cls, policies: list, params: dict | None = None) -> "DOSPolicy":
        return cls(None, params=params, members=[(m.net, m.ws, m.offsets)
                                                 for p in policies for m in p.members])

    def offset_for(self, w: float) -> float:
        return self.members[0].offset_for(w)

    def reset(self, context: EpisodeContext) -> None:
        self.h = HistoryTracker(context)
        self.w = float(context.w)
        self.gain = gain_ratio(context)
        self.offs = [m.offset_for(self.w) for m in self.members]

    def decide(self, step: int, cost: float) -> bool:
        self.h.update(step, cost)
        if step >= self.h.steps:
            return True
        raw = dos_input_step(self.h, self.gain, self.w)[None, :]
        margin = 0.0
        for m, off in zip(self.members, self.offs):
            margin += mlp_forward(m.layers, (raw - m.mean) / m.std)[0, 0] - off
        return bool(margin > 0.0)

    def margins(self, levels, gain, w, Q, T):
        """Mean over members of logit - offset(w), per profile and step."""
        raw = dos_inputs(levels, gain, w, Q, T)
        out = 0.0
        for m in self.members:
            off = np.array([m.offset_for(x) for x in np.atleast_1d(w)])
            out = out + mlp_forward(m.layers, (raw - m.mean) / m.std)[..., 0] - off[:, None]
        return out / len(self.members)

    def logits(self, levels, gain, w, Q, T):
        m = self.members[0]
        X = (dos_inputs(levels, gain, w, Q, T) - m.mean) / m.std
        return mlp_forward(m.layers, X)[..., 0]

    def stop_steps(self, costs, contexts) -> np.ndarray:
        lv = levels_of(costs, contexts)
        Q, T = contexts[0].levels, contexts[0].steps
        w = np.array([c.w for c in contexts])
        gain = np.array([gain_ratio(c) for c in contexts])
        out = np.empty(len(lv), dtype=np.int64)
        for s in range(0, len(lv), 2000):  # bounded memory
            sl = slice(s, s + 2000)
            out[sl] = first_stop(self.margins(lv[sl], gain[sl], w[sl], Q, T) > 0.0)
        return out

    def params(self) -> dict:
        return dict(self.params_)

    def arrays(self) -> dict:
        if len(self.members) == 1:
            m = self.members[0]
            return {"ws": m.ws, "offsets": m.offsets,
                    **{f"net_{k}": v for k, v in m.net.items()}}
        out = {"members": np.array(len(self.members))}
        for j, m in enumerate(self.members):
            out.update({f"m{j}_ws": m.ws, f"m{j}_offsets": m.offsets,
                        **{f"m{j}_net_{k}": v for k, v in m.net.items()}})
        return out

    @classmethod
    def from_arrays(cls, params, arrays):
        if "members" not in arrays:
            return cls(_prefixed(arrays, "net_"), arrays["ws"], arrays["offsets"], params)
        n = int(arrays["members"])
        if n < 1:
            raise ValueError("members must be >= 1")
        return cls(None, params=params, members=[
            (_prefixed(arrays, f"m{j}_net_"), arrays[f"m{j}_ws"], arrays[f"m{j}_offsets"])
            for j in range(n)])

    def describe(self) -> dict:
        m = self.members[0]
        return {"name": self.name, "members": len(self.members),
                "layers": [int(W.shape[0]) for W, _ in m.layers],
                "offsets": [dict(zip(x.ws.round(3).tolist(), x.offsets.round(3).tolist()))
                            for x in self.members]}


class _DOSMember:
    """One network of a DOS policy: weights, input standardisation, per-w offsets."""

    def __init__(self, net: dict, ws, offsets):
        self.net = {k: np.asarray(v, float) for k, v in net.items()}
        self.ws = np.asarray(ws, dtype=float)
        self.offsets = np.asarray(offsets, dtype=float)
        n = sum(1 for k in self.net if k.startswith("l") and k.endswith("_w"))
        if n == 0:
            raise ValueError("a DOS network needs layers l0_w, l0_b, ...")
        self.layers = _layers(self.net, n)
        self.mean = self.net.get("mean", np.zeros(len(DOS_INPUTS)))
        self.std = self.net.get("std", np.ones(len(DOS_INPUTS)))

    def offset_for(self, w: float) -> float:
        if not len(self.ws):
            return 0.0
        return float(np.interp(w, self.ws, self.offsets))


def first_stop(stop) -> np.ndarray:
    """First True per row, the last step when none (a run always ends at T)."""
    s = np.array(stop, dtype=bool, copy=True)
    s[:, -1] = True
    return np.argmax(s, axis=1)
