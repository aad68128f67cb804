"""Running the two nodes as processes and talking to them: shared by `metareason demo`,
`metareason bench ros` and the end-to-end tests.

Every process started here gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the caller's
``ROS_DOMAIN_ID``, so DDS never leaves the machine and runs do not see each other.
"""
from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import OccupancyGrid, Path
from nav_msgs.srv import GetPlan
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Image
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rclpy.action import ActionClient
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

from metareason_ros.nodes import interfaces
from metareason_ros.nodes import conversions as conv, protocol as proto

NODE_MODULES = {"planner_node": "metareason_ros.nodes.planner_node",
                "metareasoner_node": "metareason_ros.nodes.metareasoner_node"}


def pick_domain_id(lo: int = 30, hi: int = 90) -> int:
    return random.SystemRandom().randint(lo, hi)


def ros_env(domain_id: int, base: dict | None = None) -> dict:
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def use_domain(domain_id: int) -> None:
    """Make this process's own ROS context local and on ``domain_id`` (before rclpy.init)."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(int(domain_id))


def _param_text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_param_text(float(x) if not isinstance(x, str) else x)
                               for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        if v[:1] in "[{":  # a string that YAML would read as a list (Nav2's footprint)
            return '"' + v + '"'
        return v if v else "''"
    return str(v)


def node_command(kind: str, params: dict | None = None, params_file: str | None = None,
                 log_level: str | None = None, namespace: str | None = None,
                 remaps: dict | None = None) -> list[str]:
    cmd = [sys.executable, "-m", NODE_MODULES[kind], "--ros-args"]
    if namespace:
        cmd += ["-r", f"__ns:={namespace}"]
    for old, new in (remaps or {}).items():
        cmd += ["-r", f"{old}:={new}"]
    if params_file:
        cmd += ["--params-file", params_file]
    for k, v in (params or {}).items():
        cmd += ["-p", f"{k}:={_param_text(v)}"]
    if log_level:
        cmd += ["--log-level", log_level]
    return cmd


def start_node(kind: str, domain_id: int, params: dict | None = None, *, log_path: str,
               params_file: str | None = None, log_level: str | None = None,
               namespace: str | None = None, remaps: dict | None = None,
               autostart_node: bool | None = True):
    """Popen a node with its output (stdout and stderr) in ``log_path``; ``remaps``: topic
    remappings (old -> new name). ``autostart_node``: the node brings itself up (True, as a
    standalone node), waits for a lifecycle manager (False), or None: as ``params`` and
    ``params_file`` say (Nav2's default: wait)."""
    params = dict(params or {})
    if autostart_node is not None:
        params.setdefault("autostart_node", bool(autostart_node))
    log = open(log_path, "ab")
    proc = subprocess.Popen(node_command(kind, params, params_file, log_level, namespace,
                                         remaps),
                            env=ros_env(domain_id), stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL)
    proc.log_path = log_path
    log.close()
    return proc


def stop_node(proc, sig=signal.SIGINT, timeout: float = 15.0) -> int | None:
    """Signal a node and wait for it; kill it if it does not exit. Returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            return None
    return proc.returncode


def read_log(proc) -> str:
    try:
        with open(proc.log_path, encoding="utf-8", errors="replace") as f:
            return f.read()
    except OSError:
        return ""


class Monitor:
    """An rclpy node in this process: publishes maps, calls make_plan, records every topic.

    It spins in a background thread; the recorded lists (``profile``, ``decisions``,
    ``episodes``, ``diagnostics``) only grow, each entry stamped with ``time.monotonic()``.
    """

    def __init__(self, domain_id: int, name: str = "metareason_monitor", *,
                 record_steps: bool = True, message_format: str = "auto"):

        self._rclpy = rclpy
        use_domain(domain_id)
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id))
        self.node = rclpy.create_node(name, context=self.context)
        self.lock = threading.RLock()
        self.profile, self.decisions, self.episodes, self.diagnostics = [], [], [], []
        self.plans = []
        n = self.node
        self.map_pub = n.create_publisher(OccupancyGrid, proto.TOPIC_MAP, proto.MAP_QOS)
        self.image_pub = n.create_publisher(Image, proto.TOPIC_MAP_IMAGE, proto.MAP_QOS)

        self.goal_pub = n.create_publisher(PoseStamped, proto.TOPIC_GOAL, proto.GOAL_QOS)
        self.initial_pose_pub = n.create_publisher(PoseWithCovarianceStamped,
                                                   proto.TOPIC_INITIAL_POSE, proto.GOAL_QOS)
        self._stop_pub = None
        self.message_format = fmt = proto.resolve_format(message_format)  # as the nodes'
        if record_steps:  # off for benchmarks: every subscriber costs the planner a little
            n.create_subscription(proto.profile_type(fmt), proto.TOPIC_PROFILE,
                                  self._rec(self.profile, proto.parse_profile),
                                  proto.PROFILE_QOS)
            n.create_subscription(proto.decision_type(fmt), proto.TOPIC_STOP,
                                  self._rec(self.decisions, proto.parse_decision),
                                  proto.STOP_QOS)
        n.create_subscription(DiagnosticStatus, proto.TOPIC_EPISODE,
                              self._rec(self.episodes, proto.parse_episode), proto.EPISODE_QOS)
        n.create_subscription(DiagnosticArray, proto.TOPIC_DIAGNOSTICS,
                              self._rec(self.diagnostics, lambda m: list(m.status)),
                              proto.DIAGNOSTICS_QOS)

        n.create_subscription(Path, proto.TOPIC_PLAN, self._rec(self.plans, lambda m: m),
                              proto.PLAN_QOS)
        self.client = n.create_client(GetPlan, proto.SERVICE_MAKE_PLAN)
        self._param_clients = {}
        self._GetPlan = GetPlan
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        # rclpy's (Jazzy) ActionClient registers a goal, result or cancel request only after
        # sending it, without a lock: a fast server's answer taken by the spin thread in between
        # is dropped ("Ignoring unexpected goal response") and the caller waits for ever. The
        # spin thread and those calls take turns on this lock.
        self._spin_lock = threading.RLock()
        self._spinning = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            while self._spinning and self.context.ok():
                with self._spin_lock:
                    self.executor.spin_once(timeout_sec=0.02)
        except Exception:  # noqa: BLE001 - context shut down
            pass

    def _action_call(self, fn, *args, **kwargs):
        """An ActionClient call (send_goal_async, get_result_async, cancel_goal_async) while the
        spin thread waits (see _spin_lock)."""
        with self._spin_lock:
            return fn(*args, **kwargs)

    def _rec(self, store, parse):
        def cb(msg):
            try:
                item = parse(msg)
            except ValueError:
                return
            with self.lock:
                store.append((time.monotonic(), item))
        return cb

    # ------------------------------------------------------------------ helpers
    def wait_for(self, predicate, timeout: float, interval: float = 0.02):
        deadline = time.monotonic() + timeout
        while True:
            with self.lock:
                value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                return value
            time.sleep(interval)

    def statuses(self, name_part: str = "", since: float = 0.0):
        with self.lock:
            return [(t, s) for t, arr in self.diagnostics if t >= since for s in arr
                    if name_part in s.name]

    def wait_status(self, name_part: str, text: str, timeout: float, since: float = 0.0):
        def pred():
            for t, arr in self.diagnostics:
                if t < since:
                    continue
                for s in arr:
                    if name_part in s.name and text in s.message:
                        return s
            return None
        return self.wait_for(pred, timeout)

    def publish_map(self, ws, frame_id: str = "map"):
        msg = conv.workspace_to_occupancy_grid(ws, frame_id, self.node.get_clock().now().to_msg())
        self.map_pub.publish(msg)
        return msg

    def publish_raw_map(self, msg):
        self.map_pub.publish(msg)

    def stop_publisher(self):
        """A publisher on metareason/stop in the nodes' message format (a stand-in
        meta-reasoner)."""
        if self._stop_pub is None:
            self._stop_pub = self.node.create_publisher(
                proto.decision_type(self.message_format), proto.TOPIC_STOP, proto.STOP_QOS)
        return self._stop_pub

    # ------------------------------------------------------------------ the action
    def through_poses_client(self):
        """An action client of metareason/compute_path_through_poses."""
        if getattr(self, "_through_client", None) is None:
            action_type, _ = interfaces.compute_path_through_poses()
            if action_type is None:
                raise RuntimeError("no ComputePathThroughPoses type: metareason_msgs is not "
                                   "built")
            self._through_type = action_type
            self._through_client = ActionClient(self.node, action_type,
                                                proto.ACTION_COMPUTE_THROUGH)
        return self._through_client

    def compute_path_through(self, start, goals, *, use_start: bool = True,
                             planner_id: str = "", frame_id: str = "map",
                             feedback: list | None = None, timeout: float = 60.0):
        """One ComputePathThroughPoses round trip: (result, status); (None, None) if not
        accepted in time."""
        client = self.through_poses_client()
        if not client.wait_for_server(timeout_sec=timeout):
            return None, None
        g = self._through_type.Goal()
        g.start = conv.pose_stamped(*start, frame_id=frame_id)
        g.goals = [conv.pose_stamped(*p, frame_id=frame_id) for p in goals]
        g.use_start, g.planner_id = use_start, planner_id
        cb = None if feedback is None else (lambda m: feedback.append(m.feedback))
        handle = self._wait(self._action_call(client.send_goal_async, g, feedback_callback=cb),
                            timeout)
        if handle is None or not handle.accepted:
            return None, None
        return self.goal_result(handle, timeout)

    def is_path_valid(self, poses, frame_id: str = "map", timeout: float = 30.0):
        """metareason/is_path_valid on (x, y, yaw) poses: (is_valid, invalid indices), or None
        if it did not answer in time."""

        if getattr(self, "_valid_client", None) is None:
            srv_type, _ = interfaces.is_path_valid()
            if srv_type is None:
                raise RuntimeError("no IsPathValid type: metareason_msgs is not built")
            self._valid_type = srv_type
            self._valid_client = self.node.create_client(srv_type, proto.SERVICE_IS_PATH_VALID)
        if not self._valid_client.wait_for_service(timeout_sec=timeout):
            return None
        req = self._valid_type.Request()
        req.path = conv.path_to_msg(poses, frame_id)
        res = self._wait(self._valid_client.call_async(req), timeout)
        return None if res is None else (bool(res.is_valid), list(res.invalid_pose_indices))

    def action_client(self):
        if getattr(self, "_action_client", None) is None:
            action_type, _ = interfaces.compute_path_to_pose()
            if action_type is None:
                raise RuntimeError("no ComputePathToPose type: metareason_msgs is not built")
            self._action_type = action_type
            self._action_client = ActionClient(self.node, action_type,
                                               proto.ACTION_COMPUTE_PATH)
        return self._action_client

    def send_goal(self, start, goal, *, use_start: bool = True, planner_id: str = "",
                  frame_id: str = "map", feedback: list | None = None, timeout: float = 30.0):
        """Send a ComputePathToPose goal; returns the goal handle (None if not accepted in
        time or rejected). ``feedback`` collects the feedback messages."""
        client = self.action_client()
        if not client.wait_for_server(timeout_sec=timeout):
            return None
        g = self._action_type.Goal()
        g.start = conv.pose_stamped(*start, frame_id=frame_id)
        g.goal = conv.pose_stamped(*goal, frame_id=frame_id)
        g.use_start, g.planner_id = use_start, planner_id
        cb = None if feedback is None else (lambda m: feedback.append(m.feedback))
        return self._wait(self._action_call(client.send_goal_async, g, feedback_callback=cb),
                          timeout)

    def goal_result(self, handle, timeout: float = 60.0):
        """(result, status) of an accepted goal, or (None, None) on timeout."""
        res = self._wait(self._action_call(handle.get_result_async), timeout)
        return (None, None) if res is None else (res.result, res.status)

    def compute_path(self, start, goal, timeout: float = 60.0, **kwargs):
        """One ComputePathToPose round trip: (result, status); (None, None) if not accepted."""
        handle = self.send_goal(start, goal, timeout=timeout, **kwargs)
        if handle is None or not handle.accepted:
            return None, None
        return self.goal_result(handle, timeout)

    @staticmethod
    def _wait(fut, timeout: float):
        done = threading.Event()
        fut.add_done_callback(lambda f: done.set())
        if not done.wait(timeout):
            return None
        return fut.result()

    # ------------------------------------------------------------------ lifecycle
    def lifecycle(self, node_name: str, transition: str | None = None,
                  timeout: float = 30.0) -> str | bool | None:
        """With ``transition`` (configure, activate, deactivate, cleanup, shutdown): request it
        through /<node>/change_state and return whether it succeeded; without: the node's state
        label from /<node>/get_state. None if the service did not answer in time.

        get_state is asked again every few seconds until ``timeout``: a request that reaches a
        new server before its reply path to this client is matched gets no reply ("failed to
        send response" in the server's log). It is a read, so asking again is safe; a
        transition is sent once, since a second one would be a different request."""

        clients = self._param_clients
        if (node_name, True) not in clients:  # both at once: discovery of one runs beside the other
            clients[(node_name, True)] = self.node.create_client(
                GetState, f"/{node_name}/get_state")
            clients[(node_name, False)] = self.node.create_client(
                ChangeState, f"/{node_name}/change_state")
        client = clients[(node_name, transition is None)]
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        if transition is None:
            deadline = time.monotonic() + timeout
            while True:
                left = deadline - time.monotonic()
                res = self._wait(client.call_async(GetState.Request()), max(min(3.0, left), 0.0))
                if res is not None:
                    return res.current_state.label
                if time.monotonic() >= deadline:
                    return None
        ids = {"configure": Transition.TRANSITION_CONFIGURE,
               "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE,
               "cleanup": Transition.TRANSITION_CLEANUP,
               "shutdown": Transition.TRANSITION_ACTIVE_SHUTDOWN}
        req = ChangeState.Request()
        req.transition.id = ids[transition]
        res = self._wait(client.call_async(req), timeout)
        return None if res is None else bool(res.success)

    def wait_service(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.client.wait_for_service(timeout_sec=0.5):
                return True
        return False

    def request(self, start, goal, frame_id: str = "map", goal_frame: str | None = None):
        req = self._GetPlan.Request()
        req.start = conv.pose_stamped(*start, frame_id=frame_id)
        req.goal = conv.pose_stamped(*goal, frame_id=frame_id if goal_frame is None
                                     else goal_frame)
        return req

    def call_async(self, req):
        return self.client.call_async(req)

    def call(self, req, timeout: float = 60.0):
        """make_plan; returns (nav_msgs/Path or None on timeout, seconds)."""
        t0 = time.monotonic()
        fut = self.client.call_async(req)
        done = threading.Event()
        fut.add_done_callback(lambda f: done.set())
        if not done.wait(timeout):
            self.client.remove_pending_request(fut)
            return None, time.monotonic() - t0
        return fut.result().plan, time.monotonic() - t0

    def set_parameters(self, node_name: str, values: dict, timeout: float = 10.0):
        """Set parameters on a running node; returns [(successful, reason)] or None."""

        client = self._param_clients.get(node_name)
        if client is None:
            client = self.node.create_client(SetParameters, f"/{node_name}/set_parameters")
            self._param_clients[node_name] = client
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        fut = client.call_async(req)
        done = threading.Event()
        fut.add_done_callback(lambda f: done.set())
        if not done.wait(timeout):
            return None
        return [(r.successful, r.reason) for r in fut.result().results]

    def episode_events(self, episode_id: int):
        with self.lock:
            return {e["event"]: e for _, e in self.episodes if e["episode_id"] == episode_id}

    def last_episode_end(self, since: float = 0.0):
        with self.lock:
            ends = [e for t, e in self.episodes if t >= since and e["event"] == "end"]
        return ends[-1] if ends else None

    def samples(self, episode_id: int):
        with self.lock:
            return [s for _, s in self.profile if s.episode_id == episode_id]

    def decisions_for(self, episode_id: int):
        with self.lock:
            return [d for _, d in self.decisions if d.episode_id == episode_id]

    def cancel_goal(self, handle, timeout: float = 30.0):
        """Cancel an accepted goal; the cancel response, or None if none came in time."""
        return self._wait(self._action_call(handle.cancel_goal_async), timeout)

    def close(self):
        self._spinning = False
        try:
            self.executor.shutdown(timeout_sec=2.0)
        except Exception:  # noqa: BLE001
            pass
        try:
            self.node.destroy_node()
        except Exception:  # noqa: BLE001
            pass
        self._rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)


def finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)



class LifecycleManagerStandIn:
    """What nav2_lifecycle_manager does at bring-up (``autostart: true``), through a Monitor's
    node: ``configure`` every node in order, then ``activate`` every node, aborting the whole
    bring-up at the first transition that fails (as Nav2's manager does, leaving the rest
    untouched); after each activate it waits ``bond_timeout`` / 2 for the node's bond
    heartbeats on ``bond`` (id = node name), as the manager's bond does, and counts a node it
    does not hear as a failed bring-up. ``bond_timeout`` 0: no bonds (the manager's switch)."""

    def __init__(self, monitor: "Monitor", node_names, bond_timeout: float = 4.0,
                 transition_timeout: float = 60.0):
        self.mon = monitor
        self.names = list(node_names)
        self.bond_timeout = float(bond_timeout)
        self.timeout = float(transition_timeout)
        self.heard = {}  # bond id -> monotonic time of its last active heartbeat
        self.log = []  # (node, transition, result) in the order sent
        if self.bond_timeout > 0:
            from bond.msg import Status  # optional: built into the venv by scripts/build_msgs.py

            qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
            self._sub = monitor.node.create_subscription(Status, "bond", self._on_bond, qos)

    def _on_bond(self, msg) -> None:
        if msg.active:
            with self.mon.lock:
                self.heard[msg.id] = time.monotonic()

    def bring_up(self) -> tuple:
        """(True, "") when every node is active (and bonded), else (False, why) at the first
        failure; ``log`` holds every transition sent."""
        for transition in ("configure", "activate"):
            for name in self.names:
                sent = time.monotonic()
                ok = self.mon.lifecycle(name, transition, timeout=self.timeout)
                self.log.append((name, transition, ok))
                if not ok:
                    return False, f"{transition} of {name} failed ({ok}): bring-up aborted"
                if transition == "activate" and self.bond_timeout > 0:
                    if not self.mon.wait_for(lambda n=name: self.heard.get(n, 0.0) >= sent,
                                             self.bond_timeout / 2):
                        return False, (f"{name} unable to be reached by bond within "
                                       f"{self.bond_timeout / 2:g} s: bring-up aborted")
        return True, ""
