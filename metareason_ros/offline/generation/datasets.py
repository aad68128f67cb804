"""Datasets of performance profiles: generation (process pool or Ray), Parquet storage, resume,
reading back as numpy arrays.

The unit of work is one workspace: build its collision structures once, run the dedicated
reference runs that give its optimum, then the K profile runs. Units are independent, so they run
in any order on any worker; the driver alone writes results, in atomically renamed Parquet shards,
so a killed run (even SIGKILL) leaves only whole shards and a rerun of the same command does the
missing units, never one twice.

Layout of a dataset directory::

    manifest.json              the spec, versions, counts, status ("running" / "complete")
    runs/part-*.parquet        one row per profile run
    workspaces/part-*.parquet  one row per workspace (compressed occupancy, start, goal,
                               reference optimum and how it was obtained)

Reference optimum: the least final cost of dedicated long runs (``ReferenceSpec``: planners,
seeds, running time), never of the profile runs themselves (a minimum over a run's own final
cost would tell its q how much improvement is left). It is judged converged when the best two
reference runs agree within ``tolerance`` (relative); the flag and every reference cost are
stored so a user can judge again. Reading back, a run is scored with ``scoring_optimum``: the
least of the references and of the *other* runs' final costs on its workspace (leave-one-out).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import platform
import sys
import time
import uuid
import warnings
import zlib
from dataclasses import dataclass, field
import fcntl
import functools
import re

import numpy as np

from metareason_ros.offline.generation import distributions
from metareason_ros.core.planning.planner import (ANYTIME_PLANNERS, WORK_MODEL, PlannerSpec,
                                                  PlanningContext, PlanningError, RunConfig)
from metareason_ros.core.process_pool import pool_map
from metareason_ros.core.world.robot import FootprintError, Robot, robot_of, same_robot
from metareason_ros import __version__
from metareason_ros.core.progress import progress
from metareason_ros.core.planning.profile import profile_from_events
from metareason_ros.core.world.workspace import Workspace
import importlib.metadata as md

FORMAT_VERSION = 1
OPTIMA_DIR = "optima"  # lattice optima stored beside the runs (core/relabel.py)
RERUNS_DIR = "reruns"  # one planner's runs again, reruns/<planner>/ (core/relabel.py)


class DatasetError(ValueError):
    """Bad dataset input or a directory that does not hold what was asked for."""


@dataclass
class ReferenceSpec:
    """How each workspace's optimum is obtained: long runs of these planners, several seeds."""

    planners: tuple = ("RRTstar", "BITstar")
    seeds: int = 1
    running_time: float = 8.0
    tolerance: float = 0.01
    # Also search the lattice optimum (offline/optimum.py) of each workspace; the stored optimum is
    # the least of it and the runs. Left out of the spec's dict when False, so datasets made
    # before it existed keep their fingerprint (and resume); they get it by `metareason optimum`.
    lattice: bool = True


@dataclass
class GenerateSpec:
    """Everything that determines a dataset's content."""

    env: str
    planner: str  # one OMPL name, or several separated by commas (one workspace, all planners)
    workspaces: int
    runs_per_workspace: int
    running_time: float
    params: dict = field(default_factory=dict)
    steps: int = 200
    phase1_time: float = 5.0
    seed: int = 0
    clock: str = "work"  # reproducible by default; "wall" for real timing
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    # The robot: footprint vertices [[x, y], ...] in metres; None = the paper's L shape. Left out
    # of the spec's dict when None, so datasets made before the field existed keep their
    # fingerprint (and resume).
    footprint: list | None = None
    # The work clock's model (planning.WORK_MODELS); datasets made before v2 read as "v1" (left
    # out of the spec's dict, so their fingerprint and resume are unchanged).
    work_model: str = WORK_MODEL
    # Keep every run's improvement events (times and costs of each new best cost), so that
    # profiles of any budget R' <= running_time and any T derive from the same runs
    # (ProfileDataset.at_budget). Left out of the spec's dict when False (older datasets).
    events: bool = True

    @property
    def planners(self) -> list:
        return [p.strip() for p in self.planner.split(",") if p.strip()]

    def validate(self) -> None:
        if not self.planners:
            raise DatasetError("planner: give at least one OMPL planner name")
        for p in self.planners:
            if p not in ANYTIME_PLANNERS:
                raise DatasetError(f"planner: unknown name {p!r}; choose one of "
                                   f"{', '.join(ANYTIME_PLANNERS)}")
        for p in self.reference.planners:
            if p not in ANYTIME_PLANNERS:
                raise DatasetError(f"reference planner: unknown name {p!r}")
        if self.workspaces < 1 or self.runs_per_workspace < 1:
            raise DatasetError("workspaces and runs-per-workspace must be >= 1")
        if self.reference.seeds < 1 or not self.reference.planners:
            raise DatasetError("reference: need at least one planner and one seed")
        profile_run_config(self, None)  # raises on bad values
        check_env_name(self.env)
        if self.footprint is not None:
            if not self.env.startswith(distributions.MAP_PREFIX):
                raise DatasetError(
                    f"footprint: the built-in distribution {self.env!r} is drawn for the "
                    "paper's L-shaped robot (its passages are sized for it); give --footprint "
                    "with --env map:PATH.yaml, or leave it out")
            self.robot()  # raises DatasetError on a bad polygon

    def robot(self) -> Robot:
        """The robot the profiles are planned for (what a normaliser of this data must use)."""
        return spec_robot(self.footprint)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["reference"]["planners"] = list(self.reference.planners)
        if not d["reference"]["lattice"]:
            del d["reference"]["lattice"]
        if d["work_model"] == "v1":
            del d["work_model"]
        if not d["events"]:
            del d["events"]
        if d["footprint"] is None:
            del d["footprint"]
        else:
            d["footprint"] = [[float(x), float(y)] for x, y in d["footprint"]]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "GenerateSpec":
        d = dict(d)
        ref = dict(d.pop("reference"))
        ref["planners"] = tuple(ref["planners"])
        ref.setdefault("lattice", False)  # written before the lattice optimum existed
        d.setdefault("work_model", "v1")  # written before the v2 work clock
        d.setdefault("events", False)  # written before improvement events were kept
        return cls(reference=ReferenceSpec(**ref), **d)

    def fingerprint(self) -> str:
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def spec_robot(footprint) -> Robot:
    """Robot of a footprint as a spec or a manifest stores it ([[x, y], ...]; None = L shape)."""
    try:
        return robot_of(footprint)
    except (FootprintError, ValueError, TypeError) as exc:
        why = str(exc).removeprefix("footprint: ")
        raise DatasetError(f"footprint: {why} (e.g. --footprint -0.3 -0.2 0.3 -0.2 0.3 0.2 "
                           "-0.3 0.2: x, y pairs in metres)") from exc


def dataset_robot(ds) -> Robot:
    """The robot a loaded ProfileDataset was planned for (its manifest's spec; for datasets
    concatenated by ``concat``, the one robot of all the parts)."""
    return _manifest_robot(getattr(ds, "spec", None) or {})


def _manifest_robot(m: dict) -> Robot:
    if "parts" in m:
        parts = m["parts"]
        return one_robot([_manifest_robot(p or {}) for p in parts],
                         [f"part {i}" for i in range(len(parts))])
    return spec_robot((m.get("spec") or m).get("footprint"))


def one_robot(robots: list, names: list) -> Robot:
    """The one robot of several datasets (``names`` say which in the error); the L shape for
    none. Data of different robots mean different optima: they are never used together."""
    if not robots:
        return Robot.l_shape()
    for r, name in zip(robots[1:], names[1:]):
        if not same_robot(r, robots[0]):
            raise DatasetError(f"datasets of different robots together: {name} was planned for "
                               f"the footprint {r.flat()}, {names[0]} for {robots[0].flat()}; "
                               "use one robot's data (one normaliser or policy per robot)")
    return robots[0]


def common_robot(datasets, names) -> Robot:
    """The one robot of loaded datasets (``names``: their directories, for the error)."""
    return one_robot([dataset_robot(ds) for ds in datasets], list(names))


def check_env_name(env: str) -> None:
    """Fail fast on an unknown distribution or a map file that is not there."""
    if env.startswith("map:"):
        path = env[4:]
        if not os.path.isfile(path):
            raise DatasetError(f"--env {env!r}: map file {path!r} does not exist")
    elif env not in distributions.DISTRIBUTIONS:
        raise DatasetError(f"--env: unknown distribution {env!r}; choose one of "
                           f"{', '.join(sorted(distributions.DISTRIBUTIONS))} or map:PATH.yaml")


def derive_seed(*parts: int) -> int:
    """A 31-bit seed from integers, stable across processes and machines."""
    h = hashlib.sha256(",".join(str(int(p)) for p in parts).encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF or 1


# ----------------------------------------------------------------------------- one unit
def reference_run_config(spec: GenerateSpec, seed: int) -> RunConfig:
    """How a reference run of ``spec`` plans: its own running time, a first solution allowed
    at least as long."""
    return RunConfig(running_time=spec.reference.running_time, steps=10,
                     phase1_time=max(spec.phase1_time, spec.reference.running_time), seed=seed,
                     clock=spec.clock, work_model=spec.work_model)


def profile_run_config(spec: GenerateSpec, seed: int | None) -> RunConfig:
    """How a profile run of ``spec`` plans (T steps over its running time)."""
    return RunConfig(running_time=spec.running_time, steps=spec.steps,
                     phase1_time=spec.phase1_time, seed=seed, clock=spec.clock,
                     work_model=spec.work_model, record_events=spec.events)


def run_unit(spec_dict: dict, index: int) -> dict:
    """Plan one workspace: reference runs, then the profile runs. Runs in a worker process."""
    spec = GenerateSpec.from_dict(spec_dict)
    t_cpu, t_wall = time.process_time(), time.monotonic()
    wseed = derive_seed(spec.seed, index)
    robot = spec.robot()
    problem = distributions.sample(spec.env, wseed, robot=robot)
    ctx = PlanningContext(problem.workspace, robot)
    ref_costs, ref_runs = [], []
    for p in spec.reference.planners:
        for s in range(spec.reference.seeds):
            rseed = derive_seed(spec.seed, index, 1_000_003, ANYTIME_PLANNERS.index(p), s)
            cfg = reference_run_config(spec, rseed)
            try:
                res = ctx.plan(problem.start, problem.goal, PlannerSpec(p), cfg)
                cost = res.cost if res.status == "solved" else math.inf
            except Exception as exc:  # noqa: BLE001 - recorded, never dropped
                cost, res = math.inf, None
                ref_runs.append({"planner": p, "seed": rseed, "cost": None, "error": repr(exc)})
                continue
            ref_costs.append(cost)
            ref_runs.append({"planner": p, "seed": rseed,
                             "cost": cost if math.isfinite(cost) else None})
    finite = sorted(c for c in ref_costs if math.isfinite(c))
    optimum = finite[0] if finite else math.nan
    converged = len(finite) >= 2 and (finite[1] - finite[0]) <= spec.reference.tolerance * finite[0]
    if spec.reference.lattice:
        # lazy: the optimum search, only for reference runs
        from metareason_ros.offline.optimum.lattice import lattice_optimum

        lat = lattice_optimum(ctx, problem.start, problem.goal, RunConfig().goal_tolerance,
                              seed=index + 1)
        ref_runs.append({"planner": "lattice", **lat.to_dict()})
        if math.isfinite(lat.lattice_cost) and not lat.lattice_cost > optimum:
            optimum = lat.lattice_cost
    runs = []
    for planner in spec.planners:
        runs += _profile_runs(spec, ctx, problem, index, planner)
    ws = problem.workspace
    occ = np.packbits(ws.occupied)
    workspace = {"workspace_id": index, "seed": wseed, "distribution": problem.distribution,
                 "width": ws.width, "height": ws.height, "resolution": ws.resolution,
                 "origin_x": ws.origin_x, "origin_y": ws.origin_y,
                 "occupancy": zlib.compress(occ.tobytes(), 6),
                 "start": list(problem.start), "goal": list(problem.goal),
                 "reference_optimum": optimum, "reference_converged": bool(converged),
                 "reference_runs": json.dumps(ref_runs)}
    return {"index": index, "workspace": workspace, "runs": runs,
            "cpu_s": time.process_time() - t_cpu, "wall_s": time.monotonic() - t_wall}


def _profile_runs(spec: GenerateSpec, ctx, problem, index: int, planner: str) -> list:
    """The K profile runs of one planner on one workspace; failures recorded, never dropped."""
    rows = []
    for k in range(spec.runs_per_workspace):
        rseed = derive_seed(spec.seed, index, k, ANYTIME_PLANNERS.index(planner))
        cfg = profile_run_config(spec, rseed)
        row = {"run_id": f"{index:06d}-{planner}-{k:03d}", "workspace_id": index,
               "planner": planner, "run": k, "seed": rseed, "status": "error",
               "stop_reason": "", "error": "", "first_solution_time": math.nan,
               "final_cost": math.nan, "work": 0,
               "costs": [math.nan] * (spec.steps + 1), "times": [math.nan] * (spec.steps + 1)}
        if spec.events:
            row.update(event_times=[], event_costs=[])
        try:
            res = ctx.plan(problem.start, problem.goal, PlannerSpec(planner, spec.params), cfg)
            row.update(status="ok" if res.status == "solved" else res.status,
                       stop_reason=res.stop_reason, work=int(res.work))
            if res.profile is not None and res.status == "solved":
                row.update(first_solution_time=res.profile.first_solution_time,
                           final_cost=res.profile.final_cost,
                           costs=res.profile.costs.tolist(), times=res.profile.times.tolist())
                if spec.events:
                    row.update(event_times=res.events[:, 0].tolist(),
                               event_costs=res.events[:, 1].tolist())
        except (PlanningError, RuntimeError, ValueError) as exc:
            row.update(status="error", error=f"{type(exc).__name__}: {exc}")
        rows.append(row)
    return rows


# ----------------------------------------------------------------------------- storage
def _runs_schema(steps: int, events: bool = False):
    import pyarrow as pa  # pyarrow: only where Parquet is read or written

    fields = [
        ("run_id", pa.string()), ("workspace_id", pa.int64()), ("planner", pa.string()),
        ("run", pa.int32()),
        ("seed", pa.int64()), ("status", pa.string()), ("stop_reason", pa.string()),
        ("error", pa.string()), ("first_solution_time", pa.float64()),
        ("final_cost", pa.float64()), ("work", pa.int64()),
        ("costs", pa.list_(pa.float64(), steps + 1)), ("times", pa.list_(pa.float64(), steps + 1)),
    ]
    if events:
        fields += [("event_times", pa.list_(pa.float64())),
                   ("event_costs", pa.list_(pa.float64()))]
    return pa.schema(fields)


def _workspaces_schema():
    import pyarrow as pa  # pyarrow: only where Parquet is read or written

    return pa.schema([
        ("workspace_id", pa.int64()), ("seed", pa.int64()), ("distribution", pa.string()),
        ("width", pa.int32()), ("height", pa.int32()), ("resolution", pa.float64()),
        ("origin_x", pa.float64()), ("origin_y", pa.float64()), ("occupancy", pa.binary()),
        ("start", pa.list_(pa.float64(), 3)), ("goal", pa.list_(pa.float64(), 3)),
        ("reference_optimum", pa.float64()), ("reference_converged", pa.bool_()),
        ("reference_runs", pa.string()),
    ])


def _write_atomic(table, path: str) -> None:
    import pyarrow.parquet as pq  # pyarrow: only where Parquet is read or written

    tmp = f"{path}.tmp-{uuid.uuid4().hex[:8]}"
    pq.write_table(table, tmp, compression="zstd")
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def take_writer_lock(path: str, field: str = "dataset"):
    """An exclusive lock on dataset directory ``path`` (``.writer.lock``, holding the pid), for
    every command that writes there (generate, optimum, rerun): two at once would run the same
    units twice or lose one's manifest update. Returns the open lock file (closing it, or the
    process's end, releases the lock); raises DatasetError naming the holder's pid."""
    if not os.path.isdir(path):
        raise DatasetError(f"{field} {path!r}: no such dataset directory")
    f = open(os.path.join(path, ".writer.lock"), "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        holder = f.read().strip() or "unknown"
        f.close()
        raise DatasetError(f"{field} {path!r}: another command is writing this dataset "
                           f"(pid {holder}); wait for it to end or stop it, then run this "
                           "one again (it resumes)") from None
    f.seek(0)
    f.truncate()
    f.write(str(os.getpid()))
    f.flush()
    return f


class DatasetWriter:
    """Writes whole units in shards: the workspaces shard first, then the runs shard of the same
    name; a unit counts as done once its runs shard exists. One writer per directory: ``prepare``
    takes an exclusive lock (``.writer.lock``, released by ``close`` or the process's end), since
    two generate commands on one directory would both run the units neither has finished."""

    def __init__(self, out: str, spec: GenerateSpec):
        self.out, self.spec = out, spec
        self.runs_dir = os.path.join(out, "runs")
        self.ws_dir = os.path.join(out, "workspaces")
        self._lock = None

    def _take_lock(self) -> None:
        self._lock = take_writer_lock(self.out, "--out")

    def close(self) -> None:
        """Release the directory's lock (the process's end does too)."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def prepare(self) -> set:
        """Create the layout (or check it matches the spec) and return the done unit ids."""
        try:
            os.makedirs(self.runs_dir, exist_ok=True)
            os.makedirs(self.ws_dir, exist_ok=True)
            probe = os.path.join(self.out, f".write-test-{uuid.uuid4().hex[:8]}")
            with open(probe, "w") as f:
                f.write("ok")
            os.remove(probe)
        except OSError as exc:
            raise DatasetError(f"--out {self.out!r}: cannot write there ({exc.strerror}); "
                               "choose a writable directory") from exc
        self._take_lock()
        manifest_path = os.path.join(self.out, "manifest.json")
        if os.path.exists(manifest_path):
            old = read_manifest(self.out)
            if old.get("fingerprint") != self.spec.fingerprint():
                diff = _spec_diff(old.get("spec", {}), self.spec.to_dict())
                if diff != "workspaces":
                    raise DatasetError(f"--out {self.out!r} holds a different dataset (spec "
                                       f"differs in {diff}); use a new directory or the same "
                                       "arguments (only --workspaces may grow)")
        for d in (self.runs_dir, self.ws_dir):  # leftovers of a killed write
            for name in os.listdir(d):
                if ".tmp-" in name:
                    os.remove(os.path.join(d, name))
        runs_parts = set(os.listdir(self.runs_dir))
        for name in os.listdir(self.ws_dir):  # a workspaces shard whose runs never landed
            if name not in runs_parts:
                os.remove(os.path.join(self.ws_dir, name))
        done = set(_done_ids(self.runs_dir))
        beyond = sorted(i for i in done if i >= self.spec.workspaces)
        if beyond:  # workspace i is the same problem in any size: a dataset may grow, not shrink
            raise DatasetError(f"--workspaces {self.spec.workspaces}: {self.out!r} already holds "
                               f"{len(beyond)} workspaces beyond that (ids from {beyond[0]}); "
                               "give at least as many workspaces as were generated")
        return done

    def write(self, units: list) -> None:
        import pyarrow as pa  # pyarrow: only where Parquet is read or written

        if not units:
            return
        ids = sorted(u["index"] for u in units)
        name = f"part-{ids[0]:06d}-{len(ids):04d}-{uuid.uuid4().hex[:8]}.parquet"
        ws_rows = [u["workspace"] for u in units]
        run_rows = [r for u in units for r in u["runs"]]
        ws_table = pa.Table.from_pylist(ws_rows, schema=_workspaces_schema())
        runs_table = pa.Table.from_pylist(run_rows, schema=_runs_schema(self.spec.steps,
                                                                        self.spec.events))
        _write_atomic(ws_table, os.path.join(self.ws_dir, name))
        _write_atomic(runs_table, os.path.join(self.runs_dir, name))


def _done_ids(runs_dir: str):
    import pyarrow.parquet as pq  # pyarrow: only where Parquet is read or written

    for name in sorted(os.listdir(runs_dir)):
        if name.endswith(".parquet"):
            col = pq.read_table(os.path.join(runs_dir, name), columns=["workspace_id"])
            yield from set(col.column(0).to_pylist())


def _spec_diff(a: dict, b: dict) -> str:
    keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    return ", ".join(keys) or "format"


def read_manifest(path: str) -> dict:
    mpath = os.path.join(path, "manifest.json")
    try:
        with open(mpath, encoding="utf-8") as f:
            m = json.load(f)
    except FileNotFoundError as exc:
        raise DatasetError(f"{path!r} is not a dataset: no manifest.json") from exc
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{mpath}: corrupt manifest ({exc})") from exc
    if m.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{mpath}: format version {m.get('format_version')!r}, this package "
                           f"reads {FORMAT_VERSION}")
    return m


def write_manifest(out: str, spec: GenerateSpec, status: str, counts: dict | None = None,
                   extra: dict | None = None) -> None:
    versions = {"metareason_ros": __version__, "python": platform.python_version(),
                "numpy": np.__version__}
    try:
        for pkg in ("ompl", "pyarrow", "numba"):
            versions[pkg] = md.version(pkg)
    except Exception:  # noqa: BLE001 - versions are informative only
        pass
    m = {"format_version": FORMAT_VERSION, "fingerprint": spec.fingerprint(),
         "spec": spec.to_dict(), "status": status, "versions": versions,
         "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "counts": counts or {}}
    m.update(extra or {})
    tmp = os.path.join(out, f"manifest.json.tmp-{uuid.uuid4().hex[:8]}")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(m, f, indent=2, allow_nan=False, default=str)
    os.replace(tmp, os.path.join(out, "manifest.json"))


def _compute_record(out: str) -> dict:
    """``history`` (and ``last_run``) of an existing manifest; empty for a new dataset. Datasets
    written before the history existed start it at their next growth."""
    try:
        old = read_manifest(out)
    except DatasetError:
        old = {}
    record = {"history": list(old.get("history", []))}
    for key in ("optimum", "reruns"):  # written by core/relabel.py: kept across growth
        if key in old:
            record[key] = old[key]
    if "last_run" in old:
        record["last_run"] = old["last_run"]
        if not record["history"] and old["last_run"].get("core_seconds", 0) > 0:
            record["history"] = [old["last_run"]]  # the one run an older manifest recorded
    return record


# ----------------------------------------------------------------------------- generation
@dataclass
class GenerateSummary:
    runs: int
    failures: int
    workspaces: int
    skipped: int
    core_seconds: float
    wall_seconds: float


def generate(spec: GenerateSpec, out: str, workers: int | None = None, ray: str | None = None,
             progress: bool = True, flush_every: int | None = None) -> GenerateSummary:
    """Generate (or complete) the dataset ``spec`` in ``out``; see the module docstring."""
    spec.validate()
    distributions.sample(spec.env, derive_seed(spec.seed, 0), robot=spec.robot())  # fail early
    writer = DatasetWriter(out, spec)
    try:
        return _generate(spec, out, writer, writer.prepare(), workers, ray, progress,
                         flush_every)
    finally:
        writer.close()


def _generate(spec, out, writer, done, workers, ray, progress, flush_every) -> GenerateSummary:
    # the compute that built the dataset, one entry per invocation that added workspaces: a
    # resumed or grown dataset keeps its record, and a rerun with nothing to do changes nothing
    record = _compute_record(out)
    write_manifest(out, spec, "running", extra=record)
    todo = [i for i in range(spec.workspaces) if i not in done]
    workers = max(1, workers or os.cpu_count() or 1)
    flush_every = flush_every or max(1, min(32, len(todo) // (4 * workers) or 1))
    t0 = time.monotonic()
    stats = {"runs": 0, "failures": 0, "cpu": 0.0, "units": 0}
    pending: list = []
    bar = _progress(len(todo), progress, f"{spec.env}/{spec.planner}")

    def accept(unit):
        pending.append(unit)
        stats["runs"] += len(unit["runs"])
        stats["failures"] += sum(r["status"] != "ok" for r in unit["runs"])
        stats["cpu"] += unit["cpu_s"]
        stats["units"] += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix(runs=stats["runs"], failures=stats["failures"])
        if len(pending) >= flush_every:
            writer.write(pending)
            pending.clear()

    finished = False
    try:
        if ray:
            _run_ray(spec, todo, workers, ray, accept)
        elif workers == 1:
            for i in todo:
                accept(run_unit(spec.to_dict(), i))
        else:
            _run_pool(spec, todo, workers, accept)
        finished = True
    finally:
        # also on Ctrl-C or a failed unit: the units accepted so far are kept, a rerun resumes
        # after them, and the manifest records their compute (an interrupted growth is paid for)
        if pending:
            writer.write(pending)
            pending.clear()
        if bar is not None:
            bar.close()
        try:
            counts = _record_call(out, spec, record, stats, time.monotonic() - t0, workers, ray,
                                  interrupted=not finished)
        except Exception as exc:
            if finished:
                raise
            # never hide why the run stopped
            print(f"warning: {out}: could not record the interrupted run's compute in "
                  f"manifest.json ({exc}); its workspaces are kept", file=sys.stderr)
    return GenerateSummary(stats["runs"], stats["failures"], counts["workspaces"], len(done),
                           stats["cpu"], time.monotonic() - t0)


def _record_call(out, spec, record, stats, wall_s, workers, ray, interrupted=False) -> dict:
    """Write the manifest after one generate call: counts of what is on disk, its status, and
    (when the call added workspaces) one history entry with its compute. Returns the counts."""
    ds = load_dataset(out, require_complete=False)
    counts = {"workspaces": int(len(np.unique(ds.workspace_id))), "runs": int(len(ds.costs)),
              "ok": int(ds.ok.sum()), "failed": int((~ds.ok).sum()),
              "reference_converged": int(sum(w["reference_converged"]
                                             for w in ds.workspaces.values())),
              "reference_beaten": int(np.sum(ds.ok & (ds.final_cost < np.array(
                  [ds.workspaces[i]["reference_optimum"] for i in ds.workspace_id]) - 1e-9)))}
    status = "complete" if counts["workspaces"] == spec.workspaces else "running"
    if stats["units"]:
        record["last_run"] = {
            "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "workspaces_added": stats["units"],
            "core_seconds": round(stats["cpu"], 1), "wall_seconds": round(wall_s, 1),
            "workers": workers, "engine": f"ray:{ray}" if ray else "process-pool"}
        if interrupted:
            record["last_run"]["interrupted"] = True
        record["history"] = record["history"] + [record["last_run"]]
    write_manifest(out, spec, status, counts, record)
    return counts


def _progress(total, enabled, desc):
    return progress(total, desc, "ws", enabled)


def _run_pool(spec, todo, workers, accept) -> None:
    pool_map(functools.partial(run_unit, spec.to_dict()), todo, workers, accept)


def _run_ray(spec, todo, workers, address, accept) -> None:
    import ray  # ray: optional (a cluster), only with --ray

    started = False
    if not ray.is_initialized():
        if address == "auto-local" or address == "local":
            address = "auto"
        if address == "auto":
            # A private local Ray on loopback (tests, laptops); ADDRESS joins a cluster.
            ray.init(num_cpus=workers, include_dashboard=False, _node_ip_address="127.0.0.1",
                     log_to_driver=False, configure_logging=False)
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        started = True
    try:
        remote = ray.remote(max_retries=3, retry_exceptions=False)(run_unit)
        spec_ref = ray.put(spec.to_dict())
        refs = [remote.remote(spec_ref, i) for i in todo]
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            for r in ready:
                accept(ray.get(r))
    finally:
        if started:
            ray.shutdown()


# ----------------------------------------------------------------------------- reading
HELD_OUT_FRACTION = 0.2


def is_held_out(workspace, start, goal, fraction: float = HELD_OUT_FRACTION) -> bool:
    """Whether a problem (map, start, goal) is in the held-out set: a hash of its content, so
    every model and every evaluation agree on the split (no workspace in both)."""
    key = (f"{workspace.fingerprint()}|{np.round(np.asarray(start, float), 6).tolist()}|"
           f"{np.round(np.asarray(goal, float), 6).tolist()}")
    return int(hashlib.sha256(key.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF < fraction


@dataclass
class ProfileDataset:
    """Profiles as numpy arrays, one row per run, ready for training."""

    costs: np.ndarray  # (N, T + 1) best cost per decision step; NaN for failed runs
    times: np.ndarray  # (N, T + 1) seconds since the first solution
    ok: np.ndarray  # (N,) bool
    status: np.ndarray  # (N,) str
    workspace_id: np.ndarray  # (N,) int64
    run_seed: np.ndarray  # (N,) int64
    first_solution_time: np.ndarray  # (N,)
    final_cost: np.ndarray  # (N,)
    optimum: np.ndarray  # (N,) what the run is scored with: ``scoring_optimum``
    distribution: np.ndarray  # (N,) str
    planner: np.ndarray  # (N,) str
    steps: int
    running_time: float
    spec: dict
    workspaces: dict  # workspace_id -> dict (decoded occupancy under "occupied")
    # (N,) object: per run an (n, 2) array of improvement events (time, cost), None where the
    # dataset kept none (spec.events False) or the run failed
    events: np.ndarray | None = None

    def __post_init__(self):
        if self.events is None:
            self.events = np.full(len(self.costs), None, dtype=object)

    def at_budget(self, running_time: float, steps: int | None = None) -> "ProfileDataset":
        """The same runs as profiles of a shorter budget ``running_time`` with ``steps`` decision
        steps (default: this dataset's T), derived from the improvement events
        (profile.profile_from_events): equal to runs made with that budget."""
        steps = int(steps or self.steps)
        if not (0 < running_time <= self.running_time + 1e-12) or steps < 1:
            raise DatasetError(f"running_time: {running_time!r} s must be in (0, "
                               f"{self.running_time}] (the recorded budget), steps >= 1")
        n = len(self.costs)
        costs = np.full((n, steps + 1), np.nan)
        for i in np.flatnonzero(self.ok):
            ev = self.events[i]
            if ev is None or len(ev) == 0:
                raise DatasetError("at_budget: this dataset kept no improvement events; "
                                   "generate it with events (the default for new datasets)")
            costs[i] = profile_from_events(ev[:, 0], ev[:, 1], running_time, steps)
        times = np.where(self.ok[:, None],
                         np.linspace(0.0, running_time, steps + 1)[None, :], np.nan)
        return dataclasses.replace(self, costs=costs, times=times, steps=steps,
                                   running_time=float(running_time),
                                   final_cost=np.where(self.ok, costs[:, -1], np.nan))

    def subset(self, mask) -> "ProfileDataset":
        mask = np.asarray(mask)
        per_run = {f.name: getattr(self, f.name)[mask] for f in dataclasses.fields(self)
                   if isinstance(getattr(self, f.name), np.ndarray)}
        ids = set(np.unique(per_run["workspace_id"]).tolist())
        return dataclasses.replace(self, **per_run,
                                   workspaces={k: v for k, v in self.workspaces.items()
                                               if k in ids})

    def split_by_workspace(self, fraction: float, seed: int = 0):
        """(train, test): ``fraction`` of the workspaces for training, no workspace in both."""
        ids = np.unique(self.workspace_id)
        rng = np.random.default_rng(seed)
        rng.shuffle(ids)
        n_train = int(round(fraction * len(ids)))
        train_ids = ids[:n_train]
        mask = np.isin(self.workspace_id, train_ids)
        return self.subset(mask), self.subset(~mask)

    def held_out_mask(self, fraction: float = HELD_OUT_FRACTION) -> np.ndarray:
        """(N,) bool: runs whose problem is held out (``is_held_out``), the split that training
        and every evaluation share, whatever datasets they are given and in whatever order."""
        test_ids = {k for k in self.workspaces
                    if is_held_out(self.workspace(k), self.workspaces[k]["start"],
                                   self.workspaces[k]["goal"], fraction)}
        return np.isin(self.workspace_id, sorted(test_ids))

    def workspace(self, workspace_id: int):
        """The Workspace of a row's workspace id (decoded from storage)."""
        w = self.workspaces[int(workspace_id)]
        return Workspace(w["occupied"], w["resolution"], w["origin_x"], w["origin_y"])

    @staticmethod
    def concat(parts: list) -> "ProfileDataset":
        """Several datasets (e.g. one per distribution) as one; workspace ids made unique."""
        if len(parts) == 1:
            return parts[0]
        steps = {p.steps for p in parts}
        if len(steps) != 1:
            raise DatasetError(f"cannot concatenate datasets with different T: {sorted(steps)}")
        times = {p.running_time for p in parts}
        if len(times) != 1:
            raise DatasetError("cannot concatenate datasets with different running times "
                               f"({sorted(times)} s): their t would mean different things")
        _manifest_robot({"parts": [p.spec for p in parts]})  # one robot, or a named error
        arrays, workspaces, offset = {}, {}, 0
        for p in parts:
            for f in dataclasses.fields(p):
                v = getattr(p, f.name)
                if isinstance(v, np.ndarray):
                    arrays.setdefault(f.name, []).append(
                        v + offset if f.name == "workspace_id" else v)
            workspaces.update({k + offset: v for k, v in p.workspaces.items()})
            offset += 1 + max(p.workspaces, default=0)
        merged = {k: np.concatenate(v) for k, v in arrays.items()}
        return ProfileDataset(**merged, steps=parts[0].steps,
                              running_time=parts[0].running_time,
                              spec={"parts": [p.spec for p in parts]}, workspaces=workspaces)


def scoring_optimum(wid, final, ok, workspaces) -> np.ndarray:
    """Per run, the optimum its utility is scored with: the least of the workspace's reference
    runs and of the final costs of the *other* runs on that workspace (leave-one-out: never the
    run's own final cost, which would tell its q how much improvement is left). Short reference
    runs are often beaten by some profile run; this keeps q <= 1 for every other run.

    Also sets ``workspaces[k]["best_known_optimum"]`` (references and all runs): the normaliser's
    label."""
    ref = np.array([workspaces[i]["reference_optimum"] for i in wid], dtype=float)
    f = np.where(ok & np.isfinite(final), final, np.inf)
    out = ref.copy()
    for k in np.unique(wid):
        idx = np.flatnonzero(wid == k)
        vals = f[idx]
        order = np.argsort(vals)
        best = vals[order[0]]
        second = vals[order[1]] if len(idx) > 1 else np.inf
        others = np.where(np.arange(len(idx)) == order[0], second, best)
        out[idx] = np.fmin(ref[idx], others)
        workspaces[int(k)]["best_known_optimum"] = float(np.fmin(
            workspaces[int(k)]["reference_optimum"], best))
    for row in workspaces.values():
        row.setdefault("best_known_optimum", row["reference_optimum"])
    return out


def load_dataset(path: str, require_complete: bool = True) -> ProfileDataset:
    """Read a dataset directory into numpy arrays (see ``ProfileDataset``)."""
    import pyarrow as pa  # pyarrow: only where Parquet is read or written
    import pyarrow.parquet as pq  # pyarrow: only where Parquet is read or written

    manifest = read_manifest(path)
    if require_complete and manifest.get("status") != "complete":
        raise DatasetError(f"{path!r}: dataset is not complete (status "
                           f"{manifest.get('status')!r}); rerun the generate command to finish it")
    spec = GenerateSpec.from_dict(manifest["spec"])
    try:
        spec.robot()
    except DatasetError as exc:
        raise DatasetError(f"{os.path.join(path, 'manifest.json')}: {exc}") from exc
    steps = spec.steps

    def read_dir(sub, schema):
        d = os.path.join(path, sub)
        files = sorted(f for f in os.listdir(d) if f.endswith(".parquet"))
        if not files:
            return schema.empty_table()
        return pa.concat_tables([pq.read_table(os.path.join(d, f)) for f in files])

    runs = read_dir("runs", _runs_schema(steps, spec.events))
    runs = _with_reruns(path, manifest, runs, steps)
    runs = runs.sort_by(
        [("workspace_id", "ascending"), ("planner", "ascending"), ("run", "ascending")])
    wst = read_dir("workspaces", _workspaces_schema())
    workspaces = {}
    optima = read_optima(path)
    for row in wst.to_pylist():
        if row["workspace_id"] in optima:
            # the least of the lattice optimum and the reference runs; the sampling-only
            # value stays beside it, and reference_source says which one is stored
            row["sampling_optimum"] = row["reference_optimum"]
            row["reference_optimum"], row["reference_source"] = combined_optimum(
                row, optima[row["workspace_id"]])
        else:
            row.setdefault("reference_source", _stored_source(row))
        n = row["width"] * row["height"]
        bits = np.frombuffer(zlib.decompress(row.pop("occupancy")), dtype=np.uint8)
        row["occupied"] = np.unpackbits(bits)[:n].astype(bool).reshape(row["height"],
                                                                       row["width"])
        workspaces[row["workspace_id"]] = row
    n = runs.num_rows

    def col(name):
        return runs.column(name).to_numpy(zero_copy_only=False)

    def matrix(name):
        flat = runs.column(name).combine_chunks().flatten().to_numpy(zero_copy_only=False)
        return np.asarray(flat, dtype=float).reshape(n, steps + 1)

    wid = col("workspace_id").astype(np.int64)
    status = col("status").astype(str)
    final = col("final_cost").astype(float)
    optimum = scoring_optimum(wid, final, status == "ok", workspaces)
    dist = np.array([workspaces[i]["distribution"] for i in wid], dtype=object)
    return ProfileDataset(
        costs=matrix("costs"), times=matrix("times"), ok=status == "ok", status=status,
        workspace_id=wid, run_seed=col("seed").astype(np.int64),
        first_solution_time=col("first_solution_time").astype(float),
        final_cost=final, optimum=optimum, distribution=dist,
        planner=col("planner").astype(object), steps=steps,
        running_time=spec.running_time, spec=manifest, workspaces=workspaces,
        events=_events(runs) if spec.events else None)


def _events(runs) -> np.ndarray:
    out = np.full(runs.num_rows, None, dtype=object)
    times = runs.column("event_times").to_pylist()
    costs = runs.column("event_costs").to_pylist()
    for i, (t, c) in enumerate(zip(times, costs)):
        if t:
            out[i] = np.column_stack([np.asarray(t, float), np.asarray(c, float)])
    return out


def method_version(method) -> tuple:
    """Sort key of an optimum method name ("lattice-astar-v2" -> ("lattice-astar-v", 2)): a
    later version of a method sorts after the earlier ones."""
    m = re.fullmatch(r"(.*?)(\d+)", str(method or ""))
    return (m.group(1), int(m.group(2))) if m else (str(method or ""), -1)


def read_optima(path: str) -> dict:
    """workspace_id -> the stored lattice result (dict, see OptimumResult.to_dict). Where a
    workspace was searched by more than one method (``metareason optimum --redo-older``), the
    latest version is read once it covers every workspace the older one does; until then the
    older one, so a dataset's optima change all at once, not as a relabel grows."""
    by_ws = searched_optima(path)
    covers: dict = {}
    for wid, results in by_ws.items():
        for method in results:
            covers.setdefault(method, set()).add(wid)
    out = {}
    for wid, results in by_ws.items():
        order = sorted(results, key=method_version)
        pick = order[0]
        for method in order[1:]:
            if covers[method] >= covers[pick]:
                pick = method
        out[wid] = results[pick]
    return out


def searched_optima(path: str) -> dict:
    """workspace_id -> {method: stored lattice result} of every method that searched it."""
    import pyarrow.parquet as pq  # pyarrow: only where Parquet is read or written

    d = os.path.join(path, OPTIMA_DIR)
    out: dict = {}
    if not os.path.isdir(d):
        return out
    for name in sorted(os.listdir(d)):
        if name.endswith(".parquet"):
            for row in pq.read_table(os.path.join(d, name)).to_pylist():
                new = json.loads(row["lattice"])
                out.setdefault(row["workspace_id"], {}).setdefault(str(new.get("method")), new)
    return out


def read_reruns(path: str, planner: str, steps: int, events: bool = False):
    """The rerun rows of ``planner`` as one pyarrow table (empty table when none)."""
    import pyarrow as pa  # pyarrow: only where Parquet is read or written
    import pyarrow.parquet as pq  # pyarrow: only where Parquet is read or written

    d = os.path.join(path, RERUNS_DIR, planner)
    schema = _runs_schema(steps, events)
    if not os.path.isdir(d):
        return schema.empty_table()
    files = sorted(f for f in os.listdir(d) if f.endswith(".parquet"))
    if not files:
        return schema.empty_table()
    return pa.concat_tables([pq.read_table(os.path.join(d, f)) for f in files])


def combined_optimum(row: dict, lattice: dict | None) -> tuple:
    """(optimum, source) of a workspace: the least of its lattice optimum and its reference
    runs' optimum; ``source`` is "lattice", "sampling" or "none"."""
    ref = row.get("reference_optimum")
    ref = float(ref) if ref is not None and math.isfinite(ref) else math.inf
    lat = (lattice or {}).get("lattice_cost")
    lat = float(lat) if lat is not None else math.inf
    if not math.isfinite(lat) and not math.isfinite(ref):
        return math.nan, "none"
    return (lat, "lattice") if lat <= ref else (ref, "sampling")


def _stored_source(row: dict) -> str:
    """Where a workspace row's stored optimum came from (a lattice entry in its reference runs
    when the dataset computed one, else the sampling reference runs)."""
    try:
        runs = json.loads(row.get("reference_runs") or "[]")
    except json.JSONDecodeError:
        return "sampling"
    lat = [r for r in runs if r.get("planner") == "lattice"]
    ref = row.get("reference_optimum")
    if lat and lat[0].get("lattice_cost") is not None and ref is not None and \
            abs(lat[0]["lattice_cost"] - ref) <= 1e-9 * max(1.0, abs(ref)):
        return "lattice"
    return "sampling"


def _with_reruns(path: str, manifest: dict, runs, steps: int):
    """Replace a planner's runs by its complete rerun (core/relabel.py), if there is one."""
    import pyarrow as pa  # pyarrow: only where Parquet is read or written
    import pyarrow.compute as pc  # pyarrow: only where Parquet is read or written

    for planner, entry in (manifest.get("reruns") or {}).items():
        if entry.get("status") != "complete":
            continue
        new = read_reruns(path, planner, steps, "event_times" in runs.column_names)
        mine = runs.filter(pc.equal(runs.column("planner"), planner))
        missing = set(mine.column("workspace_id").to_pylist()) - \
            set(new.column("workspace_id").to_pylist())
        if missing:  # the dataset grew after the rerun: all of one kind, or none
            warnings.warn(f"{path}: the {planner} rerun lacks {len(missing)} workspaces added "
                          f"after it; reading the original {planner} runs (finish it with "
                          f"`metareason rerun --data {path} --planner {planner}`)")
            continue
        keep = runs.filter(pc.not_equal(runs.column("planner"), planner))
        runs = pa.concat_tables([keep, new.cast(keep.schema)])
    return runs
