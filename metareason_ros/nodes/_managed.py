"""The managed node both nodes are: parameters from one table, diagnostics under the node's
name, the two map topics, bond heartbeats, and lifecycle requests checked before rclpy sees them.

Why the check: nav2_lifecycle_manager's first request to each node is ``configure``. rclpy's
Jazzy wheels turn a transition that the current state does not offer (``configure`` to an
active node) into an ``RCLError`` raised out of the executor, which ends the process. Nav2's
own servers answer such a request with ``success: false`` and stay up; so do these nodes: a
request whose transition the state machine does not list for the current state is refused
(logged, state unchanged) before rclpy's handler runs, whatever that handler does.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image

from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import interfaces
from metareason_ros.nodes import protocol as proto
from metareason_ros.nodes._runner import start_lifecycle
from metareason_ros.nodes.bond_heartbeat import HEARTBEAT_TIMEOUT_S
from metareason_ros.nodes.map_input import grid_workspace, image_workspace


# Nav2's lifecycle parameters (nav2_util::LifecycleNode), declared by both nodes.
LIFECYCLE_PARAMETERS = {
    "autostart_node": (False, "configure and activate at start-up, without a lifecycle manager "
                       "(standalone: ros2 run, the demo); false, as Nav2's servers: wait for "
                       "nav2_lifecycle_manager", {"read_only": True}),
    "bond_heartbeat_period": (0.1, "seconds between bond heartbeats to nav2_lifecycle_manager "
                              "(Nav2's default 0.1); 0 or less: no bond",
                              {"read_only": True}),
}


class ManagedNode(LifecycleNode):
    """A LifecycleNode with the parameters of ``parameters`` declared (name -> (default,
    description, extra descriptor fields); a default of a Parameter.Type declares the
    parameter without a value).

    Subclasses implement ``_map_received(workspace, stamp, source)``,
    ``_map_rejected(reason, stamp, source)`` and ``_diag_state()``; they end their __init__
    with ``_start_lifecycle()``, call ``_bond_start()`` on activate and ``_bond_stop()`` on
    deactivate, and keep what configure made in ``_entities``.
    """

    def __init__(self, node_name: str, parameters: dict, **kwargs):
        super().__init__(node_name, **kwargs)
        self._parameter_table = {}
        self._declare({**LIFECYCLE_PARAMETERS, **parameters})
        self._pub_diag = self.create_publisher(DiagnosticArray, proto.TOPIC_DIAGNOSTICS,
                                               proto.DIAGNOSTICS_QOS)
        self._bond = None
        self._entities = []  # (destroy function, entity) made at configure
        self._guard_transitions()

    def _start_lifecycle(self) -> None:
        """The end of a subclass's __init__: the state on /diagnostics every second, and
        configure + activate now with ``autostart_node`` (else wait for a manager)."""
        self.create_timer(1.0, self._diag_state)
        start_lifecycle(self, self.get_parameter("autostart_node").value)

    def _diag_state(self) -> None:
        raise NotImplementedError

    def _state_label(self, active: bool) -> str:
        return "active" if active else ("inactive" if self._entities else "unconfigured")

    def _configure_failed(self, reason: str):
        """A failed configure: the reason kept for start_lifecycle's exit line
        (autostart_node), else logged for the manager's operator."""
        self.configure_error = reason
        if not self.get_parameter("autostart_node").value:
            self.get_logger().error(f"configure failed: {reason}")
        return TransitionCallbackReturn.FAILURE

    configure_error = ""  # why the last configure failed (start_lifecycle's exit line)

    def on_shutdown(self, state):
        self.before_exit()
        return TransitionCallbackReturn.SUCCESS

    def before_exit(self) -> None:
        """SIGINT/SIGTERM or the shutdown transition: release what the node holds."""

    # ------------------------------------------------------------------ lifecycle requests
    def _guard_transitions(self) -> None:
        """Refuse, on the change_state service, a transition the current state does not offer."""
        service = getattr(self, "_service_change_state", None)
        if service is None:  # no communication interface: nobody can send one
            return
        handler = service.callback

        def guarded(request, response):
            reason = self.transition_refusal(request.transition.id, request.transition.label)
            if reason:
                self.get_logger().warning(f"lifecycle request refused: {reason}")
                response.success = False
                return response
            try:
                return handler(request, response)
            except Exception as exc:  # noqa: BLE001 - rclpy's RCLError: refuse, keep serving
                self.get_logger().error(f"lifecycle request failed: {exc}")
                response.success = False
                return response

        service.callback = guarded

    def lifecycle_state(self) -> str:
        """The current state's label (unconfigured, inactive, active, finalized, ...)."""
        return self._state_machine.current_state[1]

    def transition_refusal(self, transition_id: int, label: str = "") -> str:
        """Why a requested transition cannot run now ("" if it can)."""
        offered = [(t[0], t[1]) for t in self._state_machine.available_transitions]
        if any((label and name == label) or (not label and tid == transition_id)
               for tid, name in offered):
            return ""
        names_by_id = {t[0]: t[1] for t in self._state_machine.transition_graph}
        asked = label or names_by_id.get(transition_id, f"id {transition_id}")
        names = ", ".join(name for _, name in offered) or "none"
        return (f"transition {asked} is not available in state {self.lifecycle_state()!r} "
                f"(available: {names}); the node stays {self.lifecycle_state()} and keeps "
                "serving")

    # ------------------------------------------------------------------ bond
    def _bond_start(self) -> None:
        """Heartbeats on ``bond`` for nav2_lifecycle_manager (bond_heartbeat.py), where the
        bond interface is built: started on activate, as Nav2's servers do; none with
        ``bond_heartbeat_period`` <= 0 (Nav2's switch)."""
        period = float(self.get_parameter("bond_heartbeat_period").value)
        if self._bond is None and period <= 0:
            self._bond = False
            self.get_logger().info(f"no bond heartbeats: bond_heartbeat_period is {period:g}")
        if self._bond is None and period >= HEARTBEAT_TIMEOUT_S:
            self._bond = False
            self.get_logger().error(
                f"no bond heartbeats: bond_heartbeat_period {period:g} s is not below the "
                f"heartbeat timeout ({HEARTBEAT_TIMEOUT_S:g} s); set it to 0.1 (Nav2's) or 0 "
                "for no bond")
        if self._bond is None:
            try:
                # optional: needs bond/msg/Status (scripts/build_msgs.py)
                from metareason_ros.nodes.bond_heartbeat import BondHeartbeat

                self._bond = BondHeartbeat(self, self.get_name(), heartbeat_period_s=period,
                                           callback_group=MutuallyExclusiveCallbackGroup())
            except ImportError as exc:  # no bond type here: no heartbeats (docs/ros.md)
                self._bond = False
                self.get_logger().info(f"no bond heartbeats: {exc}")
        if self._bond:
            self._bond.start()

    def _bond_stop(self) -> None:
        """Break the bond (on deactivate)."""
        if self._bond:
            self._bond.stop()

    def destroy_node(self):
        """The bond's timer, publisher and subscription go first."""
        if self._bond:
            try:
                self._bond.close()
            except Exception:  # noqa: BLE001 - already gone at shutdown
                pass
        self._bond = None
        return super().destroy_node()

    @property
    def bond_state(self) -> str:
        """For diagnostics: none (no bond type), off, sending, formed (the manager answers)."""
        if self._bond is False:
            return "none"
        if not self._bond or not self._bond.active:
            return "off"
        return "formed" if self._bond.formed else "sending"

    # ------------------------------------------------------------------ parameters
    def unused_parameters(self) -> list:
        """Names given to this node (params file, -p) that it does not declare: keys of
        Nav2's planner_server section (expected_planner_frequency, <id>.tolerance, ...) or
        of the lifecycle manager (autostart) that have no effect here."""
        given = getattr(self, "_parameter_overrides", None) or {}
        return sorted(n for n in given if not self.has_parameter(n))

    def _warn_unused_parameters(self) -> None:
        """One warning at configure naming every given parameter this node does not use."""
        unused = self.unused_parameters()
        if unused:
            self.get_logger().warning(
                f"{len(unused)} given parameter(s) have no effect on this node: "
                f"{', '.join(unused)} (Nav2 keys it does not use; `ros2 param list "
                f"{self.get_fully_qualified_name()}` shows the ones it does)")

    def _declare(self, parameters: dict) -> None:
        """Declare a table of parameters and add it to the node's own."""
        for name, (default, description, extra) in parameters.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                name=name, description=description, **extra))
        self._parameter_table.update(parameters)

    def _values(self, overrides=None) -> dict:
        """Every parameter of the table by name (None where unset), ``overrides`` (a list of
        rclpy Parameters being set) applied."""
        out = {}
        for name in self._parameter_table:
            p = self.get_parameter_or(name, None)
            out[name] = None if p is None or p.type_ == Parameter.Type.NOT_SET else p.value
        for p in overrides or ():
            out[p.name] = None if p.type_ == Parameter.Type.NOT_SET else p.value
        return out

    # ------------------------------------------------------------------ diagnostics
    def _diag(self, task: str, level, message: str, values: dict) -> None:
        """One status ``<node>: <task>`` on the diagnostics topic."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=level, name=f"{self.get_name()}: {task}", message=message,
                              hardware_id="metareason_ros")
        st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        arr.status = [st]
        try:
            self._pub_diag.publish(arr)
        except Exception:  # noqa: BLE001 - publisher destroyed at shutdown
            pass

    # ------------------------------------------------------------------ maps
    def _map_subscriptions(self, qos) -> list:
        """The two map topics, as (destroy function, subscription) pairs. Each in a mutually
        exclusive group of its own: messages of one topic in order, the other topic not held
        up behind it (a multi-threaded executor can leave a message of a busy group untaken
        until a later wake-up: rclcpp#832, #2012)."""
        out = []
        grid_group = MutuallyExclusiveCallbackGroup()  # full maps and their patches in order
        for msg_type, topic, callback, group in (
                (OccupancyGrid, proto.TOPIC_MAP, self._on_map, grid_group),
                (Image, proto.TOPIC_MAP_IMAGE, self._on_map_image,
                 MutuallyExclusiveCallbackGroup())):
            out.append((self.destroy_subscription, self.create_subscription(
                msg_type, topic, callback, qos, callback_group=group)))
        update_type = interfaces.occupancy_grid_update()
        if update_type is None:
            self.get_logger().info(f"no '{proto.TOPIC_MAP_UPDATES}' subscription: "
                                   "map_msgs/OccupancyGridUpdate does not import (build it with "
                                   "scripts/build_msgs.py); full maps only")
        else:  # Nav2's costmap publishes its patches reliable + transient local, depth 1
            updates_qos = proto.MAP_UPDATES_QOS if qos is proto.MAP_QOS else \
                proto.MAP_UPDATES_QOS_VOLATILE
            out.append((self.destroy_subscription, self.create_subscription(
                update_type, proto.TOPIC_MAP_UPDATES, self._on_map_update, updates_qos,
                callback_group=grid_group)))
        return out

    _grid = None  # (the last full OccupancyGrid message, its values with patches applied)

    def _on_map(self, msg) -> None:
        try:
            grid = conv.grid_values(msg)
        except conv.ConversionError as exc:
            self._map_rejected(f"{proto.TOPIC_MAP}: {exc}",
                               conv.stamp_to_float(msg.header.stamp), proto.TOPIC_MAP)
            return
        def convert(m, values):
            ws = grid_workspace(m, values, grid)
            self._grid = (msg, grid)  # the base of later patches: only a map that converted
            return ws

        self._on_any_map(msg, convert, proto.TOPIC_MAP)

    def _on_map_update(self, msg) -> None:
        """A patch of the last full map (Nav2's costmap_updates): applied to it and offered as
        the new map; one that does not fit, or comes before any full map, is refused with a log
        line and the current map kept."""
        stamp = conv.stamp_to_float(msg.header.stamp)
        source = proto.TOPIC_MAP_UPDATES
        if self._grid is None:
            self.get_logger().warning(f"{source}: a patch before any full map on "
                                      f"'{proto.TOPIC_MAP}': refused (a costmap publishes its "
                                      "full map first, transient local)")
            return
        full, grid = self._grid
        frame = msg.header.frame_id
        if frame and frame != full.header.frame_id:
            self.get_logger().warning(f"{source}: header.frame_id {frame!r} is not the map's "
                                      f"{full.header.frame_id!r}: patch refused, the map kept")
            return
        try:
            patched = conv.apply_grid_update(grid, msg)
            ws = grid_workspace(full, self._values(), patched)
        except conv.ConversionError as exc:
            self.get_logger().warning(f"{source}: {exc}")
            return
        self._grid = (full, patched)
        self._map_received(ws, stamp, source)

    def _on_map_image(self, msg) -> None:
        self._grid = None  # patches refer to a grid on map, not to an image
        self._on_any_map(msg, image_workspace, proto.TOPIC_MAP_IMAGE)

    def _on_any_map(self, msg, to_workspace, source: str) -> None:
        stamp = conv.stamp_to_float(msg.header.stamp)
        try:
            ws = to_workspace(msg, self._values())
        except conv.ConversionError as exc:
            self._map_rejected(str(exc), stamp, source)
            return
        self._map_received(ws, stamp, source)

    def _map_received(self, ws, stamp: float, source: str) -> None:
        raise NotImplementedError

    def _map_rejected(self, reason: str, stamp: float, source: str) -> None:
        raise NotImplementedError
