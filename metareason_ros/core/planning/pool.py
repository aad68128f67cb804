"""k planner instances on one request: one worker process per instance, one profile.

Why: most of what an oracle stop knows is the luck of the run (its seed), and k instances with
different seeds turn that luck into utility: the best path of k runs at every moment. Each
instance is a :class:`~metareason_ros.core.planning.worker.PlanningWorker` (its own process,
so its own core), seeded ``seed + i`` (or left to each process's own entropy without a seed).

The pool's profile is on the request's own clock: its phase 2 starts at the first solution of
any instance, and step i (i = 0..T, every running_time / T seconds of the steady clock) carries
the best cost any instance has reported by then; an instance still in phase 1 counts as +inf.
That is the elementwise best of the instances' profiles aligned on the time since the request.
The instances run until the pool stops them all: on the caller's stop (a meta-reasoner's
decision), on ``on_sample`` returning True, or when the pool's running time ends. The best
verified path is returned. An instance whose worker dies mid-request leaves the others'
answer, and the result's ``notes`` say so. The collision structures are built once and mapped
by every instance from one RAM-backed copy (``build_async``). Only the steady clock is
supported for k > 1: work clocks of several processes do not share one time line.
"""
from __future__ import annotations

import dataclasses
import math
import os
import shutil
import tempfile
import threading
import time

import numpy as np

from metareason_ros.core.planning.planner import (PlannerSpec, PlanningError, PlanResult,
                                                  RunConfig, StopHandle)
from metareason_ros.core.planning.profile import Profile
from metareason_ros.core.planning.worker import PlanningWorker, WorkerCrashed
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace


class PlanningWorkerPool:
    """``k`` planning workers behind the interface of one (build, check_pose, plan, close)."""

    def __init__(self, k: int, robot: Robot | None = None, *, n_yaw: int = 64,
                 margin: float = 0.25):
        if not (isinstance(k, int) and k >= 1):
            raise ValueError(f"instances must be an integer >= 1, got {k!r}")
        self.workers = [PlanningWorker(robot, n_yaw=n_yaw, margin=margin) for _ in range(k)]

    @property
    def k(self) -> int:
        return len(self.workers)

    @property
    def alive(self) -> bool:
        return all(w.alive for w in self.workers)

    @property
    def pid(self) -> int | None:
        return self.workers[0].pid

    @property
    def pids(self) -> list:
        return [w.pid for w in self.workers]

    def build(self, workspace: Workspace, timeout: float = 120.0) -> float:
        """Build on every instance at once; the seconds of the slowest."""
        done = threading.Event()
        out = self._gather(done)
        self.build_async(workspace, out["cb"])
        if not done.wait(timeout):
            raise WorkerCrashed(f"the planning workers did not build the map within "
                                f"{timeout:g} s")
        if out["error"] is not None:
            raise PlanningError("INVALID_MAP", out["error"])
        return float(out["seconds"])

    def build_async(self, workspace: Workspace, on_done) -> None:
        """As ``PlanningWorker.build_async``; ``on_done(seconds, error)`` once every instance
        plans on the new map. The first worker builds it (from its last map) and saves the
        structures in a RAM-backed folder; the others map them from there, so all instances
        read one copy in memory. The folder's names go once every worker has mapped them (the
        mappings stay valid); seconds: the build plus the slowest load."""
        if self.k == 1:
            self.workers[0].build_async(workspace, on_done)
            return
        share = tempfile.mkdtemp(prefix="metareason-map-",
                                 dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
        state = {"left": self.k - 1, "seconds": 0.0, "error": None}
        lock = threading.Lock()

        def finish(seconds, error):
            shutil.rmtree(share, ignore_errors=True)
            on_done(seconds, error)

        def loaded(seconds, error):
            with lock:
                state["left"] -= 1
                state["seconds"] = max(state["seconds"], seconds)
                if error is not None and state["error"] is None:
                    state["error"] = error
                last = state["left"] == 0
            if last:
                finish(state["built"] + state["seconds"], state["error"])

        def built(report):
            if report["error"] is not None or report.get("unchanged"):
                finish(float(report["seconds"]), report["error"])  # nothing new to map
                return
            state["built"] = float(report["seconds"])
            for w in self.workers[1:]:
                try:
                    w.build_async(None, loaded, share_dir=share, load=True)
                except PlanningError as exc:
                    loaded(0.0, exc.message)

        self.workers[0].build_async(workspace, None, share_dir=share, on_report=built)

    @staticmethod
    def _gather(done: threading.Event) -> dict:
        out = {"seconds": 0.0, "error": None}

        def cb(seconds, error):
            out.update(seconds=seconds, error=error)
            done.set()

        out["cb"] = cb
        return out

    def check_pose(self, pose, which: str, timeout: float = 10.0) -> None:
        self.workers[0].check_pose(pose, which, timeout)

    def close(self, timeout: float = 5.0) -> None:
        for w in self.workers:
            w.close(timeout)

    # ------------------------------------------------------------------ planning
    def plan(self, start, goal, planner: PlannerSpec | None = None,
             config: RunConfig | None = None, stop: StopHandle | None = None,
             on_sample=None, on_first_solution=None) -> PlanResult:
        """One request on every instance; the signature and callbacks of
        ``PlanningContext.plan`` (``on_sample(step, t, cost)`` on the pool's steps)."""
        planner = planner or PlannerSpec()
        config = config or RunConfig()
        stop = stop or StopHandle()
        if self.k == 1:
            return self.workers[0].plan(start, goal, planner, config, stop, on_sample,
                                        on_first_solution)
        if config.clock != "wall":
            raise PlanningError("INVALID_CONFIG", f"{self.k} instances need clock 'wall' (the "
                                f"steady clock all processes share), not {config.clock!r}")
        self.check_pose(start, "start")
        self.check_pose(goal, "goal")
        return _PoolRun(self, start, goal, planner, config, stop, on_sample,
                        on_first_solution).run()


class _PoolRun:
    """One request's instances, their latest costs and the pool's own step clock."""

    def __init__(self, pool, start, goal, planner, config, stop, on_sample, on_first):
        self.pool, self.start, self.goal, self.planner = pool, start, goal, planner
        self.config, self.stop, self.on_sample, self.on_first = config, stop, on_sample, on_first
        k = pool.k
        self.best = np.full(k, math.inf)  # each instance's best cost so far
        self.lock = threading.Lock()
        self.first = threading.Event()
        self.t_first = math.nan
        self.stops = [StopHandle() for _ in range(k)]
        self.results: list = [None] * k
        self.errors: list = [None] * k
        self.finished = threading.Event()
        self.left = k
        stop.add_callback(lambda: self._stop_all(stop.reason or "stopped"))

    def _stop_all(self, reason: str) -> None:
        for s in self.stops:
            s.stop(reason)

    def _member_config(self, i: int) -> RunConfig:
        c = self.config
        # Long enough that no instance ends before the pool does (the pool's phase 2 starts at
        # the earliest first solution); samples as often as the pool's steps.
        running = c.running_time + c.phase1_time
        steps = max(1, int(math.ceil(c.steps * running / c.running_time)))
        seed = None if c.seed is None else int(c.seed) + i
        return dataclasses.replace(c, running_time=running, steps=steps, seed=seed)

    def _member(self, i: int) -> None:
        w = self.pool.workers[i]

        def on_first(cost):
            self._report(i, cost)

        def on_sample(step, t, cost):
            self._report(i, cost)
            return False

        try:
            self.results[i] = w.plan(self.start, self.goal, self.planner,
                                     self._member_config(i), self.stops[i], on_sample, on_first)
        except PlanningError as exc:
            self.errors[i] = exc
        finally:
            with self.lock:
                self.left -= 1
                if self.left == 0:
                    self.finished.set()
                    self.first.set()  # wake the step clock: nobody will report any more

    def _report(self, i: int, cost: float) -> None:
        if not math.isfinite(cost):
            return
        with self.lock:
            if cost < self.best[i]:
                self.best[i] = cost
            fire = not self.first.is_set()
            if fire:
                self.t_first = time.monotonic()
                self.first.set()
        if fire and self.on_first is not None:
            self.on_first(float(np.min(self.best)))

    def run(self) -> PlanResult:
        c = self.config
        t_request = time.monotonic()
        threads = [threading.Thread(target=self._member, args=(i,), daemon=True,
                                    name=f"instance-{i}") for i in range(self.pool.k)]
        for t in threads:
            t.start()
        costs = np.full(c.steps + 1, np.nan)
        times = np.full(c.steps + 1, np.nan)
        self.per_instance = np.full((self.pool.k, c.steps + 1), np.nan)
        last = -1
        self.first.wait(c.phase1_time + c.running_time * 3 + 60.0)
        if math.isfinite(self.t_first):
            dt = c.running_time / c.steps
            reason = "running_time"
            for step in range(c.steps + 1):
                due = self.t_first + step * dt
                while not self.stop.is_set() and not self.finished.is_set():
                    wait = due - time.monotonic()
                    if wait <= 0:
                        break
                    self.stop.wait(min(wait, 0.05))
                if self.stop.is_set():
                    reason = self.stop.reason or "stopped"
                    break
                if self.finished.is_set():
                    reason = "instances_ended"
                    break
                with self.lock:
                    self.per_instance[:, step] = self.best
                    cost = float(np.min(self.best))
                costs[step] = cost
                times[step] = time.monotonic() - self.t_first
                last = step
                if self.on_sample is not None and self.on_sample(step, times[step], cost):
                    self.stop.stop("policy")
                    reason = "policy"
                    break
            self._stop_all(reason)
        else:
            reason = "phase1_timeout"
            self._stop_all(reason)
        for t in threads:
            t.join()
        return self._result(t_request, costs, times, last, reason)

    def _result(self, t_request, costs, times, last, reason) -> PlanResult:
        notes = [f"instance {i} (pid {self.pool.workers[i].pid}) failed: {e.code}: "
                 f"{e.message}" for i, e in enumerate(self.errors) if e is not None]
        done = [r for r in self.results if r is not None]
        if not done:
            err = next(e for e in self.errors if e is not None)
            raise err
        solved = [r for r in done if r.status == "solved" and r.verified and len(r.path)]
        best = min(solved, key=lambda r: r.cost) if solved else done[0]
        profile = None
        if last >= 0:
            costs[last + 1:] = np.nan
            # meta: each instance's best cost at each step (inf before its first solution)
            profile = Profile(costs, times, self.config.running_time,
                              self.t_first - t_request, last, self.planner.name,
                              {"instances": self.pool.k,
                               "instance_costs": self.per_instance[:, :last + 1].tolist()})
        stop_reason = reason if solved else best.stop_reason
        return dataclasses.replace(
            best, stop_reason=stop_reason, profile=profile, seconds=time.monotonic() - t_request,
            work=int(sum(r.work for r in done)),
            solve_returned_at=max(r.solve_returned_at for r in done),
            notes=tuple(notes) + tuple(f"instance {i}: cost {r.cost:.3f}" for i, r in
                                       enumerate(self.results) if r is not None))
