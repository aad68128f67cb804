"""Occupancy-grid workspaces: the map a robot plans on, in ROS conventions.

Row 0 of ``occupied`` is the bottom of the map (the row that touches the origin), exactly like
``nav_msgs/OccupancyGrid.data``; map_server images store the top row first, so loading flips them.
Unknown cells count as occupied unless asked otherwise: a planner must not drive into the unknown.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import hashlib


class WorkspaceError(ValueError):
    """Invalid map input; the message names the offending field and how to fix it."""


@dataclass(frozen=True)
class Workspace:
    """A 2D occupancy grid with resolution (m/cell) and origin (world pose of cell (0, 0)'s corner)."""

    occupied: np.ndarray  # bool, shape (height, width), row 0 at y = origin_y
    resolution: float
    origin_x: float = 0.0
    origin_y: float = 0.0

    def __post_init__(self):
        occ = np.asarray(self.occupied)
        if occ.ndim != 2 or occ.size == 0:
            raise WorkspaceError(
                f"occupied: expected a non-empty 2D grid, got shape {occ.shape}; "
                "pass an array of shape (height, width)")
        if not _finite_positive(self.resolution):
            raise WorkspaceError(
                f"resolution: must be a finite number > 0 (metres per cell), got {self.resolution!r}")
        for name in ("origin_x", "origin_y"):
            if not math.isfinite(float(getattr(self, name))):
                raise WorkspaceError(f"{name}: must be finite, got {getattr(self, name)!r}")
        occ = np.ascontiguousarray(occ.astype(bool))
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "resolution", float(self.resolution))
        object.__setattr__(self, "origin_x", float(self.origin_x))
        object.__setattr__(self, "origin_y", float(self.origin_y))

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_array(cls, grid, resolution: float, origin=(0.0, 0.0), *,
                   unknown_is_occupied: bool = True, occupied_threshold: int = 65) -> "Workspace":
        """Build from a bool grid or an OccupancyGrid-style int grid (-1 unknown, 0..100)."""
        arr = np.asarray(grid)
        if arr.ndim != 2 or arr.size == 0:
            raise WorkspaceError(
                f"grid: expected a non-empty 2D array, got shape {arr.shape}")
        if arr.dtype == bool:
            occ = arr
        else:
            if np.issubdtype(arr.dtype, np.floating) and not np.all(np.isfinite(arr)):
                raise WorkspaceError("grid: contains NaN or infinite values; use -1 for unknown")
            unknown = arr < 0
            occ = (arr >= occupied_threshold) | (unknown & unknown_is_occupied)
        ox, oy = _origin_xy(origin)
        return cls(occ, resolution, ox, oy)

    @classmethod
    def from_occupancy_data(cls, data, width: int, height: int, resolution: float,
                            origin=(0.0, 0.0), **kwargs) -> "Workspace":
        """Build from the flat, row-major ``data`` of a nav_msgs/OccupancyGrid."""
        if int(width) <= 0 or int(height) <= 0:
            raise WorkspaceError(f"info.width/info.height: must be > 0, got {width} x {height}")
        flat = np.asarray(data, dtype=np.int16).ravel()
        if flat.size != int(width) * int(height):
            raise WorkspaceError(
                f"data: length {flat.size} does not match info.width x info.height = "
                f"{width} x {height} = {int(width) * int(height)}")
        return cls.from_array(flat.reshape(int(height), int(width)), resolution, origin, **kwargs)

    @classmethod
    def from_yaml(cls, path: str, *, unknown_is_occupied: bool = True) -> "Workspace":
        """Load a map_server map (YAML beside a PGM/PNG whose first row is the map's top)."""
        import yaml  # yaml, PIL: only for map files (PIL ~0.1 s)
        from PIL import Image  # as above

        if not os.path.isfile(path):
            raise WorkspaceError(f"map yaml: file {path!r} does not exist")
        with open(path, encoding="utf-8") as f:
            try:
                meta = yaml.safe_load(f)
            except yaml.YAMLError as exc:
                raise WorkspaceError(f"map yaml {path!r}: not valid YAML ({exc})") from exc
        if not isinstance(meta, dict):
            raise WorkspaceError(f"map yaml {path!r}: expected a mapping with 'image', "
                                 "'resolution' and 'origin'")
        for key in ("image", "resolution", "origin"):
            if key not in meta:
                raise WorkspaceError(f"map yaml {path!r}: missing field '{key}'")
        image_path = meta["image"]
        if not os.path.isabs(image_path):
            image_path = os.path.join(os.path.dirname(os.path.abspath(path)), image_path)
        if not os.path.isfile(image_path):
            raise WorkspaceError(
                f"map yaml {path!r}: field 'image' names {meta['image']!r}, which does not exist "
                f"(looked for {image_path})")

        def number(key, raw):
            try:
                out = float(raw)
            except (TypeError, ValueError):
                out = math.nan
            if not math.isfinite(out):
                raise WorkspaceError(f"map yaml {path!r}: field '{key}' must be a number, got "
                                     f"{raw!r}")
            return out

        origin = meta["origin"]
        if not isinstance(origin, (list, tuple)) or len(origin) < 2:
            raise WorkspaceError(f"map yaml {path!r}: field 'origin' must be [x, y, yaw]")
        origin = [number("origin", v) for v in origin]
        if len(origin) > 2 and abs(origin[2]) > 1e-9:
            raise WorkspaceError(
                f"map yaml {path!r}: field 'origin' has yaw {origin[2]}; rotated maps are not "
                "supported, rotate the image and set yaw to 0")
        resolution = number("resolution", meta["resolution"])
        negate = int(number("negate", meta.get("negate", 0)))
        occ_t = number("occupied_thresh", meta.get("occupied_thresh", 0.65))
        free_t = number("free_thresh", meta.get("free_thresh", 0.196))
        mode = str(meta.get("mode", "trinary"))
        with Image.open(image_path) as img:
            pix = np.asarray(img.convert("L"), dtype=np.float64)
        p = pix / 255.0 if negate else (255.0 - pix) / 255.0
        occupied = p > occ_t
        if mode == "trinary" or mode == "scale":
            unknown = (p >= free_t) & ~occupied
            if unknown_is_occupied:
                occupied = occupied | unknown
        elif mode != "raw":
            raise WorkspaceError(f"map yaml {path!r}: field 'mode' must be trinary, scale or raw")
        return cls(np.flipud(occupied), resolution, origin[0], origin[1])

    def to_yaml(self, path: str, image_name: str | None = None) -> str:
        """Write a map_server YAML + PGM pair (0 = occupied, 254 = free); returns the YAML path."""
        import yaml  # yaml, PIL: only for map files (PIL ~0.1 s)
        from PIL import Image  # as above

        base = os.path.splitext(path)[0]
        image_name = image_name or os.path.basename(base) + ".pgm"
        pix = np.where(np.flipud(self.occupied), 0, 254).astype(np.uint8)
        Image.fromarray(pix, mode="L").save(os.path.join(os.path.dirname(path) or ".", image_name))
        meta = {"image": image_name, "resolution": self.resolution,
                "origin": [self.origin_x, self.origin_y, 0.0], "negate": 0,
                "occupied_thresh": 0.65, "free_thresh": 0.196, "mode": "trinary"}
        with open(path, "w", encoding="utf-8") as f:
            yaml.safe_dump(meta, f, sort_keys=False)
        return path

    # ----------------------------------------------------------------- geometry
    @property
    def height(self) -> int:
        return int(self.occupied.shape[0])

    @property
    def width(self) -> int:
        return int(self.occupied.shape[1])

    @property
    def size_m(self) -> tuple[float, float]:
        return self.width * self.resolution, self.height * self.resolution

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) in metres."""
        w, h = self.size_m
        return self.origin_x, self.origin_y, self.origin_x + w, self.origin_y + h

    def world_to_cell(self, x, y):
        """World metres -> integer (col, row); may lie outside the grid (check ``in_bounds``)."""
        col = np.floor((np.asarray(x, dtype=float) - self.origin_x) / self.resolution).astype(int)
        row = np.floor((np.asarray(y, dtype=float) - self.origin_y) / self.resolution).astype(int)
        return col, row

    def cell_to_world(self, col, row):
        """Integer (col, row) -> world metres of the cell's centre."""
        x = self.origin_x + (np.asarray(col, dtype=float) + 0.5) * self.resolution
        y = self.origin_y + (np.asarray(row, dtype=float) + 0.5) * self.resolution
        return x, y

    def in_bounds(self, x, y):
        xmin, ymin, xmax, ymax = self.bounds
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        return (x >= xmin) & (x < xmax) & (y >= ymin) & (y < ymax)

    def fingerprint(self) -> str:
        """A stable content hash: same grid, resolution and origin give the same string.
        Computed once (the grid is read-only), since every per-map cache looks it up."""
        fp = self.__dict__.get("_fingerprint")
        if fp is None:
            h = hashlib.sha256()
            h.update(np.packbits(self.occupied).tobytes())
            h.update(np.asarray(self.occupied.shape, dtype=np.int64).tobytes())
            h.update(np.asarray([self.resolution, self.origin_x, self.origin_y]).tobytes())
            fp = h.hexdigest()[:16]
            object.__setattr__(self, "_fingerprint", fp)
        return fp


def _finite_positive(v) -> bool:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return False
    return math.isfinite(v) and v > 0


def _origin_xy(origin) -> tuple[float, float]:
    try:
        ox, oy = float(origin[0]), float(origin[1])
    except (TypeError, ValueError, IndexError) as exc:
        raise WorkspaceError(f"origin: expected (x, y) or (x, y, yaw), got {origin!r}") from exc
    if not (math.isfinite(ox) and math.isfinite(oy)):
        raise WorkspaceError(f"origin: must be finite, got {origin!r}")
    if len(origin) > 2 and abs(float(origin[2])) > 1e-9:
        raise WorkspaceError(f"origin: yaw {origin[2]} not supported; rotated maps must be "
                             "rotated into the grid with yaw 0")
    return ox, oy
