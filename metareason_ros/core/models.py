"""Model sets: where the meta-reasoner and the tools get a policy and a normaliser, always
saying which they use. A set is a folder laid out as ``models/``; besides the single-run set,
``budgets/<b>s/`` holds sets for other running times and ``instances/<k>/`` sets for k planner
instances (the nearest set below k stands in for a missing one).

Policies come from ``models/policies/<planner>/<method>.npz`` through the core's
``load_policy_for(model_dir, method, planner, w)``; normalisers through
``core.normalise.named.load_normaliser(name, model_dir)`` (``cnn``: ``models/normaliser/cnn.pt``).
A model asked for by name that is missing, corrupt or of another format version raises
:class:`ModelLoadError` naming the file and the problem (the node exits 2 at start-up), and so
does a broken file under ``auto``. Only a missing file under ``auto`` falls back, and says so:
to the first trained method that has a file (AUTO_POLICIES order) and whose manifest records no
held-out cell below fixed time at this w, else the built-in ``fraction`` policy; to ``cnn`` if
present, else ``geodesic``. A method asked for by name whose manifest records such a cell (the
gate's ``held_out`` block: offline/evaluation/gate.py) loads, with a warning naming the better
shipped method (:func:`below_fixed_time_warning`).
"""
from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass

import numpy as np

from metareason_ros.core.policies import builtin
from metareason_ros.core.policies.registry import METHODS, load_policy as load_file, policy_path
from metareason_ros.core.policies.registry import load_policy_for as registry_load_for
from metareason_ros.core.modelfiles import ModelFileError, read_manifest
from metareason_ros.core.normalise import named
PACKAGE = "metareason_ros"
# "auto" picks the first of these with a model file: ours first, then the paper's best. Not the
# RNN: its files fail the shipping gate (below fixed time in some cells), so none ships.
AUTO_POLICIES = ("dos", "model_based", "mlp", "best_fixed_time", "fixed_time")
AUTO_NORMALISERS = ("cnn",)
FALLBACK_NORMALISER = "geodesic"


class ModelLoadError(RuntimeError):
    """A requested model that cannot be used; the message names the file and the problem."""


@dataclass
class Loaded:
    obj: object  # a Policy, or a Normaliser (predict(workspace, start, goal) -> float)
    name: str  # what is actually used
    note: str  # how it was chosen (shown in the log); "" when exactly what was asked for
    fallback: bool = False
    warning: str = ""  # its manifest records a held-out cell below fixed time at this w


def default_model_dir() -> str:
    """share/metareason_ros/models (ament index, then this Python prefix), else the source
    checkout's models/ (a pip -e install)."""
    try:
        # optional: an ament install's share/
        from ament_index_python.packages import get_package_share_directory

        d = os.path.join(get_package_share_directory(PACKAGE), "models")
        if os.path.isdir(d):
            return d
    except Exception:  # noqa: BLE001 - no ament index (pip install, source tree)
        pass
    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [os.path.join(sys.prefix, "share", PACKAGE, "models"),
                  os.path.join(os.path.dirname(os.path.dirname(here)), "models")]
    for d in candidates:
        if os.path.isdir(d):
            return d
    return candidates[-1]


def _is_missing(exc: BaseException) -> bool:
    """The loader's way of saying "no file for this": not a damaged one."""
    return isinstance(exc, FileNotFoundError) or getattr(exc, "problem", None) == "no such file"


# --------------------------------------------------------------------------- policies
def _policy_file(model_dir: str, method: str, planner: str, w: float):
    """``method``'s file for ``planner`` (policies.registry.load_policy_for), a missing one named by
    its path and how a shipped set comes to lack it."""
    path = policy_path(model_dir, method, planner)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file (a shipped set holds only the files "
                                "that pass the shipping gate: reports/checks.json names the "
                                f"refused ones; train it with `metareason train --method "
                                f"{method} ...`)")
    return registry_load_for(model_dir, method, planner, w)


def load_policy(method: str, *, planner: str, w: float, model_dir: str, model_file: str = "",
                fraction: float = 0.3) -> Loaded:
    """The policy to run (see the module docstring for the order and the errors)."""
    if method in builtin.BUILTIN_POLICIES:
        cls = builtin.BUILTIN_POLICIES[method]
        return Loaded(cls(fraction) if method == "fraction" else cls(), method, "")
    if not 0.0 < float(w) < 1.0:
        raise ModelLoadError(f"w: {w:g} must lie strictly between 0 and 1 for a trained policy "
                             "(U = w q - (1 - w) t)")
    if model_file:
        try:
            obj, man = load_file(model_file, None if method == "auto" else method)
        except ModelFileError as exc:
            raise ModelLoadError(f"model_file: {exc}") from exc
        if man.get("planner") not in (planner, "", None):
            raise ModelLoadError(f"model_file: {model_file}: trained for planner "
                                 f"{man['planner']!r}, not {planner!r} (set planner, or give "
                                 f"that planner's file)")
        return Loaded(obj, man["method"], f"from {model_file} (planner {man.get('planner')}, "
                                          f"trained for w {man.get('w')})",
                      warning=below_fixed_time_warning(man["method"], planner, w, man,
                                                       shipped_manifests(model_dir, planner)))
    if method != "auto" and method not in METHODS:
        raise ModelLoadError(f"policy: {method!r} is not a method; use auto, fraction, none or "
                             f"one of {', '.join(METHODS)}")
    tried, passed_over = [], []
    shipped = shipped_manifests(model_dir, planner)
    for m in AUTO_POLICIES if method == "auto" else (method,):
        try:
            obj = _policy_file(model_dir, m, planner, w)
        except Exception as exc:  # noqa: BLE001 - every loader error becomes a named failure
            if method == "auto" and _is_missing(exc):
                tried.append(m)
                continue
            raise ModelLoadError(f"policy {m!r} for planner {planner}: {exc}") from exc
        warning = below_fixed_time_warning(m, planner, w, getattr(obj, "manifest", None),
                                           shipped)
        if method == "auto" and warning:  # auto never picks a file below fixed time here
            passed_over.append(m)
            tried.append(m)
            continue
        over = (f"; passed over {', '.join(passed_over)}: below fixed time at w {w:g} in "
                "their held-out evaluation" if passed_over else "")
        return Loaded(obj, m, f"auto: chose {m!r} ({policy_path(model_dir, m, planner)}){over}"
                      if method == "auto" else "", warning=warning)
    return Loaded(builtin.FractionPolicy(fraction), "fraction",
                  f"auto: no trained policy file for planner {planner} in "
                  f"{os.path.join(model_dir, 'policies', planner)} (looked for "
                  f"{', '.join(m + '.npz' for m in tried)}"
                  + (f"; {', '.join(passed_over)} below fixed time at w {w:g}" if passed_over
                     else "") + "); using the built-in 'fraction' "
                  f"policy (stop at {fraction:g} of the running time)", fallback=True)


# --------------------------------------------------------------------------- the gate's record
def _held_out_cells(manifest) -> list:
    """The per-w cells of a manifest's ``held_out`` block (the shipping gate's record)."""
    block = (manifest or {}).get("held_out") if isinstance(manifest, dict) else None
    cells = block.get("cells") if isinstance(block, dict) else None
    return [c for c in cells or () if isinstance(c, dict)
            and isinstance(c.get("w"), (int, float))]


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and x == x and abs(x) != float("inf")


def below_fixed_time_warning(method: str, planner: str, w: float, manifest,
                             shipped: dict) -> str:
    """What to say when ``manifest`` (``method``'s file for ``planner``) records a held-out cell
    below fixed time (the gate's paired test) at the evaluated w nearest to ``w``; "" when it
    does not, or records no held-out evaluation. ``shipped`` maps the planner's shipped methods
    to their manifests: the one with the best held-out utility in that cell, itself not below
    fixed time there, is named as the better choice."""
    cells = _held_out_cells(manifest)
    if not cells:
        return ""
    cell = min(cells, key=lambda c: (abs(float(c["w"]) - float(w)), -float(c["w"])))
    if not cell.get("below_fixed_time"):
        return ""
    cw = float(cell["w"])
    best = None
    for m, man in sorted(shipped.items()):
        if m == method:
            continue
        for c in _held_out_cells(man):
            if abs(float(c["w"]) - cw) < 1e-9 and not c.get("below_fixed_time") and \
                    _finite(c.get("mean")) and (best is None or c["mean"] > best[1]):
                best = (m, float(c["mean"]))
    diff, ci = cell.get("diff_fixed_time"), cell.get("diff_fixed_time_ci")
    where = f"w {cw:g}" + ("" if abs(cw - float(w)) < 1e-9 else
                           f", the evaluated w nearest to {float(w):g}")
    text = (f"policy {method!r} for {planner}: its held-out evaluation "
            f"({(manifest.get('held_out') or {}).get('evaluation') or 'manifest held_out'}) is "
            f"below fixed time at {where}: paired difference "
            + (f"{diff:+.3f} ± {ci:.3f}" if _finite(diff) and _finite(ci) else "below 0")
            + (f" (U {cell['mean']:.3f} against fixed time's {cell['fixed_time_mean']:.3f})"
               if _finite(cell.get("mean")) and _finite(cell.get("fixed_time_mean")) else ""))
    if best:
        return text + (f"; the better shipped method there is {best[0]!r} (U {best[1]:.3f}): "
                       f"set policy: {best[0]}")
    return text + "; no other shipped method for this planner records that cell"


def shipped_manifests(model_dir: str, planner: str) -> dict:
    """{method: manifest} of the policy files shipped for ``planner`` in ``model_dir`` (a
    broken file is left out: loading it names its problem)."""

    folder = os.path.dirname(policy_path(model_dir, "x", planner))
    out = {}
    try:
        names = sorted(os.listdir(folder))
    except OSError:
        return out
    for f in names:
        if f.endswith(".npz"):
            try:
                out[f[:-4]] = read_manifest(os.path.join(folder, f))
            except ModelFileError:
                continue
    return out


# --------------------------------------------------------------------------- normalisers
def load_normaliser(name: str, *, model_dir: str, robot=None) -> Loaded:
    """The named normaliser for ``robot`` (default the L shape). ``auto`` passes over a CNN that
    is missing or that learned another robot's optima, and says so in the note."""
    if name != "auto" and name not in named.names():
        raise ModelLoadError(f"normaliser: {name!r} is not one of auto, "
                             f"{', '.join(named.names())}")
    skipped = ""
    for n in AUTO_NORMALISERS if name == "auto" else (name,):
        try:
            obj = named.load_normaliser(n, model_dir, robot=robot)
        except Exception as exc:  # noqa: BLE001
            if name == "auto" and _is_missing(exc):
                continue
            if name == "auto" and isinstance(exc, named.NormaliserRobotError):
                skipped = str(exc)
                continue
            if name == "auto" and isinstance(exc, ImportError) and exc.name == "torch":
                skipped = ("the CNN needs torch, which is not installed (pip install "
                           "torch==2.13.0)")
                continue
            if isinstance(exc, ImportError) and exc.name == "torch":
                raise ModelLoadError(f"normaliser {n!r} needs torch, which is not installed: "
                                     "pip install torch==2.13.0 (the CPU build), or use the "
                                     "geodesic normaliser") from exc
            raise ModelLoadError(f"normaliser {n!r} from {model_dir}: {exc}") from exc
        return Loaded(obj, n, f"auto: chose {n!r}" if name == "auto" else "")
    cnn = os.path.join(model_dir, named.CNN_FILE)
    why = (f"auto: {skipped}" if skipped else
           f"auto: no trained normaliser ({cnn}.pt / .json missing)")
    return Loaded(named.load_normaliser(FALLBACK_NORMALISER, model_dir, robot=robot),
                  FALLBACK_NORMALISER,
                  f"{why}; using the built-in '{FALLBACK_NORMALISER}' normaliser (fast marching "
                  "for a disc of the robot's inscribed radius)", fallback=True)


def prepare_normaliser(obj, workspace) -> None:
    """Do a normaliser's per-map work (clearance map, image channel) on map arrival, not inside
    the first episode."""
    if workspace is not None:
        obj.prepare(workspace)
        # one throw-away prediction: the first call in a process loads compiled code and
        # torch's kernels (~40 ms), which would otherwise land on the first episode
        xmin, ymin, xmax, ymax = workspace.bounds
        centre = (0.5 * (xmin + xmax), 0.5 * (ymin + ymax), 0.0)
        try:
            obj.predict(workspace, centre, centre)
        except Exception:  # noqa: BLE001 - a real episode reports the normaliser's errors
            pass


BUDGETS_DIR = "budgets"  # <model_dir>/budgets/<b>s/policies/...: models for a b s budget


def budget_model_dirs(model_dir: str) -> dict:
    """{budget in s: directory} of the model sets for other budgets under
    ``<model_dir>/budgets/<b>s`` (each laid out like ``model_dir``: ``policies/<planner>/``)."""
    root = os.path.join(model_dir, BUDGETS_DIR)
    try:
        names = sorted(os.listdir(root))
    except OSError:
        return {}
    out = {}
    for name in names:
        m = re.fullmatch(r"(\d+(?:\.\d+)?)s", name)
        if m and float(m.group(1)) > 0 and os.path.isdir(os.path.join(root, name)):
            out[float(m.group(1))] = os.path.join(root, name)
    return out


def budget_model_dir(model_dir: str, running_time: float) -> str | None:
    """The model set trained for ``running_time`` (within 1%), or None."""
    if not (isinstance(running_time, (int, float)) and running_time > 0):
        return None
    for b, d in budget_model_dirs(model_dir).items():
        if abs(running_time - b) <= 0.01 * b:
            return d
    return None


def budget_note(policy, running_time: float, model_dir: str = "") -> str:
    """What to say when an episode's running time is not the budget ``policy`` was trained for
    (its manifest's ``data.running_time``); "" when it is, or when the file does not say.

    The policy still decides (its inputs are fractions of the budget), but it learned the
    profiles of another budget; the note names the budgets ``model_dir`` has models for and how
    to train one for this budget."""
    data = (getattr(policy, "manifest", None) or {}).get("data") or {}
    trained = data.get("running_time") if isinstance(data, dict) else None
    if not (isinstance(trained, (int, float)) and trained > 0 and running_time > 0):
        return ""
    if abs(running_time - trained) <= 0.01 * trained:
        return ""
    others = ", ".join(f"{b:g} s" for b in budget_model_dirs(model_dir)) if model_dir else ""
    return (f"trained for a {trained:g} s budget, this episode runs {running_time:g} s: it "
            f"decides on fractions of the budget. No {policy_method(policy)} model for "
            f"{running_time:g} s in {os.path.join(model_dir or '<model_dir>', BUDGETS_DIR)}"
            f" ({'it has ' + others if others else 'none there'}); train one on data "
            f"recorded at that budget into {BUDGETS_DIR}/{running_time:g}s/policies "
            "(docs/results.md, the budget study)")


def policy_method(policy) -> str:
    """The method name a loaded policy's manifest records ("this policy's" when none)."""
    return str((getattr(policy, "manifest", None) or {}).get("method") or "this policy's")


# --------------------------------------------------------------------------- sets by k instances
INSTANCES_DIR = "instances"  # <model_dir>/instances/<k>/policies/<planner>/: models for k


def instances_model_dirs(model_dir: str) -> dict:
    """{k: directory} of the model sets for k instances under ``<model_dir>/instances/<k>``."""
    root = os.path.join(model_dir or "", INSTANCES_DIR)
    try:
        names = sorted(os.listdir(root))
    except OSError:
        return {}
    return {int(n): os.path.join(root, n) for n in names
            if n.isdigit() and int(n) >= 1 and os.path.isdir(os.path.join(root, n, "policies"))}


def instances_model_chain(model_dir: str, k: int) -> list:
    """[(k', directory)] of the model sets an episode of k instances may use, nearest first:
    the set for k itself, then each set for a smaller k', down to (1, ``model_dir``), the
    single-run models."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"instances: {k!r} is not a number of planner instances (1 or more)")
    sets = instances_model_dirs(model_dir)
    return [(j, sets[j]) for j in sorted(sets, reverse=True) if 1 < j <= k] + [(1, model_dir)]


def load_policy_from_sets(method: str, *, planner: str, w: float, sets: list,
                          fraction: float = 0.3) -> Loaded:
    """The policy from a chain of model sets ([(label, directory)], nearest first), per
    (planner, method): the nearest set that holds ``method``'s file for ``planner``. With
    ``auto`` the methods go in AUTO_POLICIES order, each looked for along the whole chain
    before the next, so a learned method's file anywhere in the chain wins over a baseline's
    in a nearer set; a file whose manifest records a held-out cell below fixed time at w is
    passed over, as ``load_policy`` does. The note names the set and the file used."""
    if method in builtin.BUILTIN_POLICIES or (method != "auto" and method not in METHODS):
        return load_policy(method, planner=planner, w=w, model_dir=sets[-1][1],
                           fraction=fraction)
    passed_over = []
    for m in AUTO_POLICIES if method == "auto" else (method,):
        for label, directory in sets:
            path = policy_path(directory, m, planner)
            if not os.path.isfile(path):
                continue
            loaded = load_policy(m, planner=planner, w=w, model_dir=directory,
                                 fraction=fraction)
            if method == "auto" and loaded.warning:
                passed_over.append(path)
                continue
            over = (f"; passed over {', '.join(passed_over)}: below fixed time at w {w:g}"
                    if passed_over else "")
            return Loaded(loaded.obj, m, f"{label}: {m!r} from {path}{over}",
                          warning=loaded.warning)
    return load_policy(method, planner=planner, w=w, model_dir=sets[-1][1], fraction=fraction)
