"""ROS messages <-> core types, and the meta-reasoning topics' layouts: real message objects,
no ROS context."""
import math

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseStamped, PoseWithCovarianceStamped, Quaternion
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import Image

from metareason_ros.core.world.workspace import Workspace
from metareason_ros.data import SAMPLE_MAP
from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import protocol as proto


def _grid(width=4, height=3, res=0.5, origin=(1.0, -2.0), data=None):
    msg = OccupancyGrid()
    msg.header.frame_id = "map"
    msg.info.width, msg.info.height, msg.info.resolution = width, height, res
    msg.info.origin.position.x, msg.info.origin.position.y = origin
    msg.info.origin.orientation.w = 1.0
    msg.data = list(data) if data is not None else [0] * (width * height)
    return msg


# ----------------------------------------------------------------------------- poses
@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, math.pi - 1e-6, 3.0])
def test_yaw_quaternion_round_trip(yaw):
    assert conv.yaw_from_quaternion(conv.quaternion_from_yaw(yaw)) == pytest.approx(yaw, abs=1e-9)


def test_unnormalised_and_invalid_quaternions():
    q = conv.quaternion_from_yaw(1.2)
    q2 = Quaternion(x=q.x * 3, y=q.y * 3, z=q.z * 3, w=q.w * 3)
    assert conv.yaw_from_quaternion(q2) == pytest.approx(1.2)
    assert math.isnan(conv.yaw_from_quaternion(Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)))
    assert math.isnan(conv.yaw_from_quaternion(Quaternion(x=0.0, y=0.0, z=math.nan, w=1.0)))


def test_pose_types():
    ps = conv.pose_stamped(3.0, -4.5, 0.25, "map")
    assert ps.header.frame_id == "map"
    assert conv.pose_to_xyyaw(ps) == pytest.approx((3.0, -4.5, 0.25))
    assert conv.pose_to_xyyaw(ps.pose) == pytest.approx((3.0, -4.5, 0.25))
    pw = PoseWithCovarianceStamped()
    pw.pose.pose = ps.pose
    assert conv.pose_to_xyyaw(pw) == pytest.approx((3.0, -4.5, 0.25))
    nan = PoseStamped()
    nan.pose.position.x = math.nan
    assert math.isnan(conv.pose_to_xyyaw(nan)[0])
    with pytest.raises(conv.ConversionError):
        conv.pose_to_xyyaw("not a pose")


def test_path_round_trip_and_length():
    poses = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.5], [3.0, 10.0, -1.0]])
    msg = conv.path_to_msg(poses, "map")
    assert msg.header.frame_id == "map" and len(msg.poses) == 3
    assert all(p.header.frame_id == "map" for p in msg.poses)
    np.testing.assert_allclose(conv.path_from_msg(msg), poses, atol=1e-12)
    assert conv.path_length(poses) == pytest.approx(11.0)
    assert conv.path_from_msg(conv.path_to_msg(np.zeros((0, 3)))).shape == (0, 3)


# ----------------------------------------------------------------------------- grids
def test_occupancy_grid_rows_start_at_the_origin():
    data = [0] * 12
    data[1] = 100  # row 0 (the bottom row, at the origin), column 1
    data[4 * 2 + 3] = -1  # top row, last column: unknown
    ws = conv.occupancy_grid_to_workspace(_grid(data=data))
    assert ws.occupied.shape == (3, 4)
    assert ws.occupied[0, 1] and ws.occupied[2, 3] and ws.occupied.sum() == 2
    assert (ws.resolution, ws.origin_x, ws.origin_y) == (0.5, 1.0, -2.0)
    free_unknown = conv.occupancy_grid_to_workspace(_grid(data=data), unknown_is_occupied=False)
    assert not free_unknown.occupied[2, 3]
    # threshold: 64 is free, 65 occupied (map_server's 0.65)
    ws2 = conv.occupancy_grid_to_workspace(_grid(width=2, height=1, data=[64, 65]))
    assert ws2.occupied.tolist() == [[False, True]]


def test_workspace_to_grid_and_back():
    rng = np.random.default_rng(0)
    ws = Workspace(rng.random((7, 9)) < 0.3, 0.25, -3.0, 5.0)
    msg = conv.workspace_to_occupancy_grid(ws, "map")
    assert (msg.info.width, msg.info.height) == (9, 7) and len(msg.data) == 63
    back = conv.occupancy_grid_to_workspace(msg)
    np.testing.assert_array_equal(back.occupied, ws.occupied)
    assert (back.resolution, back.origin_x, back.origin_y) == (0.25, -3.0, 5.0)


@pytest.mark.parametrize("change, field", [
    (dict(data=[0] * 11), "data: length 11 does not match"),
    (dict(res=0.0), "info.resolution"),
    (dict(res=math.nan), "info.resolution"),
    (dict(width=0, data=[]), "info.width"),
    (dict(origin=(math.nan, 0.0)), "info.origin.position"),
])
def test_bad_grids_name_the_field(change, field):
    with pytest.raises(conv.ConversionError, match=field.replace("(", r"\(")):
        conv.occupancy_grid_to_workspace(_grid(**change))


def test_rotated_origin_is_rejected():
    msg = _grid()
    msg.info.origin.orientation = conv.quaternion_from_yaw(0.3)
    with pytest.raises(conv.ConversionError, match="rotated"):
        conv.occupancy_grid_to_workspace(msg)


# ----------------------------------------------------------------------------- images
def _image(pix, encoding="mono8", step=None):
    msg = Image()
    msg.height, msg.width = pix.shape
    msg.encoding = encoding
    msg.step = step or msg.width
    rows = np.zeros((msg.height, msg.step), dtype=np.uint8)
    rows[:, :msg.width] = pix
    msg.data = rows.tobytes()
    return msg


def test_image_thresholds_and_orientation():
    # top image row = top of the map; 0 occupied, 254 free, 205 unknown (map_server's PGM)
    pix = np.array([[0, 254, 205],
                    [254, 254, 254]], dtype=np.uint8)
    ws = conv.image_to_workspace(_image(pix), 0.1, (2.0, 3.0, 0.0))
    assert ws.occupied.tolist() == [[False, False, False], [True, False, True]]
    assert (ws.resolution, ws.origin_x, ws.origin_y) == (0.1, 2.0, 3.0)
    ws_u = conv.image_to_workspace(_image(pix), 0.1, unknown_is_occupied=False)
    assert ws_u.occupied[1].tolist() == [True, False, False]
    neg = conv.image_to_workspace(_image(255 - pix), 0.1, negate=1)
    np.testing.assert_array_equal(neg.occupied[1, :2], [True, False])
    padded = conv.image_to_workspace(_image(pix, "8UC1", step=8), 0.1)
    np.testing.assert_array_equal(padded.occupied, ws.occupied)


def test_image_path_matches_the_map_server_yaml_path():
    from PIL import Image as PILImage

    ws = Workspace.from_yaml(SAMPLE_MAP)
    with PILImage.open(SAMPLE_MAP.replace(".yaml", ".png")) as img:
        pix = np.asarray(img.convert("L"), dtype=np.uint8)
    ws_img = conv.image_to_workspace(_image(pix), 1.0, (0.0, 0.0, 0.0))
    np.testing.assert_array_equal(ws_img.occupied, ws.occupied)
    # and the image the demo would publish comes back the same
    back = conv.image_to_workspace(conv.workspace_to_image(ws), ws.resolution)
    np.testing.assert_array_equal(back.occupied, ws.occupied)


@pytest.mark.parametrize("mutate, field", [
    (lambda m: setattr(m, "encoding", "rgb8"), "encoding"),
    (lambda m: setattr(m, "data", m.data[:-3]), "data: length"),
    (lambda m: setattr(m, "step", 1), "step"),
])
def test_bad_images_name_the_field(mutate, field):
    msg = _image(np.zeros((4, 5), dtype=np.uint8))
    mutate(msg)
    with pytest.raises(conv.ConversionError, match=field):
        conv.image_to_workspace(msg, 0.1)
    with pytest.raises(conv.ConversionError, match="resolution"):
        conv.image_to_workspace(_image(np.zeros((4, 5), dtype=np.uint8)), 0.0)


# ----------------------------------------------------------------------------- topics
def test_profile_and_decision_layouts():
    msg = proto.profile_msg(123456789012, 7, 200, 0.071, 512.5, 700.0, 2.0)
    assert msg.layout.dim[0].label == ",".join(proto.PROFILE_FIELDS)
    assert msg.layout.dim[0].size == len(proto.PROFILE_FIELDS) == len(msg.data)
    s = proto.parse_profile(msg)
    assert (s.episode_id, s.step, s.steps, s.cost, s.first_cost) == (123456789012, 7, 200,
                                                                     512.5, 700.0)
    d = proto.parse_decision(proto.decision_msg(123456789012, 7, True, 0.4, 0.31, 361.0))
    assert d.stop and d.step == 7 and d.q == 0.4 and d.predicted_optimum == 361.0
    assert not proto.parse_decision(proto.decision_msg(1, 0, False)).stop
    short = proto.decision_msg(1, 0, False)
    short.data = [1.0, 0.0]
    with pytest.raises(ValueError, match="expected 6 values"):
        proto.parse_decision(short)
    bad = proto.profile_msg(1, 0, 10, 0.0, 1.0, 1.0, 1.0)
    bad.data = [math.nan] + list(bad.data[1:])
    with pytest.raises(ValueError):
        proto.parse_profile(bad)


def test_episode_messages_round_trip():
    info = {"episode_id": 2**45 + 3, "planner": "RRTstar", "steps": 200,
            "running_time_s": 2.0, "start": (1.0, 2.0, 0.5), "goal": (3.0, 4.0, -0.5),
            "map_stamp": 12.5, "first_cost": 700.25, "stop_reason": "metareasoner",
            "stop_step": 60, "final_cost": math.nan}
    msg = proto.episode_msg("end", info)
    assert msg.name == proto.EPISODE_NAME and msg.message == "end"
    back = proto.parse_episode(msg)
    assert back["episode_id"] == 2**45 + 3 and back["event"] == "end"
    assert back["start"] == (1.0, 2.0, 0.5) and back["goal"] == (3.0, 4.0, -0.5)
    assert back["first_cost"] == 700.25 and back["stop_step"] == 60
    assert math.isnan(back["final_cost"]) and back["stop_reason"] == "metareasoner"
    with pytest.raises(ValueError):
        proto.episode_msg("middle", info)
    other = proto.episode_msg("start", info)
    other.name = "something else"
    with pytest.raises(ValueError):
        proto.parse_episode(other)


def test_a_map_differs_by_its_obstacles_not_its_stamp():
    info = proto.parse_episode(proto.episode_msg("request", {
        "episode_id": 1, "map_stamp": 12.5, "map_fingerprint": "da373837a417cdf3"}))
    assert info["map_fingerprint"] == "da373837a417cdf3"
    # a costmap republished: another stamp, the same obstacles
    assert proto.map_mismatch(info, "da373837a417cdf3", 13.5) is None
    why = proto.map_mismatch(info, "0123456789abcdef", 12.5)
    assert "da373837a417cdf3" in why and "0123456789abcdef" in why
    # a planner that sends no fingerprint: the stamps decide
    old = {"episode_id": 1, "map_stamp": 12.5}
    assert proto.map_mismatch(old, "0123456789abcdef", 12.5) is None
    assert "stamp 12.5" in proto.map_mismatch(old, "0123456789abcdef", 13.5)
    assert proto.map_mismatch({"episode_id": 1, "map_stamp": math.nan}, None, 13.5) is None


def test_episode_ids_are_exact_in_float64():
    eid = (2**31 - 1 << 20) + 999_999
    assert proto.parse_profile(proto.profile_msg(eid, 0, 1, 0, 1, 1, 1)).episode_id == eid
    assert proto.parse_decision(proto.decision_msg(eid, 0, True)).episode_id == eid


def test_pose_is_plain_message():
    # The conversions never need a ROS context: building messages is plain Python.
    assert isinstance(conv.xyyaw_to_pose(1, 2, 3), Pose)
