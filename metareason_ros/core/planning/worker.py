"""Planning in a process of its own, so that OMPL's ``solve()`` never holds the caller's GIL.

Why: ``solve()`` holds the GIL for its whole run and hands it over only while the solving thread
is inside a Python callback, so a process that plans in a thread answers its other work late
whenever the planner spends a while in C++ (RRT*'s nearest-neighbour rebuilds: a ROS node
planning in-process measured a decision round trip of 86 ms at p99). A :class:`PlanningWorker`
owns the :class:`~metareason_ros.core.planning.PlanningContext` in a child process; the caller
keeps its GIL for its messages, and a crash inside OMPL ends the worker, not the caller.

The child is a fresh interpreter (``subprocess``, not ``multiprocessing``: nothing of the
caller's ``__main__`` is re-imported, and nothing is forked from a process that runs DDS threads).
Wire: a socket pair with ``multiprocessing.connection`` framing, carrying JSON headers plus raw
numpy buffers (no pickled payloads), profile samples as fixed binary records (the hot path).
Stop: a shared 64-bit word (an 8-byte memfd mapped by both) holding the token of the run to stop,
read by the worker's termination condition (one memory read per planner iteration), so a stop
reaches ``solve()`` as fast as it does in-process.
"""
from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import mmap
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import traceback
from multiprocessing.connection import Connection

import numpy as np

from metareason_ros.core.planning.planner import (PlannerSpec, PlanningError, PlanResult,
                                                  RunConfig, StopHandle)
from metareason_ros.core.planning.profile import Profile
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.core.world.collision import CSpaceMap
from metareason_ros.core.planning.planner import PlanningContext

_SAMPLE = struct.Struct("<qqdd")  # token, step, time_s, cost
_FIRST = struct.Struct("<qd")  # token, cost
_K_SAMPLE, _K_FIRST, _K_MSG = b"s", b"f", b"m"
# A run that has not answered this long after its own deadline has hung: the worker is killed.
HANG_GRACE_S = 30.0


class WorkerCrashed(PlanningError):
    """The worker process died or hung; the next call starts a fresh one (see ``alive``)."""

    def __init__(self, message: str):
        super().__init__("PLANNER_CRASHED", message)


# ---------------------------------------------------------------- framing (both sides)
def _pack(header: dict, arrays: dict | None = None) -> bytes:
    arrays = {k: np.ascontiguousarray(v) for k, v in (arrays or {}).items()}
    specs, offset = {}, 0
    for name, a in arrays.items():
        specs[name] = [a.dtype.str, list(a.shape), offset, a.nbytes]
        offset += a.nbytes
    head = json.dumps({**header, "_arrays": specs}).encode()
    return b"".join([_K_MSG, struct.pack("<I", len(head)), head]
                    + [a.tobytes() for a in arrays.values()])


def _unpack(buf: bytes) -> tuple[dict, dict]:
    (n,) = struct.unpack_from("<I", buf, 1)
    header = json.loads(buf[5:5 + n])
    base = 5 + n
    arrays = {}
    for name, (dtype, shape, offset, nbytes) in header.pop("_arrays").items():
        arrays[name] = np.frombuffer(buf, dtype=dtype, count=nbytes // np.dtype(dtype).itemsize,
                                     offset=base + offset).reshape(shape).copy()
    return header, arrays


def _result_arrays(res: PlanResult) -> tuple[dict, dict]:
    header = {"status": res.status, "stop_reason": res.stop_reason, "cost": res.cost,
              "work": res.work, "verified": res.verified, "seconds": res.seconds,
              "solve_returned_at": res.solve_returned_at, "solve_seconds": res.solve_seconds,
              "iterations": res.iterations}
    arrays = {"path": np.asarray(res.path, dtype=float)}
    if res.profile is not None:
        p = res.profile
        header["profile"] = {"running_time": p.running_time,
                             "first_solution_time": p.first_solution_time,
                             "stop_step": int(p.stop_step), "planner": p.planner}
        arrays.update(costs=p.costs, times=p.times)
    return header, arrays


def _result_from(header: dict, arrays: dict) -> PlanResult:
    prof = None
    if "profile" in header:
        p = header["profile"]
        prof = Profile(arrays["costs"], arrays["times"], p["running_time"],
                       p["first_solution_time"], p["stop_step"], p["planner"])
    return PlanResult(header["status"], header["stop_reason"], arrays["path"],
                      _float(header["cost"]), prof, header["work"], header["verified"],
                      header["seconds"], _float(header["solve_returned_at"]),
                      _float(header["solve_seconds"]), header["iterations"])


def _float(v) -> float:
    return math.nan if v is None else float(v)


# ---------------------------------------------------------------- the child process
class _SharedStop(StopHandle):
    """A StopHandle that is also set when the parent writes this run's token to shared memory."""

    def __init__(self, shared, token: int):
        super().__init__()
        self._shared, self._token = shared, token

    def is_set(self) -> bool:
        if self._shared.value == self._token and not self._event.is_set():
            self.stop("stopped")
        return self._event.is_set()


def _entry() -> None:
    """The child's command line: fd of its socket, fd of the stop word, robot and grid options."""
    sock_fd, stop_fd = int(sys.argv[1]), int(sys.argv[2])
    opts = json.loads(sys.argv[3])
    mm = mmap.mmap(stop_fd, 8)
    os.close(stop_fd)
    _worker_main(Connection(sock_fd), ctypes.c_int64.from_buffer(mm), opts["footprint"],
                 opts["n_yaw"], opts["margin"])


class _Builder:
    """The child's map builds, on a thread of their own: requests go on planning on the
    structures in use while the next map is built (its numba kernels run without the GIL), and
    the new context is swapped in between two requests. Each build starts from the last one
    built (``CSpaceMap.update``: unchanged content is free, a changed one costs what changed).
    Of several maps queued while one builds, only the newest is built; the others are
    reported superseded."""

    def __init__(self, robot, n_yaw, margin, send, serving: threading.Lock):
        self.robot, self.n_yaw, self.margin = robot, n_yaw, margin
        self.send, self.serving = send, serving
        self.ctx = None  # the context requests use
        self._last = None  # the last context built (the next update's base)
        self._queued = None  # (generation, workspace)
        self._cond = threading.Condition()
        threading.Thread(target=self._loop, name="map-builder", daemon=True).start()

    def submit(self, generation: int, ws: Workspace | None, share_dir: str | None = None,
               load: bool = False) -> None:
        """Queue a map: ``ws`` to build (from the last one built), and with ``share_dir`` also
        saved there and used memory-mapped from there; or with ``load`` the structures another
        worker saved in ``share_dir`` (k instances: one build, one copy in memory)."""
        with self._cond:
            if self._queued is not None:
                self._report(self._queued[0], 0.0, "superseded", False)
            self._queued = (generation, ws, share_dir, load)
            self._cond.notify()

    def _report(self, generation, seconds, error, unchanged) -> None:
        self.send(_pack({"call": -1, "built": generation, "seconds": seconds, "error": error,
                         "unchanged": unchanged}))

    def _context(self, ws, share_dir, load):
        """(the PlanningContext of the queued map, whether its content was unchanged)."""

        last = self._last
        if load:
            cs = CSpaceMap.load_shared(share_dir)
            ws = Workspace(np.asarray(cs.occupied, dtype=bool), cs.resolution, cs.origin_x,
                           cs.origin_y)
        elif last is None:
            cs = CSpaceMap.build(ws, self.robot, n_yaw=self.n_yaw, margin=self.margin)
        else:
            cs = last.cspace.update(ws)
            if cs is last.cspace:
                return last, True
        if share_dir and not load:  # the others load it; this process maps it too
            cs.save_shared(share_dir)
            cs = CSpaceMap.load_shared(share_dir)
        cs.passable()  # the guide's and NO_VALID_PATH's cells: with the build, not a request
        return PlanningContext(ws, self.robot, n_yaw=self.n_yaw, margin=self.margin,
                               cspace=cs), False

    def _loop(self) -> None:
        while True:
            with self._cond:
                while self._queued is None:
                    self._cond.wait()
                generation, ws, share_dir, load = self._queued
                self._queued = None
            t0 = time.monotonic()
            try:
                ctx, unchanged = self._context(ws, share_dir, load)
            except Exception as exc:  # noqa: BLE001 - reported to the caller
                self._report(generation, time.monotonic() - t0,
                             f"{type(exc).__name__}: {exc}", False)
                continue
            self._last = ctx
            seconds = 0.0 if unchanged else time.monotonic() - t0  # the build, not the wait
            with self.serving:  # between two requests
                self.ctx = ctx
            try:
                self._report(generation, seconds, None, unchanged)
            except (OSError, ValueError):
                return


def _worker_main(conn, shared_stop, footprint, n_yaw, margin) -> None:
    """Serve build / check / plan requests until the pipe closes or 'quit' arrives."""
    # The parent decides when this process ends: Ctrl-C in a terminal reaches the whole process
    # group, and the parent must still be able to stop the run and collect its answer.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)

    robot = Robot(np.asarray(footprint, dtype=float))
    send_lock = threading.Lock()
    serving = threading.Lock()

    def send(data: bytes) -> None:
        with send_lock:
            conn.send_bytes(data)

    builder = _Builder(robot, n_yaw, margin, send, serving)
    try:
        while True:
            try:
                header, arrays = _unpack(conn.recv_bytes())
            except (EOFError, OSError):
                break
            op, call = header["op"], header["call"]
            if op == "quit":
                break
            try:
                if op == "build":
                    ws = None if header.get("load") else Workspace(
                        arrays["occupied"].astype(bool), header["resolution"],
                        header["origin_x"], header["origin_y"])
                    builder.submit(header["generation"], ws, header.get("share_dir"),
                                   bool(header.get("load")))
                    send(_pack({"call": call, "ok": True}))
                    continue
                with serving:
                    ctx = builder.ctx
                    if ctx is None:
                        raise PlanningError("NO_MAP", "the planning worker has no map yet")
                    if op == "check":
                        ctx.check_pose(header["pose"], header["which"])
                        send(_pack({"call": call, "ok": True}))
                    elif op == "plan":
                        token = header["token"]
                        stop = _SharedStop(shared_stop, token)

                        def on_first(cost, token=token):
                            send(_K_FIRST + _FIRST.pack(token, float(cost)))

                        def on_sample(step, t, cost, token=token):
                            send(_K_SAMPLE + _SAMPLE.pack(token, int(step), float(t),
                                                          float(cost)))
                            return False

                        res = ctx.plan(header["start"], header["goal"],
                                       PlannerSpec(header["planner"], header["params"]),
                                       RunConfig(**header["config"]), stop=stop,
                                       on_sample=on_sample, on_first_solution=on_first)
                        rh, ra = _result_arrays(res)
                        send(_pack({"call": call, "ok": True, **rh}, ra))
                    else:
                        raise PlanningError("PLANNER_ERROR", f"unknown worker request {op!r}")
                    ctx = None  # a map swapped in meanwhile frees the old one at once
            except PlanningError as exc:
                send(_pack({"call": call, "ok": False, "code": exc.code,
                            "message": exc.message}))
            except Exception as exc:  # noqa: BLE001 - reported to the caller, worker lives on
                send(_pack({"call": call, "ok": False, "code": "PLANNER_ERROR",
                            "message": f"{type(exc).__name__}: {exc}",
                            "trace": traceback.format_exc(limit=6)}))
    except (BrokenPipeError, EOFError, OSError):
        pass
    finally:
        conn.close()
        # Skip interpreter teardown: nothing is left to flush, and OMPL's extension modules
        # are happiest not being finalised.
        os._exit(0)


# ---------------------------------------------------------------- the caller's side
class _Call:
    def __init__(self):
        self.done = threading.Event()
        self.header: dict | None = None
        self.arrays: dict | None = None


class PlanningWorker:
    """A planning process for one robot: ``build(workspace)``, then ``check_pose`` and ``plan``.

    ``plan`` has the signature of ``PlanningContext.plan``; its ``on_sample`` and
    ``on_first_solution`` run on this object's reader thread as the worker's records arrive.
    Calls from several threads are safe; the worker serves them in order (one plan at a time).
    """

    def __init__(self, robot: Robot | None = None, *, n_yaw: int = 64, margin: float = 0.25):
        robot = robot or Robot.l_shape()
        parent, child = socket.socketpair()
        stop_fd = os.memfd_create("metareason-stop")
        os.ftruncate(stop_fd, 8)
        self._stop_map = mmap.mmap(stop_fd, 8)
        self._shared_stop = ctypes.c_int64.from_buffer(self._stop_map)
        opts = json.dumps({"footprint": robot.footprint.tolist(), "n_yaw": n_yaw,
                           "margin": margin})
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", "from metareason_ros.core.planning.worker import "
                 "_entry; _entry()", str(child.fileno()), str(stop_fd), opts],
                pass_fds=(child.fileno(), stop_fd), stdin=subprocess.DEVNULL)
        finally:
            child.close()
            os.close(stop_fd)
        self._conn = Connection(parent.detach())
        self._send_lock = threading.Lock()
        self._calls: dict[int, _Call] = {}
        self._calls_lock = threading.Lock()
        self._next_call = 0
        self._next_token = 0
        self._run = None  # (token, on_sample, on_first) of the plan in flight
        self._builds: dict = {}  # generation -> on_done of each build not yet reported
        self._next_generation = 0
        self._dead_reason = ""
        self._reader = threading.Thread(target=self._read, name="planning-worker-reader",
                                        daemon=True)
        self._reader.start()

    # -- state
    @property
    def alive(self) -> bool:
        return not self._dead_reason and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    # -- requests
    def build(self, workspace: Workspace, timeout: float = 120.0) -> float:
        """Build the collision structures for ``workspace`` and wait until the worker plans on
        them; returns the seconds the build took (0 when the content had not changed)."""
        done = threading.Event()
        out = {}

        def on_done(seconds, error):
            out.update(seconds=seconds, error=error)
            done.set()

        self.build_async(workspace, on_done)
        if not done.wait(timeout):
            self._proc.kill()
            self._mark_dead(f"the planning worker did not build the map within {timeout:g} s "
                            "and was killed")
            raise WorkerCrashed(self._dead_reason)
        if out["error"] is not None:
            if not self.alive:
                raise WorkerCrashed(out["error"])
            raise PlanningError("INVALID_MAP", out["error"])
        return float(out["seconds"])

    def build_async(self, workspace: Workspace | None, on_done, *, share_dir: str | None = None,
                    load: bool = False, on_report=None) -> None:
        """Start building ``workspace``'s collision structures and return at once.

        The worker goes on planning on its current structures; once the new ones are built it
        swaps them in between two requests and ``on_done(seconds, error)`` runs (on this
        object's reader thread; error None on success). A map queued behind a build in
        progress and replaced by a newer one before its turn gets error "superseded". A map
        whose content equals the last one built costs nothing (its seconds are 0).

        For k instances (``PlanningWorkerPool``): ``share_dir`` also saves the structures
        there and maps them from there; ``load`` (no workspace) maps the ones another worker
        saved in ``share_dir``; ``on_report(header)``, if given, gets the whole report instead
        of ``on_done`` (its ``unchanged`` flag included)."""
        with self._calls_lock:
            self._next_generation += 1
            generation = self._next_generation
            self._builds[generation] = on_report or (
                lambda h: on_done(float(h["seconds"]), h["error"]))
        header = {"op": "build", "generation": generation, "share_dir": share_dir,
                  "load": bool(load)}
        if not load:
            header.update(resolution=workspace.resolution, origin_x=workspace.origin_x,
                          origin_y=workspace.origin_y)
        try:
            self._request(header, None if load else
                          {"occupied": workspace.occupied.astype(np.uint8)}, 30.0)
        except Exception:
            with self._calls_lock:
                self._builds.pop(generation, None)
            raise

    def check_pose(self, pose, which: str, timeout: float = 10.0) -> None:
        """Raise PlanningError(<WHICH>_OUTSIDE_MAP / _OCCUPIED / _INVALID) for a bad pose."""
        try:
            pose = [float(v) for v in pose]
        except (TypeError, ValueError) as exc:
            raise PlanningError(f"{which.upper()}_INVALID", f"{which} must be (x, y, yaw)") \
                from exc
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise PlanningError(f"{which.upper()}_INVALID", f"{which} pose must be three finite "
                                f"numbers (x, y, yaw), got {pose}")
        self._request({"op": "check", "pose": pose, "which": which}, None, timeout)

    def plan(self, start, goal, planner: PlannerSpec | None = None,
             config: RunConfig | None = None, stop: StopHandle | None = None,
             on_sample=None, on_first_solution=None) -> PlanResult:
        planner = planner or PlannerSpec()
        config = config or RunConfig()
        stop = stop or StopHandle()
        self._next_token += 1
        token = self._next_token
        cfg = dataclasses.asdict(config)  # RunConfig(**cfg) rebuilds it in the worker
        self._run = (token, on_sample, on_first_solution, stop)
        stop.add_callback(lambda: self._stop(token))
        try:
            h, a = self._request(
                {"op": "plan", "token": token, "start": [float(v) for v in start],
                 "goal": [float(v) for v in goal], "planner": planner.name,
                 "params": planner.params, "config": cfg}, None,
                config.phase1_time + config.running_time * 3 + HANG_GRACE_S)
        finally:
            self._run = None
        res = _result_from(h, a)
        if stop.is_set() and res.stop_reason == "stopped" and stop.reason:
            res.stop_reason = stop.reason
        return res

    def close(self, timeout: float = 5.0) -> None:
        """Ask the worker to quit (after the run in flight); kill it if it does not."""
        if self._proc.poll() is None:
            try:
                with self._send_lock:
                    self._conn.send_bytes(_pack({"op": "quit", "call": -1}))
            except (OSError, ValueError):
                pass
            try:
                self._proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(2.0)
        self._mark_dead("the planning worker was closed")
        self._reader.join(2.0)
        self._conn.close()

    # -- internals
    def _stop(self, token: int) -> None:
        self._shared_stop.value = token

    def _request(self, header: dict, arrays: dict | None, timeout: float):
        if self._dead_reason:
            raise WorkerCrashed(self._dead_reason)
        call = _Call()
        with self._calls_lock:
            self._next_call += 1
            cid = self._next_call
            self._calls[cid] = call
        try:
            with self._send_lock:
                self._conn.send_bytes(_pack({**header, "call": cid}, arrays))
        except (OSError, ValueError) as exc:
            self._mark_dead(f"the planning worker is gone ({exc})")
        if not call.done.wait(timeout):
            self._proc.kill()
            self._mark_dead(f"the planning worker did not answer {header['op']!r} within "
                            f"{timeout:g} s and was killed")
        with self._calls_lock:
            self._calls.pop(cid, None)
        h = call.header
        if h is None:
            raise WorkerCrashed(self._dead_reason or "the planning worker did not answer")
        if not h.get("ok"):
            raise PlanningError(h["code"], h["message"])
        return h, call.arrays

    def _read(self) -> None:
        conn = self._conn
        while True:
            try:
                buf = conn.recv_bytes()
            except (EOFError, OSError):
                break
            kind = buf[:1]
            if kind in (_K_SAMPLE, _K_FIRST):
                self._record(kind, buf)
                continue
            header, arrays = _unpack(buf)
            if "built" in header:
                self._built(header)
                continue
            with self._calls_lock:
                call = self._calls.get(header.get("call"))
            if call is not None:
                call.header, call.arrays = header, arrays
                call.done.set()
        try:
            code = self._proc.wait(1.0)
        except subprocess.TimeoutExpired:
            code = None
        self._mark_dead(f"the planning worker process exited (exit code {code})")

    def _record(self, kind: bytes, buf: bytes) -> None:
        """A profile record of the run in flight: hand it to that run's callback."""
        run = self._run
        try:
            if kind == _K_SAMPLE:
                token, step, t, cost = _SAMPLE.unpack_from(buf, 1)
                if run is not None and run[0] == token and run[1] is not None:
                    if run[1](step, t, cost):
                        run[3].stop("policy")
            else:
                token, cost = _FIRST.unpack_from(buf, 1)
                if run is not None and run[0] == token and run[2] is not None:
                    run[2](cost)
        except Exception:  # noqa: BLE001 - a caller's callback must not end the reader
            traceback.print_exc()

    def _built(self, header: dict) -> None:
        with self._calls_lock:
            on_report = self._builds.pop(header["built"], None)
        if on_report is not None:
            try:
                on_report(header)
            except Exception:  # noqa: BLE001 - a caller's callback must not end the reader
                traceback.print_exc()

    def _mark_dead(self, reason: str) -> None:
        if not self._dead_reason:
            self._dead_reason = reason
        with self._calls_lock:
            calls = list(self._calls.values())
            builds = list(self._builds.values())
            self._builds.clear()
        for call in calls:
            call.done.set()
        for on_report in builds:
            try:
                on_report({"seconds": 0.0, "error": reason, "unchanged": False})
            except Exception:  # noqa: BLE001
                traceback.print_exc()
