"""metareasoner_node: answers every profile step of the planner with continue or stop.

Translation only: the episode's context and each sample go to a core
:class:`~metareason_ros.core.policies.base.Policy` (``reset`` once per episode, ``decide`` per
step), the same objects that evaluation replays recorded profiles through. The normaliser
predicts the episode's optimal cost once, when the episode is announced (its ``request`` event,
so usually during phase 1), on the map the planner reads (``map`` or ``map_image``, with the same
parameters: map_input.py), prepared when it arrives.

At start-up the policy and normaliser are loaded (loading.py): a requested model file that is
missing, corrupt or of another format version ends the process at once (exit 2) with a message
naming the file and the problem; where no trained model can be used yet the built-in stand-ins
run and the log says so. Parameter changes (policy, w, ...) are checked when they are set and
take effect at the next episode.
"""
from __future__ import annotations

import collections
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import FloatingPointRange, IntegerRange
from rcl_interfaces.msg import SetParametersResult
from rclpy.logging import LoggingSeverity
from rclpy.lifecycle import TransitionCallbackReturn

from metareason_ros.core import defaults
from metareason_ros.core.normalise.normalisers import StraightLine
from metareason_ros.core.policies.base import EpisodeContext
from metareason_ros.core.planning.profile import quality, utility
from metareason_ros.nodes import protocol as proto
from metareason_ros.nodes._managed import ManagedNode
from metareason_ros.nodes._runner import StartupError, destroy_all, run
from metareason_ros.core.policies.builtin import BUILTIN_POLICIES, FractionPolicy
from metareason_ros.core.normalise.named import names as normaliser_names
from metareason_ros.nodes.map_input import (MAP_PARAMETERS, map_qos, robot_from_values,
                                            validate_map_values)
from metareason_ros.core.models import (AUTO_POLICIES, Loaded, ModelLoadError,
                                        budget_model_dir, budget_note, default_model_dir,
                                        instances_model_chain, load_normaliser, load_policy,
                                        load_policy_from_sets, prepare_normaliser)

NODE_NAME = "metareasoner_node"
# Parameters whose change reloads the policy / normaliser (checked at once, used next episode).
POLICY_PARAMS = ("policy", "w", "model_dir", "model_file", "planner", "stop_fraction")
NORMALISER_PARAMS = ("normaliser", "model_dir")

PARAMETERS = {
    "policy": ("auto", "stopping policy: a trained method (dos, model_based, mlp, rnn, "
               "best_fixed_time, fixed_time, ...; needs model_dir/policies/<planner>/"
               "<method>.npz), auto (the first of " + ", ".join(AUTO_POLICIES) + " with a "
               "file, else fraction), or the built-ins fraction / none", {}),
    "w": (defaults.W, "utility trade-off w in U = w q - (1 - w) t",
          {"floating_point_range": [FloatingPointRange(from_value=0.0, to_value=1.0)],
           "additional_constraints": "strictly between 0 and 1 for a trained policy (the "
                                     "built-ins fraction and none also take 0 and 1)"}),
    "model_dir": ("", "directory of trained model files (default: the package's installed "
                  "share/metareason_ros/models)", {}),
    "model_file": ("", "a policy model file to load and check (optional; default: found in "
                   "model_dir by the loader)", {}),
    "planner": (defaults.PLANNER, "planner whose models are loaded at start-up (an episode of another "
                "planner loads that planner's model)", {}),
    "normaliser": ("auto", "optimal-cost predictor: " + ", ".join(normaliser_names()) + " (cnn "
                   "needs model_dir/normaliser/cnn.pt), or auto (cnn if present, else "
                   "geodesic)", {}),
    "levels": (30, "quality levels Q (q is floored to multiples of 1/Q)",
               {"integer_range": [IntegerRange(from_value=1, to_value=10000, step=1)]}),
    "stop_fraction": (0.3, "the built-in 'fraction' policy stops at this share of the running "
                      "time", {"floating_point_range": [FloatingPointRange(from_value=0.0,
                                                                           to_value=1.0)]}),
    **MAP_PARAMETERS,  # the planner's map input: the normaliser reads the same map
}


@dataclass
class Episode:
    """What the node knows of one episode: filled from the planner's ``metareason/episode``
    events (request, start) and updated per profile step; the node holds the current one."""

    id: int
    info: dict
    predicted: float = math.nan
    normaliser_note: str = ""
    first_cost: float = math.nan
    steps: int = 0
    ready: bool = False  # reset with the first cost: decisions can be made
    last_step: int = -1
    stopped: bool = False
    stop_step: int | None = None
    pending: list = field(default_factory=list)  # samples that came before the first cost
    policy: object = None
    policy_name: str = ""
    policy_loaded: object = None
    w: float = defaults.W
    levels: int = 30


class MetareasonerNode(ManagedNode):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, PARAMETERS, **kwargs)
        v = self._values()
        reason = validate_map_values(v)
        if reason:
            raise StartupError(f"invalid parameter: {reason}")
        self._robot = robot_from_values(v)
        self._fmt = proto.resolve_format(v["message_format"])
        self._active = False
        self._configured = False
        self._config = v
        self._pending_config = None
        self._workspace = None
        self._map_stamp = math.nan
        self._map_fingerprint: str | None = None  # of self._workspace
        self._current: Episode | None = None
        self._finished = collections.OrderedDict()  # episode ids that ended (bounded)
        self._orphans = collections.OrderedDict()  # samples of episodes not announced yet
        self._decisions = 0
        self._start_lifecycle()

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state) -> TransitionCallbackReturn:
        """Load the policy and the normaliser (a broken model file fails the transition) and
        subscribe to the map and the episodes; decisions wait for activate."""
        self._warn_unused_parameters()
        v = self._values()
        try:
            self._policy = self._make_policy(v)
            self._normaliser = self._make_normaliser(v)
        except (ModelLoadError, ValueError) as exc:
            return self._configure_failed(str(exc))
        if "torch" in sys.modules:
            # One small inference per episode or step: a second intra-op thread only contends
            # with the planner for the cores (measured: CNN 55-77 ms per episode with torch's
            # default threads beside a planner, against ~9 ms with one).
            sys.modules["torch"].set_num_threads(1)
        self._policy_cache = {self._policy_key(v): self._policy}
        self._config = v
        if not self._configured:
            self.add_on_set_parameters_callback(self._on_set_parameters)
        self._configured = True
        self._pub_stop = self.create_publisher(proto.decision_type(self._fmt), proto.TOPIC_STOP,
                                               proto.STOP_QOS)
        self._entities = [
            (self.destroy_publisher, self._pub_stop), *self._map_subscriptions(map_qos(v)),
            (self.destroy_subscription, self.create_subscription(
                DiagnosticStatus, proto.TOPIC_EPISODE, self._on_episode, proto.EPISODE_QOS)),
            (self.destroy_subscription, self.create_subscription(
                proto.profile_type(self._fmt), proto.TOPIC_PROFILE, self._on_profile,
                proto.PROFILE_QOS)),
        ]
        for loaded in (self._policy, self._normaliser):
            if loaded.fallback:
                self.get_logger().warning(loaded.note)
            elif loaded.note:
                self.get_logger().info(loaded.note)
        self._warn_once(self._policy)
        self._diag_config()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self._active = True
        v = self._config
        self.get_logger().info(
            f"ready: policy {self._policy.name!r}, normaliser {self._normaliser.name!r}, "
            f"w {v['w']:g}, Q {v['levels']}")
        self._bond_start()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self._active = False  # the planner then runs its episodes to the full time
        self._bond_stop()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._active = False
        self._entities = destroy_all(self._entities)
        self._current = None
        return TransitionCallbackReturn.SUCCESS

    def _diag_state(self) -> None:
        """Every second: the lifecycle state and what it runs, under the node's name."""
        state = self._state_label(self._active)
        values = {"state": state, "decisions": self._decisions}
        if self._entities:
            values.update(policy=self._policy.name, normaliser=self._normaliser.name)
        self._diag("state", DiagnosticStatus.OK if self._active else DiagnosticStatus.WARN,
                   state, values)

    # ------------------------------------------------------------------ configuration
    def _values(self, overrides=None) -> dict:
        out = super()._values(overrides)
        out["model_dir"] = out["model_dir"] or default_model_dir()
        return out

    @staticmethod
    def _policy_key(v: dict, planner: str | None = None):
        return tuple(v[k] for k in POLICY_PARAMS) + (planner or v["planner"],)

    def _make_policy(self, v: dict, planner: str | None = None):
        return load_policy(v["policy"], planner=planner or v["planner"], w=float(v["w"]),
                           model_dir=v["model_dir"], model_file=v["model_file"],
                           fraction=float(v["stop_fraction"]))

    def _make_normaliser(self, v: dict):
        loaded = load_normaliser(v["normaliser"], model_dir=v["model_dir"], robot=self._robot)
        prepare_normaliser(loaded.obj, getattr(self, "_workspace", None))
        return loaded

    def _config_values(self) -> dict:
        c = self._config
        return {"policy": self._policy.name, "policy_requested": c["policy"],
                "policy_note": self._policy.note, "policy_warning": self._policy.warning,
                "normaliser": self._normaliser.name,
                "normaliser_requested": c["normaliser"], "normaliser_note": self._normaliser.note,
                "w": c["w"], "levels": c["levels"], "model_dir": c["model_dir"],
                "planner": c["planner"], "footprint": self._robot.flat()}

    def _on_set_parameters(self, params) -> SetParametersResult:
        names = {p.name for p in params}
        v = self._values(params)
        reason = validate_map_values(v)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        pending = dict(self._pending_config or {})
        try:
            if names & set(POLICY_PARAMS):
                pending["policy"] = self._make_policy(v)
            if names & set(NORMALISER_PARAMS):
                pending["normaliser"] = self._make_normaliser(v)
        except (ModelLoadError, ValueError) as exc:
            self.get_logger().warning(f"parameter change rejected: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        pending["config"] = v
        self._pending_config = pending
        self.get_logger().info(f"parameters {sorted(names)} changed: in effect from the next "
                               "episode")
        return SetParametersResult(successful=True)

    def _apply_pending(self) -> None:
        p, self._pending_config = self._pending_config, None
        if not p:
            return
        self._config = p["config"]
        if "policy" in p:
            self._policy = p["policy"]
            self._policy_cache = {self._policy_key(self._config): self._policy}
        if "normaliser" in p:
            self._normaliser = p["normaliser"]
        for loaded in (p.get("policy"), p.get("normaliser")):
            if loaded is not None and loaded.note:
                (self.get_logger().warning if loaded.fallback else self.get_logger().info)(
                    loaded.note)
        self._diag_config()

    def _policy_for(self, planner: str, running_time: float = 0.0, instances: int = 1):
        """The loaded policy for this episode's planner and budget: the model set for its
        running time under ``<model_dir>/budgets/<b>s`` when there is one, else for an episode
        of k > 1 planner instances the set for k (or the largest k' < k) under
        ``<model_dir>/instances/<k>`` (and no ``model_file`` pins the policy), else the
        model_dir's own; the start-up one if none loads."""
        base = self._planner_policy(planner)
        v = self._config
        pinned = v["model_file"] or v["policy"] in BUILTIN_POLICIES
        budget_dir = None if pinned else budget_model_dir(v["model_dir"], running_time)
        note_of = f"the {running_time:g} s models ({budget_dir})"
        if budget_dir is None and not pinned and instances > 1:
            return self._instances_policy(planner, instances, base)
        if budget_dir is None:
            return base
        key = self._policy_key(v, planner) + (budget_dir,)
        if key not in self._policy_cache:
            try:
                loaded = self._make_policy({**v, "model_dir": budget_dir}, planner)
            except (ModelLoadError, ValueError) as exc:
                self.get_logger().warning(f"models for {running_time:g} s ({budget_dir}): "
                                          f"{exc}; using {base.name} from {v['model_dir']}")
                loaded = base
            if loaded.fallback:  # auto found no trained file there: the model_dir's own
                loaded = base
            elif loaded is not base:
                note = note_of
                loaded = Loaded(loaded.obj, loaded.name,
                                f"{note}; {loaded.note}" if loaded.note else note,
                                warning=loaded.warning)
            self._policy_cache[key] = loaded
        return self._policy_cache[key]

    def _instances_policy(self, planner: str, k: int, base):
        """The policy of an episode of k planner instances: per (planner, method) the nearest
        model set of ``<model_dir>/instances/<k'>`` (k' <= k) down to the single-run set
        (models.load_policy_from_sets); logged once per (planner, k), naming the file."""
        v = self._config
        key = self._policy_key(v, planner or v["planner"]) + ("instances", int(k))
        if key not in self._policy_cache:
            sets = [(f"the models for {j} instances" + (
                "" if j == k else f" (the nearest set below {k} with this file)") if j > 1
                else "the single-run models", d)
                    for j, d in instances_model_chain(v["model_dir"], int(k))]
            try:
                loaded = load_policy_from_sets(v["policy"], planner=planner or v["planner"],
                                               w=float(v["w"]), sets=sets,
                                               fraction=float(v["stop_fraction"]))
            except (ModelLoadError, ValueError) as exc:
                self.get_logger().warning(f"models for {k} instances: {exc}; using "
                                          f"{base.name} from {v['model_dir']}")
                loaded = base
            self.get_logger().info(f"{k} instances, planner {planner or v['planner']}: policy "
                                   f"{loaded.name} ({loaded.note or 'as configured'})")
            self._policy_cache[key] = loaded
        return self._policy_cache[key]

    def _planner_policy(self, planner: str):
        """The loaded policy for this episode's planner (the start-up one if it cannot load)."""
        if not planner or planner == self._config["planner"]:
            return self._policy
        key = self._policy_key(self._config, planner)
        if key not in self._policy_cache:
            try:
                self._policy_cache[key] = self._make_policy(self._config, planner)
            except (ModelLoadError, ValueError) as exc:
                self.get_logger().warning(f"no policy for planner {planner}: {exc}; using "
                                          f"the one for {self._config['planner']}")
                self._policy_cache[key] = self._policy
        return self._policy_cache[key]

    def _warn_once(self, loaded) -> str:
        """The loaded policy's warning (its manifest records a held-out cell below fixed time
        at this w: loading.below_fixed_time_warning), logged the first time it is seen."""
        text = getattr(loaded, "warning", "")
        said = self.__dict__.setdefault("_warnings_said", set())
        if text and text not in said:
            said.add(text)
            self.get_logger().warning(text)
        return text

    # ------------------------------------------------------------------ diagnostics
    def _diag_config(self) -> None:
        """What runs now; WARN while a built-in stand-in runs instead of a trained model."""
        self._diag("config", DiagnosticStatus.WARN if self._policy.fallback
                   or self._policy.warning or self._normaliser.fallback else DiagnosticStatus.OK,
                   f"policy {self._policy.name}, normaliser {self._normaliser.name}",
                   self._config_values())

    # ------------------------------------------------------------------ map
    def _map_rejected(self, reason: str, stamp: float, source: str) -> None:
        self._workspace, self._map_stamp, self._map_fingerprint = None, stamp, None
        self.get_logger().warning(f"map rejected ({reason}); the normaliser works without a "
                                  "map until a valid one arrives")
        self._diag("map", DiagnosticStatus.WARN, f"INVALID_MAP: {reason}", {"stamp": stamp})

    def _map_received(self, ws, stamp: float, source: str) -> None:
        old = self._workspace
        if old is not None and old.fingerprint() == ws.fingerprint():
            self._map_stamp = stamp  # same obstacles (a costmap republished): nothing to redo
            self._diag("map", DiagnosticStatus.OK, f"received {ws.width}x{ws.height}@"
                       f"{ws.resolution:g} from {source} (unchanged)", {"stamp": repr(stamp)})
            return
        t0 = time.monotonic()
        self._workspace, self._map_stamp, self._map_fingerprint = ws, stamp, ws.fingerprint()
        prepare_normaliser(self._normaliser.obj, ws)
        self.get_logger().info(f"map received: {ws.width} x {ws.height} cells of "
                               f"{ws.resolution:g} m (normaliser prepared in "
                               f"{time.monotonic() - t0:.3f} s)")
        self._diag("map", DiagnosticStatus.OK, f"received {ws.width}x{ws.height}@"
                   f"{ws.resolution:g} from {source}", {"stamp": repr(stamp)})

    # ------------------------------------------------------------------ episodes
    def _finish(self, eid: int) -> None:
        self._finished[eid] = True
        while len(self._finished) > 200:
            self._finished.popitem(last=False)
        self._orphans.pop(eid, None)

    def _on_episode(self, msg: DiagnosticStatus) -> None:
        try:
            info = proto.parse_episode(msg)
        except ValueError as exc:
            self.get_logger().warning(f"ignored an episode message: {exc}")
            return
        eid, event = info["episode_id"], info["event"]
        if eid in self._finished:
            return
        cur = self._current
        if event == "end":
            if cur is not None and cur.id == eid:
                self._current = None
                self.get_logger().info(
                    f"episode {eid} ended: {info.get('stop_reason')} at step "
                    f"{info.get('stop_step')} (decided {cur.stop_step}), final cost "
                    f"{info.get('final_cost', math.nan):.2f}")
            self._finish(eid)
            return
        if cur is None or cur.id != eid:
            if cur is not None:  # the planner moved on without an "end" we saw
                self._finish(cur.id)
            cur = self._begin(eid, info)
        if event == "start" and not cur.ready:
            self._start(cur, info)

    def _begin(self, eid: int, info: dict) -> Episode:
        self._apply_pending()
        cfg = self._config
        ep = Episode(eid, info, w=float(cfg["w"]), levels=int(cfg["levels"]))
        running_time = float(info.get("running_time_s") or 0.0)
        instances = info.get("instances")
        ep.policy_loaded = self._policy_for(info.get("planner", ""), running_time,
                                            instances if isinstance(instances, int) else 1)
        ep.policy = ep.policy_loaded.obj
        ep.policy_name = ep.policy_loaded.name
        warning = self._warn_once(ep.policy_loaded)
        start, goal = info.get("start"), info.get("goal")
        t0 = time.monotonic()
        ep.normaliser_note = self._normaliser.name
        if start and goal and len(start) == 3 and len(goal) == 3:
            if self._workspace is None:  # every map-based normaliser needs the map
                ep.predicted = StraightLine().predict(None, start, goal)
                ep.normaliser_note = "straight_line (no map received)"
            else:
                try:
                    ep.predicted = float(self._normaliser.obj.predict(self._workspace, start,
                                                                      goal))
                except Exception as exc:  # noqa: BLE001 - a normaliser failure must not stop us
                    self.get_logger().error(f"normaliser {self._normaliser.name} failed: {exc}; "
                                            "using the straight line")
                    ep.predicted = StraightLine().predict(None, start, goal)
                    ep.normaliser_note = f"straight_line ({self._normaliser.name} failed)"
        mismatch = None if self._workspace is None else proto.map_mismatch(
            info, self._map_fingerprint, self._map_stamp)
        if mismatch:
            ep.normaliser_note += f" [{mismatch}]"
            self.get_logger().warning(f"episode {eid}: {mismatch}")
        self._current = ep
        budget = budget_note(ep.policy, running_time, cfg["model_dir"])
        if budget:
            self.get_logger().warning(f"episode {eid}: policy {ep.policy_name} {budget}")
        self.get_logger().info(
            f"episode {eid}: policy {ep.policy_name}, w {ep.w:g}, predicted optimum "
            f"{ep.predicted:.2f} ({ep.normaliser_note}, {1e3 * (time.monotonic() - t0):.1f} ms)")
        self._diag("episode", DiagnosticStatus.OK, f"episode {eid}",
                   {"episode_id": eid, "policy": ep.policy_name, "w": ep.w,
                    "normaliser": self._normaliser.name, "normaliser_method": ep.normaliser_note,
                    "predicted_optimum": ep.predicted, "policy_warning": warning,
                    "policy_note": "; ".join(n for n in (ep.policy_loaded.note, budget) if n)})
        for s in self._orphans.pop(eid, []):
            ep.pending.append(s)
        return ep

    def _start(self, ep: Episode, info: dict) -> None:
        ep.first_cost = float(info.get("first_cost", math.nan))
        ep.steps = int(info.get("steps") or 0)
        if not (math.isfinite(ep.first_cost) and ep.steps > 0):
            self.get_logger().warning(f"episode {ep.id}: start without first_cost/steps")
            return
        if not math.isfinite(ep.predicted):
            ep.predicted = ep.first_cost  # nothing better: q stays 1 (stop policies decide)
        ctx = EpisodeContext(w=ep.w, predicted_optimum=ep.predicted, first_cost=ep.first_cost,
                             steps=ep.steps, levels=ep.levels,
                             running_time=float(info.get("running_time_s", 0.0)) or 1.0)
        try:
            ep.policy.reset(ctx)
        except ValueError as exc:  # e.g. a model trained for another T or Q than this episode's
            fraction = float(self.get_parameter("stop_fraction").value)
            self.get_logger().error(
                f"episode {ep.id}: policy {ep.policy_name} cannot serve this episode ({exc}); "
                f"using the built-in 'fraction' policy (stop at {fraction:g} of the running "
                "time) for it")
            self._diag("episode", DiagnosticStatus.WARN, f"episode {ep.id}: policy fallback",
                       {"episode_id": ep.id, "policy": ep.policy_name, "problem": str(exc)})
            ep.policy = FractionPolicy(fraction)
            ep.policy_name = "fraction"
            ep.policy.reset(ctx)
        ep.ready = True
        pending, ep.pending = ep.pending, []
        for s in sorted(pending, key=lambda s: s.step):
            self._decide(ep, s)

    # ------------------------------------------------------------------ decisions
    def _on_profile(self, msg) -> None:
        if not self._active:
            return
        try:
            s = proto.parse_profile(msg)
        except ValueError as exc:
            self.get_logger().warning(f"ignored a profile message: {exc}")
            return
        ep = self._current
        if ep is not None and ep.id == s.episode_id:
            if ep.ready:
                self._decide(ep, s)
            else:
                ep.pending.append(s)
            return
        if s.episode_id in self._finished:
            return
        # A sample may overtake its episode's announcement (different topics): keep it.
        self._orphans.setdefault(s.episode_id, []).append(s)
        while len(self._orphans) > 4:
            self._orphans.popitem(last=False)

    def _decide(self, ep: Episode, s: proto.ProfileSample) -> None:
        if s.step <= ep.last_step:
            return  # a duplicate or out-of-order sample
        ep.last_step = s.step
        if ep.stopped:
            stop = True
        else:
            try:
                stop = bool(ep.policy.decide(s.step, s.cost))
            except Exception as exc:  # noqa: BLE001 - keep answering; the planner runs on
                self.get_logger().error(f"policy {ep.policy_name} failed at step {s.step}: "
                                        f"{exc}; answering continue")
                stop = False
        q = float(quality(np.array([s.cost]), ep.first_cost, ep.predicted, ep.levels)[0])
        u = float(utility(q, s.step / ep.steps, ep.w))
        self._pub_stop.publish(proto.decision_msg(
            ep.id, s.step, stop, q, u, ep.predicted, self._fmt,
            self.get_clock().now().to_msg() if self._fmt == "typed" else None,
            self._config["frame_id"]))
        self._decisions += 1
        if self.get_logger().is_enabled_for(LoggingSeverity.DEBUG):
            self.get_logger().debug(f"episode {ep.id} step {s.step}/{ep.steps}: cost "
                                    f"{s.cost:.3f} q {q:.3f} U {u:.3f} -> "
                                    f"{'stop' if stop else 'continue'}")
        if stop and not ep.stopped:
            ep.stopped, ep.stop_step = True, s.step
            self.get_logger().info(f"episode {ep.id}: stop at step {s.step}/{ep.steps} "
                                   f"(q {q:.3f}, U {u:.3f}, policy {ep.policy_name})")

    def before_exit(self) -> None:
        """SIGINT/SIGTERM: nothing to stop (decisions are answered as profiles arrive)."""
        self._active = False


def main(args=None) -> int:
    return run(MetareasonerNode, args, num_threads=1, prog=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
