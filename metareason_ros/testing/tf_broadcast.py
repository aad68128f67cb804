"""A robot's TF as a stack publishes it, for tests and benchmarks of the nodes' TF use:
static transforms on ``/tf_static`` (transient local, as tf2_ros's static broadcaster) and one
dynamic transform re-stamped on ``/tf`` at a rate (as odometry).
"""
from __future__ import annotations

import random
import threading
import time

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import TransformStamped

from metareason_ros.nodes import conversions as conv


class TfBroadcaster:
    """A robot's TF as a stack publishes it, from ``node``: static transforms on /tf_static
    (transient local) and one dynamic transform on /tf re-stamped at ``rate_hz`` (odometry)."""

    def __init__(self, node, rate_hz: float = 20.0, lag_s: tuple = (0.0, 0.0)):
        """``lag_s``: each dynamic transform is stamped this much (uniform in the range) before
        it is sent, as a stack whose odometry arrives late."""
        # optional: built into the venv by scripts/build_msgs.py where no wheel exists
        from tf2_msgs.msg import TFMessage

        self._node, self._TFMessage = node, TFMessage
        self._static = node.create_publisher(TFMessage, "/tf_static", QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._dynamic = node.create_publisher(TFMessage, "/tf", QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE))
        self._statics = []
        self._lag = (float(lag_s[0]), float(lag_s[1]))
        self._rng = random.Random(0)
        self.moving = None  # (parent, child, (x, y, yaw)) re-published at the rate
        self._period = 1.0 / rate_hz
        self._running = True
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _transform(self, parent, child, pose, lag_s: float = 0.0):
        t = TransformStamped()
        now = self._node.get_clock().now()
        t.header.stamp = (now - Duration(seconds=lag_s)).to_msg() if lag_s > 0 else now.to_msg()
        t.header.frame_id, t.child_frame_id = parent, child
        t.transform.translation.x, t.transform.translation.y = float(pose[0]), float(pose[1])
        t.transform.rotation = conv.quaternion_from_yaw(pose[2])
        return t

    def static(self, parent: str, child: str, pose) -> None:
        self._statics.append(self._transform(parent, child, pose))
        self._static.publish(self._TFMessage(transforms=list(self._statics)))

    def _loop(self) -> None:
        while self._running:
            moving = self.moving
            if moving is not None:
                try:
                    lag = self._rng.uniform(*self._lag)
                    self._dynamic.publish(self._TFMessage(
                        transforms=[self._transform(*moving, lag_s=lag)]))
                except Exception:  # noqa: BLE001 - node destroyed at the end
                    return
            time.sleep(self._period)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
