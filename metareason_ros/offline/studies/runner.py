"""The study runner the budget study and the k-instance study share.

Both load the same datasets, check the same trade-offs, cut the profiles into (setting, planner)
stages, run each stage (train, then score on the held-out split) on a process pool or in turn,
and stamp the report with its machine, date and command. Those steps live here once; what a
stage does and how its results are summarised stays with each study.
"""
from __future__ import annotations

import os
import platform
import sys
import time
from datetime import datetime, timezone

import numpy as np

from metareason_ros.core.modelfiles import manifest_path
from metareason_ros.core.process_pool import pool_map
from metareason_ros.offline.generation.datasets import ProfileDataset, load_dataset


def load_datasets(dataset_dirs) -> tuple:
    """(dirs, parts, full, spec): the dataset folders as strings, each loaded dataset, their
    concatenation, and the data part of a report's spec. A folder that does not load is named
    with the reason (``--data: <dir>: ...``)."""
    dirs = [os.fspath(d) for d in dataset_dirs]
    parts = []
    for p in dirs:
        try:
            parts.append(load_dataset(p))
        except Exception as exc:  # the message load_dataset gives
            raise ValueError(f"--data: {p}: {exc}") from exc
    spec = {"data": [manifest_path(p) for p in dirs],  # as load_many records it
            "fingerprints": [d.spec.get("fingerprint") for d in parts]}
    return dirs, parts, ProfileDataset.concat(parts), spec


def check_ws(ws) -> list:
    """The trade-offs as floats, each strictly between 0 and 1."""
    ws = [float(w) for w in ws]
    for w in ws:
        if not 0.0 < w < 1.0:
            raise ValueError(f"--w: each trade-off must lie strictly between 0 and 1, got {w:g}")
    return ws


class StageProgress:
    """One line per finished stage on stderr when it is not a terminal, a tqdm bar on a
    terminal, nothing when disabled."""

    def __init__(self, total: int, enabled: bool, name: str):
        self.enabled = bool(enabled)
        self.name = name
        self.tty = self.enabled and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
        self.bar = None
        self.done = 0
        self.total = total
        if self.tty:
            from tqdm import tqdm  # tqdm: only on a terminal

            self.bar = tqdm(total=total, desc=name, dynamic_ncols=True)

    def stage(self, text: str) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=False)
            self.bar.update(1)
        elif self.enabled:
            print(f"{self.name} [{self.done}/{self.total}] {text}", file=sys.stderr, flush=True)

    def say(self, text: str) -> None:
        """A line that is not a finished stage (a stage read from a checkpoint)."""
        if self.enabled:
            print(f"{self.name}: {text}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_stages(fn, tasks: list, todo: list, workers: int, accept, index_of) -> None:
    """``accept(i, fn(tasks[i]))`` for every index in ``todo``: on a pool of ``workers``
    processes (a result finds its task through ``index_of(result)``), else in turn."""
    if workers > 1 and len(todo) > 1:
        pool_map(fn, [tasks[i] for i in todo], min(workers, len(todo)),
                 lambda out: accept(index_of(out), out))
    else:
        for i in todo:
            accept(i, fn(tasks[i]))


def dataset_records(dataset_dirs, parts) -> list:
    """Per dataset: folder, fingerprint, size, budget and runs per planner (complete or not)."""
    out = []
    for p, ds in zip(dataset_dirs, parts):
        pl = np.asarray(ds.planner).astype(str)
        names = sorted(set(pl.tolist()))
        out.append({
            "dir": p, "fingerprint": (ds.spec or {}).get("fingerprint"),
            "workspaces": len(ds.workspaces), "running_time": ds.running_time,
            "steps": ds.steps,
            "runs_per_planner": {n: int((pl == n).sum()) for n in names},
            "complete_runs_per_planner": {n: int(((pl == n) & ds.ok).sum()) for n in names}})
    return out


def run_record(argv, t_start: float) -> dict:
    """What every study report records of its run: date, machine, command, wall time."""
    return {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "machine": {"machine": platform.machine(), "cpus": os.cpu_count()},
            "argv": list(argv) if argv is not None else None,
            "wall_s": round(time.monotonic() - t_start, 2)}
