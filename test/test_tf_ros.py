"""TfListener over DDS between real processes: a publisher process sends /tf_static map -> odom
(transient local, as tf2_ros's static broadcaster) and /tf odom -> base_link at 20 Hz for a few
seconds; a listener process composes the robot's pose in map, moves a goal from odom into map,
and, once the publisher stops, still gets the robot's latest pose (Nav2's semantics: no age
limit), while a frame nobody publishes fails after waiting the tolerance.
The /tf publisher's type hash is checked against ROS 2 Jazzy's tf2_msgs/msg/TFMessage.

Skipped only where neither tf2_ros nor tf2_msgs imports because no compiler exists to build
tf2_msgs (under CI=true that fails instead)."""
import json
import math
import os
import subprocess
import sys
import uuid

import pytest

from metareason_ros.nodes.tf_lookup import tf_backend

# /tf and /tf_static are global names: a domain of this run's own keeps concurrent runs apart
DOMAIN_ID = str(60 + os.getpid() % 40)
# tf2_msgs/msg/TFMessage in ROS 2 Jazzy (the hash of the real package's definition)
JAZZY_TFMESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
PUBLISH_S = 10.0  # long enough for discovery on a loaded 2-core machine


@pytest.fixture(scope="module")
def backend():
    name = tf_backend()
    if name is None:
        msg = ("neither tf2_ros nor tf2_msgs imports; build tf2_msgs with "
               "`.venv/bin/python scripts/build_msgs.py`")
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{msg} (CI=true: a missing build fails)")
        pytest.skip(msg)
    return name


PUBLISHER = r'''
import math, sys, time
import rclpy
from geometry_msgs.msg import TransformStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

publish_s, linger_s = float(sys.argv[1]), float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("tf_test_publisher_" + sys.argv[3])
static_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
tf_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
static_pub = node.create_publisher(TFMessage, "/tf_static", static_qos)
tf_pub = node.create_publisher(TFMessage, "/tf", tf_qos)

def transform(parent, child, x, y, yaw):
    t = TransformStamped()
    t.header.stamp = node.get_clock().now().to_msg()
    t.header.frame_id, t.child_frame_id = parent, child
    t.transform.translation.x, t.transform.translation.y = x, y
    t.transform.rotation.z, t.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return t

static_pub.publish(TFMessage(transforms=[transform("map", "odom", 1.0, 2.0, math.pi / 2)]))
t0 = time.monotonic()
k = 0
while time.monotonic() - t0 < publish_s:  # the robot drives along odom's x at 0.5 m/s
    x = 0.5 * (time.monotonic() - t0)
    tf_pub.publish(TFMessage(transforms=[transform("odom", "base_link", x, 0.0, 0.3)]))
    k += 1
    time.sleep(0.05)
print(f"published {k}", flush=True)
time.sleep(linger_s)  # /tf_static stays up; /tf has stopped
node.destroy_node()
rclpy.shutdown()
'''

LISTENER = r'''
import json, math, sys, time
import rclpy
from metareason_ros.nodes.tf_lookup import TfListener, TransformUnavailable

rclpy.init()
node = rclpy.create_node("tf_test_listener_" + sys.argv[1])
tf = TfListener(node)
out = {"backend": tf.backend, "poses": [], "before": None}

def spin(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)

def pose():
    return tf.lookup_pose("map", "base_link", 0.1)

try:
    pose()
except TransformUnavailable as exc:
    out["before"] = str(exc)
deadline = time.monotonic() + 20
while time.monotonic() < deadline and len(out["poses"]) < 10:
    spin(0.1)
    try:
        out["poses"].append(pose())
    except TransformUnavailable as exc:  # after the first pose: a refused lookup
        if out["poses"]:
            out.setdefault("misses", []).append(str(exc))
out["goal"] = tf.transform_pose(2.0, 0.0, 0.0, "odom", "map", 0.1)
hashes = [f"RIHS{i.topic_type_hash.version:02d}_{i.topic_type_hash.value.hex()}"
          for i in node.get_publishers_info_by_topic("/tf")]
out["tf_hashes"] = hashes
spin(float(sys.argv[2]))  # the publisher has stopped /tf by now
out["after"] = [pose() for _ in range(3)]
t0 = time.monotonic()
try:
    tf.lookup_pose("map", "base_footprint", 0.3)
except TransformUnavailable as exc:
    out["unknown"], out["unknown_wait_s"] = str(exc), time.monotonic() - t0
out["static_after"] = tf.lookup_pose("map", "odom", 0.1)
tf.close()
print("RESULT " + json.dumps(out), flush=True)
'''


@pytest.mark.slow
def test_listener_composes_tf_between_processes_and_keeps_the_latest(backend, tmp_path):
    tag = uuid.uuid4().hex[:8]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=DOMAIN_ID)
    (tmp_path / "pub.py").write_text(PUBLISHER)
    (tmp_path / "sub.py").write_text(LISTENER)
    pub = subprocess.Popen([sys.executable, str(tmp_path / "pub.py"), str(PUBLISH_S), "25", tag],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        sub = subprocess.run([sys.executable, str(tmp_path / "sub.py"), tag,
                              str(PUBLISH_S + 2.0)], env=env,
                             capture_output=True, text=True, timeout=90)
    finally:
        pub.kill()
        pub_out = pub.communicate()[0]
    lines = [ln for ln in sub.stdout.splitlines() if ln.startswith("RESULT ")]
    assert sub.returncode == 0 and lines, sub.stdout[-2000:] + sub.stderr[-2000:] + pub_out
    out = json.loads(lines[-1][len("RESULT "):])
    assert out["backend"] == backend
    if out["before"] is not None:  # asked before anything arrived
        assert "no transform from 'base_link' to 'map'" in out["before"]
    assert len(out["poses"]) == 10, out
    # odom is map rotated +90 deg at (1, 2): base_link at odom x = s is at map (1, 2 + s)
    xs = [p[0] for p in out["poses"]]
    ss = [p[1] - 2.0 for p in out["poses"]]
    assert xs == pytest.approx([1.0] * 10, abs=1e-9)
    assert all(0.0 <= s <= 0.5 * PUBLISH_S + 1e-9 for s in ss), ss
    assert ss[-1] > ss[0] and ss == sorted(ss), ss  # the latest transform, as the robot drives
    assert all(p[2] == pytest.approx(math.pi / 2 + 0.3) for p in out["poses"])
    # a goal 2 m along odom's x, in map
    assert out["goal"] == pytest.approx([1.0, 4.0, math.pi / 2])
    assert set(out["tf_hashes"]) == {JAZZY_TFMESSAGE_HASH}
    assert not out.get("misses"), out  # no lookup refused once TF was coming
    # once the publisher stops: the latest pose, seconds old, still answers (no age limit)
    assert out["after"][0][1] >= ss[-1] and out["after"] == [out["after"][0]] * 3, out
    # a frame nobody publishes: refused after waiting the tolerance, both frames named
    assert out["unknown"].startswith("no transform from 'base_footprint' to 'map': ")
    if backend == "tf2_msgs":
        assert "waited 0.30 s" in out["unknown"]
    assert 0.25 <= out["unknown_wait_s"] < 5.0, out
    assert out["static_after"] == pytest.approx([1.0, 2.0, math.pi / 2])
    assert "published" in pub_out
