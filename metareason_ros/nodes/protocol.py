"""The meta-reasoning topics: names, QoS and the layout of their (standard) messages.

Both nodes, the demo, the benchmark and the tests use these helpers, so the layout lives once.
No ROS context is needed to build or parse the messages.

``metareason/profile``  std_msgs/Float64MultiArray, one message per decision step:
    data = [episode_id, step, steps, time_s, cost, first_cost, running_time_s]
    (``layout.dim[0].label`` spells the field names). ``time_s`` is the real (steady-clock) time
    since the first solution at which the step was sampled, ``cost`` the best path cost then
    (OMPL SE(2) length: metres + 0.5 x radians turned).
``metareason/stop``     std_msgs/Float64MultiArray, one decision per profile step:
    data = [episode_id, step, stop, q, utility, predicted_optimum]; stop is 1.0 (stop) or 0.0
    (continue); q the normalised quality the policy saw (floored to 1/Q), utility
    U = w q - (1 - w) step / steps.
``metareason/episode``  diagnostic_msgs/DiagnosticStatus, name ``metareason/episode``, message
    = the event (``request``, ``start`` = phase 2 begins at the first solution, ``end``), values
    = key/value strings, cumulative (each event repeats what the earlier ones said); see
    EPISODE_KEYS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
import uuid

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

TOPIC_MAP = "map"
TOPIC_MAP_IMAGE = "map_image"
# patches of the map (map_msgs/OccupancyGridUpdate), Nav2's <costmap>_updates; remap it with map
TOPIC_MAP_UPDATES = "map_updates"
TOPIC_PROFILE = "metareason/profile"
TOPIC_STOP = "metareason/stop"
TOPIC_EPISODE = "metareason/episode"
TOPIC_PLAN = "metareason/plan"  # not Nav2's "plan": both may run in one namespace
TOPIC_GOAL = "metareason/goal_pose"  # not RViz's "goal_pose" (remap it for standalone use)
TOPIC_INITIAL_POSE = "initialpose"
TOPIC_DIAGNOSTICS = "/diagnostics"  # absolute, as diagnostic_updater: aggregators read it
SERVICE_MAKE_PLAN = "make_plan"
ACTION_COMPUTE_PATH = "metareason/compute_path_to_pose"  # not Nav2's compute_path_to_pose
ACTION_COMPUTE_THROUGH = "metareason/compute_path_through_poses"
SERVICE_IS_PATH_VALID = "metareason/is_path_valid"
# planner_server mode: Nav2's own names (the node runs as planner_server)
NAV2_ACTION_COMPUTE_PATH = "compute_path_to_pose"
NAV2_ACTION_COMPUTE_THROUGH = "compute_path_through_poses"
NAV2_SERVICE_IS_PATH_VALID = "is_path_valid"

PROFILE_FIELDS = ("episode_id", "step", "steps", "time_s", "cost", "first_cost",
                  "running_time_s")
DECISION_FIELDS = ("episode_id", "step", "stop", "q", "utility", "predicted_optimum")
EPISODE_NAME = "metareason/episode"
EPISODE_EVENTS = ("request", "start", "end")
EPISODE_KEYS = (
    "episode_id", "event", "source", "planner", "planner_params", "steps", "running_time_s",
    "phase1_time_s", "start", "goal", "frame_id", "map_stamp", "map_size",
    "map_fingerprint",  # Workspace.fingerprint of the map planned on (same obstacles, same hash)
    "leg",  # "i/n" for leg i of a path through n poses
    "instances",  # planner instances on the request (the profile is their best cost)
    "first_cost", "first_solution_s",  # from "start" on
    "status", "stop_reason", "stop_step", "decision_step", "final_cost", "phase2_time_s",
    "planning_time_s", "path_length_m", "decisions",  # "end" only
)


def _qos(depth: int, transient_local: bool) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                    else DurabilityPolicy.VOLATILE))


MAP_QOS = _qos(1, True)  # map_server's latched map
MAP_QOS_VOLATILE = _qos(1, False)
# costmap patches: each covers only what changed since the last, so none may be dropped while a
# map is being converted (depth 10; Nav2 publishes them reliable and transient local)
MAP_UPDATES_QOS = _qos(10, True)
MAP_UPDATES_QOS_VOLATILE = _qos(10, False)  # a costmap publisher (map_subscribe_transient_local false)
PLAN_QOS = _qos(1, True)  # the last plan, for RViz joining late
EPISODE_QOS = _qos(10, True)  # a meta-reasoner started mid-episode still learns the episode
DIAGNOSTICS_QOS = _qos(20, True)  # compatible with volatile subscribers (aggregators, echo)
PROFILE_QOS = _qos(500, False)  # a slow subscriber queues steps instead of losing them
STOP_QOS = _qos(100, False)
GOAL_QOS = _qos(5, False)


# --------------------------------------------------------------------------- arrays
def _array(fields, values) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=",".join(fields), size=len(fields),
                                          stride=len(fields))]
    msg.data = [float(v) for v in values]
    return msg


def _unpack(msg: Float64MultiArray, fields, what: str):
    data = list(msg.data)
    if len(data) < len(fields):
        raise ValueError(f"{what}: expected {len(fields)} values ({', '.join(fields)}), "
                         f"got {len(data)}")
    return data


@dataclass(frozen=True)
class ProfileSample:
    episode_id: int
    step: int
    steps: int
    time_s: float
    cost: float
    first_cost: float
    running_time_s: float


@dataclass(frozen=True)
class Decision:
    episode_id: int
    step: int
    stop: bool
    q: float = math.nan
    utility: float = math.nan
    predicted_optimum: float = math.nan


# --------------------------------------------------------------------------- typed messages
MESSAGE_FORMATS = ("auto", "typed", "arrays")


def typed_messages():
    """The (Profile, Decision) message classes of metareason_msgs, or None where the interface
    package was not built (no C compiler at set-up): the arrays are used then."""
    try:
        # optional: built by scripts/build_msgs.py; else the array messages
        from metareason_msgs.msg import Decision as DecisionMsg
        from metareason_msgs.msg import Profile as ProfileMsg  # optional: as above
    except ImportError:
        return None
    return ProfileMsg, DecisionMsg


def resolve_format(fmt: str) -> str:
    """``typed`` or ``arrays`` for the ``message_format`` parameter; ValueError naming it when
    typed messages are asked for and not built."""
    if fmt not in MESSAGE_FORMATS:
        raise ValueError(f"message_format: must be one of {', '.join(MESSAGE_FORMATS)}, got "
                         f"{fmt!r}")
    if fmt == "arrays":
        return fmt
    if typed_messages() is None:
        if fmt == "typed":
            raise ValueError("message_format: typed needs the metareason_msgs interfaces, "
                             "which are not built here (bash scripts/dev.sh builds them; it "
                             "needs a C++ compiler: apt install g++), or use arrays")
        return "arrays"
    return "typed"


def profile_type(fmt: str):
    return typed_messages()[0] if fmt == "typed" else Float64MultiArray


def decision_type(fmt: str):
    return typed_messages()[1] if fmt == "typed" else Float64MultiArray


def episode_uuid(episode_id: int) -> bytes:
    """A UUID for an episode id, the same in every process (uuid5 of the id)."""
    return uuid.uuid5(uuid.NAMESPACE_OID, f"metareason_ros.episode.{int(episode_id)}").bytes


def _typed(cls, stamp, frame_id: str, episode_id: int, **fields):
    msg = cls()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.episode_uuid.uuid = list(episode_uuid(episode_id))
    msg.episode_id = int(episode_id)
    for k, v in fields.items():
        setattr(msg, k, v)
    return msg


def profile_msg(episode_id: int, step: int, steps: int, time_s: float, cost: float,
                first_cost: float, running_time_s: float, fmt: str = "arrays", stamp=None,
                frame_id: str = "map"):
    if fmt == "typed":
        return _typed(typed_messages()[0], stamp, frame_id, episode_id, step=int(step),
                      steps=int(steps), time_s=float(time_s), cost=float(cost),
                      first_cost=float(first_cost), running_time_s=float(running_time_s))
    return _array(PROFILE_FIELDS, (episode_id, step, steps, time_s, cost, first_cost,
                                   running_time_s))


def parse_profile(msg) -> ProfileSample:
    if not isinstance(msg, Float64MultiArray):
        return ProfileSample(int(msg.episode_id), int(msg.step), int(msg.steps),
                             float(msg.time_s), float(msg.cost), float(msg.first_cost),
                             float(msg.running_time_s))
    d = _unpack(msg, PROFILE_FIELDS, "profile sample")
    if not all(math.isfinite(v) for v in d[:3]):
        raise ValueError("profile sample: episode_id, step and steps must be finite")
    return ProfileSample(int(d[0]), int(d[1]), int(d[2]), d[3], d[4], d[5], d[6])


def decision_msg(episode_id: int, step: int, stop: bool, q: float = math.nan,
                 utility: float = math.nan, predicted_optimum: float = math.nan,
                 fmt: str = "arrays", stamp=None, frame_id: str = "map"):
    if fmt == "typed":
        return _typed(typed_messages()[1], stamp, frame_id, episode_id, step=int(step),
                      stop=bool(stop), q=float(q), utility=float(utility),
                      predicted_optimum=float(predicted_optimum))
    return _array(DECISION_FIELDS, (episode_id, step, 1.0 if stop else 0.0, q, utility,
                                    predicted_optimum))


def parse_decision(msg) -> Decision:
    if not isinstance(msg, Float64MultiArray):
        return Decision(int(msg.episode_id), int(msg.step), bool(msg.stop), float(msg.q),
                        float(msg.utility), float(msg.predicted_optimum))
    d = _unpack(msg, DECISION_FIELDS, "decision")
    if not all(math.isfinite(v) for v in d[:3]):
        raise ValueError("decision: episode_id, step and stop must be finite")
    return Decision(int(d[0]), int(d[1]), d[2] >= 0.5, d[3], d[4], d[5])


# --------------------------------------------------------------------------- episode
def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else repr(v))
    if isinstance(v, (tuple, list)):
        return " ".join(_fmt(float(x)) for x in v)
    return str(v)


def episode_msg(event: str, info: dict, level: int | None = None) -> DiagnosticStatus:
    """A DiagnosticStatus for an episode event; ``info`` maps EPISODE_KEYS to values."""
    if event not in EPISODE_EVENTS:
        raise ValueError(f"event must be one of {EPISODE_EVENTS}, got {event!r}")
    msg = DiagnosticStatus()
    msg.name = EPISODE_NAME
    msg.message = event
    msg.hardware_id = "metareason_ros"
    msg.level = DiagnosticStatus.OK if level is None else level
    items = dict(info)
    items["event"] = event
    msg.values = [KeyValue(key=k, value=_fmt(items[k])) for k in EPISODE_KEYS if k in items
                  and items[k] is not None]
    return msg


def parse_episode(msg: DiagnosticStatus) -> dict:
    """Back to a dict with numbers and (x, y, yaw) tuples where the key holds them."""
    if msg.name != EPISODE_NAME:
        raise ValueError(f"episode: status name is {msg.name!r}, expected {EPISODE_NAME!r}")
    raw = {kv.key: kv.value for kv in msg.values}
    out: dict = {"event": msg.message}
    for k, v in raw.items():
        if k in ("episode_id", "steps", "stop_step", "decision_step", "decisions", "instances"):
            try:
                out[k] = int(v)
            except ValueError:
                out[k] = None
        elif k in ("start", "goal"):
            try:
                out[k] = tuple(float(x) for x in v.split())
            except ValueError:
                out[k] = None
        elif k in ("running_time_s", "phase1_time_s", "first_cost", "first_solution_s",
                   "final_cost", "phase2_time_s", "planning_time_s", "path_length_m",
                   "map_stamp"):
            try:
                out[k] = float(v)
            except ValueError:
                out[k] = math.nan
        elif k != "event":
            out[k] = v
    if "episode_id" not in out or out["episode_id"] is None:
        raise ValueError("episode: no episode_id")
    return out


def map_mismatch(info: dict, fingerprint: str | None, stamp: float) -> str | None:
    """Why the planner's map of an episode is not the map held here, or None when it is.

    Obstacles decide, not stamps: a costmap republished at 1 Hz reaches the two nodes at
    different moments, so equal obstacles under different stamps are the same map. When either
    side has no fingerprint (a planner that sends none) the stamps are compared."""
    theirs = info.get("map_fingerprint")
    if theirs and fingerprint:
        if theirs == fingerprint:
            return None
        return (f"planner's map (fingerprint {theirs}, stamp {info.get('map_stamp')}) has other "
                f"obstacles than this node's (fingerprint {fingerprint}, stamp {stamp})")
    theirs_stamp = info.get("map_stamp", math.nan)
    if isinstance(theirs_stamp, float) and math.isfinite(theirs_stamp) and theirs_stamp != stamp:
        return f"planner's map (stamp {theirs_stamp}) is not the one this node holds (stamp {stamp})"
    return None
