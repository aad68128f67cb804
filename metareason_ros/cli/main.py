"""The `metareason` command: one entry point, one subcommand per offline tool.

Each cli module imports the library inside its run function, not at its top: `metareason --help`
builds every subcommand's parser, which takes 0.33 s so; importing the core and offline
libraries first takes 1.28 s (measured 2026-12-25 on the 2-core VM, `/usr/bin/time`).
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading

# Subcommand -> module under metareason_ros.cli exposing add_parser(subparsers). Listed in the
# order `--help` shows them.
SUBCOMMANDS = {
    "demo": "demo",
    "plan": "plan",
    "generate": "generate",
    "optimum": "optimum",
    "rerun": "optimum",
    "plot": "plot",
    "train": "train",
    "evaluate": "evaluate",
    "evaluate-normaliser": "evaluate_normaliser",
    "budget-study": "budget_study",
    "parallel-study": "parallel_study",
    "reproduce": "reproduce",
    "bench": "bench",
}


def _modules():
    for module in dict.fromkeys(SUBCOMMANDS.values()):  # a module may add several commands
        try:
            yield importlib.import_module(f"{__package__}.{module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.{module}":
                raise  # a real missing dependency, not a command that has not landed


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="metareason",
        description="Learning when to stop anytime motion planners: run the demo, plan, "
                    "generate datasets, train and evaluate stopping policies and normalisers, "
                    "reproduce the paper's tables, benchmark.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Run `metareason <command> --help` for a command's options.")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for module in _modules():
        module.add_parser(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM (what a cluster scheduler or `kill` sends), unwound like Ctrl-C so that every
    command keeps and records what it finished before exiting."""


def _raise_terminated(signum, frame):
    raise Terminated()


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    # keep a host's own handler; signals can only be set from the main thread
    own_term = (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL)
    if own_term:
        signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:  # Terminated included
        print("terminated" if isinstance(exc, Terminated) else "interrupted", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except (ValueError, OSError) as exc:  # our input errors name the field; no traceback
        print(f"metareason {args.command}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if own_term:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


if __name__ == "__main__":
    sys.exit(main())
