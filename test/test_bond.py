"""BondHeartbeat over DDS between real processes: a node process starts a bond, runs it for a few
seconds and stops it; a second process listens on `bond` as nav2_lifecycle_manager's end would.
It sees heartbeats at the period with the node's name as id and active = true, then active =
false after stop(). With the listener answering as a bondcpp sister (its own heartbeats, and
active = false once the node's stop arrives) the node reports the bond formed and falls silent
at the answer; with a silent listener the node repeats active = false for the disconnect
timeout (2 s), then stops.

Skipped only where bond/msg/Status does not import because no compiler exists to build the
stand-in (under CI=true that fails instead)."""
import json
import os
import statistics
import subprocess
import sys
import uuid

import pytest

from metareason_ros.nodes.bond_heartbeat import (DISCONNECT_TIMEOUT_S, HEARTBEAT_PERIOD_S,
                                                 HEARTBEAT_TIMEOUT_S)

DOMAIN_ID = "84"  # this file's own


@pytest.fixture(scope="module")
def bond_built():
    try:
        import bond.msg  # noqa: F401
    except ImportError:
        msg = ("bond/msg/Status does not import; build it with "
               "`.venv/bin/python scripts/build_msgs.py`")
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{msg} (CI=true: a missing build fails)")
        pytest.skip(msg)


SERVER = r'''
import json, sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from metareason_ros.nodes.bond_heartbeat import BondHeartbeat

name, run_s, after_s = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = rclpy.create_node(name)
bond = BondHeartbeat(node)
ex = SingleThreadedExecutor()
ex.add_node(node)

def spin(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)

# wait for the listener to be matched, so that it sees the first heartbeat
deadline = time.monotonic() + 30
while node.count_subscribers("bond") < 2 and time.monotonic() < deadline:
    spin(0.05)
bond.start()
spin(run_s)
out = {"formed": bond.formed, "sister_alive": bond.sister_alive, "active": bond.active,
       "id": bond.id, "instance_id": bond.instance_id}
bond.stop()
out["active_after_stop"] = bond.active
spin(after_s)
bond.close()
print("RESULT " + json.dumps(out), flush=True)
'''

LISTENER = r'''
import json, os, sys, time, uuid
import rclpy
from bond.msg import Status
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

bond_id, answer, stop_file = sys.argv[1], sys.argv[2] == "answer", sys.argv[3]
rclpy.init()
node = rclpy.create_node("bond_test_manager_" + uuid.uuid4().hex[:6])
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
pub = node.create_publisher(Status, "bond", QoSProfile(depth=5))
me = str(uuid.uuid4())
seen, state = [], {"sister": None, "answered_at": None}

def send(active):
    pub.publish(Status(id=bond_id, instance_id=me, active=active, heartbeat_timeout=4.0,
                       heartbeat_period=0.1))

def on_status(m):
    if m.instance_id == me:
        return
    now = time.monotonic()
    seen.append([now, m.id, m.instance_id, m.active, m.heartbeat_period, m.heartbeat_timeout])
    if not answer or m.id != bond_id:
        return
    if m.active and state["sister"] is None:
        state["sister"] = m.instance_id
        node.create_timer(0.1, lambda: state["answered_at"] is None and send(True))
    if not m.active and state["answered_at"] is None:
        state["answered_at"] = now
        send(False)

node.create_subscription(Status, "bond", on_status, qos)
end = time.monotonic() + 180
while time.monotonic() < end:  # until the test says the server has exited
    rclpy.spin_once(node, timeout_sec=0.01)
    if os.path.exists(stop_file):
        end = min(end, time.monotonic() + 0.3)
print("RESULT " + json.dumps({"seen": seen, "answered_at": state["answered_at"]}), flush=True)
'''


def _run(tmp_path, answer: bool, run_s: float, after_s: float):
    tag = uuid.uuid4().hex[:8]
    name = f"bond_test_server_{tag}"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=DOMAIN_ID)
    (tmp_path / "server.py").write_text(SERVER)
    (tmp_path / "listener.py").write_text(LISTENER)
    stop_file = tmp_path / "server_done"
    listener = subprocess.Popen(
        [sys.executable, str(tmp_path / "listener.py"), name, "answer" if answer else "silent",
         str(stop_file)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        server = subprocess.run([sys.executable, str(tmp_path / "server.py"), name, str(run_s),
                                 str(after_s)], env=env, capture_output=True, text=True,
                                timeout=120)
        stop_file.write_text("done")
        l_out, l_err = listener.communicate(timeout=60)
    finally:
        if listener.poll() is None:
            listener.kill()
            listener.communicate()
    assert server.returncode == 0, server.stdout[-2000:] + server.stderr[-2000:]
    assert listener.returncode == 0, l_out[-2000:] + l_err[-2000:]
    return name, _result(server.stdout, "the node"), _result(l_out, "the listener")


def _result(stdout: str, what: str):
    lines = [ln for ln in stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, f"{what} printed no result: {stdout[-2000:]}"
    return json.loads(lines[-1][len("RESULT "):])


def _heartbeats(seen, name):
    ours = [m for m in seen if m[1] == name]
    assert ours, f"no status with id {name!r} on bond: {seen[:5]}"
    assert len({m[2] for m in ours}) == 1  # one instance id: one bond
    assert all(m[4] == pytest.approx(HEARTBEAT_PERIOD_S) and
               m[5] == pytest.approx(HEARTBEAT_TIMEOUT_S) for m in ours)
    alive = [m for m in ours if m[3]]
    dead = [m for m in ours if not m[3]]
    assert alive and dead, ours
    assert max(m[0] for m in alive) < min(m[0] for m in dead)  # active, then only inactive
    gaps = [b[0] - a[0] for a, b in zip(alive, alive[1:])]
    return alive, dead, gaps


@pytest.mark.slow
def test_heartbeats_form_a_bond_and_stop_ends_it(bond_built, tmp_path):
    name, node, seen = _run(tmp_path, answer=True, run_s=3.0, after_s=1.5)
    assert node["id"] == name and node["formed"] and node["sister_alive"] and node["active"]
    assert node["active_after_stop"] is False
    alive, dead, gaps = _heartbeats(seen["seen"], name)
    assert alive[0][2] == node["instance_id"]
    assert len(alive) >= 20, len(alive)  # 3 s at 0.1 s
    assert 0.8 * HEARTBEAT_PERIOD_S <= statistics.median(gaps) <= 1.3 * HEARTBEAT_PERIOD_S, gaps
    # the listener answered the first active = false; the node's dead publishing ends there
    assert seen["answered_at"] is not None
    assert all(m[0] <= seen["answered_at"] + 0.25 for m in dead), (dead, seen["answered_at"])


@pytest.mark.slow
def test_without_an_answer_stop_repeats_inactive_for_the_disconnect_timeout(
        bond_built, tmp_path):
    name, node, seen = _run(tmp_path, answer=False, run_s=1.0, after_s=3.5)
    assert not node["formed"] and not node["sister_alive"]
    alive, dead, _ = _heartbeats(seen["seen"], name)
    span = dead[-1][0] - dead[0][0]
    assert 0.8 * DISCONNECT_TIMEOUT_S <= span <= DISCONNECT_TIMEOUT_S + 0.5, span
    assert len(dead) >= 20, len(dead)  # every 0.05 s for 2 s, less the loaded machine's misses
