"""Print Table III of docs/results.md (one row per planner and w, the paper's value in brackets)
and the mean-G table below it, from the JSON that `metareason reproduce` writes: the methods of
the shipped set, and the paper's fixed quality rule from the rows the gate refused (marked "not
shipped": `not_shipped` in the JSON); a refused method without kept rows, such as the RNN, has no
column, and the paper's best G still counts the paper's own figures for it.

    .venv/bin/python -m metareason_ros.offline.evaluation.table3_docs [reports/table3.json]
    .venv/bin/python -m metareason_ros.offline.evaluation.table3_docs --table2 [...]  # Table IIb
"""
import json
import sys

from metareason_ros.offline.evaluation import paper
from metareason_ros.offline.reports import table3_markdown


def main(path: str) -> None:
    with open(path, encoding="utf-8") as f:
        print(table3_markdown(json.load(f), layout="docs")[0], end="")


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


def cli(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = [a for a in argv if a != "--table2"]
    path = args[0] if args else "reports/table3.json"
    table2(path) if "--table2" in argv else main(path)
    return 0


if __name__ == "__main__":
    sys.exit(cli())
