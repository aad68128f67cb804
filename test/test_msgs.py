"""The interface packages built into the venv by scripts/build_msgs.py (called from
scripts/dev.sh): metareason_msgs imports, matches protocol.py's layouts and Nav2 Jazzy's
ComputePathToPose, ComputePathThroughPoses and IsPathValid (fields, constants, and the error-code
tables of nodes/interfaces.py), and works over DDS between two processes (Profile pub/sub, an
ActionServer/ActionClient round trip); the tf2_msgs, bond, map_msgs and nav2_msgs stand-ins have
Jazzy's definitions (TFMessage, OccupancyGridUpdate, ComputePathToPose, ComputePathThroughPoses
and IsPathValid: Jazzy's type hashes).

Skipped only where the set-up could not build the packages because no compiler (or no Python
headers) exists, and then only outside CI: under CI=true a missing build fails. With a
toolchain present, a missing or stale build fails."""
import json
import os
import re
import subprocess
import sys
import uuid

import pytest

from _scripts import load_script

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
build_msgs = load_script("build_msgs")

DOMAIN_ID = "87"  # this file's own; the names below are unique per run on top of that
HOW_TO_BUILD = ("rebuild it with `bash scripts/dev.sh` "
                "(or `.venv/bin/python scripts/build_msgs.py`)")


@pytest.fixture(scope="module")
def msgs():
    reason = build_msgs.toolchain_missing()
    if reason:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"metareason_msgs was not built: {reason} (CI=true: a missing build "
                        "fails instead of skipping)")
        pytest.skip(f"metareason_msgs was not built: {reason}")
    try:
        from metareason_msgs.action import ComputePathToPose
        from metareason_msgs.msg import Decision, Profile
    except ImportError as exc:
        pytest.fail(f"metareason_msgs does not import ({exc}); {HOW_TO_BUILD}; build log: "
                    "build/metareason_msgs.log")
    return ComputePathToPose, Profile, Decision


def test_build_is_current(msgs):
    checked = []
    for pkg in build_msgs.PACKAGES:
        if pkg.stand_in and build_msgs.installed_elsewhere(sys.prefix, pkg):
            continue  # a real tf2_msgs / bond is installed: the stand-in is not built
        stamp = os.path.join(sys.prefix, pkg.stamp_name)
        have = open(stamp).read().strip() if os.path.isfile(stamp) else None
        assert have == build_msgs.source_hash(pkg.name), (
            f"the installed {pkg.name} is older than {os.path.relpath(pkg.src, ROOT)}/ or the "
            f"requirements (or missing); " + HOW_TO_BUILD)
        checked.append(pkg.name)
    assert "metareason_msgs" in checked


def test_a_stand_in_is_skipped_where_another_installation_imports(tmp_path, monkeypatch):
    # a tf2_msgs ahead on sys.path (as a sourced apt ROS puts it): not ours, so not built
    (tmp_path / "tf2_msgs").mkdir()
    (tmp_path / "tf2_msgs" / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "tf2_msgs", raising=False)
    pkg = build_msgs.BY_NAME["tf2_msgs"]
    found = build_msgs.installed_elsewhere(sys.prefix, pkg)
    assert found == os.path.realpath(tmp_path / "tf2_msgs")
    assert pkg not in build_msgs.plan(sys.prefix, force=True)
    assert build_msgs.BY_NAME["metareason_msgs"] in build_msgs.plan(sys.prefix, force=True)


def _fields(cls):
    return list(cls.get_fields_and_field_types().items())


def test_message_layouts(msgs):
    from metareason_ros.nodes import protocol

    ComputePathToPose, Profile, Decision = msgs
    head = [("header", "std_msgs/Header"), ("episode_uuid", "unique_identifier_msgs/UUID")]
    prof = _fields(Profile)
    assert prof[:2] == head
    assert [name for name, _ in prof[2:]] == list(protocol.PROFILE_FIELDS)
    dec = _fields(Decision)
    assert dec[:2] == head
    assert [name for name, _ in dec[2:]] == list(protocol.DECISION_FIELDS)
    assert dict(dec)["stop"] == "boolean"
    assert dict(prof)["episode_id"] == dict(dec)["episode_id"] == "uint64"  # ids use 51 bits
    # nav2_msgs/action/ComputePathToPose (Jazzy): fields, types and error codes
    assert _fields(ComputePathToPose.Goal) == [
        ("goal", "geometry_msgs/PoseStamped"), ("start", "geometry_msgs/PoseStamped"),
        ("planner_id", "string"), ("use_start", "boolean")]
    assert _fields(ComputePathToPose.Result) == [
        ("path", "nav_msgs/Path"), ("planning_time", "builtin_interfaces/Duration"),
        ("error_code", "uint16"), ("error_msg", "string")]
    assert _fields(ComputePathToPose.Feedback) == [
        ("step", "uint32"), ("steps", "uint32"), ("best_cost", "double"),
        ("elapsed_s", "double")]
    R = ComputePathToPose.Result
    assert (R.NONE, R.UNKNOWN, R.INVALID_PLANNER, R.TF_ERROR, R.START_OUTSIDE_MAP,
            R.GOAL_OUTSIDE_MAP, R.START_OCCUPIED, R.GOAL_OCCUPIED, R.TIMEOUT,
            R.NO_VALID_PATH) == (0, *range(200, 209))


def _constants(cls) -> dict:
    return {k: v for k, v in vars(cls).items() if k.isupper() and isinstance(v, int)}


def test_through_poses_and_is_path_valid_are_nav2_jazzys(msgs):
    from metareason_msgs.action import ComputePathThroughPoses
    from metareason_msgs.srv import IsPathValid

    T = ComputePathThroughPoses
    assert _fields(T.Goal) == [
        ("goals", "sequence<geometry_msgs/PoseStamped>"), ("start", "geometry_msgs/PoseStamped"),
        ("planner_id", "string"), ("use_start", "boolean")]
    assert _fields(T.Result) == [
        ("path", "nav_msgs/Path"), ("planning_time", "builtin_interfaces/Duration"),
        ("error_code", "uint16"), ("error_msg", "string")]
    assert _fields(T.Feedback) == [
        ("leg", "uint32"), ("legs", "uint32"), ("step", "uint32"), ("steps", "uint32"),
        ("best_cost", "double"), ("elapsed_s", "double")]
    R = T.Result
    assert (R.NONE, R.UNKNOWN, R.INVALID_PLANNER, R.TF_ERROR, R.START_OUTSIDE_MAP,
            R.GOAL_OUTSIDE_MAP, R.START_OCCUPIED, R.GOAL_OCCUPIED, R.TIMEOUT, R.NO_VALID_PATH,
            R.NO_VIAPOINTS_GIVEN) == (0, *range(300, 310))
    # Jazzy's IsPathValid: the path alone (max_cost etc. came after Jazzy)
    assert _fields(IsPathValid.Request) == [("path", "nav_msgs/Path")]
    assert _fields(IsPathValid.Response) == [
        ("is_valid", "boolean"), ("invalid_pose_indices", "sequence<int32>")]


def test_error_code_tables_are_the_messages_constants(msgs):
    from metareason_msgs.action import ComputePathThroughPoses, ComputePathToPose

    from metareason_ros.nodes import interfaces

    assert interfaces.NAV2_ERROR_CODES == _constants(ComputePathToPose.Result)
    assert (interfaces.NAV2_THROUGH_POSES_ERROR_CODES
            == _constants(ComputePathThroughPoses.Result))
    assert interfaces.nav2_through_poses_error_code("NO_VIAPOINTS_GIVEN") == 309
    assert interfaces.nav2_through_poses_error_code("WRONG_FRAME") == 302
    assert interfaces.nav2_through_poses_error_code("INVALID_PLANNER_PARAM") == 301
    assert interfaces.nav2_through_poses_error_code("NO_MAP") == 300
    for get, name in ((interfaces.compute_path_to_pose, "ComputePathToPose"),
                      (interfaces.compute_path_through_poses, "ComputePathThroughPoses"),
                      (interfaces.is_path_valid, "IsPathValid")):
        cls, source = get()
        assert source in ("nav2_msgs", "metareason_msgs") and cls.__name__ == name
        if source == "metareason_msgs":
            assert cls.__module__.startswith("metareason_msgs.")


# ROS 2 Jazzy's type hash of tf2_msgs/msg/TFMessage (from the real package's definition)
JAZZY_TFMESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def _type_hash(module, type_name: str) -> str:
    """The hash rosidl wrote for `type_name` beside the module's install (share/<pkg>/...)."""
    prefix = re.sub(r"/lib/python3\.\d+/(site|dist)-packages/.*$", "",
                    os.path.abspath(module.__file__))
    with open(os.path.join(prefix, "share", type_name + ".json")) as f:
        return json.load(f)["type_hashes"][0]["hash_string"]


def test_stand_ins_have_jazzys_definitions(msgs):
    import bond.msg
    import tf2_msgs.msg

    assert _fields(tf2_msgs.msg.TFMessage) == [
        ("transforms", "sequence<geometry_msgs/TransformStamped>")]
    assert _type_hash(tf2_msgs.msg, "tf2_msgs/msg/TFMessage") == JAZZY_TFMESSAGE_HASH
    assert _fields(bond.msg.Status) == [
        ("header", "std_msgs/Header"), ("id", "string"), ("instance_id", "string"),
        ("active", "boolean"), ("heartbeat_timeout", "float"), ("heartbeat_period", "float")]
    C = bond.msg.Constants
    assert (C.DEAD_PUBLISH_PERIOD, C.DEFAULT_CONNECT_TIMEOUT, C.DEFAULT_HEARTBEAT_TIMEOUT,
            C.DEFAULT_DISCONNECT_TIMEOUT, C.DEFAULT_HEARTBEAT_PERIOD) == pytest.approx(
        (0.05, 10.0, 4.0, 2.0, 1.0))
    assert C.DISABLE_HEARTBEAT_TIMEOUT_PARAM == "/bond_disable_heartbeat_timeout"


# ROS 2 Jazzy's type hashes (nav2_msgs 1.3.7, map_msgs of navigation_msgs), as published in
# generated rosidl code / `ros2 topic info -v` output of real installations
JAZZY_HASHES = {
    "map_msgs/msg/OccupancyGridUpdate":
        "RIHS01_c4095b0be2e4363f8978a1570e0293ee093436f1e1c61d99b48502ac317025e8",
    "nav2_msgs/action/ComputePathToPose":
        "RIHS01_b11d50c914791956069419b8f4ad441e3c66fcfbd9461f8e87110b77dc6febe9",
    "nav2_msgs/action/ComputePathThroughPoses":
        "RIHS01_bb3cde2342f7eadfe65ed4dff5253edc37e44ae14a3fcee77272d7fef552440c",
    "nav2_msgs/srv/IsPathValid":
        "RIHS01_0949cf401a29b88bd6e2a8cd8c1df0ccd9374ca4e51557266eaab2b0a9db5778",
}


def test_map_msgs_and_nav2_msgs_stand_ins_have_jazzys_definitions(msgs):
    import map_msgs.msg
    import nav2_msgs.action
    import nav2_msgs.srv
    from metareason_msgs.action import ComputePathThroughPoses, ComputePathToPose
    from metareason_msgs.srv import IsPathValid

    assert _fields(map_msgs.msg.OccupancyGridUpdate) == [
        ("header", "std_msgs/Header"), ("x", "int32"), ("y", "int32"), ("width", "uint32"),
        ("height", "uint32"), ("data", "sequence<int8>")]
    N = nav2_msgs.action
    assert _fields(N.ComputePathToPose.Goal) == [
        ("goal", "geometry_msgs/PoseStamped"), ("start", "geometry_msgs/PoseStamped"),
        ("planner_id", "string"), ("use_start", "boolean")]
    assert _fields(N.ComputePathThroughPoses.Goal) == [
        ("goals", "sequence<geometry_msgs/PoseStamped>"), ("start", "geometry_msgs/PoseStamped"),
        ("planner_id", "string"), ("use_start", "boolean")]
    for action in (N.ComputePathToPose, N.ComputePathThroughPoses):
        assert _fields(action.Result) == [
            ("path", "nav_msgs/Path"), ("planning_time", "builtin_interfaces/Duration"),
            ("error_code", "uint16"), ("error_msg", "string")]
        assert _fields(action.Feedback) == []  # Nav2's feedback is empty
    assert N.ComputePathToPose.Result.NO_VALID_PATH == 208
    assert N.ComputePathThroughPoses.Result.NO_VIAPOINTS_GIVEN == 309
    assert _fields(nav2_msgs.srv.IsPathValid.Request) == [("path", "nav_msgs/Path")]
    assert _fields(nav2_msgs.srv.IsPathValid.Response) == [
        ("is_valid", "boolean"), ("invalid_pose_indices", "sequence<int32>")]
    # metareason_msgs has the same goals, results, error codes and IsPathValid (its feedback
    # differs: Nav2's is empty)
    for ours, nav2 in ((ComputePathToPose, N.ComputePathToPose),
                       (ComputePathThroughPoses, N.ComputePathThroughPoses)):
        assert _fields(ours.Goal) == _fields(nav2.Goal)
        assert _fields(ours.Result) == _fields(nav2.Result)
        assert _constants(ours.Result) == _constants(nav2.Result)
    assert _fields(IsPathValid.Request) == _fields(nav2_msgs.srv.IsPathValid.Request)
    assert _fields(IsPathValid.Response) == _fields(nav2_msgs.srv.IsPathValid.Response)
    for module, type_name in ((map_msgs.msg, "map_msgs/msg/OccupancyGridUpdate"),
                              (nav2_msgs.action, "nav2_msgs/action/ComputePathToPose"),
                              (nav2_msgs.action, "nav2_msgs/action/ComputePathThroughPoses"),
                              (nav2_msgs.srv, "nav2_msgs/srv/IsPathValid")):
        assert _type_hash(module, type_name) == JAZZY_HASHES[type_name], type_name


PREAMBLE = r'''
import json, sys, time
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from metareason_msgs.action import ComputePathToPose
from metareason_msgs.msg import Profile

action_name, topic = sys.argv[1], sys.argv[2]
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
rclpy.init()
'''

SERVER = PREAMBLE + r'''
from rclpy.action import ActionServer
from rclpy.executors import MultiThreadedExecutor
from geometry_msgs.msg import PoseStamped
node = rclpy.create_node("msgs_test_server")
pub = node.create_publisher(Profile, topic, QOS)
done = []

def execute(handle):
    goal = handle.request
    result = ComputePathToPose.Result()
    if goal.planner_id != "rrtstar":
        result.error_code = ComputePathToPose.Result.INVALID_PLANNER
        result.error_msg = f"no planner {goal.planner_id!r}"
        handle.abort()
        done.append(1)
        return result
    steps = 3
    for step in range(1, steps + 1):
        cost = 10.0 - step
        handle.publish_feedback(ComputePathToPose.Feedback(
            step=step, steps=steps, best_cost=cost, elapsed_s=0.01 * step))
        msg = Profile(episode_id=7, step=step, steps=steps, time_s=0.01 * step, cost=cost,
                      first_cost=9.0, running_time_s=0.5)
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.header.frame_id = "map"
        msg.episode_uuid.uuid = list(range(16))
        pub.publish(msg)
        time.sleep(0.05)
    start = goal.start if goal.use_start else PoseStamped()
    result.path.header.frame_id = goal.goal.header.frame_id
    result.path.poses = [start, goal.goal]
    result.planning_time.nanosec = 150_000_000
    result.error_code = ComputePathToPose.Result.NONE
    handle.succeed()
    done.append(1)
    return result

server = ActionServer(node, ComputePathToPose, action_name, execute)
executor = MultiThreadedExecutor()
executor.add_node(node)
deadline = time.monotonic() + 60
while len(done) < 2 and time.monotonic() < deadline:
    executor.spin_once(timeout_sec=0.1)
t_end = time.monotonic() + 1.0  # let the last result reach the client
while time.monotonic() < t_end:
    executor.spin_once(timeout_sec=0.1)
print("server done", len(done), flush=True)
'''

CLIENT = PREAMBLE + r'''
from rclpy.action import ActionClient
node = rclpy.create_node("msgs_test_client")
profiles, feedback = [], []
node.create_subscription(Profile, topic, profiles.append, QOS)
client = ActionClient(node, ComputePathToPose, action_name)
out = {"server_found": client.wait_for_server(timeout_sec=30.0)}

def wait(future, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not future.done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    return future.result() if future.done() else None

def send(goal):
    handle = wait(client.send_goal_async(goal, feedback_callback=lambda m: feedback.append(
        m.feedback)))
    if handle is None or not handle.accepted:
        return {"accepted": False}
    res = wait(handle.get_result_async())
    r = res.result
    return {"accepted": True, "status": res.status, "error_code": r.error_code,
            "error_msg": r.error_msg, "frame_id": r.path.header.frame_id,
            "poses": [[p.pose.position.x, p.pose.position.y] for p in r.path.poses],
            "planning_time_ns": r.planning_time.nanosec}

if out["server_found"]:
    goal = ComputePathToPose.Goal(planner_id="rrtstar", use_start=True)
    goal.goal.header.frame_id = "map"
    goal.goal.pose.position.x, goal.goal.pose.position.y = 4.0, 2.0
    goal.start.pose.position.x, goal.start.pose.position.y = 1.0, 1.0
    out["ok"] = send(goal)
    out["bad"] = send(ComputePathToPose.Goal(planner_id="nope"))
    deadline = time.monotonic() + 10
    while len(profiles) < 3 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
out["feedback"] = [[f.step, f.steps, f.best_cost] for f in feedback]
out["profiles"] = [[p.episode_id, p.step, p.steps, p.cost, p.header.frame_id,
                    [int(b) for b in p.episode_uuid.uuid]] for p in profiles]
print("RESULT " + json.dumps(out), flush=True)
'''


@pytest.mark.slow
def test_action_round_trip_and_pubsub_between_processes(msgs, tmp_path):
    from action_msgs.msg import GoalStatus

    ComputePathToPose = msgs[0]
    tag = uuid.uuid4().hex[:8]  # unique names: concurrent test runs on this machine never mix
    names = [f"msgs_test_{tag}/compute_path_to_pose", f"msgs_test_{tag}/profile"]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=DOMAIN_ID)
    (tmp_path / "server.py").write_text(SERVER)
    (tmp_path / "client.py").write_text(CLIENT)
    server = subprocess.Popen([sys.executable, str(tmp_path / "server.py"), *names], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        client = subprocess.run([sys.executable, str(tmp_path / "client.py"), *names], env=env,
                                capture_output=True, text=True, timeout=120)
        server_out, _ = server.communicate(timeout=70)
    finally:
        if server.poll() is None:
            server.kill()
            server.communicate()
    lines = [ln for ln in client.stdout.splitlines() if ln.startswith("RESULT ")]
    assert client.returncode == 0 and lines, client.stdout[-2000:] + client.stderr[-2000:]
    out = json.loads(lines[-1][len("RESULT "):])
    assert out["server_found"], "the action server (other process) was not discovered"
    ok, bad = out["ok"], out["bad"]
    assert ok["accepted"] and ok["status"] == GoalStatus.STATUS_SUCCEEDED, ok
    assert ok["error_code"] == ComputePathToPose.Result.NONE
    assert ok["frame_id"] == "map" and ok["poses"] == [[1.0, 1.0], [4.0, 2.0]]
    assert ok["planning_time_ns"] == 150_000_000
    assert bad["accepted"] and bad["status"] == GoalStatus.STATUS_ABORTED, bad
    assert bad["error_code"] == ComputePathToPose.Result.INVALID_PLANNER
    assert bad["error_msg"] == "no planner 'nope'"
    assert out["feedback"] == [[1, 3, 9.0], [2, 3, 8.0], [3, 3, 7.0]]
    assert out["profiles"] == [[7, s, 3, 10.0 - s, "map", list(range(16))] for s in (1, 2, 3)]
    assert server.returncode == 0 and "server done 2" in server_out, server_out[-2000:]
