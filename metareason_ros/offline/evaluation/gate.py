"""The shipping gate: a stopping policy's model file ships only if, on the held-out profiles, it
is not worse than the paper's fixed time beyond the noise in any (planner, w) cell.

The test is the one Table III's "cells below fixed time" column uses (protocol.py): per cell,
the paired difference of the method's utility to fixed time's on the same held-out profiles,
with its 95% interval (1.96 standard errors, clustered by workspace: ``protocol.ci95``). A cell
fails when the whole interval lies below 0 (mean + half-width < 0), a one-sided test at the
2.5% level. A cell whose interval is undefined (fewer than two profiles) cannot fail; it is
reported as untested. A file with no fixed-time figures for its planner is refused: there is
nothing to compare it with.

The comparison baselines (:data:`COMPARISON_BASELINES`: the paper's fixed quality rule,
OMPL's cost convergence, online projection) are rules Table III compares against. They pass the
same gate as every other file: one below fixed time in some cell does not ship, and Table III
keeps its rows apart, as evaluated but not shipped (``not_shipped`` in ``reports/table3.json``),
so the comparison with the paper stays without offering a rule worse than a timeout.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from metareason_ros.offline.evaluation.scoring import ci95

COMPARISON_BASELINES = frozenset({"fixed_quality", "cost_convergence_default",
                                  "cost_convergence_tuned", "projection"})
REFERENCE = "fixed_time"  # every difference is taken to it (its own is 0: it passes)
TEST = ("paired difference to fixed time on the held-out profiles, 95% interval clustered by "
        "workspace (1.96 standard errors); a cell fails when the interval lies wholly below 0")


@dataclass(frozen=True)
class CellDiff:
    """One (planner, w) cell: mean of (U_method - U_fixed_time) and its 95% half-width."""
    planner: str
    w: float
    diff: float
    ci: float
    mean: float = math.nan  # the method's own mean utility there (for messages)
    fixed_time: float = math.nan  # fixed time's mean utility there

    @property
    def tested(self) -> bool:
        return math.isfinite(self.diff) and math.isfinite(self.ci)

    @property
    def below(self) -> bool:
        """Significantly below fixed time: the paired 95% interval lies below 0."""
        return self.tested and self.diff + self.ci < 0

    def describe(self) -> str:
        return (f"{self.planner} w={self.w:g}: {self.diff:+.3f} ± {self.ci:.3f} against fixed "
                f"time (U {self.mean:.3f} vs {self.fixed_time:.3f})")

    def to_dict(self) -> dict:
        return {"planner": self.planner, "w": self.w, "diff_fixed_time": self.diff,
                "diff_fixed_time_ci": self.ci, "mean": self.mean,
                "fixed_time_mean": self.fixed_time, "below_fixed_time": self.below}


@dataclass(frozen=True)
class GateResult:
    """The gate's verdict on one model file."""
    path: str
    method: str
    planner: str
    cells: tuple = ()
    problem: str = ""  # why the file could not be judged (then it does not pass)
    baseline: bool = False  # a comparison baseline (Table III keeps its rows if refused)
    failures: tuple = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "failures", tuple(c for c in self.cells if c.below))

    @property
    def passed(self) -> bool:
        return not self.problem and not self.failures

    @property
    def ships(self) -> bool:
        return self.passed

    def message(self) -> str:
        if self.problem:
            return f"{self.path}: refused: {self.problem}"
        if not self.failures:
            untested = [c for c in self.cells if not c.tested]
            return (f"{self.path}: passes (not below fixed time in any of {len(self.cells)} "
                    f"cells" + (f"; {len(untested)} untested" if untested else "") + ")")
        what = " (a comparison baseline: Table III keeps its rows as not shipped)" \
            if self.baseline else ""
        return (f"{self.path}: refused{what}: significantly below fixed time in "
                f"{len(self.failures)} of {len(self.cells)} cells: "
                + "; ".join(c.describe() for c in self.failures))

    def to_dict(self) -> dict:
        return {"method": self.method, "planner": self.planner, "passed": self.passed,
                "ships": self.ships, "baseline": self.baseline, "problem": self.problem,
                "cells_below_fixed_time": [f"{c.planner} w={c.w:g}" for c in self.failures],
                "message": self.message(), "cells": [c.to_dict() for c in self.cells]}


def cell_diff(planner: str, w: float, u_method, u_fixed, groups) -> CellDiff:
    """A cell from per-profile utilities of the method and of fixed time on the same profiles
    (``groups``: each profile's workspace)."""
    u_method, u_fixed = np.asarray(u_method, float), np.asarray(u_fixed, float)
    if u_method.shape != u_fixed.shape:
        raise ValueError(f"{planner} w={w:g}: {len(u_method)} method utilities but "
                         f"{len(u_fixed)} fixed-time ones: the difference must be paired")
    d = u_method - u_fixed
    return CellDiff(planner, float(w), float(d.mean()) if len(d) else math.nan,
                    ci95(d, groups), float(u_method.mean()) if len(d) else math.nan,
                    float(u_fixed.mean()) if len(d) else math.nan)


def cells_from_table3(table3: dict, method: str, planner: str) -> list:
    """The method's cells for one planner from `metareason evaluate`'s JSON (its ``table3``
    part: {planner: {w: {method: {mean, diff_fixed_time, diff_fixed_time_ci, ...}}}})."""
    out = []
    for w, rows in (table3.get(planner) or {}).items():
        r, ft = rows.get(method), rows.get(REFERENCE)
        if not isinstance(r, dict) or not isinstance(ft, dict):
            continue
        out.append(CellDiff(planner, float(w), _num(r.get("diff_fixed_time")),
                            _num(r.get("diff_fixed_time_ci")), _num(r.get("mean")),
                            _num(ft.get("mean"))))
    return sorted(out, key=lambda c: -c.w)


def judge(path: str, method: str, planner: str, cells) -> GateResult:
    """The verdict on the file of (method, planner) from its held-out cells."""
    cells = tuple(cells)
    problem = "" if cells else (f"no held-out cells with a {REFERENCE} baseline for planner "
                                f"{planner} in the evaluation: nothing to compare it with")
    return GateResult(path, method, planner, cells, problem,
                      baseline=method in COMPARISON_BASELINES)


def judge_table3(path: str, method: str, planner: str, table3: dict) -> GateResult:
    """:func:`judge` with the cells read from an evaluation's ``table3``."""
    return judge(path, method, planner, cells_from_table3(table3, method, planner))


def _num(x) -> float:
    return float(x) if isinstance(x, (int, float)) else math.nan


__all__ = ["COMPARISON_BASELINES", "TEST", "CellDiff", "GateResult", "cell_diff",
           "cells_from_table3", "judge", "judge_table3"]
