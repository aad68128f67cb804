"""The map planner_node plans on, and the planning worker that holds its collision structures.

Why a keeper of its own: a Nav2 global costmap is republished in full, often at 1 Hz, and a
1.7 M-cell map takes seconds to build. So a map whose obstacles have not changed (the same
``Workspace.fingerprint``: occupancy bits, shape, resolution, origin) is not built again; a
changed one is built in the background (``PlanningWorker.build_async`` where the worker has it)
while requests go on planning on the current structures, which the worker swaps for the new
ones between two requests; a request waits only while no map has been built yet.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace

from diagnostic_msgs.msg import DiagnosticStatus

from metareason_ros.core.planning.pool import PlanningWorkerPool
from metareason_ros.core.planning.worker import PlanningWorker, WorkerCrashed
from metareason_ros.nodes import protocol as proto


class MapUnavailable(Exception):
    """No map to plan on: ``code`` NO_MAP or INVALID_MAP, ``reason`` says why and what to do."""

    def __init__(self, code: str, reason: str):
        super().__init__(f"{code}: {reason}")
        self.code, self.reason = code, reason


@dataclass(frozen=True)
class MapState:
    status: str = "none"  # none | building (no map built yet) | ready | invalid
    workspace: object = None  # the map the worker plans on (kept to rebuild a crashed worker)
    error: str = ""
    stamp: float = 0.0
    size: str = ""
    fingerprint: str = ""
    source: str = ""


def _size(ws) -> str:
    return f"{ws.width}x{ws.height}@{ws.resolution:g}"


class MapKeeper:
    """The current map and the worker; ``offer`` a converted map, ``current`` for a request.

    ``log`` is the node's logger, ``diag(task, level, message, values)`` its diagnostics."""

    def __init__(self, robot, log, diag, instances: int = 1):
        self.robot = robot
        self.instances = int(instances)  # > 1: a PlanningWorkerPool behind the same interface
        self._log, self._diag = log, diag
        self._cond = threading.Condition()
        self._state = MapState()
        self._pending = ""  # fingerprint of the map being built ("" when none)
        self._pending_stamp = 0.0  # the latest stamp of a map with that fingerprint
        self._generation = 0
        self._worker = None
        self._worker_lock = threading.Lock()
        self._build_lock = threading.Lock()  # blocking builds: one at a time, in arrival order
        self.builds = 0  # maps built (not counting rebuilds in a restarted worker)
        self.unchanged = 0  # maps received whose obstacles had not changed

    # ------------------------------------------------------------------ worker
    def _new_worker(self):
        if self.instances > 1:
            return PlanningWorkerPool(self.instances, self.robot)
        return PlanningWorker(self.robot)

    def start(self) -> None:
        self._worker = self._new_worker()

    def close(self) -> None:
        with self._worker_lock:
            if self._worker is not None:
                self._worker.close()
                self._worker = None

    def reset(self) -> None:
        """Forget the map (cleanup)."""
        with self._cond:
            self._generation += 1
            self._pending = ""
            self._state = MapState()
            self._cond.notify_all()

    @property
    def state(self) -> MapState:
        return self._state

    def _live_worker(self) -> PlanningWorker:
        """The planning worker, started afresh if the last one died."""
        with self._worker_lock:
            if self._worker is None:
                raise WorkerCrashed("the node is not configured")
            if not self._worker.alive:
                self._log.error(f"planning worker (pid {self._worker.pid}) is gone; starting a "
                                "new one")
                self._worker.close()
                self._worker = self._new_worker()
            return self._worker

    def worker_for(self, state: MapState) -> PlanningWorker:
        """A worker that holds ``state``'s map (rebuilt there if the worker was restarted)."""
        worker = self._worker
        if worker is not None and worker.alive:
            return worker
        worker = self._live_worker()
        t0 = time.monotonic()
        worker.build(state.workspace)
        self._log.info(f"map rebuilt in the new planning worker in {time.monotonic() - t0:.2f} s")
        return worker

    # ------------------------------------------------------------------ maps in
    def reject(self, reason: str, stamp: float) -> None:
        with self._cond:
            self._generation += 1
            self._pending = ""
            self._state = MapState("invalid", None, reason, stamp)
            self._cond.notify_all()
        self._log.error(f"map rejected: {reason}")
        self._diag("map", DiagnosticStatus.ERROR, f"INVALID_MAP: {reason}",
                   {"code": "INVALID_MAP", "reason": reason})

    def offer(self, ws, stamp: float, source: str) -> str:
        """Take a map: "unchanged" (same obstacles as the current or pending one: only its stamp
        is noted), "building" (built in the background) or the blocking build's outcome
        ("ready" / "invalid")."""
        fp = ws.fingerprint()
        with self._cond:
            cur = self._state
            same = fp == (self._pending or (cur.fingerprint if cur.status == "ready" else None))
            if same:
                self.unchanged += 1
                if self._pending:
                    self._pending_stamp = stamp  # the build in progress takes the latest stamp
                    return "unchanged"
                self._state = replace(cur, stamp=stamp)
        if same:  # the map planned on now: said, as a build would be
            self._diag("map", DiagnosticStatus.OK, f"ready: {cur.size} from {source} "
                       "(unchanged: not built again)", {"source": source, "size": cur.size,
                                                        "stamp": repr(stamp), "fingerprint": fp})
            return "unchanged"
        with self._cond:
            cur = self._state
            self._generation += 1
            gen = self._generation
            self._pending, self._pending_stamp = fp, stamp
            if cur.status != "ready":
                self._state = MapState("building", None, "", stamp, _size(ws), fp, source)
        t0 = time.monotonic()
        try:
            worker = self._live_worker()
        except WorkerCrashed as exc:
            self._failed(gen, source, stamp, exc.message)
            return "invalid"
        if hasattr(worker, "build_async"):
            try:
                worker.build_async(ws, lambda seconds, error: self._built(
                    gen, ws, stamp, source, seconds, error, t0))
            except Exception as exc:  # noqa: BLE001 - the worker died meanwhile
                self._failed(gen, source, stamp, getattr(exc, "message", None) or str(exc))
                return "invalid"
            return "building"
        with self._build_lock:
            try:
                seconds = worker.build(ws)
                error = None
            except WorkerCrashed as exc:
                seconds, error = 0.0, f"the planning worker failed: {exc.message}"
            except Exception as exc:  # noqa: BLE001 - any other failure is the map's
                seconds, error = 0.0, str(exc)
        self._built(gen, ws, stamp, source, seconds, error, t0)
        return self._state.status

    def _failed(self, gen: int, source: str, stamp: float, error: str) -> None:
        with self._cond:
            if gen != self._generation:
                return
        self.reject(f"{source}: collision structures failed: {error}", stamp)

    def _built(self, gen, ws, stamp, source, seconds, error, t0) -> None:
        """A build's end (the worker's reader thread for a background build)."""
        if error == "superseded":
            return
        if error:
            self._failed(gen, source, stamp, error)
            return
        with self._cond:
            if gen != self._generation:
                return  # a later map (or a rejection) came meanwhile
            self._pending, stamp = "", max(stamp, self._pending_stamp)
            self._state = MapState("ready", ws, "", stamp, _size(ws), ws.fingerprint(), source)
            self.builds += 1
            self._cond.notify_all()
            state = self._state
        size = state.size
        wall = time.monotonic() - t0
        self._log.info(f"map from '{source}' ready: {ws.width} x {ws.height} cells of "
                       f"{ws.resolution:g} m, collision structures in {seconds:.2f} s "
                       f"({wall:.2f} s from arrival)")
        self._diag("map", DiagnosticStatus.OK, f"ready: {size} from {source}",
                   {"source": source, "size": size, "stamp": repr(stamp),
                    "build_s": f"{seconds:.3f}", "fingerprint": state.fingerprint})

    # ------------------------------------------------------------------ maps out
    def current(self, timeout: float) -> MapState:
        """The map to plan on now; waits (up to ``timeout``) only while no map is built yet.
        MapUnavailable says why there is none."""
        with self._cond:
            self._cond.wait_for(lambda: self._state.status != "building", timeout)
            state = self._state
        if state.status == "ready":
            return state
        if state.status == "invalid":
            raise MapUnavailable("INVALID_MAP", f"the last map was rejected: {state.error}")
        if state.status == "building":
            raise MapUnavailable("NO_MAP", f"the first map ({state.size} from "
                                 f"'{state.source}') is still being built after {timeout:g} s "
                                 "(map_wait_time)")
        raise MapUnavailable("NO_MAP", f"no map received yet on '{proto.TOPIC_MAP}' or "
                                       f"'{proto.TOPIC_MAP_IMAGE}'")

    def waited_note(self, waited_s: float) -> str:
        return f"waited {waited_s:.2f} s for the first map to be built" if waited_s > 0.05 else ""
