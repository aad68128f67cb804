"""Dataset generation: local pool, Ray, kill-and-resume, bad input."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from _procs import children, signal_when, has_parquet
from metareason_ros.offline.generation.datasets import (DatasetError, GenerateSpec, ReferenceSpec,
                                                        generate, load_dataset)

pytestmark = pytest.mark.slow

ARGS = ["--env", "two_passages", "--planner", "RRTstar", "--workspaces", "4",
        "--runs-per-workspace", "2", "--running-time", "0.2", "--steps", "20",
        "--reference-planners", "RRTstar", "--reference-time", "0.4", "--seed", "5"]


def _spec():
    return GenerateSpec(env="two_passages", planner="RRTstar", workspaces=4,
                        runs_per_workspace=2, running_time=0.2, steps=20, seed=5,
                        reference=ReferenceSpec(("RRTstar",), 1, 0.4))


@pytest.fixture(scope="module")
def local_dataset(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("local"))
    summary = generate(_spec(), out, workers=2, progress=False)
    assert summary.runs == 8
    return out


@pytest.fixture
def own_dataset(local_dataset, tmp_path):
    """A copy of local_dataset for a test that writes to it (a lock, a refused generate call):
    the shared one stays as generated, whatever order the tests run in."""
    import shutil

    out = str(tmp_path / "own")
    shutil.copytree(local_dataset, out)
    return out


def _assert_complete(ds):
    assert len(ds.costs) == 8 and ds.costs.shape[1] == 21
    ids = [(int(w), int(s)) for w, s in zip(ds.workspace_id, ds.run_seed)]
    assert len(set(ids)) == 8, "every planned run exactly once"
    assert sorted(set(ds.workspace_id.tolist())) == [0, 1, 2, 3]
    assert len(ds.workspaces) == 4


def test_local_dataset_is_readable_and_consistent(local_dataset):
    ds = load_dataset(local_dataset)
    _assert_complete(ds)
    assert ds.ok.all()
    assert np.all(np.diff(ds.costs, axis=1) <= 1e-9)
    assert np.allclose(ds.final_cost, ds.costs[:, -1])
    assert np.all(np.isfinite(ds.optimum)) and np.all(ds.optimum > 0)
    manifest = json.load(open(os.path.join(local_dataset, "manifest.json")))
    assert manifest["status"] == "complete" and manifest["counts"]["runs"] == 8
    assert manifest["spec"]["clock"] == "work" and "ompl" in manifest["versions"]
    for w in ds.workspaces.values():  # the least of its reference run and lattice optimum
        refs = json.loads(w["reference_runs"])
        assert [r["planner"] for r in refs] == ["RRTstar", "lattice"]
        best = min(refs[0]["cost"], refs[1]["lattice_cost"])
        assert w["reference_optimum"] == pytest.approx(best)
    train, test = ds.split_by_workspace(0.5, seed=1)
    assert not set(train.workspace_id) & set(test.workspace_id)


def test_ray_matches_local_run(local_dataset, tmp_path):
    out = str(tmp_path / "ray")
    generate(_spec(), out, workers=2, ray="auto", progress=False)
    a, b = load_dataset(local_dataset), load_dataset(out)
    _assert_complete(b)
    assert np.array_equal(a.costs, b.costs), "same seed, deterministic clock: same profiles"
    assert np.array_equal(a.optimum, b.optimum)


def _wait_for_first_part(proc, runs: str, timeout: float) -> None:
    """Until the running generate ``proc`` has written its first part file (or ended)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if os.path.isdir(runs) and any(f.endswith(".parquet") for f in os.listdir(runs)):
            return
        time.sleep(0.05)


def _runs_shards(runs: str) -> dict:
    """runs shard name -> the workspace ids it holds."""
    return {f: set(pq.read_table(os.path.join(runs, f), columns=["workspace_id"])
                   .column(0).to_pylist())
            for f in sorted(os.listdir(runs)) if f.endswith(".parquet")}


def _runs_by_id(path: str) -> dict:
    """The runs table's columns in run_id order (NaN as None, so == compares them)."""
    t = pq.read_table(os.path.join(path, "runs")).sort_by("run_id")
    cols = ("run_id", "workspace_id", "planner", "run", "seed", "status", "costs", "work")
    return {c: [[None if v != v else v for v in x] if isinstance(x, list) else x
                for x in t.column(c).to_pylist()] for c in cols}


def test_sigkill_and_resume_with_two_workers_repeatedly(local_dataset, tmp_path):
    """SIGKILL to the command and its pool (as an OOM kill or a lost machine would), twice: once
    after the first shard landed, once while the resumed call's workers were starting; the third
    call completes the dataset. Nothing lost, nothing twice: the same run ids, seeds and
    profiles as the uninterrupted run (local_dataset: same spec, same seed, two workers, the
    work clock), each workspace in exactly one shard, no temporary file left."""
    out = str(tmp_path / "resume")
    runs = os.path.join(out, "runs")
    cmd = [sys.executable, "-m", "metareason_ros.cli.main", "generate", *ARGS, "--out", out,
           "--workers", "2", "--no-progress"]

    def start(extra=()):
        log = open(tmp_path / "stderr.txt", "ab")
        try:  # a session of its own: killpg takes the pool's workers with it
            return subprocess.Popen(cmd + list(extra), stdout=subprocess.PIPE, stderr=log,
                                    start_new_session=True)
        finally:
            log.close()

    def kill(proc):
        assert proc.poll() is None, "the call ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(60)
        shards = _runs_shards(runs)
        ids = [i for s in shards.values() for i in s]
        assert len(ids) == len(set(ids)), shards  # no workspace in two shards
        return set(ids)

    # 1: killed once its first workspace is on disk
    proc = start()
    _wait_for_first_part(proc, runs, 300)
    done1 = kill(proc)
    assert 1 <= len(done1) < 4
    with pytest.raises(DatasetError, match="not complete"):
        load_dataset(out)
    # 2: resumed, and killed again while its two workers start
    proc = start()
    deadline = time.monotonic() + 300
    while len(children(proc.pid)) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    done2 = kill(proc)
    assert done2 >= done1 and len(done2) < 4
    # 3: resumed to the end
    proc = start(["--json"])
    stdout, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, (tmp_path / "stderr.txt").read_text()[-3000:]
    summary = json.loads(stdout.decode().strip().splitlines()[-1])
    assert summary["workspaces_done_before"] == len(done2)
    assert summary["runs_this_call"] == 2 * (4 - len(done2))
    _assert_complete(load_dataset(out))
    got, want = _runs_by_id(out), _runs_by_id(local_dataset)
    assert len(got["run_id"]) == len(set(got["run_id"])) == 8  # each run once
    assert got == want  # the same runs: ids, workspaces, seeds, statuses, profiles
    assert np.array_equal(load_dataset(out).optimum, load_dataset(local_dataset).optimum)
    shards = _runs_shards(runs)
    assert sorted(i for s in shards.values() for i in s) == [0, 1, 2, 3]
    assert sorted(os.listdir(os.path.join(out, "workspaces"))) == sorted(shards)
    leftovers = [f for d in ("runs", "workspaces") for f in os.listdir(os.path.join(out, d))
                 if ".tmp-" in f]
    assert not leftovers
    manifest = json.load(open(os.path.join(out, "manifest.json")))
    assert manifest["status"] == "complete" and manifest["counts"]["runs"] == 8
    assert manifest["history"][-1]["workspaces_added"] == 4 - len(done2)


def test_ctrl_c_drops_the_queue_and_keeps_what_is_done(tmp_path):
    """Ctrl-C (SIGINT to the command) on a long queue: the command stops its workers and exits
    130 instead of running the queue to its end, what was accepted stays, and a rerun does
    exactly one more workspace when asked for one more."""
    out = str(tmp_path / "interrupted")
    args = [a if a != "4" else "40" for a in ARGS]  # 40 workspaces on the pool: minutes
    cmd = [sys.executable, "-m", "metareason_ros.cli.main", "generate", *args, "--out", out,
           "--workers", "2", "--no-progress"]
    runs = os.path.join(out, "runs")
    # own session: whatever happens, the pool's workers go with the test (killpg)
    code, err = signal_when(cmd, lambda: has_parquet(runs), 180)
    assert code == 130, err[-2000:]
    with pytest.raises(DatasetError, match="not complete"):
        load_dataset(out)
    done = len(set(pq.read_table(runs).column("workspace_id").to_pylist()))
    assert 1 <= done < 30
    # the interrupted call's compute is recorded: what it added, marked as interrupted
    history = json.load(open(os.path.join(out, "manifest.json")))["history"]
    assert [(h["workspaces_added"], h.get("interrupted")) for h in history] == [(done, True)]
    assert history[0]["core_seconds"] > 0
    more = [a if a != "40" else str(done + 1) for a in cmd]
    again = subprocess.run(more + ["--json"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert json.loads(again.stdout.strip().splitlines()[-1])["runs_this_call"] == 2
    ds = load_dataset(out)
    assert sorted(set(ds.workspace_id.tolist())) == list(range(done + 1))
    history = json.load(open(os.path.join(out, "manifest.json")))["history"]
    assert [h["workspaces_added"] for h in history] == [done, 1]
    assert len(set(zip(ds.workspace_id.tolist(), ds.run_seed.tolist()))) == len(ds.costs)


_POOL_TERMINATED = """
import signal, sys, threading, time
from metareason_ros.cli.main import Terminated, _raise_terminated
from metareason_ros.core.process_pool import pool_map

signal.signal(signal.SIGTERM, _raise_terminated)

def to_this_thread():  # the kernel may hand a process's SIGTERM to any of its threads
    time.sleep(2.0)
    signal.pthread_kill(threading.get_ident(), signal.SIGTERM)

threading.Thread(target=to_this_thread, daemon=True).start()
try:
    pool_map(time.sleep, [86400.0] * 4, 2, lambda result: None)
except Terminated:
    sys.exit(143)
sys.exit(1)
"""


def test_a_pool_stops_on_a_sigterm_that_another_thread_received():
    """SIGTERM delivered to a thread other than the main one (which waits on the pool's
    results) still stops the pool, whose units would otherwise sleep for a day: the child
    exits 143 (the timeout only guards against a hang)."""
    r = subprocess.run([sys.executable, "-c", _POOL_TERMINATED], capture_output=True, text=True,
                       timeout=600, start_new_session=True)
    assert r.returncode == 143, r.stderr[-2000:]


@pytest.mark.parametrize("change, message", [
    (dict(env="nowhere"), "unknown distribution 'nowhere'"),
    (dict(planner="RRTfast"), "unknown name 'RRTfast'"),
    (dict(env="map:/no/such/map.yaml"), "does not exist"),
])
def test_bad_input_fails_before_writing(change, message, tmp_path):
    spec = _spec()
    for k, v in change.items():
        setattr(spec, k, v)
    out = tmp_path / "out"
    with pytest.raises(DatasetError, match=message):
        generate(spec, str(out), workers=1, progress=False)
    assert not out.exists()


def test_unwritable_output_and_spec_mismatch(tmp_path, own_dataset):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(DatasetError, match="cannot write there"):
        generate(_spec(), str(blocker / "sub"), workers=1, progress=False)
    other = _spec()
    other.running_time = 0.3
    with pytest.raises(DatasetError, match="different dataset.*running_time"):
        generate(other, own_dataset, workers=1, progress=False)


def test_a_second_writer_of_one_dataset_is_refused_until_the_first_ends(own_dataset):
    """Two generate commands on one directory would both run the units neither has finished
    (duplicates): the second is refused, naming the first's pid, and goes on once it ends."""
    from metareason_ros.offline.generation.datasets import DatasetWriter

    first = DatasetWriter(own_dataset, _spec())
    first.prepare()
    try:
        with pytest.raises(DatasetError, match=f"another command is writing.*pid {os.getpid()}"):
            generate(_spec(), own_dataset, workers=1, progress=False)
    finally:
        first.close()
    assert generate(_spec(), own_dataset, workers=1, progress=False).runs == 0
    _assert_complete(load_dataset(own_dataset))


def test_a_dataset_grows_but_never_shrinks(tmp_path, local_dataset):
    import dataclasses
    import shutil

    grown = str(tmp_path / "grown")
    shutil.copytree(local_dataset, grown)
    before = load_dataset(grown)
    summary = generate(dataclasses.replace(_spec(), workspaces=5), grown, workers=1,
                       progress=False)
    assert summary.runs == 2  # only workspace 4 is new
    ds = load_dataset(grown)
    assert sorted(set(ds.workspace_id.tolist())) == [0, 1, 2, 3, 4]
    old = ds.subset(ds.workspace_id < 4)
    assert np.array_equal(old.costs, before.costs, equal_nan=True)
    # the manifest keeps the compute of every invocation that added workspaces
    history = json.load(open(os.path.join(grown, "manifest.json")))["history"]
    assert [h["workspaces_added"] for h in history] == [4, 1]
    assert all(h["core_seconds"] > 0 and h["wall_seconds"] > 0 for h in history)
    generate(dataclasses.replace(_spec(), workspaces=5), grown, workers=1, progress=False)
    again = json.load(open(os.path.join(grown, "manifest.json")))
    assert again["history"] == history and again["last_run"] == history[-1]  # nothing to do
    with pytest.raises(DatasetError, match="beyond that"):
        generate(dataclasses.replace(_spec(), workspaces=3), grown, workers=1, progress=False)


def test_scoring_optimum_is_leave_one_out():
    from metareason_ros.offline.generation.datasets import scoring_optimum

    wid = np.array([0, 0, 0, 1, 1])
    final = np.array([10.0, 8.0, 9.0, 5.0, np.nan])
    ok = np.array([True, True, True, True, False])
    ws = {0: {"reference_optimum": 9.5}, 1: {"reference_optimum": 6.0}}
    out = scoring_optimum(wid, final, ok, ws)
    # run 1 (the best) is scored with the next best (9.0), never with its own 8.0
    assert out.tolist() == [8.0, 9.0, 8.0, 6.0, 5.0]
    assert ws[0]["best_known_optimum"] == 8.0 and ws[1]["best_known_optimum"] == 5.0
