"""Build this package's rosidl interface packages into the venv, from PyPI wheels only.

Run by scripts/dev.sh after its pip installs, as ``.venv/bin/python scripts/build_msgs.py``.
The packages (``PACKAGES`` below):

- ``metareason_msgs`` (metareason_msgs/): this package's own interfaces, always built;
- ``tf2_msgs`` (interfaces/tf2_msgs/), ``bond`` (interfaces/bond/), ``map_msgs``
  (interfaces/map_msgs/) and ``nav2_msgs`` (interfaces/nav2_msgs/): stand-ins for the ROS
  packages of those names, with the same definitions (so the same type hashes on the wire) of
  the interfaces planner_node needs: ``tf2_msgs/msg/TFMessage`` (/tf, /tf_static),
  ``bond/msg/Status`` (+ ``Constants``), ``map_msgs/msg/OccupancyGridUpdate`` (costmap updates)
  and Nav2 Jazzy's ``nav2_msgs/action/ComputePathToPose``, ``ComputePathThroughPoses`` and
  ``nav2_msgs/srv/IsPathValid``. PyPI has no wheels for them. Each is built only where no other
  installation of it imports (an apt/colcon ROS has the real ones; nothing is shadowed).

Steps:

1. If no C/C++ compiler (or no Python headers) is found, print one line saying what to install
   and exit 0: the rest of metareason_ros works without the interfaces.
2. Skip a package if its stamp (``.venv/.metareason-msgs-built``,
   ``.venv/.metareason-tf2_msgs-built``, ...) matches the hash of its folder,
   requirements-msgs.txt, requirements.txt and this script (and its Python package is still
   installed); ``--force`` rebuilds anyway. Nothing to build: exit 0 at once.
3. pip-install the pinned build-time wheels (requirements-msgs.txt); use the system cmake (>= 3.20)
   and ninja, else pip-install the pinned ``cmake`` / ``ninja`` wheels into the venv.
4. Rewrite the build machine's include paths in the wheels' ``*__rosidl_generator_pyExport.cmake``
   files to this venv's Python and numpy includes (idempotent).
5. Per package: cmake -G Ninja + ninja; once that built, delete what the package's last build
   installed and ninja install into the venv prefix (Python package in
   lib/python3.X/site-packages, libraries in lib/, which the ROS wheels' bootstrap puts on
   LD_LIBRARY_PATH); smoke-test the import, write the stamp.

A failed build exits non-zero with the log's tail (the log is build/<name>.log); the packages
that built keep their stamps.
"""
from __future__ import annotations

import argparse
import glob
import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import time
from dataclasses import dataclass

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG_DIR = os.path.join(ROOT, "metareason_msgs")
REQUIREMENTS = os.path.join(ROOT, "requirements-msgs.txt")
BUILD_ROOT = os.path.join(ROOT, "build")
CMAKE_WHEEL = "cmake==4.4.4"
NINJA_WHEEL = "ninja==1.13.2"
MIN_CMAKE = (3, 20)
STAMP_NAME = ".metareason-msgs-built"
MANIFEST_NAME = ".metareason-msgs-manifest.txt"
_ROUND_TRIP = """
from rclpy.serialization import deserialize_message, serialize_message
def round_trip(msg):
    out = deserialize_message(serialize_message(msg), type(msg))
    assert type(out) is type(msg) and out == msg, (msg, out)
"""
SMOKE = _ROUND_TRIP + """
from metareason_msgs.action import ComputePathThroughPoses, ComputePathToPose
from metareason_msgs.msg import Decision, Profile
from metareason_msgs.srv import IsPathValid
for cls in (Profile, Decision, ComputePathToPose.Goal, ComputePathToPose.Result,
            ComputePathToPose.Feedback, ComputePathThroughPoses.Goal,
            ComputePathThroughPoses.Result, ComputePathThroughPoses.Feedback,
            IsPathValid.Request, IsPathValid.Response):
    round_trip(cls())
assert ComputePathToPose.Result.NO_VALID_PATH == 208
assert ComputePathThroughPoses.Result.NO_VIAPOINTS_GIVEN == 309
round_trip(IsPathValid.Response(is_valid=False, invalid_pose_indices=[2, 5]))
"""
SMOKE_TF2 = _ROUND_TRIP + """
from geometry_msgs.msg import TransformStamped
from tf2_msgs.msg import TFMessage
t = TransformStamped(child_frame_id="base_link")
t.header.frame_id = "odom"
t.transform.rotation.w = 1.0
round_trip(TFMessage(transforms=[t, t]))
"""
SMOKE_BOND = _ROUND_TRIP + """
from bond.msg import Constants, Status
round_trip(Status(id="planner_node", instance_id="x", active=True, heartbeat_timeout=4.0,
                  heartbeat_period=0.5))
assert abs(Constants.DEFAULT_HEARTBEAT_TIMEOUT - 4.0) < 1e-6
"""
SMOKE_MAP = _ROUND_TRIP + """
from map_msgs.msg import OccupancyGridUpdate
round_trip(OccupancyGridUpdate())
u = OccupancyGridUpdate(x=-3, y=4, width=2, height=2, data=[0, -1, 100, 99])
u.header.frame_id = "map"
round_trip(u)
"""
SMOKE_NAV2 = _ROUND_TRIP + """
from geometry_msgs.msg import PoseStamped
from nav2_msgs.action import ComputePathThroughPoses, ComputePathToPose
from nav2_msgs.srv import IsPathValid
for cls in (ComputePathToPose.Goal, ComputePathToPose.Result, ComputePathToPose.Feedback,
            ComputePathThroughPoses.Goal, ComputePathThroughPoses.Result,
            ComputePathThroughPoses.Feedback, IsPathValid.Request, IsPathValid.Response):
    round_trip(cls())
p = PoseStamped()
p.header.frame_id = "map"
p.pose.position.x = 1.5
round_trip(ComputePathToPose.Goal(goal=p, start=p, planner_id="GridBased", use_start=True))
round_trip(ComputePathThroughPoses.Goal(goals=[p, p], planner_id="GridBased"))
r = ComputePathToPose.Result(error_code=ComputePathToPose.Result.NO_VALID_PATH, error_msg="x")
r.path.poses = [p]
round_trip(r)
round_trip(ComputePathThroughPoses.Result(
    error_code=ComputePathThroughPoses.Result.NO_VIAPOINTS_GIVEN, error_msg="no goals"))
assert ComputePathToPose.Result.NONE == 0 and ComputePathToPose.Result.UNKNOWN == 200
assert ComputePathToPose.Result.NO_VALID_PATH == 208
assert ComputePathThroughPoses.Result.UNKNOWN == 300
assert ComputePathThroughPoses.Result.NO_VALID_PATH == 308
assert ComputePathThroughPoses.Result.NO_VIAPOINTS_GIVEN == 309
round_trip(IsPathValid.Request(path=r.path))
round_trip(IsPathValid.Response(is_valid=False, invalid_pose_indices=[2, 5]))
"""


@dataclass(frozen=True)
class Package:
    """One rosidl package this script builds into the venv."""

    name: str
    src: str  # the folder with its package.xml and CMakeLists.txt
    smoke: str  # Python run after the install: imports and serialises its messages
    stand_in: bool  # True: skipped where another installation of `name` imports
    stamp_name: str
    manifest_name: str

    @property
    def build_dir(self) -> str:
        return os.path.join(BUILD_ROOT, self.name)

    @property
    def log(self) -> str:
        return os.path.join(BUILD_ROOT, f"{self.name}.log")


def _stand_in(name: str, smoke: str) -> Package:
    return Package(name, os.path.join(ROOT, "interfaces", name), smoke, True,
                   f".metareason-{name}-built", f".metareason-{name}-manifest.txt")


PACKAGES = (
    Package("metareason_msgs", PKG_DIR, SMOKE, False, STAMP_NAME, MANIFEST_NAME),
    _stand_in("tf2_msgs", SMOKE_TF2),
    _stand_in("bond", SMOKE_BOND),
    _stand_in("map_msgs", SMOKE_MAP),
    _stand_in("nav2_msgs", SMOKE_NAV2),
)
BY_NAME = {p.name: p for p in PACKAGES}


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


def source_hash(name: str = "metareason_msgs") -> str:
    """The hash a package's stamp must hold: its folder, the requirements and this script."""
    src = BY_NAME[name].src
    h = hashlib.sha256()
    files = [os.path.join(r, f) for r, dirs, fs in os.walk(src) for f in fs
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


def _manifest(prefix: str, pkg: Package) -> set[str]:
    path = os.path.join(prefix, pkg.manifest_name)
    if not os.path.isfile(path):
        return set()
    with open(path) as f:
        return {line.strip() for line in f if line.strip()}


def installed_elsewhere(prefix: str, pkg: Package) -> str | None:
    """Where Python finds a `pkg.name` this script did not install (the real ROS package of an
    apt/colcon install, or a future wheel), else None."""
    spec = importlib.util.find_spec(pkg.name)
    if spec is None:
        return None
    where = spec.origin or next(iter(spec.submodule_search_locations or []), None)
    if where is None or not os.path.exists(where):
        return None  # a namespace portion (e.g. a source folder on sys.path): not a package
    where = os.path.realpath(where)
    ours = os.path.realpath(os.path.join(site_packages(prefix), pkg.name))
    if where.startswith(ours + os.sep) and (
            os.path.isfile(os.path.join(prefix, pkg.stamp_name))
            or where in {os.path.realpath(p) for p in _manifest(prefix, pkg)}):
        return None  # the one this script built (also after the venv was moved)
    return os.path.dirname(where) if where.endswith("__init__.py") else where


def is_current(prefix: str, pkg: Package) -> bool:
    stamp = os.path.join(prefix, pkg.stamp_name)
    init = os.path.join(site_packages(prefix), pkg.name, "__init__.py")
    if not (os.path.isfile(stamp) and os.path.isfile(init)):
        return False
    with open(stamp) as f:
        return f.read().strip() == source_hash(pkg.name)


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


def remove_previous_install(prefix: str, pkg: Package) -> None:
    """Delete what the package's last build installed (so a removed .msg leaves nothing)."""
    for path in _manifest(prefix, pkg):
        if path.startswith(prefix + os.sep) and os.path.lexists(path):
            os.remove(path)
    manifest = os.path.join(prefix, pkg.manifest_name)
    if os.path.isfile(manifest):
        os.remove(manifest)


def prepare(prefix: str, log) -> tuple[str, str]:
    """Once per run: the build-time wheels, cmake and ninja, the patched export files."""
    _run([sys.executable, "-m", "pip", "install", "-q", "-r", REQUIREMENTS], log)
    tools = build_tools(prefix, log)
    log.write(f"\npatched {patch_py_exports(prefix)} rosidl_generator_py export files\n")
    return tools


def build(prefix: str, pkg: Package, tools: tuple[str, str], log) -> None:
    cmake, ninja = tools
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = prefix  # the venv only: never a sourced /opt/ros underlay
    env["CMAKE_PREFIX_PATH"] = prefix
    env["PATH"] = os.path.join(prefix, "bin") + os.pathsep + env.get("PATH", "")
    shutil.rmtree(pkg.build_dir, ignore_errors=True)
    _run([cmake, "-S", pkg.src, "-B", pkg.build_dir, "-G", "Ninja",
          f"-DCMAKE_MAKE_PROGRAM={ninja}", f"-DPython3_EXECUTABLE={sys.executable}",
          "-DBUILD_TESTING=OFF", "-DCMAKE_BUILD_TYPE=Release",
          f"-DCMAKE_INSTALL_PREFIX={prefix}"], log, env=env)
    _run([ninja, "-C", pkg.build_dir], log, env=env)  # a failed build leaves the old install be
    remove_previous_install(prefix, pkg)
    _run([ninja, "-C", pkg.build_dir, "install"], log, env=env)
    shutil.copyfile(os.path.join(pkg.build_dir, "install_manifest.txt"),
                    os.path.join(prefix, pkg.manifest_name))
    _run([sys.executable, "-c", pkg.smoke], log, cwd=ROOT)


def plan(prefix: str, force: bool) -> list[Package]:
    """The packages to build now: stale or missing ones, less stand-ins installed elsewhere."""
    todo = []
    for pkg in PACKAGES:
        if pkg.stand_in and installed_elsewhere(prefix, pkg):
            continue
        if force or not is_current(prefix, pkg):
            todo.append(pkg)
    return todo


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--force", action="store_true", help="rebuild even if the stamps match")
    args = ap.parse_args(argv)
    prefix = sys.prefix
    if prefix == sys.base_prefix:
        print("build_msgs.py: run it with the venv's python (.venv/bin/python)", file=sys.stderr)
        return 2
    reason = toolchain_missing()
    if reason:
        print(f"{', '.join(p.name for p in PACKAGES)} not built: {reason}; continuing without "
              "them (the rest of metareason_ros works without the interfaces).")
        return 0
    todo = plan(prefix, args.force)
    if not todo:
        return 0
    os.makedirs(BUILD_ROOT, exist_ok=True)
    print(f"building {', '.join(p.name for p in todo)} into the venv (20-60 s each) ...",
          flush=True)
    tools = None
    failed = 0
    for pkg in todo:
        t0 = time.monotonic()
        stamp = os.path.join(prefix, pkg.stamp_name)
        if os.path.exists(stamp):
            os.remove(stamp)
        with open(pkg.log, "w") as log:
            try:
                if tools is None:
                    tools = prepare(prefix, log)
                build(prefix, pkg, tools, log)
            except (RuntimeError, OSError) as exc:
                log.flush()
                with open(pkg.log) as f:
                    tail = f.read()[-4000:]
                print(f"{tail}\n{pkg.name}: build failed ({exc}); full log: "
                      f"{os.path.relpath(pkg.log, ROOT)}", file=sys.stderr)
                failed += 1
                continue
        with open(stamp, "w") as f:
            f.write(source_hash(pkg.name) + "\n")
        print(f"{pkg.name}: built and installed in {time.monotonic() - t0:.1f} s", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
