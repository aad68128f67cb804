"""Writing reports: standard JSON (NaN and inf as null, numpy values as plain numbers).

Every study, evaluation and benchmark writes its JSON through these, so a report read back by
the doc renderer or another tool is plain JSON.
"""
from __future__ import annotations

import json
import math

from metareason_ros.offline.evaluation.scoring import markdown_table, markdown_table2
from metareason_ros.offline.evaluation import paper


def finite(o):
    """NaN/inf -> None, recursively, so the JSON is standard."""
    if isinstance(o, dict):
        return {k: finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [finite(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def dump_json(obj) -> str:
    def default(o):
        if hasattr(o, "tolist"):
            return o.tolist()
        if hasattr(o, "item"):
            return o.item()
        raise TypeError(type(o))

    return json.dumps(obj, default=default, allow_nan=False, indent=None)


def emit_json(obj, out: str | None = None) -> str:
    """Print ``obj`` as one JSON line (the benchmarks' output) and also write it to ``out``."""
    text = dump_json(obj)
    print(text)
    if out:
        with open(out, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    return text


def nulls_to_nan(o):
    """JSON's null back to NaN (the reports write NaN as null: :func:`finite`), recursively."""
    if isinstance(o, dict):
        return {k: nulls_to_nan(v) for k, v in o.items()}
    if isinstance(o, list):
        return [nulls_to_nan(v) for v in o]
    return math.nan if o is None else o


# ----------------------------------------------------------------------------- Table III
# One renderer for Table III's Markdown, from an evaluation (`metareason evaluate`'s JSON, or
# the same dict before it is written): layout "report" is table3.md (`metareason evaluate
# --out`, `metareason reproduce`), layout "docs" the table of docs/results.md with its mean-G
# table (offline/evaluation/table3_docs.py).

# the methods after the oracle and ``ours``, in the report's column order
TABLE3_ORDER = ("model_based", "mlp", "rnn", "fixed_time", "best_fixed_time", "fixed_quality",
                "cost_convergence_default", "cost_convergence_tuned", "projection", "random")
# docs/results.md: these columns (those in every cell), the planners and w in this order, and
# the paper's best G over its own methods
DOCS_METHODS = ("oracle", "fixed_time", "best_fixed_time", "fixed_quality", "model_based", "mlp",
                "rnn", "dos")
DOCS_PLANNERS = ("RRTstar", "PRMstar", "LazyPRMstar")
DOCS_WS = (0.8, 0.6, 0.4, 0.2)
PAPER_METHODS = ("model_based", "mlp", "rnn", "fixed_quality")
NOT_SHIPPED = " (not shipped)"


def _below(s: dict) -> str:
    return ", ".join(s["cells_below_fixed_time"]) or "none"


def _below_short(s: dict) -> str:
    bad = s["cells_below_fixed_time"]
    return ("none" if not bad else "all 12 cells" if len(bad) == s["cells"] == 12
            else ", ".join(bad) if len(bad) <= 2 else f"{len(bad)} cells")


_BELOW = "cells below fixed time (paired difference's 95% CI below 0)"
# the columns of the mean-G summary tables: (header, cell of a summary entry)
SUMMARY_COLUMNS = {
    "cells": ("cells", lambda s: f"{s['cells']}"),
    "G": ("mean G vs fixed time", lambda s: f"{s['mean_G_fixed_time']:.3f}"),
    "G_clear": ("mean G, cells with a clear oracle gain",
                lambda s: f"{s['mean_G_fixed_time_clear_cells']:.3f} ({s['clear_cells']} cells)"),
    "G_clear_n": ("mean G over the cells whose oracle gain is clear of noise (n)",
                  lambda s: f"{s['mean_G_fixed_time_clear_cells']:.3f} ({s['clear_cells']})"),
    "G_best": ("mean G vs best fixed time", lambda s: f"{s['mean_G_best_fixed_time']:.3f}"),
    "below": (_BELOW, _below),
    "below_short": (_BELOW, _below_short),
    "below_plain": ("cells below fixed time", _below),
}


def summary_table(entries, columns) -> list:
    """The lines of a mean-G table: one row per (label, summary entry) of ``entries``, the
    ``columns`` named by their keys in :data:`SUMMARY_COLUMNS`."""
    cols = [SUMMARY_COLUMNS[c] for c in columns]
    return (["| method | " + " | ".join(h for h, _ in cols) + " |",
             "|---|" + "---|" * len(cols)]
            + [f"| {label} | " + " | ".join(cell(s) for _, cell in cols) + " |"
               for label, s in entries])


def with_not_shipped(ev: dict) -> dict:
    """``ev``'s table3 with the rows kept apart (``not_shipped``) merged into their cells."""
    apart = (ev.get("not_shipped") or {}).get("table3", {})
    return {p: {w: {**rows, **apart.get(p, {}).get(w, {})} for w, rows in per_w.items()}
            for p, per_w in ev["table3"].items()}


def table3_columns(methods, ours: str = "dos") -> list:
    """The report's method columns: the oracle, ``ours``, then :data:`TABLE3_ORDER`, those of
    ``methods`` only."""
    return [m for m in _order(ours) if m in methods or m == "oracle"]


def _order(ours: str) -> list:
    return ["oracle", ours] + [m for m in TABLE3_ORDER if m != ours]


def table3_markdown(ev: dict, ours: str = "dos", layout: str = "report", data=None,
                    models=None) -> tuple:
    """(Table III's Markdown from the evaluation ``ev``, its method columns).

    layout "report": table3.md as `metareason evaluate --out` writes it (summary led by
    ``ours``, Table III per planner, the test sets, the rows the gate refused apart, Table II);
    ``data`` and ``models`` name them in its header (default: the evaluation's own ``data`` and
    ``models``). layout "docs": the table of docs/results.md (one row per planner and w, the
    paper's value in brackets, ``ours``' G and the paper's best G) and the mean-G table below
    it, refused rows marked "not shipped".
    """
    ev = nulls_to_nan(ev)
    apart = ev.get("not_shipped") or {}
    if layout == "docs":
        return _docs_table3(ev, apart, ours)
    if layout != "report":
        raise ValueError(f"layout: 'report' or 'docs', got {layout!r}")
    summary, results = ev["summary"], ev["table3"]
    cols = table3_columns(summary, ours)
    data = ev["data"] if data is None else data
    models = ev["models"] if models is None else models
    lines = ["# Stopping policies on held-out workspaces", "",
             f"Normaliser seen by the policies: {ev['normaliser']}. Data: "
             + ", ".join(data) + f". Models: {models}.", "",
             "## Summary: mean G over the (planner, w) cells", "",
             *summary_table([(m, summary[m]) for m in cols[1:]],
                            ("cells", "G", "G_clear", "G_best", "below")),
             "", "A cell has a clear oracle gain when the oracle's paired gain over fixed time "
             "has a 95% interval (clustered by workspace) above 0; elsewhere G is mostly noise.",
             "", "", "## Table III: mean utility ± 95% CI (G vs fixed time / vs best fixed time)",
             "", markdown_table(results, cols), "",
             "Test sets: " + "; ".join(f"{p}: {d['test_profiles']} profiles from "
                                       f"{d['test_workspaces']} workspaces"
                                       for p, d in ev["test"].items()), ""]
    if apart.get("table3"):
        names = [m for m in _order(ours) if m in apart["summary"]]
        lines += ["## Evaluated, not shipped", "",
                  "The shipping gate (offline/evaluation/gate.py) refused these files: below fixed "
                  "time beyond the noise in some cell. Their rows are kept here for the "
                  "comparison (the paper's fixed quality among them); the meta-reasoner cannot "
                  "load them.", "",
                  *summary_table([(m, apart["summary"][m]) for m in names],
                                 ("cells", "G", "G_best", "below_plain")),
                  "", markdown_table(with_not_shipped(ev), ["oracle", "fixed_time", *names]), ""]
    if ev.get("table2"):
        lines += ["## Table II: transition models per feature set", "",
                  markdown_table2(ev["table2"]), ""]
    return "\n".join(lines) + "\n", cols


def _docs_table3(ev: dict, apart: dict, ours: str) -> tuple:
    t3 = with_not_shipped(ev)
    methods = [m for m in DOCS_METHODS if all(m in rows for per_w in t3.values()
                                              for rows in per_w.values())]
    label = lambda m: f"{m}{NOT_SHIPPED}" if m in apart.get("summary", {}) else m  # noqa: E731
    lines = ["| planner | w | " + " | ".join(map(label, methods))
             + f" | {ours} G [95%] (ours) | paper's best G |",
             "|---|---|" + "---|" * (len(methods) + 2)]
    for planner in DOCS_PLANNERS:
        for w in DOCS_WS:
            rows = t3[planner][str(w)]
            pc = paper.TABLE_3.get(planner, {}).get(w, {})
            cells = []
            for m in methods:
                r = rows[m]
                txt = f"{r['mean']:.3f} ± {r['ci']:.3f}"
                if m in pc:
                    txt += f" ({pc[m][0]:.3f})"
                cells.append(txt)
            d = rows[ours]
            lo, hi = d.get("G_fixed_time_ci95", [math.nan, math.nan])
            g = f"{d['G_fixed_time']:.2f} [{lo:.2f}, {hi:.2f}]"
            best = max(paper.table_3_gap(planner, w, m) for m in PAPER_METHODS if m in pc)
            lines.append(f"| {planner} | {w:g} | " + " | ".join(cells) + f" | {g} | {best:.2f} |")
    summary = {**ev["summary"], **{m: {**r, "method": label(m)}
                                   for m, r in (apart.get("summary") or {}).items()}}
    entries = sorted(summary.values(), key=lambda s: -s["mean_G_fixed_time"])
    lines += ["", *summary_table([(s["method"], s) for s in entries],
                                 ("G", "G_best", "G_clear_n", "below_short"))]
    return "\n".join(lines) + "\n", methods


def read_study_json(path: str, keys, kind: str) -> dict:
    """The JSON of an earlier ``kind`` run (`metareason <kind> --from-json`): ValueError naming
    the file where it cannot be read, is not JSON, or lacks one of ``keys``."""
    try:
        with open(path, encoding="utf-8") as f:
            study = json.load(f)
    except OSError as exc:
        raise ValueError(f"--from-json: cannot read {path} ({exc.strerror})") from None
    except ValueError as exc:
        raise ValueError(f"--from-json: {path} is not JSON ({exc})") from None
    missing = [k for k in keys if not isinstance(study, dict) or k not in study]
    if missing:
        raise ValueError(f"--from-json: {path} is not a {kind} JSON (no "
                         f"{', '.join(missing)}); give the --json file of a {kind} run")
    return study


def write_study_files(study: dict, report: str, json_path: str | None = None,
                      out: str | None = None) -> str:
    """A study's JSON (indented) and its markdown report, each where a path is given; returns
    the report."""
    if json_path:
        with open(json_path, "w", encoding="utf-8") as f:
            f.write(json.dumps(study, indent=1) + "\n")
    if out:
        with open(out, "w", encoding="utf-8") as f:
            f.write(report + "\n")
    return report

