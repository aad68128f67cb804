"""Model files: one ``.npz`` archive of plain arrays plus a JSON manifest; nothing executes on load.

A model file is a zip archive written by ``numpy.savez_compressed``. It holds

- ``__manifest__``: the manifest, JSON text in a 0-d unicode array, and
- the model's arrays (numeric or fixed-width unicode only; ``allow_pickle=False`` on load, so a
  file that tries to smuggle in an object array fails instead of running code).

The manifest is a dict with at least: ``format`` (:data:`FORMAT`), ``format_version``
(:data:`FORMAT_VERSION`), ``method``, ``features``, ``w`` (the trade-offs it was tuned for),
``planner``, ``data`` (the training data's spec and ``hash``), ``seed``, ``validation`` (metrics),
``params`` (the method's hyper-parameters), ``arrays`` (name -> dtype and shape of every array) and
``arrays_sha256`` (a hash over all arrays' names, dtypes, shapes and bytes).

:func:`load_model` checks, in this order, and raises :class:`ModelFileError` naming the file and
the problem: the file exists and is a complete zip archive (a truncated or corrupted file), the
manifest is present and valid JSON with the required keys, the format and version match, the
method is the expected one, the listed arrays are all there with the listed dtypes and shapes,
and the arrays hash matches.
"""
from __future__ import annotations

import hashlib
import json
import os
import zipfile
import tempfile

import numpy as np


def manifest_path(path: str) -> str:
    """A path as manifests and reports record it: relative to the working directory when it lies
    inside it (a clone elsewhere reads the same files, and no home directory leaks into a shipped
    model), else absolute."""
    full = os.path.abspath(path)
    rel = os.path.relpath(full)
    return full if rel == ".." or rel.startswith(".." + os.sep) else rel


FORMAT = "metareason-policy"
FORMAT_VERSION = 1
MANIFEST_KEY = "__manifest__"
REQUIRED_KEYS = ("format", "format_version", "method", "features", "w", "planner", "data",
                 "seed", "validation", "params", "arrays", "arrays_sha256")


class ModelFileError(ValueError):
    """A model file that cannot be used; the message names the file and the problem."""

    def __init__(self, path, problem: str):
        super().__init__(f"model file {os.fspath(path)!s}: {problem}")
        self.path = os.fspath(path)
        self.problem = problem


def arrays_hash(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype.str).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def data_hash(*arrays) -> str:
    """A short content hash of training data arrays (for the manifest's ``data.hash``)."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a))
        h.update(str(a.dtype.str).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "item"):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def save_model(path, manifest: dict, arrays: dict) -> str:
    """Write a model file; fills in format, version and the arrays' listing and hash."""
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    for k, a in arrays.items():
        if k == MANIFEST_KEY:
            raise ValueError(f"array name {MANIFEST_KEY!r} is reserved")
        if a.dtype.kind not in "biufU":
            raise ValueError(f"array {k!r}: dtype {a.dtype} cannot be stored without pickle")
    man = dict(manifest)
    man["format"] = FORMAT
    man["format_version"] = FORMAT_VERSION
    man.setdefault("features", [])
    man.setdefault("w", [])
    man.setdefault("planner", "")
    man.setdefault("data", {})
    man.setdefault("seed", None)
    man.setdefault("validation", {})
    man.setdefault("params", {})
    man["arrays"] = {k: {"dtype": a.dtype.str, "shape": list(a.shape)} for k, a in arrays.items()}
    man["arrays_sha256"] = arrays_hash(arrays)
    text = json.dumps(man, default=_json_default, allow_nan=True, sort_keys=True)
    path = os.fspath(path)
    if not path.endswith(".npz"):
        path += ".npz"
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)

    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)),
                               prefix=os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, **{MANIFEST_KEY: np.array(text)}, **arrays)
        os.replace(tmp, path)  # atomic: a reader sees the old file or the new one
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def read_manifest(path) -> dict:
    """The manifest alone (validated as in :func:`load_model`, arrays not checked)."""
    return _open(path, check_arrays=False)[0]


def load_model(path, method: str | None = None) -> tuple[dict, dict]:
    """(manifest, arrays) of a model file, after every check in the module docstring."""
    return _open(path, check_arrays=True, method=method)


def _open(path, check_arrays: bool, method: str | None = None):
    if not os.path.exists(path):
        raise ModelFileError(path, "no such file")
    if not zipfile.is_zipfile(path):  # checked first: numpy would guess at other formats
        raise ModelFileError(path, "not a complete model archive (truncated or corrupted: no "
                             "zip directory at its end); retrain or copy the file again")
    try:
        npz = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise ModelFileError(path, f"not a complete model archive (truncated or corrupted: "
                             f"{exc})") from exc
    except ValueError as exc:
        raise ModelFileError(path, f"unreadable: {exc}") from exc
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise ModelFileError(path, "not a model archive (a bare .npy array, not an .npz)")
    with npz:
        try:
            names = set(npz.files)
            if MANIFEST_KEY not in names:
                raise ModelFileError(path, "no manifest (__manifest__ is missing)")
            try:
                man = json.loads(str(npz[MANIFEST_KEY]))
            except json.JSONDecodeError as exc:
                raise ModelFileError(path, f"manifest is not valid JSON: {exc}") from exc
            if not isinstance(man, dict):
                raise ModelFileError(path, "manifest is not a JSON object")
            missing = [k for k in REQUIRED_KEYS if k not in man]
            if missing:
                raise ModelFileError(path, f"manifest lacks {', '.join(missing)}")
            if man["format"] != FORMAT:
                raise ModelFileError(path, f"format is {man['format']!r}, expected {FORMAT!r}")
            if man["format_version"] != FORMAT_VERSION:
                raise ModelFileError(path, f"format version {man['format_version']!r} is not "
                                     f"supported (this build reads version {FORMAT_VERSION})")
            if method is not None and man["method"] != method:
                raise ModelFileError(path, f"method is {man['method']!r}, expected {method!r}")
            if not check_arrays:
                return man, {}
            listed = man["arrays"]
            if not isinstance(listed, dict):
                raise ModelFileError(path, "manifest 'arrays' is not an object")
            present = names - {MANIFEST_KEY}
            if set(listed) != present:
                extra = sorted(present - set(listed))
                lost = sorted(set(listed) - present)
                raise ModelFileError(path, "arrays do not match the manifest"
                                     + (f"; missing {lost}" if lost else "")
                                     + (f"; unlisted {extra}" if extra else ""))
            arrays = {}
            for name, spec in listed.items():
                try:
                    a = npz[name]
                except ValueError as exc:  # an object array needs pickle: refused
                    raise ModelFileError(path, f"array {name!r} cannot be loaded without "
                                         f"pickle ({exc})") from exc
                if a.dtype.str != spec.get("dtype") or list(a.shape) != list(spec.get("shape")):
                    raise ModelFileError(path, f"array {name!r} is {a.dtype.str} {list(a.shape)}"
                                         f", the manifest says {spec.get('dtype')} "
                                         f"{spec.get('shape')}")
                arrays[name] = a
            if arrays_hash(arrays) != man["arrays_sha256"]:
                raise ModelFileError(path, "arrays do not match the manifest's checksum "
                                     "(arrays_sha256): the file was altered or damaged")
            return man, arrays
        except ModelFileError:
            raise
        except (zipfile.BadZipFile, EOFError, OSError, KeyError) as exc:
            raise ModelFileError(path, f"not a complete model archive (truncated or corrupted: "
                                 f"{exc})") from exc
        except Exception as exc:  # zlib.error, CRC errors, ...
            raise ModelFileError(path, f"corrupted archive ({type(exc).__name__}: {exc})") \
                from exc
