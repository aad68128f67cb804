import math

import numpy as np
import pytest
import yaml
from PIL import Image

from metareason_ros.core.world.workspace import Workspace, WorkspaceError


def test_from_array_occupancy_values_and_unknown():
    grid = np.array([[0, 100, -1], [50, 70, 0]])
    ws = Workspace.from_array(grid, 0.5, (1.0, 2.0))
    assert ws.occupied.tolist() == [[False, True, True], [False, True, False]]
    ws2 = Workspace.from_array(grid, 0.5, (1.0, 2.0), unknown_is_occupied=False)
    assert ws2.occupied[0, 2] == False  # noqa: E712
    assert ws.size_m == (1.5, 1.0)
    assert ws.bounds == (1.0, 2.0, 2.5, 3.0)


def test_world_cell_round_trip():
    ws = Workspace(np.zeros((10, 20), bool), 0.25, -1.0, 3.0)
    col, row = ws.world_to_cell(-1.0 + 0.25 * 7 + 0.1, 3.0 + 0.25 * 4 + 0.2)
    assert (int(col), int(row)) == (7, 4)
    x, y = ws.cell_to_world(7, 4)
    assert math.isclose(x, -1.0 + 7.5 * 0.25) and math.isclose(y, 3.0 + 4.5 * 0.25)
    assert bool(ws.in_bounds(-0.99, 3.01)) and not bool(ws.in_bounds(-1.01, 3.5))
    assert not bool(ws.in_bounds(4.0, 3.5))  # x max is 4.0, exclusive


@pytest.mark.parametrize("kwargs, field", [
    (dict(occupied=np.zeros((0, 3), bool), resolution=1.0), "occupied"),
    (dict(occupied=np.zeros((3, 3), bool), resolution=0.0), "resolution"),
    (dict(occupied=np.zeros((3, 3), bool), resolution=-1.0), "resolution"),
    (dict(occupied=np.zeros((3, 3), bool), resolution=float("nan")), "resolution"),
    (dict(occupied=np.zeros((3, 3), bool), resolution=1.0, origin_x=float("nan")), "origin_x"),
])
def test_invalid_input_names_the_field(kwargs, field):
    with pytest.raises(WorkspaceError, match=field):
        Workspace(**kwargs)


def test_occupancy_data_length_mismatch():
    with pytest.raises(WorkspaceError, match="data: length 5"):
        Workspace.from_occupancy_data([0] * 5, 2, 3, 1.0)
    ws = Workspace.from_occupancy_data([0, 0, 100, 0, 0, 0], 2, 3, 1.0)
    assert ws.occupied[1, 0] and ws.occupied.sum() == 1  # row-major from the origin


def test_yaml_round_trip_and_image_orientation(tmp_path):
    occ = np.zeros((4, 6), bool)
    occ[0, 0] = True  # bottom-left cell: the last image row
    ws = Workspace(occ, 0.1, 2.0, -3.0)
    path = ws.to_yaml(str(tmp_path / "m.yaml"))
    pix = np.asarray(Image.open(tmp_path / "m.pgm"))
    assert pix[-1, 0] == 0 and pix[0, 0] == 254
    back = Workspace.from_yaml(path)
    assert np.array_equal(back.occupied, occ)
    assert (back.resolution, back.origin_x, back.origin_y) == (0.1, 2.0, -3.0)
    assert back.fingerprint() == ws.fingerprint()


def test_yaml_unknown_cells_and_negate(tmp_path):
    pix = np.array([[0, 205, 254]], dtype=np.uint8)  # occupied, unknown, free
    Image.fromarray(pix).save(tmp_path / "u.png")
    meta = {"image": "u.png", "resolution": 1.0, "origin": [0, 0, 0]}
    (tmp_path / "u.yaml").write_text(yaml.safe_dump(meta))
    assert Workspace.from_yaml(str(tmp_path / "u.yaml")).occupied.tolist() == [[True, True, False]]
    ws = Workspace.from_yaml(str(tmp_path / "u.yaml"), unknown_is_occupied=False)
    assert ws.occupied.tolist() == [[True, False, False]]
    meta["negate"] = 1
    (tmp_path / "n.yaml").write_text(yaml.safe_dump(meta))
    assert Workspace.from_yaml(str(tmp_path / "n.yaml")).occupied.tolist()[0][2] is True


def test_yaml_errors_name_the_field(tmp_path):
    with pytest.raises(WorkspaceError, match="does not exist"):
        Workspace.from_yaml(str(tmp_path / "nope.yaml"))
    (tmp_path / "a.yaml").write_text(yaml.safe_dump(
        {"image": "missing.pgm", "resolution": 1.0, "origin": [0, 0, 0]}))
    with pytest.raises(WorkspaceError, match="'image' names 'missing.pgm'"):
        Workspace.from_yaml(str(tmp_path / "a.yaml"))
    (tmp_path / "b.yaml").write_text(yaml.safe_dump({"image": "x.png", "origin": [0, 0, 0]}))
    with pytest.raises(WorkspaceError, match="missing field 'resolution'"):
        Workspace.from_yaml(str(tmp_path / "b.yaml"))
    Workspace.from_array(np.zeros((2, 3), bool), 1.0).to_yaml(str(tmp_path / "c.yaml"))
    good = yaml.safe_load((tmp_path / "c.yaml").read_text())
    for key, value in (("resolution", "abc"), ("negate", "x"), ("occupied_thresh", None),
                       ("free_thresh", float("nan")), ("origin", [0, "left", 0])):
        (tmp_path / "d.yaml").write_text(yaml.safe_dump({**good, key: value}))
        with pytest.raises(WorkspaceError, match=f"field '{key}' must be a number"):
            Workspace.from_yaml(str(tmp_path / "d.yaml"))
