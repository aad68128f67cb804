"""One planning episode of planner_node: the plan in the worker, its profile published step by
step, the meta-reasoner's decisions taken in, and the outcome as a path or a failure code.

Why apart from the node: this is the part of the planner that talks the meta-reasoning
protocol (``metareason/profile``, ``metareason/stop``, ``metareason/episode``); the node around
it only turns requests into episodes.
"""
from __future__ import annotations

import json
import math
import random
import threading
import time
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticStatus

from metareason_ros.core.planning.planner import PlannerSpec, PlanningError, RunConfig, StopHandle
from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import protocol as proto
from metareason_ros.nodes.planner_config import describe_robot


class PlanFailure(Exception):
    """A request that produced no path: ``code`` (this package's name for it) and ``reason``."""

    def __init__(self, code: str, reason: str):
        super().__init__(f"{code}: {reason}")
        self.code, self.reason = code, reason


@dataclass
class Episode:
    id: int
    steps: int
    running_time: float
    t_request: float
    stop: StopHandle = field(default_factory=StopHandle)
    t_first: float = math.nan
    last_step: int = -1
    pub_times: list = field(default_factory=list)
    rtt: list = field(default_factory=list)
    decisions: int = 0
    decision_step: int | None = None
    stop_received_at: float = math.nan
    done: bool = False
    metareasoner: bool = False

    def __post_init__(self):
        self.pub_times = [math.nan] * (self.steps + 1)
        self.rtt = [math.nan] * (self.steps + 1)


# The worker's stop reasons that mean "stopped before a first solution".
_STOPPED = ("stopped_in_phase1", "shutdown", "canceled", "preempted", "deactivated")


def pose_failure(exc: PlanningError, robot) -> PlanFailure:
    """A start/goal check's failure; an occupied pose names the footprint it was checked with."""
    reason = exc.message
    if exc.code in ("START_OCCUPIED", "GOAL_OCCUPIED"):
        reason = f"{reason} (checked with the footprint {describe_robot(robot)})"
    return PlanFailure(exc.code, reason)


class EpisodeRunner:
    """Runs episodes for ``node`` (its publishers ``_pub_profile``, ``_pub_episode``, its
    ``_diag``, ``frame_id`` and ``timing_log`` parameter)."""

    def __init__(self, node):
        self.node = node
        self.current: Episode | None = None
        self.count = 0
        self._base = random.SystemRandom().getrandbits(31) << 20
        self._warned_no_metareasoner = False
        self.stopped_reason = ""

    def begin_request(self) -> None:
        """A new request holds the planning slot: stops asked for before it do not count."""
        self.stopped_reason = ""

    def stop(self, reason: str) -> None:
        """Stop the episode in progress; a request of several legs plans no further leg."""
        self.stopped_reason = reason
        ep = self.current
        if ep is not None:
            ep.stop.stop(reason)

    def _metareasoner_present(self) -> bool:
        node = self.node
        # count_publishers expands but does not remap: resolve as the subscription did
        present = node.count_publishers(node.resolve_topic_name(proto.TOPIC_STOP)) > 0
        if present:
            self._warned_no_metareasoner = False
        elif not self._warned_no_metareasoner:
            self._warned_no_metareasoner = True
            node.get_logger().warning(
                f"no meta-reasoner: nobody publishes on '{proto.TOPIC_STOP}'; planning to the "
                "full running time (start metareasoner_node to stop earlier)")
        return present

    def run(self, worker, state, start, goal, spec: PlannerSpec, cfg: RunConfig, source: str,
            rid: int, feedback=None, leg: str = ""):
        """One episode from ``start`` to ``goal``; the path as an (N, 3) array, or
        PlanFailure."""
        node = self.node
        log = node.get_logger()
        self.count += 1
        ep = Episode(self._base + self.count, cfg.steps, cfg.running_time, time.monotonic())
        info = {"episode_id": ep.id, "source": source, "planner": spec.name,
                "planner_params": " ".join(f"{k}={v}" for k, v in spec.params.items()),
                "steps": cfg.steps, "running_time_s": cfg.running_time,
                "phase1_time_s": cfg.phase1_time, "start": start, "goal": goal,
                "frame_id": node.frame_id, "map_stamp": state.stamp, "map_size": state.size,
                "map_fingerprint": state.fingerprint,
                "instances": node.maps.instances}
        if leg:
            info["leg"] = leg
        ep.metareasoner = self._metareasoner_present()
        self.current = ep
        pub_episode = node._pub_episode.publish
        pub_episode(proto.episode_msg("request", info))
        pub_profile = node._pub_profile.publish
        profile_msg = proto.profile_msg
        first = {"cost": math.nan}

        def on_first_solution(cost):
            ep.t_first = time.monotonic()
            first["cost"] = cost
            info.update(first_cost=float(cost), first_solution_s=ep.t_first - ep.t_request)
            pub_episode(proto.episode_msg("start", info))

        fmt, frame, clock = node._fmt, node.frame_id, node.get_clock()

        def on_sample(step, t, cost):
            ep.last_step = step
            ep.pub_times[step] = time.monotonic()
            pub_profile(profile_msg(ep.id, step, ep.steps, t, cost, first["cost"],
                                    ep.running_time, fmt,
                                    clock.now().to_msg() if fmt == "typed" else None, frame))
            if feedback is not None:
                feedback(step, ep.steps, cost)
            return False

        log.info(f"episode {ep.id} ({source} request {rid}{', ' + leg if leg else ''}): "
                 f"{spec.name} from ({start[0]:.2f}, {start[1]:.2f}, {start[2]:.2f}) to "
                 f"({goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f}), running time "
                 f"{cfg.running_time:g} s, T = {cfg.steps}")
        try:
            res = worker.plan(start, goal, spec, cfg, stop=ep.stop, on_sample=on_sample,
                              on_first_solution=on_first_solution)
        except PlanningError as exc:
            info.update(status="failed", stop_reason=exc.code)
            pub_episode(proto.episode_msg("end", info, DiagnosticStatus.ERROR))
            code = "INVALID_PLANNER" if exc.code.endswith(("PLANNER", "PLANNER_PARAM")) \
                else exc.code
            raise PlanFailure(code, exc.message) from None
        finally:
            ep.done = True
            self.current = None
        for note in res.notes:  # k instances: each one's cost, or how it failed
            (log.error if "failed" in note else log.info)(f"episode {ep.id}: {note}")
        prof = res.profile
        reason = res.stop_reason
        if reason == "metareasoner" and ep.decision_step is None:
            reason = "stopped"
        info.update(status=res.status, stop_reason=reason, decisions=ep.decisions,
                    planning_time_s=res.seconds)
        if ep.decision_step is not None:
            info["decision_step"] = ep.decision_step
        if prof is not None:
            info.update(stop_step=int(prof.stop_step), final_cost=float(prof.final_cost))
            if math.isfinite(ep.t_first) and math.isfinite(res.solve_returned_at):
                info["phase2_time_s"] = max(0.0, res.solve_returned_at - ep.t_first)
        solved = res.status == "solved"
        if solved:
            info["path_length_m"] = conv.path_length(res.path)
            if res.path is not None and len(res.path):
                info["final_cost"] = float(res.cost)
        t_response = time.monotonic()
        level = DiagnosticStatus.OK if solved else DiagnosticStatus.ERROR
        pub_episode(proto.episode_msg("end", info, level))
        if ep.metareasoner and prof is not None and ep.decisions < ep.last_step + 1 - 2 and \
                reason != "metareasoner":
            log.warning(f"episode {ep.id}: the meta-reasoner answered {ep.decisions} of "
                        f"{ep.last_step + 1} steps (did it stop or lag?)")
        self._write_timing(ep, info, t_response)
        if not solved:
            raise self._failure(reason, cfg)
        msg = (f"episode {ep.id}: {res.status}, stop {reason} at step "
               f"{info.get('stop_step')}/{cfg.steps}, cost {info.get('first_cost', math.nan):.2f}"
               f" -> {res.cost:.2f}, path {info['path_length_m']:.1f} m, "
               f"{res.seconds:.3f} s")
        log.info(msg)
        node._diag(source, DiagnosticStatus.OK, msg,
                   {"code": "NONE", "request_id": rid, "episode_id": ep.id, "source": source,
                    "stop_reason": reason, "stop_step": info.get("stop_step"),
                    "cost": res.cost})
        return res.path

    @staticmethod
    def _failure(reason: str, cfg: RunConfig) -> PlanFailure:
        if reason == "phase1_timeout":
            return PlanFailure("TIMEOUT", f"no path found within phase1_time = "
                               f"{cfg.phase1_time:g} s")
        if reason == "no_route":
            return PlanFailure("NO_VALID_PATH", "no path exists: the goal is not connected to "
                               "the start through space the robot fits in")
        if reason == "goal_unreachable":
            return PlanFailure("NO_VALID_PATH", "the path reaches the goal region but the last "
                               "stretch to the exact goal pose collides")
        if reason in _STOPPED:
            return PlanFailure("CANCELED", f"planning was stopped before a first solution "
                               f"({reason})")
        return PlanFailure("NO_VALID_PATH", f"no verified path ({reason})")

    def _write_timing(self, ep: Episode, info: dict, t_response: float) -> None:
        path = self.node.get_parameter("timing_log").value
        if not path or not math.isfinite(ep.t_first):
            return
        dt = ep.running_time / ep.steps
        n = ep.last_step + 1
        record = {
            "episode_id": ep.id, "steps": ep.steps, "running_time": ep.running_time,
            "t_first_monotonic": ep.t_first,
            "published": n, "stop_reason": info.get("stop_reason"),
            "stop_step": info.get("stop_step"), "decision_step": ep.decision_step,
            "lateness_ms": [round((ep.pub_times[i] - (ep.t_first + i * dt)) * 1e3, 4)
                            for i in range(n)],
            "rtt_ms": [None if not math.isfinite(r) else round(r * 1e3, 4) for r in ep.rtt[:n]],
            "stop_to_response_ms": (round((t_response - ep.stop_received_at) * 1e3, 4)
                                    if math.isfinite(ep.stop_received_at) else None),
        }

        def write():
            with open(path, "a", encoding="utf-8") as f:
                f.write(json.dumps(record) + "\n")

        threading.Thread(target=write, daemon=True).start()

    # ------------------------------------------------------------------ decisions
    def on_decision(self, msg) -> None:  # a typed Decision or the arrays layout
        t = time.monotonic()
        log = self.node.get_logger()
        try:
            d = proto.parse_decision(msg)
        except ValueError as exc:
            log.warning(f"ignored a malformed decision: {exc}")
            return
        ep = self.current
        if ep is None or ep.done or d.episode_id != ep.id:
            log.debug(f"ignored a decision for episode {d.episode_id} step {d.step}: not the "
                      "current episode")
            return
        if d.step < 0 or d.step > ep.last_step:
            log.warning(f"ignored a decision for step {d.step} of episode {ep.id}: only steps "
                        f"0..{ep.last_step} have been published")
            return
        if math.isfinite(ep.rtt[d.step]):
            return  # a duplicate: the first decision for a step counts
        ep.rtt[d.step] = t - ep.pub_times[d.step]
        ep.decisions += 1
        if d.stop and not ep.stop.is_set():
            ep.decision_step = d.step
            ep.stop_received_at = t
            ep.stop.stop("metareasoner")
