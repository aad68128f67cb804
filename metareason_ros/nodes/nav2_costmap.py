"""Nav2-style global costmaps from a workspace, for tests and benchmarks of ``map_kind: costmap``.

What nav2_costmap_2d's inflation layer and costmap publisher produce, computed the same way:
cost 254 (lethal) on obstacle cells, 253 (inscribed) within the robot's inscribed radius of one,
``252 exp(-cost_scaling_factor (d - inscribed))`` out to ``inflation_radius``, 0 beyond; then
the publisher's translation to OccupancyGrid values (0 free, 1-98 inflation, 99 inscribed, 100
lethal, -1 unknown). Distances are Euclidean between cell centres, as the inflation layer's.
"""
from __future__ import annotations

import numpy as np

from . import conversions as conv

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
