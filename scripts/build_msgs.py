"""Build the metareason_msgs interface package (rosidl) into the venv, from PyPI wheels only.

Run by scripts/dev.sh after its pip installs, as ``.venv/bin/python scripts/build_msgs.py``:

1. If no C/C++ compiler (or no Python headers) is found, print one line saying what to install
   and exit 0: the rest of metareason_ros works without the interfaces.
2. Skip everything if the stamp ``.venv/.metareason-msgs-built`` matches the hash of
   metareason_msgs/, requirements-msgs.txt, requirements.txt and this script (and the generated
   package is still there); ``--force`` rebuilds anyway.
3. pip-install the pinned build-time wheels (requirements-msgs.txt); use the system cmake (>= 3.20)
   and ninja, else pip-install the pinned ``cmake`` / ``ninja`` wheels into the venv.
4. Rewrite the build machine's include paths in the wheels' ``*__rosidl_generator_pyExport.cmake``
   files to this venv's Python and numpy includes (idempotent).
5. cmake -G Ninja + ninja install into the venv prefix (Python package in
   lib/python3.X/site-packages, libraries in lib/, which the ROS wheels' bootstrap puts on
   LD_LIBRARY_PATH), smoke-test the import, write the stamp.

A failed build exits non-zero with the log's tail (the log is build/metareason_msgs.log).
"""
from __future__ import annotations

import argparse
import glob
import hashlib
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG_DIR = os.path.join(ROOT, "metareason_msgs")
REQUIREMENTS = os.path.join(ROOT, "requirements-msgs.txt")
BUILD_DIR = os.path.join(ROOT, "build", "metareason_msgs")
LOG = os.path.join(ROOT, "build", "metareason_msgs.log")
CMAKE_WHEEL = "cmake==4.4.4"
NINJA_WHEEL = "ninja==1.13.2"
MIN_CMAKE = (3, 20)
STAMP_NAME = ".metareason-msgs-built"
MANIFEST_NAME = ".metareason-msgs-manifest.txt"
SMOKE = """
from rclpy.serialization import deserialize_message, serialize_message
from metareason_msgs.action import ComputePathToPose
from metareason_msgs.msg import Decision, Profile
for cls in (Profile, Decision, ComputePathToPose.Goal, ComputePathToPose.Result,
            ComputePathToPose.Feedback):
    assert type(deserialize_message(serialize_message(cls()), cls)) is cls
assert ComputePathToPose.Result.NO_VALID_PATH == 208
"""


def _which(*names: str) -> str | None:
    for name in names:
        if name:
            found = shutil.which(name.split()[0])
            if found:
                return found
    return None


def toolchain_missing() -> str | None:
    """None if a C and a C++ compiler and the Python headers exist, else the one-line reason.

    test/test_msgs.py uses this to tell "not built: no compiler" from a broken build."""
    missing = []
    if not _which(os.environ.get("CXX", ""), "c++", "g++", "clang++"):
        missing.append("C++ compiler")
    if not _which(os.environ.get("CC", ""), "cc", "gcc", "clang"):
        missing.append("C compiler")
    if missing:
        return (f"no {' and no '.join(missing)} found: install them with `apt install g++` "
                "and rerun the set-up")
    include = sysconfig.get_paths()["include"]
    if not os.path.isfile(os.path.join(include, "Python.h")):
        ver = f"{sys.version_info.major}.{sys.version_info.minor}"
        return (f"no Python headers ({include}/Python.h) found: install them with "
                f"`apt install python{ver}-dev` and rerun the set-up")
    return None


def source_hash() -> str:
    h = hashlib.sha256()
    files = [os.path.join(r, f) for r, dirs, fs in os.walk(PKG_DIR) for f in fs
             if not f.startswith(".") and "__pycache__" not in r]
    files += [REQUIREMENTS, os.path.join(ROOT, "requirements.txt"), os.path.abspath(__file__)]
    for path in sorted(files):
        h.update(os.path.relpath(path, ROOT).encode() + b"\0")
        with open(path, "rb") as f:
            h.update(hashlib.sha256(f.read()).digest())
    return h.hexdigest()


def site_packages(prefix: str) -> str:
    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    return os.path.join(prefix, "lib", f"python{ver}", "site-packages")


def _run(cmd, log, env=None, cwd=None) -> None:
    log.write("\n$ " + " ".join(cmd) + "\n")
    log.flush()
    t0 = time.monotonic()
    proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=cwd)
    log.write(f"[{os.path.basename(cmd[0])}: exit {proc.returncode}, "
              f"{time.monotonic() - t0:.1f} s]\n")
    log.flush()
    if proc.returncode != 0:
        raise RuntimeError(f"{os.path.basename(cmd[0])} exited {proc.returncode}")


def _cmake_ok(path: str | None) -> bool:
    if not path:
        return False
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True).stdout
    except OSError:
        return False
    m = re.search(r"version (\d+)\.(\d+)", out)
    return bool(m) and (int(m.group(1)), int(m.group(2))) >= MIN_CMAKE


def build_tools(prefix: str, log) -> tuple[str, str]:
    """(cmake, ninja): the system ones if usable, else the pinned PyPI wheels in the venv."""
    venv_bin = os.path.join(prefix, "bin")
    cmake = shutil.which("cmake")
    if not _cmake_ok(cmake):
        cmake = os.path.join(venv_bin, "cmake")
        if not _cmake_ok(cmake):
            _run([sys.executable, "-m", "pip", "install", "-q", CMAKE_WHEEL], log)
    ninja = shutil.which("ninja") or os.path.join(venv_bin, "ninja")
    if not os.access(ninja, os.X_OK):
        _run([sys.executable, "-m", "pip", "install", "-q", NINJA_WHEEL], log)
    return cmake, ninja


def patch_py_exports(prefix: str) -> int:
    """Point the wheels' rosidl_generator_py export files at this venv's Python and numpy
    includes (the wheels carry the paths of the machine that built them, and cmake refuses an
    imported target that "includes non-existent path"). Returns the number of files changed."""
    import numpy

    py_inc = sysconfig.get_paths()["include"]
    np_inc = numpy.get_include()
    changed = 0
    pattern = os.path.join(prefix, "share", "*", "cmake",
                           "export_*__rosidl_generator_pyExport.cmake")
    for path in glob.glob(pattern):
        with open(path) as f:
            text = f.read()

        def fix(m: re.Match) -> str:
            dirs = []
            for d in m.group(2).split(";"):
                if d and not os.path.isdir(d):
                    if re.search(r"/numpy/(_core|core)/include$", d):
                        d = np_inc
                    elif re.search(r"/include/python\d+\.\d+\w*$", d):
                        d = py_inc
                dirs.append(d)
            return m.group(1) + ";".join(dirs) + m.group(3)

        new = re.sub(r'(INTERFACE_INCLUDE_DIRECTORIES ")([^"]*)(")', fix, text)
        if new != text:
            with open(path, "w") as f:
                f.write(new)
            changed += 1
    return changed


def remove_previous_install(prefix: str) -> None:
    """Delete what the last build installed (so a removed .msg leaves nothing behind)."""
    manifest = os.path.join(prefix, MANIFEST_NAME)
    if not os.path.isfile(manifest):
        return
    with open(manifest) as f:
        for line in f:
            path = line.strip()
            if path.startswith(prefix + os.sep) and os.path.lexists(path):
                os.remove(path)
    os.remove(manifest)


def build(prefix: str, log) -> None:
    _run([sys.executable, "-m", "pip", "install", "-q", "-r", REQUIREMENTS], log)
    cmake, ninja = build_tools(prefix, log)
    log.write(f"\npatched {patch_py_exports(prefix)} rosidl_generator_py export files\n")
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = prefix  # the venv only: never a sourced /opt/ros underlay
    env["CMAKE_PREFIX_PATH"] = prefix
    env["PATH"] = os.path.join(prefix, "bin") + os.pathsep + env.get("PATH", "")
    shutil.rmtree(BUILD_DIR, ignore_errors=True)
    _run([cmake, "-S", PKG_DIR, "-B", BUILD_DIR, "-G", "Ninja",
          f"-DCMAKE_MAKE_PROGRAM={ninja}", f"-DPython3_EXECUTABLE={sys.executable}",
          "-DBUILD_TESTING=OFF", "-DCMAKE_BUILD_TYPE=Release",
          f"-DCMAKE_INSTALL_PREFIX={prefix}"], log, env=env)
    _run([ninja, "-C", BUILD_DIR], log, env=env)  # a failed build leaves the old install be
    remove_previous_install(prefix)
    _run([ninja, "-C", BUILD_DIR, "install"], log, env=env)
    shutil.copyfile(os.path.join(BUILD_DIR, "install_manifest.txt"),
                    os.path.join(prefix, MANIFEST_NAME))
    _run([sys.executable, "-c", SMOKE], log, cwd=ROOT)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--force", action="store_true", help="rebuild even if the stamp matches")
    args = ap.parse_args(argv)
    prefix = sys.prefix
    if prefix == sys.base_prefix:
        print("build_msgs.py: run it with the venv's python (.venv/bin/python)", file=sys.stderr)
        return 2
    reason = toolchain_missing()
    if reason:
        print(f"metareason_msgs not built: {reason}; continuing without it "
              "(the rest of metareason_ros works without the interfaces).")
        return 0
    stamp = os.path.join(prefix, STAMP_NAME)
    want = source_hash()
    built = os.path.isfile(os.path.join(site_packages(prefix), "metareason_msgs", "__init__.py"))
    if not args.force and built and os.path.isfile(stamp) and open(stamp).read().strip() == want:
        return 0
    os.makedirs(os.path.dirname(LOG), exist_ok=True)
    print("metareason_msgs: building the interface package into the venv (20-60 s) ...",
          flush=True)
    t0 = time.monotonic()
    if os.path.exists(stamp):
        os.remove(stamp)
    with open(LOG, "w") as log:
        try:
            build(prefix, log)
        except (RuntimeError, OSError) as exc:
            log.flush()
            with open(LOG) as f:
                tail = f.read()[-4000:]
            print(f"{tail}\nmetareason_msgs: build failed ({exc}); full log: "
                  f"{os.path.relpath(LOG, ROOT)}", file=sys.stderr)
            return 1
    with open(stamp, "w") as f:
        f.write(want + "\n")
    print(f"metareason_msgs: built and installed in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
