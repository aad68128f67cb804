"""Print Table III of docs/results.md (one row per planner and w, the paper's value in brackets)
and the mean-G table below it, from the JSON that `metareason reproduce` writes: the methods of
the shipped set, and the paper's fixed quality rule from the rows the gate refused (marked "not
shipped": `not_shipped` in the JSON); a refused method without kept rows, such as the RNN, has no
column, and the paper's best G still counts the paper's own figures for it.

    .venv/bin/python scripts/readme_table3.py [reports/table3.json]
    .venv/bin/python scripts/readme_table3.py --table2 [reports/table3.json]   # Table IIb
"""
import json
import math
import sys

from metareason_ros.offline.evaluation import paper

METHODS = ("oracle", "fixed_time", "best_fixed_time", "fixed_quality", "model_based", "mlp",
           "rnn", "dos")
PAPER_METHODS = ("model_based", "mlp", "rnn", "fixed_quality")


def main(path: str) -> None:
    ev = json.load(open(path, encoding="utf-8"))
    apart = ev.get("not_shipped") or {}
    t3 = {p: {w: {**rows, **(apart.get("table3", {}).get(p, {}).get(w, {}))}
              for w, rows in per_w.items()} for p, per_w in ev["table3"].items()}
    methods = [m for m in METHODS if all(m in rows for per_w in t3.values()
                                         for rows in per_w.values())]
    label = lambda m: f"{m} (not shipped)" if m in apart.get("summary", {}) else m  # noqa: E731
    print("| planner | w | " + " | ".join(map(label, methods))
          + " | dos G [95%] (ours) | paper's best G |")
    print("|---|---|" + "---|" * (len(methods) + 2))
    for planner in ("RRTstar", "PRMstar", "LazyPRMstar"):
        for w in (0.8, 0.6, 0.4, 0.2):
            rows = t3[planner][str(w)]
            pc = paper.TABLE_3.get(planner, {}).get(w, {})
            cells = []
            for m in methods:
                r = rows[m]
                txt = f"{r['mean']:.3f} ± {r['ci']:.3f}"
                if m in pc:
                    txt += f" ({pc[m][0]:.3f})"
                cells.append(txt)
            d = rows["dos"]
            lo, hi = d.get("G_fixed_time_ci95", [math.nan, math.nan])
            g = f"{d['G_fixed_time']:.2f} [{lo:.2f}, {hi:.2f}]"
            best = max(paper.table_3_gap(planner, w, m) for m in PAPER_METHODS if m in pc)
            print(f"| {planner} | {w:g} | " + " | ".join(cells) + f" | {g} | {best:.2f} |")
    print()
    summary = {**ev["summary"], **{m: {**r, "method": label(m)}
                                   for m, r in (apart.get("summary") or {}).items()}}
    print("| method | mean G vs fixed time | mean G vs best fixed time | mean G over the cells "
          "whose oracle gain is clear of noise (n) | cells below fixed time (paired "
          "difference's 95% CI below 0) |")
    print("|---|---|---|---|---|")
    for s in sorted(summary.values(), key=lambda s: -s["mean_G_fixed_time"]):
        bad = s["cells_below_fixed_time"]
        below = ("none" if not bad else "all 12 cells" if len(bad) == s["cells"] == 12
                 else ", ".join(bad) if len(bad) <= 2 else f"{len(bad)} cells")
        print(f"| {s['method']} | {s['mean_G_fixed_time']:.3f} | "
              f"{s['mean_G_best_fixed_time']:.3f} | "
              f"{s['mean_G_fixed_time_clear_cells']:.3f} ({s['clear_cells']}) | {below} |")


def table2(path: str, planner: str = "RRTstar") -> None:
    """Table IIb: held-out loss and estimation time per feature set, the paper's beside them;
    then the slowest estimate of any planner."""
    t2 = json.load(open(path, encoding="utf-8"))["table2"]
    print("| planner | features | ours: loss | ours: estimate s | paper: loss | paper: time s |")
    print("|---|---|---|---|---|---|")
    for r in t2[planner]:
        loss, secs = paper.TABLE_2_MODEL.get(r["features"], ("-", "-"))
        secs = "-" if secs is None else secs
        print(f"| {planner} | {r['features']} | {r['nll_mean']:.3f} | {r['estimate_s']:.3f} | "
              f"{loss} | {secs} |")
    slowest = max((r["estimate_s"], p, r["features"]) for p, rows in t2.items() for r in rows)
    print(f"\nslowest estimate: {slowest[0]:.3f} s ({slowest[1]}, {slowest[2]})")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--table2"]
    path = args[0] if args else "reports/table3.json"
    table2(path) if "--table2" in sys.argv[1:] else main(path)
