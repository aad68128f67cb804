"""What the dataset commands run on whole dataset directories: `metareason generate` with its
report, and `metareason optimum` / `metareason rerun` over several datasets (relabel.py).
"""
from __future__ import annotations

import os

from metareason_ros.offline.generation.datasets import GenerateSpec, generate, read_manifest
from metareason_ros.offline.generation.relabel import relabel, rerun


def generate_with_report(spec: GenerateSpec, out: str, workers: int | None = None,
                         ray: str | None = None, progress: bool = True) -> tuple[dict, str]:
    """:func:`~datasets.generate` into ``out``, then what this call did and where the dataset
    stands: as a JSON-ready dict and as two lines of text."""
    summary = generate(spec, out, workers=workers, ray=ray, progress=progress)
    manifest = read_manifest(out)
    report = {"out": out, "status": manifest["status"], "runs_this_call": summary.runs,
              "failures_this_call": summary.failures, "workspaces_done_before": summary.skipped,
              "core_seconds": round(summary.core_seconds, 1),
              "wall_seconds": round(summary.wall_seconds, 1), "counts": manifest["counts"]}
    c = manifest["counts"]
    text = (f"{out}: {manifest['status']}; {c.get('workspaces', 0)} workspaces, "
            f"{c.get('runs', 0)} runs ({c.get('failed', 0)} failed); this call "
            f"{summary.runs} runs, {summary.failures} failures, "
            f"{summary.core_seconds:.0f} core-seconds in {summary.wall_seconds:.0f} s"
            + (f" (resumed: {summary.skipped} workspaces were already done)"
               if summary.skipped else "")
            + "\n" + f"reference optimum converged on {c.get('reference_converged', 0)} "
            f"workspaces; profile runs beating it: {c.get('reference_beaten', 0)}")
    return report, text


def check_datasets(paths) -> None:
    """A ValueError naming --data for the first path that is not a dataset directory."""
    for path in paths:
        if not os.path.isfile(os.path.join(path, "manifest.json")):
            raise ValueError(f"--data {path!r}: not a dataset directory (no manifest.json)")


def relabel_datasets(paths, workers: int | None = None, progress: bool = True,
                     limit: int | None = None, redo_older: bool = False):
    """(path, what :func:`~relabel.relabel` did) for each dataset in turn, all checked first."""
    check_datasets(paths)
    for path in paths:
        yield path, relabel(path, workers, progress, limit, redo_older)


def rerun_datasets(paths, planner: str, workers: int | None = None, progress: bool = True,
                   limit: int | None = None, work_model: str | None = None):
    """(path, what :func:`~relabel.rerun` did) for each dataset in turn, all checked first."""
    check_datasets(paths)
    for path in paths:
        yield path, rerun(path, planner, workers, progress, limit, work_model)
