"""Training every stopping method from a dataset of profiles.

``train_method(method, data, ws)`` splits the training profiles by workspace into a fitting part
and a validation part (``val_fraction``; no workspace in both), fits, selects on validation, and
returns the policy with its validation metrics:

- fixed time, fixed quality, best fixed time: the paper's definitions on all training profiles.
- cost convergence: OMPL's defaults (10, 0.1), or (window, eps) tuned per w on the training data.
- projection: time scale and minimum history tuned per w on (a subsample of) the training data.
- model_based: counts on the fitting part; the Laplace strength alpha chosen per w by validation
  utility of the value-iteration policy (validation NLL reported per alpha); then the counts are
  re-estimated on all training profiles.
- mlp, rnn (one network per w, oracle labels) and dos (ours, one network for all w, expected
  utility): torch, Adam, early stopping on validation utility, best epoch kept.

The policy sees q computed with ``data.predicted`` (the normaliser); the labels, utilities and
every score use ``data.optimum`` (the reference). Torch is imported only by the neural methods.
"""
from __future__ import annotations

import math
import time

import numpy as np

from metareason_ros.offline.evaluation.scoring import mean_utilities, policy_utility
from metareason_ros.offline.training.profilesets import ProfileSet
from metareason_ros.core.policies.model_based import (ModelBasedPolicy, TransitionModel,
                                                      feature_name, parse_features,
                                                      replay_stop_table)
from metareason_ros.core.policies.neural import (DOSPolicy, MLP_FEATURES, MLPPolicy, RNNPolicy,
                                                 dos_inputs, mlp_inputs)
from metareason_ros.core.policies.projection import ProjectionPolicy
from metareason_ros.core.policies.simple import (BestFixedTimePolicy, CostConvergencePolicy,
                                                 FixedQualityPolicy, FixedTimePolicy)
from metareason_ros.core.progress import progress
from metareason_ros.core.policies.registry import save_policy
from metareason_ros.offline.generation.datasets import HELD_OUT_FRACTION

DEFAULT_WS = (0.8, 0.6, 0.4, 0.2)
ALPHAS = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001)
DEFAULT_FEATURES = {"mlp": ",".join(MLP_FEATURES), "rnn": "U",
                    "dos": "q,t,jump,flatness,improvements,gain,w,U"}


def _progress(iterable=None, total=None, desc="", enabled=True, unit="epoch"):
    return progress(total, desc, unit, enabled, leave=False)


_FITTED_ON_ALL = ("fitted on all training profiles, the validation ones included: the "
                  "validation utility is in-sample")
_CALIBRATED = ("the stop threshold (and the epoch) were chosen on these validation profiles: "
               "the validation utility is optimistic")
IN_SAMPLE_NOTES = {m: _FITTED_ON_ALL for m in ("fixed_time", "fixed_quality", "best_fixed_time",
                                               "cost_convergence_tuned", "projection")}
IN_SAMPLE_NOTES.update({"mlp": _CALIBRATED, "rnn": _CALIBRATED})


def validation_split(data: ProfileSet, val_fraction: float, seed: int):
    if val_fraction <= 0 or len(np.unique(data.workspace_id)) < 2:
        return data, data
    return data.split_by_workspace(val_fraction, seed)


def train_method(method: str, data: ProfileSet, ws=DEFAULT_WS, seed: int = 0,
                 val_fraction: float = 0.2, progress: bool = False, **opts):
    """(policy, info): info has 'validation' (metrics), 'params', 'features', 'seconds'."""
    t0 = time.monotonic()
    ws = tuple(float(w) for w in ws)
    fit, val = validation_split(data, val_fraction, seed)
    info = {"features": [], "params": {}, "validation": {}}
    if method == "fixed_time":
        policy = FixedTimePolicy.fit(data, ws)
    elif method == "fixed_quality":
        policy = FixedQualityPolicy.fit(data, ws)
    elif method == "best_fixed_time":
        policy = BestFixedTimePolicy.fit(data)
    elif method == "cost_convergence_default":
        policy = CostConvergencePolicy.defaults()
    elif method == "cost_convergence_tuned":
        policy = CostConvergencePolicy.fit(data, ws)
    elif method == "projection":
        policy = ProjectionPolicy.fit(data, ws, seed=seed)
    elif method == "model_based":
        policy, extra = train_model_based(fit, val, data, ws, progress=progress, **opts)
        info.update(extra)
    elif method == "mlp":
        policy, extra = train_mlp(fit, val, ws, seed=seed, progress=progress, **opts)
        info.update(extra)
    elif method == "rnn":
        policy, extra = train_rnn(fit, val, ws, seed=seed, progress=progress, **opts)
        info.update(extra)
    elif method == "dos":
        policy, extra = train_dos_ensemble(data, ws, seed=seed, val_fraction=val_fraction,
                                           progress=progress, **opts)
        info.update(extra)
    else:
        raise ValueError(f"--method: unknown method {method!r}")
    if method in ("cost_convergence_default", "cost_convergence_tuned"):
        policy.name = method
    info["validation"].setdefault("utility", {str(w): policy_utility(policy, val, w)
                                              for w in ws})
    if method in ("model_based", "mlp", "rnn") and len(val):
        # the baseline a learned stop must beat, on the same validation profiles: a manifest
        # whose utility is below it says that this policy lost to a constant stop step there
        base = FixedTimePolicy.fit(fit, ws)
        info["validation"]["fixed_time_utility"] = {str(w): policy_utility(base, val, w)
                                                    for w in ws}
    if method in IN_SAMPLE_NOTES:  # say what the figure is: not a held-out score
        info["validation"]["note"] = IN_SAMPLE_NOTES[method]
    info["validation"].setdefault("profiles", len(val))
    info["seconds"] = round(time.monotonic() - t0, 2)
    return policy, info


def train_and_save(method: str, data: ProfileSet, out: str, ws=DEFAULT_WS, seed: int = 0,
                   val_fraction: float = 0.2, progress: bool = False, **opts):
    command = opts.pop("command", None)
    policy, info = train_method(method, data, ws, seed, val_fraction, progress, **opts)
    manifest = {"method": method, "features": info.get("features", []), "w": list(ws),
                "planner": data.planner, "data": data.describe(), "seed": seed,
                "validation": info["validation"],
                "params": {**info.get("params", {}), "val_fraction": val_fraction},
                "split": {"test": "workspaces with datasets.is_held_out (never trained on)",
                          "held_out_fraction": HELD_OUT_FRACTION,
                          "validation": f"{val_fraction} of the training workspaces, seed "
                                        f"{seed}"},
                "command": command, "train_seconds": info["seconds"]}
    path = save_policy(policy, out, manifest)
    return path, policy, info


# ----------------------------------------------------------------------------- model-based
# model_based's feature sets tried when none is given (the paper's Table II, those with a
# planning-relevant state): the one with the best mean validation utility, each w at its best
# smoothing, is kept; a tie keeps the smaller set
FEATURE_CANDIDATES = ("t,q", "t,q,q_prev", "t,q,slope")


def _score_features(fit: ProfileSet, val: ProfileSet, feats, ws, alphas, t_bins) -> dict:
    """Validation NLL and utility of one feature set for every smoothing and w."""
    model = TransitionModel.estimate(fit.levels_seen, feats, fit.steps, fit.levels, t_bins)
    nll = {str(a): round(model.nll(val.levels_seen, a)["nll_mean"], 5) for a in alphas}
    scores = {}
    tables = model.value_iteration_many(ws, alphas)[0]  # (alpha, w, T + 1, Q + 1, A)
    for ia, a in enumerate(alphas):
        for iw, w in enumerate(ws):
            st = replay_stop_table(tables[ia, iw], val.levels_seen, model)
            scores[(w, a)] = float(val.utilities(w)[np.arange(len(val)), st].mean())
    del tables
    chosen = [max(alphas, key=lambda a: (scores[(w, a)], a)) for w in ws]
    mean = float(np.mean([scores[(w, a)] for w, a in zip(ws, chosen)]))
    return {"nll": nll, "scores": scores, "chosen": chosen,
            "mean": mean if np.isfinite(mean) else -np.inf}


def train_model_based(fit: ProfileSet, val: ProfileSet, full: ProfileSet, ws, features=None,
                      alphas=ALPHAS, t_bins=None, progress=False, **_):
    candidates = [features] if features else list(FEATURE_CANDIDATES)
    tried = {}
    for name in candidates:
        feats = parse_features(name)
        tried[feature_name(feats)] = (feats, _score_features(fit, val, feats, ws, alphas, t_bins))
    best = None
    for key, (feats, sc) in sorted(tried.items(), key=lambda kv: len(kv[1][0])):
        if best is None or sc["mean"] > tried[best][1]["mean"] + 1e-9:
            best = key
    feats, sc = tried[best]
    scores, chosen = sc["scores"], sc["chosen"]
    final = TransitionModel.estimate(full.levels_seen, feats, full.steps, full.levels, t_bins)
    policy = ModelBasedPolicy(final, ws, chosen)
    return policy, {"features": list(feats),
                    "params": {"features": feature_name(feats), "alphas_tried": list(alphas),
                               "alpha": dict(zip(map(str, ws), chosen)),
                               "t_bins": final.t_bins},
                    "validation": {"features_tried": {k: round(v[1]["mean"], 5)
                                                      for k, v in tried.items()},
                                   "nll_mean_by_alpha": sc["nll"],
                                   "utility_by_alpha": {f"{w}/{a}": round(s, 5)
                                                        for (w, a), s in scores.items()},
                                   "utility": {str(w): scores[(w, a)]
                                               for w, a in zip(ws, chosen)}}}


# ----------------------------------------------------------------------------- torch helpers
def _torch(seed: int):
    import torch  # torch: ~0.9 s to import, only where a network runs

    torch.manual_seed(seed)
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    return torch


def _seed_for_w(torch, seed: int, w: float):
    """Seed torch (weight init) and return a numpy generator (batches) for the network of one w:
    that network is then the same whichever other w values are trained with it."""
    key = int(round(1000 * float(w)))
    torch.manual_seed(seed * 1009 + key)
    return np.random.default_rng([seed, key])


def _np(t):
    return t.detach().cpu().double().numpy()


def _oracle_labels(data: ProfileSet, w: float) -> np.ndarray:
    s = data.oracle_steps(w)
    return (np.arange(data.steps + 1)[None, :] >= s[:, None]).astype(np.float32)


THRESHOLDS = (-4.0, -2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 4.0)


def _calibrate(make_policy, net, val: ProfileSet, w: float) -> float:
    """The decision threshold on the stop logit with the best validation utility (0 unless
    another is clearly better): the classifiers' labels ask "will a better step come?", which
    is not what is scored, so the 0.5 probability cut is not the best one."""
    if not len(val):
        return 0.0
    sc = {t: policy_utility(make_policy({**net, "thr": t}), val, w) for t in THRESHOLDS}
    best = max(THRESHOLDS, key=lambda t: (sc[t], -abs(t)))
    return best if sc[best] > sc[0.0] + 1e-4 else 0.0


def _early_stopped(run_epoch, export, make_policy, val: ProfileSet, w: float, epochs: int,
                   patience: int, calibrate: bool, progress: bool, desc: str,
                   stored_threshold=float, min_epochs: int = 0):
    """The classifiers' shared loop: ``run_epoch()`` (returns its last loss), then keep the
    exported weights with the best validation utility, stop after ``patience`` epochs without
    improvement (but not before ``min_epochs``: a net that starts by stopping every profile at
    the same step does not improve for a few epochs before it learns), and calibrate the stop
    threshold on validation (stored through ``stored_threshold``). Returns (best weights, their
    validation utility, epochs run)."""
    best, best_u, bad = export(), -math.inf, 0
    bar = _progress(total=epochs, desc=desc, enabled=progress)
    for ep in range(epochs):
        loss = run_epoch()
        cand = export()
        u = policy_utility(make_policy(cand), val, w)
        if u > best_u + 1e-9:
            best, best_u, bad = cand, u, 0
        else:
            bad += 1
        if progress:
            bar.update(1)
            bar.set_postfix(loss=float(loss), val_u=round(best_u, 4))
        if bad >= patience and ep + 1 >= min_epochs:
            break
    if progress:
        bar.close()
    if calibrate:
        best["thr"] = stored_threshold(_calibrate(make_policy, best, val, w))
        best_u = policy_utility(make_policy(best), val, w)
    return best, best_u, ep + 1


# ----------------------------------------------------------------------------- MLP
def train_mlp(fit: ProfileSet, val: ProfileSet, ws, seed=0, hidden=(128, 64, 32), epochs=30,
              batch=1024, lr=1e-3, patience=4, rows_per_epoch=150_000, calibrate=True,
              progress=False, **_):
    torch = _torch(seed)
    nn = torch.nn
    Q, T = fit.levels, fit.steps
    X = mlp_inputs(fit.levels_seen, Q, T).reshape(-1, len(MLP_FEATURES))
    mean, std = X.mean(0), np.maximum(X.std(0), 1e-6)
    Xt = torch.tensor((X - mean) / std, dtype=torch.float32)
    nets, val_u, epochs_run = [], {}, {}
    for w in ws:
        rng = _seed_for_w(torch, seed, w)
        y = torch.tensor(_oracle_labels(fit, w).reshape(-1))
        sizes = (len(MLP_FEATURES),) + tuple(hidden) + (1,)
        mods = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            mods += [nn.Linear(a, b), nn.ReLU()]
        net = nn.Sequential(*mods[:-1])
        opt = torch.optim.Adam(net.parameters(), lr=lr)
        lossf = nn.BCEWithLogitsLoss()

        def export():
            lin = [m for m in net if isinstance(m, nn.Linear)]
            return {"mean": mean, "std": std, "layers": [(_np(m.weight), _np(m.bias)) for m in lin]}

        def run_epoch():
            idx = rng.choice(len(Xt), min(rows_per_epoch, len(Xt)), replace=False)
            for b in range(0, len(idx), batch):
                sel = torch.from_numpy(idx[b:b + batch])
                loss = lossf(net(Xt[sel]).squeeze(-1), y[sel])
                opt.zero_grad()
                loss.backward()
                opt.step()
            return loss

        best, best_u, n_ep = _early_stopped(
            run_epoch, export, lambda n, w=w: MLPPolicy([w], [n]), val, w, epochs, patience,
            calibrate, progress, f"mlp w={w}")
        nets.append(best)
        val_u[str(w)] = best_u
        epochs_run[str(w)] = n_ep
    params = {"hidden": list(hidden), "thresholds": [float(n.get("thr", 0.0)) for n in nets],
              "lr": lr, "batch": batch, "epochs_max": epochs,
              "epochs_run": epochs_run, "patience": patience}
    return MLPPolicy(ws, nets, params), {"features": list(MLP_FEATURES), "params": params,
                                         "validation": {"utility": val_u}}


# ----------------------------------------------------------------------------- RNN
def train_rnn(fit: ProfileSet, val: ProfileSet, ws, seed=0, hidden=300, epochs=20, batch=64,
              lr=3e-3, patience=4, clip=1.0, calibrate=True, progress=False, min_epochs=10,
              **_):
    torch = _torch(seed)
    nn = torch.nn
    T = fit.steps
    t = np.arange(T + 1) / T
    nets, val_u, epochs_run = [], {}, {}
    for w in ws:
        _seed_for_w(torch, seed, w)
        u = torch.tensor((w * fit.q_seen - (1 - w) * t)[..., None], dtype=torch.float32)
        y = torch.tensor(_oracle_labels(fit, w), dtype=torch.long)
        rnn = nn.RNN(1, hidden, nonlinearity="relu", batch_first=True)
        out = nn.Linear(hidden, 2)
        params = list(rnn.parameters()) + list(out.parameters())
        opt = torch.optim.Adam(params, lr=lr)
        lossf = nn.CrossEntropyLoss()

        def export():
            return {"w_ih": _np(rnn.weight_ih_l0), "b_ih": _np(rnn.bias_ih_l0),
                    "w_hh": _np(rnn.weight_hh_l0), "b_hh": _np(rnn.bias_hh_l0),
                    "out_w": _np(out.weight), "out_b": _np(out.bias)}

        g = torch.Generator().manual_seed(seed)

        def run_epoch():
            perm = torch.randperm(len(u), generator=g)
            for b in range(0, len(perm), batch):
                sel = perm[b:b + batch]
                h, _ = rnn(u[sel])
                loss = lossf(out(h).reshape(-1, 2), y[sel].reshape(-1))
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, clip)
                opt.step()
            return loss

        best, best_u, n_ep = _early_stopped(
            run_epoch, export, lambda n, w=w: RNNPolicy([w], [n]), val, w, epochs, patience,
            calibrate, progress, f"rnn w={w}", stored_threshold=lambda t: np.array([t]),
            min_epochs=min_epochs)
        nets.append(best)
        val_u[str(w)] = best_u
        epochs_run[str(w)] = n_ep
    params = {"hidden": hidden, "thresholds": [float(n["thr"][0]) for n in nets],
              "lr": lr, "batch": batch, "epochs_max": epochs,
              "epochs_run": epochs_run, "patience": patience, "min_epochs": min_epochs,
              "input": "U(q_i, t_i)"}
    return RNNPolicy(ws, nets, params), {"features": ["U"], "params": params,
                                         "validation": {"utility": val_u}}


# ----------------------------------------------------------------------------- DOS (ours)
OFFSETS = (-1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0)


def gap_scale(data: ProfileSet, w_grid) -> np.ndarray:
    """Mean (oracle - best fixed time) utility per w: the loss's per-w normaliser."""
    out = []
    for w in w_grid:
        m = mean_utilities(data, w)
        out.append(max(m["oracle"] - m["best_fixed_time"], 0.01))
    return np.array(out)


def train_dos(fit: ProfileSet, val: ProfileSet, ws, seed=0, hidden=(64, 64), epochs=60,
              batch=256, lr=3e-3, patience=6, target_share=0.5, calibrate=True,
              min_steps=300, eval_every=20, init_bias=-3.0, progress=False, **_):
    """Ours: an MLP on the O(1) history summary + context + w, one for all w, trained by
    maximising the exact expected utility of its soft stopping rule (gap-normalised per w), with
    early stopping on the validation set's mean G against its best fixed time."""
    torch = _torch(seed)
    nn = torch.nn
    Q, T = fit.levels, fit.steps
    rng = np.random.default_rng(seed)
    w_any = rng.uniform(0.05, 0.95, len(fit))
    base = dos_inputs(fit.levels_seen, fit.gain_ratio(), w_any, Q, T)
    flat = base.reshape(-1, base.shape[-1])
    mean, std = flat.mean(0), np.maximum(flat.std(0), 1e-6)
    X = torch.tensor(base, dtype=torch.float32)
    mean_t = torch.tensor(mean, dtype=torch.float32)
    std_t = torch.tensor(std, dtype=torch.float32)
    qt = torch.tensor(fit.q_true, dtype=torch.float32)
    tt = torch.arange(T + 1, dtype=torch.float32) / T
    w_grid = np.linspace(0.05, 0.95, 19)
    scale_grid = gap_scale(fit, w_grid)
    ws_t = torch.tensor(ws, dtype=torch.float32)
    sizes = (base.shape[-1],) + tuple(hidden) + (1,)
    mods = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        mods += [nn.Linear(a, b), nn.ReLU()]
    mlp = nn.Sequential(*mods[:-1])
    with torch.no_grad():
        mlp[-1].bias.fill_(init_bias)  # start by continuing: p(stop) ~ 5% per step
    params = list(mlp.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    g = torch.Generator().manual_seed(seed)

    def forward(xb, w):
        xb = xb.clone()
        wv = w[:, None].expand(-1, xb.shape[1])
        xb[..., 7] = wv
        xb[..., 8] = wv * xb[..., 0] - (1 - wv) * xb[..., 1]
        return mlp((xb - mean_t) / std_t).squeeze(-1)

    def export():
        net = {"mean": mean, "std": std}
        lin = [m for m in mlp if isinstance(m, nn.Linear)]
        for j, m in enumerate(lin):
            net[f"l{j}_w"] = _np(m.weight)
            net[f"l{j}_b"] = _np(m.bias)
        return net

    val_ref = {w: mean_utilities(val, w) for w in ws}

    def val_gap(policy):
        gs = []
        for w in ws:
            m = val_ref[w]
            d = m["oracle"] - m["best_fixed_time"]
            gs.append((policy_utility(policy, val, w) - m["best_fixed_time"]) / max(d, 1e-6))
        return float(np.mean(gs))

    best, best_g, bad = export(), -math.inf, 0
    per_epoch = max(1, math.ceil(len(X) / batch))
    total = max(epochs * per_epoch, min_steps)
    every = max(1, eval_every)
    bar = _progress(total=total, desc="dos", enabled=progress, unit="step")
    step = 0
    while step < total and bad < patience:
        perm = torch.randperm(len(X), generator=g)
        for b in range(0, len(perm), batch):
            sel = perm[b:b + batch]
            n = len(sel)
            pick = torch.rand(n, generator=g) < target_share
            w = torch.where(pick, ws_t[torch.randint(0, len(ws), (n,), generator=g)],
                            0.05 + 0.9 * torch.rand(n, generator=g))
            U = w[:, None] * qt[sel] - (1 - w[:, None]) * tt
            e_u = expected_utility(torch, forward(X[sel], w), U)
            sc = torch.from_numpy(np.interp(w.numpy(), w_grid, scale_grid)).float()
            loss = -(e_u / sc).mean()
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 5.0)
            opt.step()
            step += 1
            if progress:
                bar.update(1)
            if step % every == 0 or step >= total:
                gv = val_gap(DOSPolicy(export()))
                if gv > best_g + 1e-6:
                    best, best_g, bad = export(), gv, 0
                else:
                    bad += 1
                if progress:
                    bar.set_postfix(loss=round(float(loss), 3), val_G=round(best_g, 3))
            if bad >= patience or step >= total:
                break
    if progress:
        bar.close()
    offsets = [0.0] * len(ws)
    if calibrate and len(val):
        offsets = []
        for w in ws:
            sc = {o: policy_utility(DOSPolicy(best, [w], [o]), val, w) for o in OFFSETS}
            o = max(OFFSETS, key=lambda o: (sc[o], -abs(o)))
            offsets.append(o if sc[o] > sc[0.0] + 1e-4 else 0.0)
    order = np.argsort(ws)
    params = {"hidden": list(hidden), "lr": lr, "batch": batch, "epochs_max": epochs,
              "epochs_run": round(step / per_epoch, 2), "steps_run": step,
              "patience_evals": patience, "target_share": target_share,
              "inputs": list(DOS_INPUT_NAMES)}
    policy = DOSPolicy(best, np.asarray(ws)[order], np.asarray(offsets)[order], params)
    return policy, {"features": list(DOS_INPUT_NAMES), "params": params,
                    "validation": {"G_vs_best_fixed_time": best_g,
                                   "offsets": dict(zip(map(str, ws), offsets))}}


DOS_MEMBERS = 4


def train_dos_ensemble(data: ProfileSet, ws, seed=0, members=DOS_MEMBERS, val_fraction=0.2,
                       progress=False, **opts):
    """DOS as a K-fold ensemble: member j is trained on the other folds' workspaces and
    early-stopped and calibrated on fold j; the policy averages their margins. Validation
    figures are each member's on its own (unseen) fold: out-of-fold, never in-sample."""
    n_ws = len(np.unique(data.workspace_id))
    k = min(int(members), n_ws)
    if k < 2:  # too few workspaces to cross-validate: one network, the usual split
        fit, val = validation_split(data, val_fraction, seed)
        return train_dos(fit, val, ws, seed=seed, progress=progress, **opts)
    pols, gs, utils, n_val = [], [], [], 0
    for j, (fit, val) in enumerate(data.workspace_folds(k, seed)):
        pol, info = train_dos(fit, val, ws, seed=seed + j, progress=progress, **opts)
        pols.append(pol)
        gs.append(info["validation"]["G_vs_best_fixed_time"])
        utils.append([policy_utility(pol, val, w) * len(val) for w in ws])
        n_val += len(val)
        params = info["params"]
    params = {**params, "members": k, "folds": "by workspace, seed " + str(seed)}
    policy = DOSPolicy.ensemble(pols, params)
    oof = np.sum(utils, axis=0) / max(n_val, 1)
    return policy, {"features": list(DOS_INPUT_NAMES), "params": params,
                    "validation": {"G_vs_best_fixed_time_members": gs,
                                   "G_vs_best_fixed_time": float(np.mean(gs)),
                                   "utility": {str(w): float(u) for w, u in zip(ws, oof)},
                                   "utility_note": "members on their own folds (out of fold)",
                                   "profiles": n_val,
                                   "offsets": [dict(zip(map(str, p.ws.tolist()),
                                                        p.offsets.tolist())) for p in pols]}}


DOS_INPUT_NAMES = ("q", "t", "jump", "flat_frac", "log_flat", "improvements", "gain", "w", "U")


def expected_utility(torch, z, U):
    """E[U] of the soft stopping rule p_i = sigmoid(z_i) (p_T = 1), per profile."""
    F = torch.nn.functional
    log_p = F.logsigmoid(z)
    log_q = F.logsigmoid(-z)
    log_s = torch.cat([torch.zeros_like(z[:, :1]), torch.cumsum(log_q[:, :-1], 1)], 1)
    stop = torch.exp(log_s + log_p)
    stop = torch.cat([stop[:, :-1], torch.exp(log_s[:, -1:])], 1)
    return (stop * U).sum(1)
