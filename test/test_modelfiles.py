"""Model files: every method round-trips; every corrupt case fails with ModelFileError naming the
file and the problem; load_policy_for finds files by (method, planner)."""
import json
import os
import zipfile

import numpy as np
import pytest

from metareason_ros.core.modelfiles import (MANIFEST_KEY, ModelFileError, load_model,
                                            manifest_path, save_model)
from metareason_ros.core.policies import load_policy_for
from metareason_ros.core.policies.registry import METHODS, load_policy
from metareason_ros.offline.training.synthetic_profiles import synthetic_profiles
from metareason_ros.offline.training.policy_training import train_and_save

TINY = {"mlp": dict(epochs=1, hidden=(8, 8), rows_per_epoch=2000),
        "rnn": dict(epochs=1, hidden=8, batch=32),
        "dos": dict(epochs=1, min_steps=3, hidden=(8,), eval_every=3),
        "model_based": dict(alphas=(0.01, 0.1))}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    data = synthetic_profiles(6, 4, steps=30, seed=1)
    data.planner = "RRTstar"
    out = {}
    for m in METHODS:
        path, pol, _ = train_and_save(m, data, str(root / "policies" / "RRTstar" / f"{m}.npz"),
                                      ws=(0.8, 0.4), seed=0, **TINY.get(m, {}))
        out[m] = (path, pol)
    return root, data, out


def test_every_method_round_trips(trained):
    root, data, out = trained
    for m, (path, pol) in out.items():
        loaded, man = load_policy(path, method=m)
        assert man["method"] == m and man["planner"] == "RRTstar"
        assert man["data"]["hash"] == data.hash() and man["seed"] == 0
        assert man["w"] == [0.8, 0.4] and "validation" in man
        for w in (0.8, 0.4, 0.55):
            ctx = data.contexts(w)
            a = pol.stop_steps(data.costs, ctx)
            b = loaded.stop_steps(data.costs, ctx)
            assert a.tolist() == b.tolist(), m
            # and the per-step path of the loaded policy agrees with its batched one
            assert [loaded.run_episode(c, x) for c, x in zip(data.costs[:6], ctx[:6])] == \
                b[:6].tolist(), m
        via = load_policy_for(root, m, "RRTstar", 0.6)
        assert type(via) is type(loaded)


def test_load_policy_for_missing_and_no_file_methods(trained, tmp_path):
    root, _, _ = trained
    with pytest.raises(FileNotFoundError, match="PRMstar"):
        load_policy_for(root, "dos", "PRMstar", 0.5)
    with pytest.raises(FileNotFoundError):
        load_policy_for(tmp_path, "mlp", "RRTstar", 0.5)
    assert load_policy_for(tmp_path, "oracle", "RRTstar", 0.5).name == "oracle"
    assert load_policy_for(tmp_path, "random", "RRTstar", 0.5).name == "random"
    with pytest.raises(ValueError, match="not one of"):
        load_policy_for(root, "nonsense", "RRTstar", 0.5)


def _copy(src, dst):
    with open(src, "rb") as f, open(dst, "wb") as g:
        g.write(f.read())
    return dst


def _rewrite(src, dst, edit_manifest=None, edit_arrays=None):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    man = json.loads(str(arrays.pop(MANIFEST_KEY)))
    if edit_manifest:
        edit_manifest(man)
    if edit_arrays:
        edit_arrays(arrays)
    with open(dst, "wb") as f:
        np.savez_compressed(f, **{MANIFEST_KEY: np.array(json.dumps(man))}, **arrays)
    return dst


def test_corrupt_files_raise_model_file_error_naming_file_and_problem(trained, tmp_path):
    _, _, out = trained
    src = out["model_based"][0]
    cases = {}
    cases["version"] = _rewrite(src, tmp_path / "version.npz",
                                lambda m: m.update(format_version=99))
    size = os.path.getsize(src)
    trunc = _copy(src, tmp_path / "truncated.npz")
    with open(trunc, "r+b") as f:
        f.truncate(size // 2)
    cases["truncated"] = trunc
    cases["mismatch_shape"] = _rewrite(src, tmp_path / "mismatch.npz", None,
                                       lambda a: a.update(ws=np.zeros(5)))
    cases["mismatch_hash"] = _rewrite(src, tmp_path / "hash.npz", None,
                                      lambda a: a.update(alphas=a["alphas"] * 2))
    cases["missing_array"] = _rewrite(src, tmp_path / "missing.npz", None,
                                      lambda a: a.pop("alphas"))
    cases["method"] = _rewrite(src, tmp_path / "method.npz", lambda m: m.update(method="mlp"))
    cases["no_manifest_key"] = _rewrite(src, tmp_path / "lacks.npz", lambda m: m.pop("seed"))
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip at all")
    cases["garbage"] = garbage
    expect = {"version": "format version 99", "truncated": "truncated",
              "mismatch_shape": "manifest says", "mismatch_hash": "checksum",
              "missing_array": "missing", "method": "expected 'model_based'",
              "no_manifest_key": "lacks seed", "garbage": "truncated or corrupted"}
    for name, path in cases.items():
        with pytest.raises(ModelFileError) as ei:
            load_policy(path, method="model_based")
        msg = str(ei.value)
        assert str(path) in msg and expect[name] in msg, (name, msg)
        assert isinstance(ei.value, ValueError)
    with pytest.raises(ModelFileError, match="no such file"):
        load_model(tmp_path / "absent.npz")


def test_object_arrays_are_refused_on_save_and_on_load(tmp_path):
    with pytest.raises(ValueError, match="pickle"):
        save_model(tmp_path / "x.npz", {"method": "fixed_time"},
                   {"bad": np.array([{"a": 1}], dtype=object)})
    p = tmp_path / "obj.npz"
    good = save_model(tmp_path / "ok.npz", {"method": "fixed_time"},
                      {"ws": np.array([0.5]), "values": np.array([3])})
    with zipfile.ZipFile(good) as z:
        man = json.loads(str(np.load(good, allow_pickle=False)[MANIFEST_KEY]))
        del z
    man["arrays"]["values"] = {"dtype": "|O", "shape": [1]}
    with open(p, "wb") as f:
        np.savez(f, **{MANIFEST_KEY: np.array(json.dumps(man)), "ws": np.array([0.5]),
                       "values": np.array([object()], dtype=object)})
    with pytest.raises(ModelFileError, match="pickle"):
        load_model(p)


def test_wrong_planner_in_manifest_is_reported(trained, tmp_path):
    _, _, out = trained
    d = tmp_path / "policies" / "PRMstar"
    d.mkdir(parents=True)
    _copy(out["fixed_time"][0], d / "fixed_time.npz")
    with pytest.raises(ModelFileError, match="planner is 'RRTstar'"):
        load_policy_for(tmp_path, "fixed_time", "PRMstar", 0.5)


def test_manifest_paths_are_relative_inside_the_working_directory(tmp_path, monkeypatch):
    # shipped manifests must not carry the trainer's home directory: inside the working
    # directory a path is recorded relative to it, outside it stays absolute
    inside = tmp_path / "repo"
    (inside / "data" / "forest").mkdir(parents=True)
    monkeypatch.chdir(inside)
    assert manifest_path(str(inside / "data" / "forest")) == os.path.join("data", "forest")
    assert manifest_path("data/forest/") == os.path.join("data", "forest")
    assert manifest_path(str(tmp_path / "elsewhere")) == str(tmp_path / "elsewhere")
    assert manifest_path("../elsewhere") == str(tmp_path / "elsewhere")


def test_a_policy_file_carrying_a_pickle_payload_is_refused_and_never_runs(tmp_path):
    """An .npz whose manifest is complete and lists an object array holding a pickle that would
    run code: load_model, the registry and the node's loader all refuse it, naming the file
    and the array, and the payload never runs (the same file does run it when loaded with
    pickle allowed: the file is a live payload)."""
    from _payloads import policy_npz

    from metareason_ros.core.models import ModelLoadError, load_policy as node_load_policy

    marker = tmp_path / "ran"
    path = policy_npz(tmp_path / "policies" / "RRTstar" / "dos.npz", marker)
    for load in (lambda: load_model(path), lambda: load_policy(path, method="dos"),
                 lambda: load_policy_for(tmp_path, "dos", "RRTstar", 0.8)):
        with pytest.raises(ModelFileError) as ei:
            load()
        assert path in str(ei.value) and "array 'values' cannot be loaded without pickle" in \
            str(ei.value)
    with pytest.raises(ModelLoadError, match="without pickle"):
        node_load_policy("dos", planner="RRTstar", w=0.8, model_dir=str(tmp_path))
    with pytest.raises(ModelLoadError, match="without pickle"):  # auto must not skip past it
        node_load_policy("auto", planner="RRTstar", w=0.8, model_dir=str(tmp_path))
    assert not marker.exists()
    np.load(path, allow_pickle=True)["values"]  # the control: unpickling runs it
    assert marker.is_dir()
