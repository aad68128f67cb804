"""Bond heartbeats to nav2_lifecycle_manager, as a Nav2 server's bondcpp end sends them.

nav2_lifecycle_manager, after activating a server, creates a ``bond::Bond`` on topic ``bond``
with the server's node name as id (heartbeat period 0.1 s, timeout ``bond_timeout``, 4 s by
default) and waits ``bond_timeout`` / 2 for it to form; a server not heard by then is reported
unreachable ("unable to be reached ... by bond") and the bring-up fails, and one whose
heartbeats stop for ``bond_timeout`` is taken as dead. Nav2's C++ servers answer from
``nav2_util::LifecycleNode::createBond`` (in on_activate: topic ``bond``, id = node name, period
``bond_heartbeat_period`` 0.1 s, timeout 4 s) and break the bond in on_deactivate; so call
``start()`` in on_activate and ``stop()`` in on_deactivate.

What this class implements of bondcpp's protocol (a reading of its behaviour, not its state
machine):

- ``start()``: publish ``bond/msg/Status`` (id, a random instance_id, active = true, the period
  and timeout) every ``heartbeat_period`` on ``bond`` (reliable, volatile, depth 5 as bondcpp);
- the other end (the "sister": same id, another instance_id) is heard on the same topic;
  ``formed`` is true once it has been, ``sister_alive`` while its heartbeats keep coming within
  ``heartbeat_timeout``;
- ``stop()`` (on deactivate): publish active = false at once and then every 0.05 s
  (``DEAD_PUBLISH_PERIOD``) until the sister answers active = false or 2 s pass
  (``DEFAULT_DISCONNECT_TIMEOUT``);
- a sister that sends active = false ends the bond from its side: one active = false answer,
  heartbeats stop (``start()`` again, on the next activate, makes a new bond).

Not implemented: bondcpp's connect timeout and the broken/formed callbacks (this end only
informs the manager; nothing here acts on the bond's state), the
``/bond_disable_heartbeat_timeout`` parameter, and refusing a third party on the same id.
"""
from __future__ import annotations

import threading
import time
import uuid

from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

BOND_TOPIC = "bond"
HEARTBEAT_PERIOD_S = 0.1  # nav2_util::LifecycleNode's bond_heartbeat_period default
HEARTBEAT_TIMEOUT_S = 4.0  # nav2_util's server side (and the manager's bond_timeout default)
DEAD_PUBLISH_PERIOD_S = 0.05  # bond/msg/Constants
DISCONNECT_TIMEOUT_S = 2.0  # bond/msg/Constants DEFAULT_DISCONNECT_TIMEOUT


def _status_type():
    try:
        from bond.msg import Status  # optional: built into the venv by scripts/build_msgs.py
    except ImportError:
        raise ImportError("bond heartbeats need bond/msg/Status, which does not import: build "
                          "the bond stand-in with `.venv/bin/python scripts/build_msgs.py` (or "
                          "install ros-jazzy-bond)") from None
    return Status


class BondHeartbeat:
    """One server end of a bond with nav2_lifecycle_manager, on `node` (id: the node's name)."""

    def __init__(self, node, bond_id: str | None = None, *,
                 heartbeat_period_s: float = HEARTBEAT_PERIOD_S,
                 heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S, callback_group=None) -> None:

        if not heartbeat_period_s > 0.0 or not heartbeat_timeout_s > heartbeat_period_s:
            raise ValueError(f"bond: heartbeat_period_s {heartbeat_period_s} must be > 0 and "
                             f"below heartbeat_timeout_s {heartbeat_timeout_s}")
        self._Status = _status_type()
        self._node = node
        self.id = bond_id or node.get_name()
        self.instance_id = str(uuid.uuid4())
        self.heartbeat_period_s = heartbeat_period_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._group = callback_group
        self._lock = threading.Lock()
        self._timer = None
        self._dying_since: float | None = None
        self.sister_instance_id: str | None = None
        self._sister_heard: float | None = None
        self._pub = node.create_publisher(
            self._Status, BOND_TOPIC,
            QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE))
        self._sub = node.create_subscription(
            self._Status, BOND_TOPIC, self._on_status,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE), callback_group=callback_group)

    # ------------------------------------------------------------------ state
    @property
    def active(self) -> bool:
        """Whether heartbeats (active = true) are being sent."""
        return self._timer is not None and self._dying_since is None

    @property
    def formed(self) -> bool:
        """Whether the sister has been heard since start()."""
        return self.sister_instance_id is not None

    @property
    def sister_alive(self) -> bool:
        """Whether the sister's last heartbeat is within heartbeat_timeout_s."""
        heard = self._sister_heard
        return heard is not None and time.monotonic() - heard <= self.heartbeat_timeout_s

    # ------------------------------------------------------------------ start / stop
    def start(self) -> None:
        """Send heartbeats every heartbeat_period_s (a new bond if one was stopped)."""
        with self._lock:
            if self.active:
                return
            self._cancel_timer()
            self._dying_since = None
            self.sister_instance_id = self._sister_heard = None
            self._timer = self._node.create_timer(self.heartbeat_period_s, self._tick,
                                                  callback_group=self._group)
        self._publish(True)

    def stop(self) -> None:
        """Break the bond: active = false now and every 0.05 s until the sister answers or 2 s
        pass."""
        with self._lock:
            if not self.active:
                return
            self._cancel_timer()
            self._dying_since = time.monotonic()
            self._timer = self._node.create_timer(DEAD_PUBLISH_PERIOD_S, self._tick,
                                                  callback_group=self._group)
        self._publish(False)

    def close(self) -> None:
        """Stop sending anything and drop the publisher and subscription."""
        with self._lock:
            self._cancel_timer()
            self._dying_since = None
        self._node.destroy_subscription(self._sub)
        self._node.destroy_publisher(self._pub)

    # ------------------------------------------------------------------ internals
    def _cancel_timer(self) -> None:
        if self._timer is not None:
            self._node.destroy_timer(self._timer)
            self._timer = None

    def _tick(self) -> None:
        with self._lock:
            if self._timer is None:
                return
            dying = self._dying_since is not None
            if dying and time.monotonic() - self._dying_since >= DISCONNECT_TIMEOUT_S:
                self._cancel_timer()
                self._dying_since = None
                return
        self._publish(not dying)

    def _end(self) -> None:
        """The bond is over: nothing more is sent."""
        with self._lock:
            self._cancel_timer()
            self._dying_since = None

    def _publish(self, active: bool) -> None:
        msg = self._Status(id=self.id, instance_id=self.instance_id, active=active,
                           heartbeat_timeout=float(self.heartbeat_timeout_s),
                           heartbeat_period=float(self.heartbeat_period_s))
        msg.header.stamp = self._steady.now().to_msg()  # bondcpp stamps with the steady clock
        self._pub.publish(msg)

    def _on_status(self, msg) -> None:
        if msg.id != self.id or msg.instance_id == self.instance_id:
            return  # another bond, or our own heartbeat
        if msg.active:
            if self.active:
                self.sister_instance_id = msg.instance_id
                self._sister_heard = time.monotonic()
            return
        if self._dying_since is not None:
            self._end()  # the sister acknowledged our stop()
        elif self.active:
            self._publish(False)  # the sister broke the bond: acknowledge, and end ours
            self._end()
