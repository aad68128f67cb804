"""Benchmark-only: the same planning problem in plain C++ OMPL, for ``native_iterations_per_s``.

``native/ompl_bench.cpp`` reproduces :class:`metareason_ros.core.planning.PlanningContext`
(SE(2) space with the workspace bounds, cube lookup with the exact fallback, the compiled
motion check) against the system's OMPL development package (Debian's ``libompl-dev``). It is
compiled once per source/compiler/OMPL and cached; each (planner, seed) runs in its own process
so that ``RNG::setSeed`` takes effect. Nothing here is used by the planner itself.

When g++ or the OMPL headers are missing, or compiling or running fails, the entry point logs
why and returns None; it never raises for those reasons.
"""
from __future__ import annotations

import glob
import hashlib
import json
import logging
import math
import os
import shutil
import statistics
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from metareason_ros.core.planning.planner import default_params
from metareason_ros.core.world.collision import kernels

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("native") / "ompl_bench.cpp"
GOAL_TOLERANCE = 1.0
_INCLUDE_GLOBS = ("/usr/include/ompl-1.*", "/usr/local/include/ompl-1.*", "/usr/include/ompl")


def _find_ompl():
    """(include dir, libompl path) of an installed OMPL development package, or None."""
    for pattern in _INCLUDE_GLOBS:
        for inc in sorted(glob.glob(pattern), reverse=True):
            if not os.path.isfile(os.path.join(inc, "ompl", "config.h")):
                continue
            prefix = Path(inc).parents[1]  # <prefix>/include/ompl-1.x
            libs = sorted(glob.glob(str(prefix / "lib" / "*" / "libompl.so"))
                          + glob.glob(str(prefix / "lib" / "libompl.so"))
                          + glob.glob(str(prefix / "lib64" / "libompl.so")))
            if libs:
                return inc, libs[0]
    return None


def _compile(build_dir) -> Path | None:
    """The cached benchmark binary, compiling it first if needed; None (logged) on failure."""
    cxx = shutil.which("g++")
    if cxx is None:
        log.info("native benchmark skipped: g++ not found")
        return None
    found = _find_ompl()
    if found is None:
        log.info("native benchmark skipped: no OMPL headers/library (apt-get install libompl-dev)")
        return None
    inc, lib = found
    if not SOURCE.is_file():
        log.warning("native benchmark skipped: %s is missing", SOURCE)
        return None
    cmd = [cxx, "-O2", "-std=c++17", f"-I{inc}"]
    if os.path.isdir("/usr/include/eigen3"):
        cmd.append("-I/usr/include/eigen3")
    cmd += [str(SOURCE), lib, f"-Wl,-rpath,{os.path.dirname(lib)}", "-lpthread"]
    key = hashlib.sha256(SOURCE.read_bytes() + repr(cmd).encode()).hexdigest()[:16]
    if build_dir is None:
        build_dir = Path.home() / ".cache" / "metareason_ros" / "native" / key
    build_dir = Path(build_dir)
    binary = build_dir / "ompl_bench"
    if binary.is_file() and (build_dir / "key").is_file() \
            and (build_dir / "key").read_text() == key:
        return binary
    try:
        build_dir.mkdir(parents=True, exist_ok=True)
        tmp = build_dir / f"ompl_bench.{os.getpid()}.tmp"
        proc = subprocess.run(cmd + ["-o", str(tmp)], capture_output=True, text=True,
                              timeout=600)
        if proc.returncode != 0:
            log.warning("native benchmark skipped: compile failed (%s):\n%s", " ".join(cmd),
                        proc.stderr[-4000:])
            tmp.unlink(missing_ok=True)
            return None
        os.replace(tmp, binary)
        (build_dir / "key").write_text(key)
    except (OSError, subprocess.SubprocessError) as exc:
        log.warning("native benchmark skipped: cannot build in %s: %s", build_dir, exc)
        return None
    return binary


def _write_problem(directory: Path, cspace, start, goal) -> None:
    cube = np.ascontiguousarray(cspace.cube, dtype=np.uint8)
    occ = np.ascontiguousarray(cspace.occupied, dtype=np.uint8)
    n_yaw, h, w = cube.shape
    if occ.shape != (h, w):
        raise ValueError(f"occupied {occ.shape} does not match cube {cube.shape}")
    fp = np.asarray(cspace.footprint, dtype=float)
    res = float(cspace.resolution)
    ox, oy = float(cspace.origin_x), float(cspace.origin_y)

    def wrap(a):
        return (float(a) + math.pi) % (2 * math.pi) - math.pi

    r = repr  # shortest round-trip text for a float
    lines = [f"n_yaw {n_yaw}", f"height {h}", f"width {w}", f"origin_x {r(ox)}",
             f"origin_y {r(oy)}", f"resolution {r(res)}", f"margin {r(float(cspace.margin))}",
             f"radius {r(float(cspace.radius))}", f"motion_step {r(float(cspace.motion_step))}",
             # As Workspace.bounds: origin + size in metres.
             f"xmin {r(ox)}", f"ymin {r(oy)}", f"xmax {r(ox + w * res)}",
             f"ymax {r(oy + h * res)}", f"footprint {len(fp)}"]
    lines += [f"{r(float(x))} {r(float(y))}" for x, y in fp]
    lines += [f"start {r(float(start[0]))} {r(float(start[1]))} {r(wrap(start[2]))}",
              f"goal {r(float(goal[0]))} {r(float(goal[1]))} {r(wrap(goal[2]))}",
              f"goal_tolerance {r(GOAL_TOLERANCE)}"]
    (directory / "problem.txt").write_text("\n".join(lines) + "\n")
    (directory / "cube.bin").write_bytes(cube.tobytes())
    (directory / "occupied.bin").write_bytes(occ.tobytes())


def native_iterations_per_s(cspace, start, goal, planners=("RRTstar", "PRMstar", "LazyPRMstar"),
                            seconds=1.5, seeds=(1, 2, 3), params=None, build_dir=None):
    """Iterations per second of plain C++ OMPL on the problem the Python planner solves.

    ``cspace`` is a :class:`~metareason_ros.core.world.collision.CSpaceMap`; ``start``/``goal`` are
    (x, y, yaw); goal tolerance 1.0. ``params`` maps a planner name to OMPL parameters (merged
    over ``planner.default_params``, as on the Python side). Each planner runs ``seconds``
    per seed; iterations are the planner's ``"iterations INTEGER"`` progress property over the
    wall time of ``solve()``. PRM* keeps OMPL's own solution-checking thread (native behaviour).

    Returns None if g++ or OMPL's development files are missing or a build or run fails (the
    reason is logged), else::

        {"iterations_per_s": {planner: median over seeds},
         "final_cost": {planner: median over seeds of the final solution's length (inf if none)},
         "work_per_s": {planner: median checked states per second (as PlanningContext.work)},
         "runs": [{"planner", "seed", "iterations", "seconds", "final_cost", "work",
                   "exact_solution", "status", ...}, ...],   # one per (planner, seed)
         "ompl_version": "1.5.2", "seconds": seconds, "seeds": [...]}
    """
    try:
        binary = _compile(build_dir)
        if binary is None:
            return None
        runs = []
        with tempfile.TemporaryDirectory(prefix="metareason_native_") as tmp:
            _write_problem(Path(tmp), cspace, start, goal)
            for name in planners:
                side = max(cspace.occupied.shape) * float(cspace.resolution)
                merged = {**default_params(name, side, float(cspace.resolution)),
                          **dict((params or {}).get(name, {}))}
                args = [f"{k}={v}" for k, v in merged.items()]
                for seed in seeds:
                    cmd = [str(binary), tmp, name, repr(float(seconds)), str(int(seed)), *args]
                    proc = subprocess.run(cmd, capture_output=True, text=True,
                                          timeout=3 * float(seconds) + 60)
                    if proc.returncode != 0:
                        log.warning("native benchmark failed: %s -> rc %d\n%s", " ".join(cmd),
                                    proc.returncode, proc.stderr[-4000:])
                        return None
                    runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    except Exception as exc:  # noqa: BLE001 - a benchmark extra must never break the caller
        log.warning("native benchmark failed: %s: %s", type(exc).__name__, exc)
        return None

    def median(planner, f):
        return float(statistics.median(f(r) for r in runs if r["planner"] == planner))

    return {
        "iterations_per_s": {p: median(p, lambda r: r["iterations"] / r["seconds"])
                             for p in planners},
        "final_cost": {p: median(p, lambda r: r["final_cost"]) for p in planners},
        "work_per_s": {p: median(p, lambda r: r["work"] / r["seconds"]) for p in planners},
        "runs": runs,
        "ompl_version": runs[0]["ompl_version"] if runs else None,
        "seconds": float(seconds),
        "seeds": [int(s) for s in seeds],
    }


def native_checker_mismatches(cspace, a, b, build_dir=None):
    """How many of the pairs (a[i] -> b[i]) of (N, 3) poses the native checkers judge differently
    from the Python kernels (state check of b[i], motion check a[i] -> b[i]); None when the
    native build is unavailable. A test aid for the reproduction; 0 is the expected answer.
    """
    a = np.asarray(a, dtype=float).reshape(-1, 3)
    b = np.asarray(b, dtype=float).reshape(-1, 3)
    try:
        binary = _compile(build_dir)
        if binary is None:
            return None
        with tempfile.TemporaryDirectory(prefix="metareason_native_") as tmp:
            _write_problem(Path(tmp), cspace, a[0], b[0])
            text = "".join(" ".join(repr(float(v)) for v in (*p, *q)) + "\n" for p, q in zip(a, b))
            proc = subprocess.run([str(binary), tmp, "--check"], input=text, capture_output=True,
                                  text=True, timeout=600)
        if proc.returncode != 0:
            log.warning("native check failed: rc %d\n%s", proc.returncode, proc.stderr[-4000:])
            return None
        got = np.array(proc.stdout.split(), dtype=int).reshape(-1, 2)
    except Exception as exc:  # noqa: BLE001
        log.warning("native check failed: %s: %s", type(exc).__name__, exc)
        return None
    cs = cspace
    common = cs.kernel_args()[:7]
    k = kernels()
    want_state = np.array([k["state_free"](*common, *q) for q in b], dtype=int)
    want_motion = np.array([k["motion_free"](*common, cs.radius, cs.motion_step, *p, *q) > 0
                            for p, q in zip(a, b)], dtype=int)
    return int(np.sum((got[:, 0] != want_state) | (got[:, 1] != want_motion)))
