"""Work on an existing dataset without regenerating it: lattice optima for its workspaces, and
new runs of one planner (e.g. after a recorder fix) on the same workspaces and seeds.

Both write beside the original shards, never over them, in atomically renamed Parquet shards::

    optima/part-*.parquet           workspace_id, the lattice optimum (JSON of OptimumResult)
    reruns/<planner>/part-*.parquet the planner's runs again (the runs schema)

so a killed job (even SIGKILL) leaves whole shards and the same command resumes with the missing
workspaces, never one twice. ``load_dataset`` reads them: a workspace's optimum becomes the least
of its lattice optimum and its reference runs (``reference_runs`` says which), and a planner
whose rerun is complete is read from the rerun instead of the original runs. The manifest's
``optimum`` and ``reruns`` entries record the method, the counts and the compute.
"""
from __future__ import annotations

import functools
import json
import os
import time
import uuid
import zlib

import numpy as np

from metareason_ros.core.process_pool import pool_map
from metareason_ros.offline.generation import datasets as D
from metareason_ros.offline.generation.datasets import (OPTIMA_DIR, RERUNS_DIR, read_optima,
                                                        searched_optima)
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.core.planning.planner import PlanningContext, RunConfig, WORK_MODEL
from metareason_ros.offline.generation.distributions import Problem


# ----------------------------------------------------------------------------- reading
def _workspace_rows(path: str) -> dict:
    import pyarrow.parquet as pq  # pyarrow: only where Parquet is read or written

    d = os.path.join(path, "workspaces")
    rows = {}
    for name in sorted(os.listdir(d)):
        if name.endswith(".parquet"):
            for row in pq.read_table(os.path.join(d, name)).to_pylist():
                rows[row["workspace_id"]] = row
    return rows


def _decode(row: dict):
    n = row["width"] * row["height"]
    bits = np.frombuffer(zlib.decompress(row["occupancy"]), dtype=np.uint8)
    occ = np.unpackbits(bits)[:n].astype(bool).reshape(row["height"], row["width"])
    return Workspace(occ, row["resolution"], row["origin_x"], row["origin_y"])


def _done(d: str, column: str = "workspace_id") -> set:
    import pyarrow.parquet as pq  # pyarrow: only where Parquet is read or written

    if not os.path.isdir(d):
        return set()
    for name in os.listdir(d):
        if ".tmp-" in name:
            os.remove(os.path.join(d, name))
    out = set()
    for name in sorted(os.listdir(d)):
        if name.endswith(".parquet"):
            out |= set(pq.read_table(os.path.join(d, name), columns=[column])
                       .column(0).to_pylist())
    return out


# ----------------------------------------------------------------------------- units
def optimum_unit(footprint, row: dict) -> dict:
    """The lattice optimum of one stored workspace (runs in a worker process)."""
    # lazy: pulls numba (~0.25 s)
    from metareason_ros.offline.optimum.lattice import lattice_optimum

    t_cpu = time.process_time()
    ctx = PlanningContext(_decode(row), D.spec_robot(footprint))
    res = lattice_optimum(ctx, row["start"], row["goal"], RunConfig().goal_tolerance,
                          seed=int(row["workspace_id"]) + 1)
    out = res.to_dict()
    out["cpu_s"] = round(time.process_time() - t_cpu, 3)
    return {"workspace_id": row["workspace_id"], "lattice": json.dumps(out)}


def rerun_unit(spec_dict: dict, planner: str, row: dict) -> dict:
    """The planner's runs on one stored workspace, same seeds as the original runs."""

    t_cpu = time.process_time()
    spec = D.GenerateSpec.from_dict(spec_dict)
    ws = _decode(row)
    ctx = PlanningContext(ws, spec.robot())
    problem = Problem(ws, tuple(row["start"]), tuple(row["goal"]), row["distribution"],
                      row["seed"])
    runs = D._profile_runs(spec, ctx, problem, row["workspace_id"], planner)
    return {"workspace_id": row["workspace_id"], "runs": runs,
            "cpu_s": time.process_time() - t_cpu}


# ----------------------------------------------------------------------------- drivers
def _one_writer(fn):
    """Run ``fn(path, ...)`` holding dataset ``path``'s writer lock (datasets.take_writer_lock):
    a relabel, a rerun and a generate on one directory would otherwise race on its manifest."""
    @functools.wraps(fn)
    def locked(path: str, *args, **kwargs):
        lock = D.take_writer_lock(path, "--data")
        try:
            return fn(path, *args, **kwargs)
        finally:
            lock.close()
    return locked


@_one_writer
def relabel(path: str, workers: int | None = None, progress: bool = True,
            limit: int | None = None, redo_older: bool = False) -> dict:
    """Compute the missing lattice optima of dataset ``path`` (resumable); returns counts.
    With ``redo_older`` also the workspaces whose stored optimum an older method searched (the
    new result is written beside the old one, and read instead of it)."""
    import pyarrow as pa  # pyarrow: only where Parquet is read or written

    from metareason_ros.offline.optimum.lattice import METHOD  # lazy: pulls numba (~0.25 s)

    manifest = D.read_manifest(path)
    footprint = manifest["spec"].get("footprint")
    rows = _workspace_rows(path)
    out_dir = os.path.join(path, OPTIMA_DIR)
    os.makedirs(out_dir, exist_ok=True)
    done = _done(out_dir)
    if redo_older:
        done = {k for k, v in searched_optima(path).items() if METHOD in v}
    todo = [rows[k] for k in sorted(rows) if k not in done][:limit]
    schema = pa.schema([("workspace_id", pa.int64()), ("lattice", pa.string())])

    def write(batch):
        ids = sorted(r["workspace_id"] for r in batch)
        name = f"part-{ids[0]:06d}-{len(ids):04d}-{uuid.uuid4().hex[:8]}.parquet"
        D._write_atomic(pa.Table.from_pylist(batch, schema=schema),
                        os.path.join(out_dir, name))

    stats = _new_stats()
    try:
        _drive(functools.partial(optimum_unit, footprint), todo, workers, write, progress,
               f"optima {os.path.basename(path.rstrip('/'))}",
               cpu=lambda u: json.loads(u["lattice"])["cpu_s"], stats=stats)
    except BaseException:
        stats["interrupted"] = True
        raise
    finally:  # also when interrupted: the manifest counts what was written, and its compute
        optima = _record_optima(path, manifest, rows, stats)
    return {"workspaces": len(rows), "done": len(optima), "added": stats["units"]}


def _record_optima(path: str, manifest: dict, rows: dict, stats: dict) -> dict:
    from metareason_ros.offline.optimum.lattice import METHOD  # lazy: pulls numba (~0.25 s)

    optima = read_optima(path)
    entry = dict(manifest.get("optimum", {}))
    history = _history(entry, stats, method=METHOD)
    found = sum(1 for v in optima.values() if v.get("lattice_cost") is not None)
    methods: dict = {}
    for v in optima.values():
        methods[v.get("method", "unknown")] = methods.get(v.get("method", "unknown"), 0) + 1
    searched: dict = {}  # every method's workspaces, read or not yet
    for v in searched_optima(path).values():
        for m in v:
            searched[m] = searched.get(m, 0) + 1
    entry.update(method=next(iter(methods)) if len(methods) == 1 else "mixed",
                 methods=dict(sorted(methods.items())), searched=dict(sorted(searched.items())),
                 workspaces=len(optima), lattice_found=found,
                 status="complete" if len(optima) >= len(rows) else "running",
                 history=history)
    _update_manifest(path, {"optimum": entry})
    return optima


@_one_writer
def rerun(path: str, planner: str, workers: int | None = None, progress: bool = True,
          limit: int | None = None, work_model: str | None = None) -> dict:
    """Run ``planner`` again on every workspace of dataset ``path`` (resumable) with the current
    recorder and the given work clock (default: that of the rerun already there, else the current
    one); returns counts."""
    import pyarrow as pa  # pyarrow: only where Parquet is read or written

    manifest = D.read_manifest(path)
    spec = D.GenerateSpec.from_dict(manifest["spec"])
    if planner not in spec.planners:
        raise D.DatasetError(f"--planner {planner!r}: {path!r} holds runs of "
                             f"{', '.join(spec.planners)} only")
    old = (manifest.get("reruns") or {}).get(planner)
    model = work_model or (old or {}).get("work_model") or WORK_MODEL  # a rerun keeps its clock
    if old and old.get("work_model") != model:
        raise D.DatasetError(f"{path!r}: the {planner} rerun there is on work model "
                             f"{old.get('work_model')!r}; finish it with --work-model "
                             f"{old.get('work_model')} or remove {RERUNS_DIR}/{planner}")
    spec_d = spec.to_dict()
    spec_d["work_model"] = model
    rows = _workspace_rows(path)
    out_dir = os.path.join(path, RERUNS_DIR, planner)
    os.makedirs(out_dir, exist_ok=True)
    done = _done(out_dir)
    todo = [rows[k] for k in sorted(rows) if k not in done][:limit]

    def write(batch):
        ids = sorted(u["workspace_id"] for u in batch)
        name = f"part-{ids[0]:06d}-{len(ids):04d}-{uuid.uuid4().hex[:8]}.parquet"
        table = pa.Table.from_pylist([r for u in batch for r in u["runs"]],
                                     schema=D._runs_schema(spec.steps, spec.events))
        D._write_atomic(table, os.path.join(out_dir, name))

    stats = _new_stats()
    try:
        _drive(functools.partial(rerun_unit, spec_d, planner), todo, workers, write, progress,
               f"rerun {planner} {os.path.basename(path.rstrip('/'))}",
               cpu=lambda u: u["cpu_s"], stats=stats)
    except BaseException:
        stats["interrupted"] = True
        raise
    finally:  # also when interrupted: what was written, and its compute
        n_done = _record_rerun(path, manifest, planner, old, model, rows, out_dir, stats)
    return {"workspaces": len(rows), "done": n_done, "added": stats["units"]}


def _record_rerun(path, manifest, planner, old, model, rows, out_dir, stats) -> int:
    n_done = len(_done(out_dir) & set(rows))
    entry = dict(old or {})
    history = _history(entry, stats)
    entry.update(work_model=model, recorder="sliced-v2", workspaces=n_done,
                 status="complete" if n_done >= len(rows) else "running", history=history)
    reruns = dict(manifest.get("reruns") or {})
    reruns[planner] = entry
    _update_manifest(path, {"reruns": reruns})
    return n_done


def _history(entry: dict, stats: dict, **extra) -> list:
    """An entry's compute history, plus this call when it added workspaces."""
    history = list(entry.get("history", []))
    if stats["units"]:
        history.append({"date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                        "workspaces_added": stats["units"],
                        "core_seconds": round(stats["cpu"], 1),
                        "wall_seconds": round(stats["wall"], 1), **extra})
        if stats.get("interrupted"):
            history[-1]["interrupted"] = True
    return history


def _new_stats() -> dict:
    return {"units": 0, "cpu": 0.0, "wall": 0.0}


def _drive(fn, todo, workers, write, progress, desc, cpu, stats: dict) -> dict:
    """Run ``fn`` over ``todo`` on worker processes (core.process_pool.pool_map), writing results
    in batches and counting them in ``stats``; whatever finished is written, also on Ctrl-C or
    a failed unit (the caller records ``stats`` in the manifest then too)."""
    workers = max(1, workers or os.cpu_count() or 1)
    flush = max(1, min(16, len(todo) // (4 * workers) or 1))
    pending = []
    t0 = time.monotonic()
    bar = D._progress(len(todo), progress, desc) if todo else None

    def accept(unit):
        pending.append(unit)
        stats["units"] += 1
        stats["cpu"] += cpu(unit)
        if bar is not None:
            bar.update(1)
        if len(pending) >= flush:
            write(list(pending))
            pending.clear()

    try:
        if todo:  # worker processes even for one worker: memory stays flat (core.process_pool.pool_map)
            pool_map(fn, todo, workers, accept)
    finally:
        if pending:
            write(list(pending))
        if bar is not None:
            bar.close()
        stats["wall"] = time.monotonic() - t0
    return stats


def _update_manifest(path: str, entries: dict) -> None:
    m = D.read_manifest(path)
    m.update(entries)
    tmp = os.path.join(path, f"manifest.json.tmp-{uuid.uuid4().hex[:8]}")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(m, f, indent=2, allow_nan=False, default=str)
    os.replace(tmp, os.path.join(path, "manifest.json"))
