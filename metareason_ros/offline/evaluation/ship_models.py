"""Ship a trained model set through the gate (offline/evaluation/gate.py), or judge a shipped one.

    # copy the candidates that pass into DEST (a refused one leaves DEST's file, or none):
    .venv/bin/python -m metareason_ros.offline.evaluation.ship_models --candidates DIR --evaluation DIR/table3.json \
        --into DEST [--checks reports/checks.json]
    # judge DEST's own files on an evaluation of DEST (manifests get the record; exit 1 when a
    # shipped policy is below fixed time in some cell, or --remove to take it out):
    .venv/bin/python -m metareason_ros.offline.evaluation.ship_models --evaluation EVAL.json --into DEST [--remove]

The evaluations are `metareason evaluate --json` outputs; reports/checks.json keeps each file's
outcome under `gate` (the entries of other sets stay).
"""
import argparse
import sys

from metareason_ros.offline.evaluation.shipping import gate_in_place, record, ship


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--candidates", default=None, help="trained set to ship (else: judge DEST)")
    p.add_argument("--evaluation", required=True, help="`metareason evaluate --json` output")
    p.add_argument("--into", required=True, help="the shipped set (e.g. models/budgets/5s)")
    p.add_argument("--checks", default="reports/checks.json", help="where outcomes are kept")
    p.add_argument("--remove", action="store_true", help="judging DEST: remove refused files")
    args = p.parse_args(argv)
    say = lambda m: print(m, file=sys.stderr)  # noqa: E731
    if args.candidates:
        outcomes = ship(args.candidates, args.into, args.evaluation, log=say)
        checks = record(args.checks, outcomes, args.into)
        shipped = sum(o["shipped"] for o in outcomes)
        print(f"ship_models: {shipped} of {len(outcomes)} files shipped into {args.into}")
        return 0
    outcomes = gate_in_place(args.into, args.evaluation, remove=args.remove, log=say)
    checks = record(args.checks, outcomes, args.into, keep_refused=True)
    for o in outcomes:
        print(o["message"])
    return 0 if checks["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
