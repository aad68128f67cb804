"""One-way variance decomposition by workspace: how much of a per-run figure (the oracle's stop
step, its gain over fixed time) differs between the seeds of one workspace, and how much between
workspaces.

The share between workspaces bounds what any rule that reads the map (and nothing of the run)
can predict; the share within is the seed's luck, the same map and a different run.

Estimator: the one-way random-effects ANOVA (method of moments, unbalanced groups). With k
groups, n_i runs in group i and N runs in all,

    MSW = SSW / (N - k),   MSB = SSB / (k - 1),   n0 = (N - sum n_i^2 / N) / (k - 1),
    sigma_within^2 = MSW,   sigma_between^2 = max(0, (MSB - MSW) / n0),

and the within share is sigma_within^2 / (sigma_within^2 + sigma_between^2) (one minus the
intraclass correlation ICC(1)). ``ss_within_share`` (SSW / SST) is the plain descriptive split; it
counts part of the seed noise of the group means as between-workspace variance.
"""
from __future__ import annotations

import numpy as np


def variance_components(y, groups) -> dict:
    """The one-way decomposition of ``y`` (N,) by ``groups`` (N,): the components, the shares and
    the sums of squares. Groups of one run count for the between part only."""
    y = np.asarray(y, dtype=float)
    if y.ndim != 1 or len(y) != len(np.asarray(groups)):
        raise ValueError("variance_components: y and groups must be 1-D and of one length")
    if not np.all(np.isfinite(y)):
        raise ValueError("variance_components: y holds NaN or inf; drop those runs first")
    _, g = np.unique(np.asarray(groups), return_inverse=True)
    k, n = int(g.max()) + 1 if len(g) else 0, len(y)
    if k < 2 or n - k < 1:
        raise ValueError(f"variance_components: need at least 2 groups and a group of 2 or more "
                         f"runs (got {k} groups, {n} runs)")
    ni = np.bincount(g, minlength=k).astype(float)
    means = np.bincount(g, weights=y, minlength=k) / ni
    grand = y.mean()
    ssb = float(ni @ (means - grand) ** 2)
    ssw = float(((y - means[g]) ** 2).sum())
    msb, msw = ssb / (k - 1), ssw / (n - k)
    n0 = (n - float(ni @ ni) / n) / (k - 1)
    s_b = max(0.0, (msb - msw) / n0)
    s_w = msw
    tot = s_b + s_w
    sst = ssb + ssw
    return {"groups": k, "runs": n, "mean": float(grand), "var_within": s_w,
            "var_between": s_b,
            "within_share": float(s_w / tot) if tot > 0 else float("nan"),
            "between_share": float(s_b / tot) if tot > 0 else float("nan"),
            "ss_within_share": float(ssw / sst) if sst > 0 else float("nan"),
            "n0": float(n0)}


def within_share_ci(y, groups, n_boot: int = 1000, seed: int = 0) -> list:
    """95% percentile interval of the within share, resampling whole groups with replacement
    (each draw's copies of a group count as separate groups)."""
    y = np.asarray(y, dtype=float)
    _, g = np.unique(np.asarray(groups), return_inverse=True)
    k = int(g.max()) + 1
    order = np.argsort(g, kind="stable")
    starts = np.searchsorted(g[order], np.arange(k))
    ni = np.bincount(g, minlength=k)
    rng = np.random.default_rng(seed)
    shares = []
    for _ in range(n_boot):
        pick = rng.integers(0, k, k)
        idx = np.concatenate([order[starts[j]:starts[j] + ni[j]] for j in pick])
        lab = np.repeat(np.arange(k), ni[pick])
        s = variance_components(y[idx], lab)["within_share"]
        if np.isfinite(s):
            shares.append(s)
    if not shares:
        return [float("nan"), float("nan")]
    lo, hi = np.percentile(shares, [2.5, 97.5])
    return [float(lo), float(hi)]


__all__ = ["variance_components", "within_share_ci"]
