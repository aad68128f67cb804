"""Method names, policy classes and their model files."""
from __future__ import annotations

import os

from metareason_ros.core.modelfiles import ModelFileError, load_model, read_manifest, save_model
from metareason_ros.core.policies.model_based import ModelBasedPolicy
from metareason_ros.core.policies.neural import DOSPolicy, MLPPolicy, RNNPolicy
from metareason_ros.core.policies.projection import ProjectionPolicy
from metareason_ros.core.policies.simple import (BestFixedTimePolicy, CostConvergencePolicy,
                                                 FixedQualityPolicy, FixedTimePolicy)
from metareason_ros.core.policies.simple import OraclePolicy, RandomStopPolicy

# method name (as `metareason train --method`) -> policy class. The oracle and random stopping
# need no training and have no files.
METHODS = {
    "fixed_time": FixedTimePolicy,
    "fixed_quality": FixedQualityPolicy,
    "best_fixed_time": BestFixedTimePolicy,
    "cost_convergence_default": CostConvergencePolicy,
    "cost_convergence_tuned": CostConvergencePolicy,
    "projection": ProjectionPolicy,
    "model_based": ModelBasedPolicy,
    "mlp": MLPPolicy,
    "rnn": RNNPolicy,
    "dos": DOSPolicy,
}
PAPER_METHODS = ("fixed_time", "fixed_quality", "model_based", "mlp", "rnn")
OURS = ("dos",)


def save_policy(policy, path, manifest: dict) -> str:
    """Write ``policy`` (its params() and arrays()) with the manifest fields given."""
    man = dict(manifest)
    man.setdefault("method", policy.name)
    man["params"] = {**policy.params(), **man.get("params", {})}
    return save_model(path, man, policy.arrays())


def load_policy(path, method: str | None = None):
    """(policy, manifest) from a model file; ModelFileError names the file and the problem."""
    man, arrays = load_model(path, method=method)
    cls = METHODS.get(man["method"])
    if cls is None:
        raise ModelFileError(path, f"unknown method {man['method']!r}")
    try:
        policy = cls.from_arrays(man.get("params", {}), arrays)
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise ModelFileError(path, f"arrays do not make a {man['method']} policy "
                             f"({type(exc).__name__}: {exc})") from exc
    if man["method"] == "fixed_time":  # its step's T
        _fill_from_data(policy, "steps", man)
    if man["method"] == "fixed_quality":  # its threshold's Q
        _fill_from_data(policy, "levels", man)
    if man["method"] in ("cost_convergence_default", "cost_convergence_tuned"):
        policy.name = man["method"]
    policy.manifest = man
    return policy, man


def _fill_from_data(policy, key: str, manifest: dict) -> None:
    """Files made before ``key`` (T or Q) was stored in the policy's params: the value of the
    data it was fitted on, from the manifest."""
    if getattr(policy, key):
        return
    v = (manifest.get("data") or {}).get(key)
    setattr(policy, key, int(v) if isinstance(v, (int, float)) and v > 0 else None)


def policy_path(model_dir, method: str, planner: str) -> str:
    """Where the file of (method, planner) lives: <model_dir>/policies/<planner>/<method>.npz
    (``model_dir`` may also be the policies folder itself)."""
    base = os.fspath(model_dir)
    if os.path.basename(os.path.normpath(base)) != "policies" and \
            os.path.isdir(os.path.join(base, "policies")):
        base = os.path.join(base, "policies")
    return os.path.join(base, planner, f"{method}.npz")


def load_policy_for(model_dir, method: str, planner: str, w: float | None = None):
    """The policy of ``method`` for ``planner``, ready for ``reset(EpisodeContext(w, ...))``.

    "oracle" and "random" need no file (oracle: evaluation only). FileNotFoundError when there is
    no file for (method, planner); ModelFileError (a ValueError naming the file and the problem)
    when the file is broken or was made for another planner or method. ``w`` is checked against
    the trade-offs the file was trained for only loosely (any w in (0, 1) works: per-w tables
    take the nearest one, dos and model_based are exact for any w).
    """
    if method == "oracle":
        return OraclePolicy()
    if method == "random":
        return RandomStopPolicy()
    if method not in METHODS:
        raise ValueError(f"method {method!r} is not one of {', '.join(sorted(METHODS))}")
    if w is not None and not 0.0 < float(w) < 1.0:
        raise ValueError(f"w = {w} must lie in (0, 1)")
    path = policy_path(model_dir, method, planner)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no {method} policy for planner {planner} in {model_dir} "
                                f"(expected {path}; train it with `metareason train --method "
                                f"{method} --planner {planner} ...`)")
    policy, man = load_policy(path, method=method)
    if man.get("planner") not in (planner, "", None):
        raise ModelFileError(path, f"manifest planner is {man.get('planner')!r}, expected "
                             f"{planner!r}")
    return policy


def find_models(directory, planner: str | None = None) -> list:
    """Model files under ``directory`` (recursively), optionally for one planner only."""
    out = []
    for root, _dirs, files in os.walk(directory):
        for f in sorted(files):
            if not f.endswith(".npz"):
                continue
            p = os.path.join(root, f)
            if planner is not None:
                try:
                    if read_manifest(p).get("planner") != planner:
                        continue
                except ModelFileError:
                    pass  # a broken file is reported when it is loaded
            out.append(p)
    return sorted(out)
