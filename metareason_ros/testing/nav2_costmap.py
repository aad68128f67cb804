"""Nav2-style global costmaps from a workspace, for tests and benchmarks of ``map_kind: costmap``.

What nav2_costmap_2d's inflation layer and costmap publisher produce, computed the same way:
cost 254 (lethal) on obstacle cells, 253 (inscribed) within the robot's inscribed radius of one,
``252 exp(-cost_scaling_factor (d - inscribed))`` out to ``inflation_radius``, 0 beyond; then
the publisher's translation to OccupancyGrid values (0 free, 1-98 inflation, 99 inscribed, 100
lethal, -1 unknown). Distances are Euclidean between cell centres, as the inflation layer's.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from metareason_ros.nodes import conversions as conv
from metareason_ros.core.world.workspace import Workspace

LETHAL, INSCRIBED, NO_INFORMATION = 254, 253, 255


def translate(cost: np.ndarray) -> np.ndarray:
    """Costmap costs (0-255) -> OccupancyGrid values, as Nav2's costmap publisher does."""
    cost = np.asarray(cost, dtype=np.int32)
    out = np.where(cost == 0, 0, 1 + (97 * (cost - 1)) // 251)
    out = np.where(cost == INSCRIBED, 99, out)
    out = np.where(cost == LETHAL, 100, out)
    out = np.where(cost == NO_INFORMATION, -1, out)
    return out.astype(np.int8)


def inflated_costs(occupied: np.ndarray, resolution: float, inscribed_radius: float,
                   inflation_radius: float, cost_scaling_factor: float = 3.0,
                   unknown: np.ndarray | None = None) -> np.ndarray:
    """Costs (0-255) of an inflated costmap over ``occupied`` (bool, rows from the origin)."""
    # scipy submodules: 0.2-0.6 s, only where used
    from scipy.ndimage import distance_transform_edt

    occ = np.asarray(occupied, dtype=bool)
    if occ.any():
        d = distance_transform_edt(~occ) * float(resolution)
    else:
        d = np.full(occ.shape, np.inf)
    cost = np.zeros(occ.shape, dtype=np.int32)
    band = (d > inscribed_radius) & (d <= inflation_radius)
    cost[band] = (252.0 * np.exp(-cost_scaling_factor * (d[band] - inscribed_radius))) \
        .astype(np.int32)
    cost[(d <= inscribed_radius) & ~occ] = INSCRIBED
    cost[occ] = LETHAL
    if unknown is not None:
        cost[np.asarray(unknown, dtype=bool) & ~occ] = NO_INFORMATION
    return cost


def costmap_msg(ws, inscribed_radius: float, inflation_radius: float,
                cost_scaling_factor: float = 3.0, frame_id: str = "map", stamp=None):
    """A nav_msgs/OccupancyGrid as Nav2 publishes ``global_costmap/costmap`` for ``ws``."""
    small = type(ws)(np.zeros((1, 1), dtype=bool), ws.resolution, ws.origin_x, ws.origin_y)
    msg = conv.workspace_to_occupancy_grid(small, frame_id, stamp)  # the header and geometry
    msg.info.width, msg.info.height = ws.width, ws.height
    values = translate(inflated_costs(ws.occupied, ws.resolution, inscribed_radius,
                                      inflation_radius, cost_scaling_factor))
    msg.data = values.tobytes()
    return msg


def rooms_map(cells: int, resolution: float = 0.05, room_m: float = 10.0,
              door_m: float = 1.2):
    """A building-like Workspace of at least ``cells`` cells (square): rooms of ``room_m``
    metres, walls 0.2 m thick with a ``door_m`` door in the middle of every wall, a closed
    border. Returns (workspace, room centres as (x, y) tuples)."""
    n = int(np.ceil(np.sqrt(cells)))
    occ = np.zeros((n, n), dtype=bool)
    t = max(1, int(round(0.2 / resolution)))
    occ[:t, :] = occ[-t:, :] = occ[:, :t] = occ[:, -t:] = True
    room = int(round(room_m / resolution))
    door = int(round(door_m / resolution))
    for k in range(room, n - t, room):
        occ[k:k + t, :] = True
        occ[:, k:k + t] = True
    for k in range(room, n - t, room):  # a door in each wall segment between two crossings
        for a in range(0, n, room):
            mid = a + room // 2
            if mid + door // 2 < n - t:
                occ[k:k + t, mid - door // 2:mid + door // 2] = False
                occ[mid - door // 2:mid + door // 2, k:k + t] = False
    centres = [((a + room / 2) * resolution, (b + room / 2) * resolution)
               for a in range(0, n - room + 1, room) for b in range(0, n - room + 1, room)]
    return Workspace(occ, resolution, 0.0, 0.0), centres


def with_box(ws, x: float, y: float, half_m: float):
    """``ws`` with a square obstacle of half side ``half_m`` centred at (x, y) (a moving
    obstacle's position)."""
    occ = ws.occupied.copy()
    c, r = ws.world_to_cell(x, y)
    h = int(round(half_m / ws.resolution))
    occ[max(0, r - h):r + h + 1, max(0, c - h):c + h + 1] = True
    return Workspace(occ, ws.resolution, ws.origin_x, ws.origin_y)


class CostmapRepublisher:
    """Publishes costmap messages on ``publisher`` at ``rate_hz`` in a thread of its own,
    cycling through ``msgs`` (each re-stamped), as Nav2's costmap publisher does with
    ``always_send_full_costmap``; ``published`` counts them."""

    def __init__(self, node, publisher, msgs, rate_hz: float = 1.0):
        self._node, self._pub, self._msgs = node, publisher, list(msgs)
        self._period = 1.0 / rate_hz
        self.published = 0
        self._running = True
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        t_next = time.monotonic()
        while self._running:
            msg = self._msgs[self.published % len(self._msgs)]
            msg.header.stamp = self._node.get_clock().now().to_msg()
            try:
                self._pub.publish(msg)
            except Exception:  # noqa: BLE001 - node destroyed at the end
                return
            self.published += 1
            t_next += self._period
            time.sleep(max(0.0, t_next - time.monotonic()))

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=5.0)
