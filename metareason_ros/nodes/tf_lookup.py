"""The robot's pose and other frames' poses from TF, in the plane, for planner_node.

Nav2's planner server takes the start from TF (``global_frame`` -> ``robot_base_frame`` within
``transform_tolerance``) and moves poses given in other frames into ``global_frame``. This module
does the lookups that needs, and nothing more:

- with ``tf2_ros`` (an apt/colcon ROS): ``tf2_ros.Buffer`` + ``TransformListener`` do the lookup
  (tf2 composes the chain in 3D; the result is projected to the plane);
- without it (the PyPI venv, where ``tf2_msgs`` is built from its definition by
  scripts/build_msgs.py): ``/tf`` and ``/tf_static`` are subscribed with tf2_ros's listener QoS
  and the latest transform of each child frame is kept; a lookup composes the chain of those
  latest transforms through the frames' common ancestor (``TransformTree``).

Nav2's semantics (nav2_util getCurrentPose, tf2's Buffer::transform): the robot's pose is the
latest transform (time 0), whatever its age, and a lookup waits up to ``transform_tolerance``
for a transform to exist; a pose with a stamp is transformed at that stamp where tf2_ros is
available (tf2 interpolates between its buffered transforms), else with the latest. In the
plane: x, y and the yaw of each rotation quaternion; roll, pitch and z are ignored (a tilted
frame composes as if it were level).
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import rclpy.duration
import rclpy.time
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

Pose2D = tuple[float, float, float]  # x, y, yaw (radians)
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
TF_DEPTH = 100  # tf2_ros's listener depth on both topics


class TransformUnavailable(Exception):
    """No usable transform between two frames; the message names both and says why."""


def yaw_of(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw (rotation about z) of a quaternion; roll and pitch are dropped."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def compose(a: Pose2D, b: Pose2D) -> Pose2D:
    """a then b: the pose b, given in frame a, expressed in a's parent."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1],
            math.remainder(a[2] + b[2], math.tau))


def invert(a: Pose2D) -> Pose2D:
    """The inverse transform: compose(a, invert(a)) is the identity."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], math.remainder(-a[2], math.tau))


@dataclass(frozen=True)
class Transform2D:
    """One edge of the frame tree: the pose of `child`'s origin in `parent`."""

    parent: str
    child: str
    pose: Pose2D
    stamp_s: float  # header stamp, seconds on the publisher's clock
    static: bool


def _frame(name: str) -> str:
    return name[1:] if name.startswith("/") else name  # tf2 strips a leading slash too


class TransformTree:
    """The latest transform of each child frame, and chain lookups through it (thread-safe)."""

    def __init__(self) -> None:
        self._edges: dict[str, Transform2D] = {}
        self._lock = threading.Lock()

    def set(self, t: Transform2D) -> None:
        """Keep `t` as the latest transform of its child frame (a frame has one parent: the
        one of its latest transform, as in tf2)."""
        parent, child = _frame(t.parent), _frame(t.child)
        if not parent or not child or parent == child:
            return  # tf2 rejects these too
        with self._lock:
            self._edges[child] = Transform2D(parent, child, t.pose, t.stamp_s, t.static)

    def frames(self) -> set[str]:
        with self._lock:
            return set(self._edges) | {e.parent for e in self._edges.values()}

    def _path_to_root(self, frame: str, target: str, source: str) -> list[Transform2D]:
        path, seen = [], {frame}
        while frame in self._edges:
            edge = self._edges[frame]
            if edge.parent in seen:
                raise TransformUnavailable(
                    f"no transform from {source!r} to {target!r}: the frames form a loop "
                    f"through {edge.parent!r}")
            seen.add(edge.parent)
            path.append(edge)
            frame = edge.parent
        return path

    def lookup(self, target: str, source: str) -> Pose2D:
        """The pose of `source`'s origin in `target`, from the latest transforms (whatever
        their age, as tf2 at time 0). Raises TransformUnavailable for an unknown frame or frames
        in different trees."""
        target, source = _frame(target), _frame(source)
        if target == source:
            return (0.0, 0.0, 0.0)
        with self._lock:
            known = set(self._edges) | {e.parent for e in self._edges.values()}
            missing = [f for f in (source, target) if f not in known]
            if missing:
                seen = ", ".join(sorted(known)[:8]) or "none yet"
                raise TransformUnavailable(
                    f"no transform from {source!r} to {target!r}: frame "
                    f"{' and '.join(repr(f) for f in missing)} unknown (frames seen on "
                    f"{TF_TOPIC} and {TF_STATIC_TOPIC}: {seen})")
            up_s = self._path_to_root(source, target, source)
            up_t = self._path_to_root(target, target, source)
        ancestors_s = [source] + [e.parent for e in up_s]
        ancestors_t = [target] + [e.parent for e in up_t]
        common = next((f for f in ancestors_s if f in set(ancestors_t)), None)
        if common is None:
            raise TransformUnavailable(
                f"no transform from {source!r} to {target!r}: they are in different frame "
                f"trees (roots {ancestors_s[-1]!r} and {ancestors_t[-1]!r})")
        chain_s = up_s[:ancestors_s.index(common)]
        chain_t = up_t[:ancestors_t.index(common)]
        return compose(invert(_to_common(chain_t)), _to_common(chain_s))


def _to_common(chain: list[Transform2D]) -> Pose2D:
    """The pose of the chain's first child in its last parent."""
    pose: Pose2D = (0.0, 0.0, 0.0)
    for edge in chain:  # child first: each step moves the pose one frame up
        pose = compose(edge.pose, pose)
    return pose


def _from_msg(t, static: bool) -> Transform2D:
    tr, q = t.transform.translation, t.transform.rotation
    stamp = t.header.stamp.sec + t.header.stamp.nanosec * 1e-9
    return Transform2D(t.header.frame_id, t.child_frame_id,
                       (tr.x, tr.y, yaw_of(q.x, q.y, q.z, q.w)), stamp, static)


def tf_backend() -> str | None:
    """'tf2_ros', 'tf2_msgs' (this module's chain lookup) or None where neither imports."""
    try:
        import tf2_ros  # noqa: F401
        return "tf2_ros"
    except ImportError:
        pass
    try:
        import tf2_msgs.msg  # noqa: F401
        return "tf2_msgs"
    except ImportError:
        return None


class TfListener:
    """Listens to /tf and /tf_static on `node` and answers planar lookups.

    `callback_group` is used for the subscriptions of the tf2_msgs fallback (tf2_ros's listener
    makes its own reentrant group)."""

    def __init__(self, node, callback_group=None) -> None:
        self._node = node
        self.backend = tf_backend()
        self._buffer = self._listener = None
        self._subs = []
        if self.backend == "tf2_ros":
            import tf2_ros  # optional: tf2_ros where installed (an apt ROS), else the chain lookup

            self._buffer = tf2_ros.Buffer()
            self._listener = tf2_ros.TransformListener(self._buffer, node)
        elif self.backend == "tf2_msgs":
            # optional: built into the venv by scripts/build_msgs.py
            from tf2_msgs.msg import TFMessage

            self._tree = TransformTree()
            dynamic = QoSProfile(depth=TF_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
            static = QoSProfile(depth=TF_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self._subs = [
                node.create_subscription(TFMessage, TF_TOPIC, lambda m: self._on_tf(m, False),
                                         dynamic, callback_group=callback_group),
                node.create_subscription(TFMessage, TF_STATIC_TOPIC,
                                         lambda m: self._on_tf(m, True), static,
                                         callback_group=callback_group)]
        else:
            raise ImportError("TF needs tf2_ros or tf2_msgs, and neither imports: build tf2_msgs "
                              "into the venv with `.venv/bin/python scripts/build_msgs.py` (or "
                              "install ros-jazzy-tf2-ros)")

    def _on_tf(self, msg, static: bool) -> None:
        for t in msg.transforms:
            self._tree.set(_from_msg(t, static))

    def lookup_pose(self, target_frame: str, source_frame: str, wait_s: float,
                    stamp_s: float = 0.0) -> Pose2D:
        """The pose (x, y, yaw) of `source_frame`'s origin in `target_frame` (the robot's pose
        for target = map, source = base_link): at ``stamp_s`` with tf2_ros (0: the latest),
        the latest otherwise; waits up to ``wait_s`` (Nav2's transform_tolerance) for it to
        exist. Raises TransformUnavailable."""
        if self.backend == "tf2_msgs":
            deadline = time.monotonic() + max(0.0, wait_s)
            while True:
                try:
                    return self._tree.lookup(target_frame, source_frame)
                except TransformUnavailable as exc:
                    if time.monotonic() >= deadline:
                        raise TransformUnavailable(f"{exc} (waited {wait_s:.2f} s: "
                                                   "transform_tolerance)") from None
                time.sleep(0.005)
        return self._tf2_lookup(target_frame, source_frame, wait_s, stamp_s)

    def _tf2_lookup(self, target: str, source: str, wait_s: float, stamp_s: float) -> Pose2D:
        import tf2_ros  # optional: tf2_ros where installed (an apt ROS), else the chain lookup

        at = rclpy.time.Time(nanoseconds=int(stamp_s * 1e9)) if stamp_s > 0 else \
            rclpy.time.Time()
        try:
            t = self._buffer.lookup_transform(target, source, at,
                                              timeout=rclpy.duration.Duration(seconds=wait_s))
        except (tf2_ros.LookupException, tf2_ros.ConnectivityException,
                tf2_ros.ExtrapolationException, tf2_ros.InvalidArgumentException) as exc:
            raise TransformUnavailable(
                f"no transform from {source!r} to {target!r}: {exc}") from None
        return _from_msg(t, static=False).pose

    def transform_pose(self, x: float, y: float, yaw: float, from_frame: str, to_frame: str,
                       wait_s: float, stamp_s: float = 0.0) -> Pose2D:
        """The pose (x, y, yaw) given in `from_frame` (stamped ``stamp_s``; 0: the latest),
        expressed in `to_frame`."""
        return compose(self.lookup_pose(to_frame, from_frame, wait_s, stamp_s), (x, y, yaw))

    def close(self) -> None:
        """Drop the subscriptions (the node lives on)."""
        if self._listener is not None:
            self._listener.unregister()
            self._listener = None
        for sub in self._subs:
            self._node.destroy_subscription(sub)
        self._subs = []
