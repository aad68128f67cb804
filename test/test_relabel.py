"""Relabelling a dataset with lattice optima and re-running one planner on it, in place:
resumable, nothing lost or duplicated, the same problems and seeds as the original runs."""
import dataclasses
import json
import math
import os
import shutil

import numpy as np
import pytest

from metareason_ros.offline.generation.datasets import (GenerateSpec, ReferenceSpec, generate,
                                                        load_dataset, read_optima)
from metareason_ros.offline.generation.relabel import relabel, rerun

pytestmark = pytest.mark.slow


def _old_spec(**kw):
    """A dataset as made before lattice optima and the v2 work clock."""
    return GenerateSpec(env="two_passages", planner="RRTstar,PRMstar", workspaces=2,
                        runs_per_workspace=1, running_time=0.2, steps=20, seed=9,
                        reference=ReferenceSpec(("RRTstar",), 1, 0.4, lattice=False),
                        work_model="v1", events=False, **kw)


@pytest.fixture(scope="module")
def generated_old_dataset(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("old"))
    generate(_old_spec(), out, workers=1, progress=False)
    return out


@pytest.fixture
def old_dataset(generated_old_dataset, tmp_path):
    """A copy of its own for each test: the tests relabel and rerun it in place, so a shared
    one would make each see what the tests before it did (they must pass in any order)."""
    out = str(tmp_path / "old")
    shutil.copytree(generated_old_dataset, out)
    return out


def test_old_specs_keep_their_fingerprint():
    spec = _old_spec()
    d = spec.to_dict()
    assert "work_model" not in d and "events" not in d and "lattice" not in d["reference"]
    assert GenerateSpec.from_dict(d).fingerprint() == spec.fingerprint()
    new = dataclasses.replace(spec, work_model="v2", events=True,
                              reference=ReferenceSpec(("RRTstar",), 1, 0.4))
    d = new.to_dict()
    assert d["work_model"] == "v2" and d["events"] and d["reference"]["lattice"]


def test_a_relabel_or_rerun_waits_for_the_datasets_other_writer(old_dataset):
    """generate, optimum and rerun all write a dataset's manifest: while one holds the
    directory, the others are refused (naming its pid) before touching anything."""
    from metareason_ros.offline.generation.datasets import DatasetError, take_writer_lock

    def files():
        return sorted((os.path.relpath(os.path.join(d, f), old_dataset), os.path.getsize(
            os.path.join(d, f))) for d, _, fs in os.walk(old_dataset) for f in fs
            if f != ".writer.lock")

    manifest, before = open(os.path.join(old_dataset, "manifest.json")).read(), files()
    lock = take_writer_lock(old_dataset)
    try:
        for call in (lambda: relabel(old_dataset, workers=1, progress=False),
                     lambda: rerun(old_dataset, "PRMstar", workers=1, progress=False)):
            with pytest.raises(DatasetError, match=f"another command.*pid {os.getpid()}"):
                call()
    finally:
        lock.close()
    assert open(os.path.join(old_dataset, "manifest.json")).read() == manifest
    assert files() == before, "nothing written while the other writer held the dataset"
    with pytest.raises(DatasetError, match="no such dataset directory"):
        relabel(os.path.join(old_dataset, "missing"), workers=1, progress=False)


def test_relabel_stores_the_least_optimum_and_resumes(old_dataset):
    before = load_dataset(old_dataset)
    got = relabel(old_dataset, workers=1, progress=False, limit=1)
    assert got == {"workspaces": 2, "done": 1, "added": 1}
    m = json.load(open(os.path.join(old_dataset, "manifest.json")))
    assert m["optimum"]["status"] == "running"
    assert relabel(old_dataset, workers=1, progress=False)["added"] == 1
    assert relabel(old_dataset, workers=1, progress=False)["added"] == 0, "nothing twice"
    m = json.load(open(os.path.join(old_dataset, "manifest.json")))
    assert m["optimum"]["status"] == "complete" and m["optimum"]["workspaces"] == 2
    assert m["optimum"]["method"].startswith("lattice") and len(m["optimum"]["history"]) == 2
    optima = read_optima(old_dataset)
    after = load_dataset(old_dataset)
    assert len(after.costs) == len(before.costs)
    for k, w in after.workspaces.items():
        lat = optima[k]["lattice_cost"]
        sampling = before.workspaces[k]["reference_optimum"]
        assert w["sampling_optimum"] == sampling
        assert w["reference_optimum"] == pytest.approx(min(lat, sampling))
        assert w["reference_source"] == ("lattice" if lat <= sampling else "sampling")
        assert optima[k]["expansions"] > 0 and optima[k]["seconds"] > 0


def test_optima_of_an_older_method_are_counted_and_searched_again_on_request(old_dataset):
    """The manifest names every method its optima came from; --redo-older searches the older
    ones again beside them (nothing deleted), and the newer result is the one read."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from metareason_ros.offline.optimum.lattice import METHOD

    relabel(old_dataset, workers=1, progress=False)  # every workspace has an optimum
    d = os.path.join(old_dataset, "optima")
    shards = sorted(f for f in os.listdir(d) if f.endswith(".parquet"))
    path = os.path.join(d, shards[0])
    rows = pq.read_table(path).to_pylist()
    older = rows[0]["workspace_id"]
    lattice = json.loads(rows[0]["lattice"])
    rows[0]["lattice"] = json.dumps({**lattice, "method": "lattice-astar-v0"})
    pq.write_table(pa.Table.from_pylist(rows, schema=pq.read_schema(path)), path)
    assert relabel(old_dataset, workers=1, progress=False)["added"] == 0  # present: kept
    m = json.load(open(os.path.join(old_dataset, "manifest.json")))["optimum"]
    assert m["method"] == "mixed" and m["methods"] == {"lattice-astar-v0": 1, METHOD: 1}
    assert relabel(old_dataset, workers=1, progress=False, redo_older=True)["added"] == 1
    assert relabel(old_dataset, workers=1, progress=False, redo_older=True)["added"] == 0
    m = json.load(open(os.path.join(old_dataset, "manifest.json")))["optimum"]
    assert m["method"] == METHOD and m["methods"] == {METHOD: 2} and m["workspaces"] == 2
    assert read_optima(old_dataset)[older]["method"] == METHOD
    assert len(os.listdir(d)) == len(shards) + 1  # the older shard is still there


def test_a_newer_method_is_read_only_once_it_covers_every_workspace(old_dataset):
    """A relabel by a newer method grows across sittings: until it has searched every
    workspace of the older one, the older optima are read (all of one kind), and the manifest
    says how far the newer one is."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from metareason_ros.offline.optimum.lattice import METHOD

    relabel(old_dataset, workers=1, progress=False)
    d = os.path.join(old_dataset, "optima")
    for name in os.listdir(d):  # as if an older method had searched both workspaces
        path = os.path.join(d, name)
        rows = pq.read_table(path).to_pylist()
        for r in rows:
            r["lattice"] = json.dumps({**json.loads(r["lattice"]), "method": "lattice-astar-v0"})
        pq.write_table(pa.Table.from_pylist(rows, schema=pq.read_schema(path)), path)
    before = load_dataset(old_dataset).optimum
    assert relabel(old_dataset, workers=1, progress=False, redo_older=True, limit=1)["added"] == 1
    m = json.load(open(os.path.join(old_dataset, "manifest.json")))["optimum"]
    assert m["methods"] == {"lattice-astar-v0": 2}
    assert m["searched"] == {"lattice-astar-v0": 2, METHOD: 1}
    assert {v["method"] for v in read_optima(old_dataset).values()} == {"lattice-astar-v0"}
    assert np.array_equal(load_dataset(old_dataset).optimum, before)
    # the resumed relabel searches only the other workspace, then the newer method is read
    assert relabel(old_dataset, workers=1, progress=False, redo_older=True)["added"] == 1
    m = json.load(open(os.path.join(old_dataset, "manifest.json")))["optimum"]
    assert m["methods"] == {METHOD: 2} and m["searched"] == {"lattice-astar-v0": 2, METHOD: 2}
    assert {v["method"] for v in read_optima(old_dataset).values()} == {METHOD}


def test_a_terminated_relabel_records_what_it_wrote_and_resumes(tmp_path):
    """SIGTERM (a scheduler's or `kill`'s stop) on `metareason optimum`: exit 143, the shards
    written stay, the manifest counts them with their compute (marked interrupted), and the
    rerun searches only the rest. (Ctrl-C takes the same path: test_generate sends SIGINT.)"""
    import signal
    import sys

    from _procs import has_parquet, signal_when
    from metareason_ros.offline.optimum.lattice import METHOD

    out = str(tmp_path / "three")
    generate(dataclasses.replace(_old_spec(), workspaces=3), out, workers=1, progress=False)
    cmd = [sys.executable, "-m", "metareason_ros.cli.main", "optimum", "--data", out,
           "--workers", "1", "--no-progress"]
    code, err = signal_when(cmd, lambda: has_parquet(os.path.join(out, "optima")), 300,
                            signal.SIGTERM)
    assert code == 143 and b"terminated" in err, err[-2000:]
    done = len(read_optima(out))
    assert 1 <= done < 3
    m = json.load(open(os.path.join(out, "manifest.json")))["optimum"]
    assert m["status"] == "running" and m["workspaces"] == done
    assert m["searched"] == {METHOD: done}
    assert [(h["workspaces_added"], h.get("interrupted"), h["method"]) for h in m["history"]] \
        == [(done, True, METHOD)]
    assert relabel(out, workers=1, progress=False) == {"workspaces": 3, "done": 3,
                                                       "added": 3 - done}
    m = json.load(open(os.path.join(out, "manifest.json")))["optimum"]
    assert m["status"] == "complete" and [h["workspaces_added"] for h in m["history"]] == \
        [done, 3 - done]


def test_rerun_replaces_one_planner_only_once_complete(old_dataset, tmp_path):
    from metareason_ros.core.planning.planner import WORK_MODEL

    before = load_dataset(old_dataset)
    partial = rerun(old_dataset, "PRMstar", workers=1, progress=False, limit=1)
    assert partial == {"workspaces": 2, "done": 1, "added": 1}
    mid = load_dataset(old_dataset)
    assert np.array_equal(mid.costs, before.costs, equal_nan=True), "incomplete: originals"
    assert rerun(old_dataset, "PRMstar", workers=1, progress=False)["added"] == 1
    m = json.load(open(os.path.join(old_dataset, "manifest.json")))
    assert m["reruns"]["PRMstar"]["status"] == "complete"
    assert m["reruns"]["PRMstar"]["work_model"] == WORK_MODEL  # a new rerun: today's clock
    after = load_dataset(old_dataset)
    key = list(zip(after.workspace_id.tolist(), after.planner.tolist(), after.run_seed.tolist()))
    assert sorted(key) == sorted(zip(before.workspace_id.tolist(), before.planner.tolist(),
                                     before.run_seed.tolist())), "same runs, none twice"
    rrt = after.planner == "RRTstar"
    assert np.array_equal(after.costs[rrt], before.costs[before.planner == "RRTstar"])
    # the rerun is what a fresh dataset of the same spec on the current clock records
    fresh_dir = str(tmp_path / "fresh")
    generate(dataclasses.replace(_old_spec(), work_model=WORK_MODEL), fresh_dir, workers=1,
             progress=False)
    fresh = load_dataset(fresh_dir)
    prm = after.planner == "PRMstar"
    assert np.array_equal(after.costs[prm], fresh.costs[fresh.planner == "PRMstar"],
                          equal_nan=True)
    with pytest.raises(ValueError, match="work model"):
        rerun(old_dataset, "PRMstar", workers=1, progress=False, work_model="v1")
    with pytest.raises(ValueError, match="holds runs of"):
        rerun(old_dataset, "LazyPRMstar", workers=1, progress=False)


def test_new_datasets_store_the_lattice_optimum_per_workspace(tmp_path):
    spec = dataclasses.replace(_old_spec(), planner="RRTstar", workspaces=1, work_model="v2",
                               reference=ReferenceSpec(("RRTstar",), 1, 0.4))
    generate(spec, str(tmp_path), workers=1, progress=False)
    ds = load_dataset(str(tmp_path))
    w = ds.workspaces[0]
    refs = json.loads(w["reference_runs"])
    lat = [r for r in refs if r["planner"] == "lattice"][0]
    rrt = [r for r in refs if r["planner"] == "RRTstar"][0]
    assert math.isfinite(lat["lattice_cost"])
    assert w["reference_optimum"] == pytest.approx(min(lat["lattice_cost"], rrt["cost"]))
    assert w["reference_source"] in ("lattice", "sampling")


def test_reproduce_reuses_the_committed_datasets():
    """`metareason reproduce`'s published calls give the committed datasets' fingerprints, so it
    resumes them (no regeneration) and then adds the optima and the PRM* rerun beside them."""
    import argparse

    from metareason_ros.cli.generate import spec_from_args
    from metareason_ros.cli.main import build_parser
    from metareason_ros.offline.reproduction import SIZES, generate_argv
    from metareason_ros.offline.generation.datasets import read_manifest

    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data",
                        "published")
    none = argparse.Namespace(workers=None, ray=None, runs=None, workspaces=None,
                              predictor_workspaces=None)
    calls, train, pred = generate_argv(root, SIZES["published"], none)
    assert len(calls) == len(train) + len(pred) == 8
    parser = build_parser()
    for argv in calls:
        args = parser.parse_args(argv)
        assert spec_from_args(args).fingerprint() == read_manifest(args.out)["fingerprint"], \
            args.out
