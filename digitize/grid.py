"""2D occupancy grids with ROS `nav_msgs/OccupancyGrid` values, saved as nav2 map.pgm + map.yaml."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from digitize.atomic import atomic_open, write_text

UNKNOWN, FREE, OCCUPIED = -1, 0, 100
# nav2 map_server's trinary image values.
_PGM_FREE, _PGM_OCCUPIED, _PGM_UNKNOWN = 254, 0, 205


@dataclass
class OccupancyGrid:
    """data: (H, W) int8 of -1/0/100; row index = y, column index = x.

    resolution: metres per cell. origin: world (x, y) of the corner of cell (0, 0).
    """

    data: np.ndarray
    resolution: float
    origin: tuple[float, float]

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """World points (N, 2) to integer cells (N, 2) as (row, col); may fall outside the grid."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        col = np.floor((xy[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((xy[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return np.stack([row, col], axis=1)

    def centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World x (W,) and y (H,) of the cell centres."""
        h, w = self.data.shape
        xs = self.origin[0] + (np.arange(w) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(h) + 0.5) * self.resolution
        return xs, ys

    def save(self, folder: str | os.PathLike, *, stem: str = "map") -> tuple[Path, Path]:
        """Write `stem`.pgm and `stem`.yaml (nav2 map_server format) into `folder`."""
        folder = Path(folder)
        pgm, meta = folder / f"{stem}.pgm", folder / f"{stem}.yaml"
        image = np.full(self.data.shape, _PGM_UNKNOWN, dtype=np.uint8)
        image[self.data == FREE] = _PGM_FREE
        image[self.data == OCCUPIED] = _PGM_OCCUPIED
        image = np.flipud(image)  # the image's first row is the top of the map (largest y)
        h, w = image.shape
        with atomic_open(pgm, "wb") as f:
            f.write(f"P5\n{w} {h}\n255\n".encode("ascii"))
            f.write(image.tobytes())
        write_text(meta, yaml.safe_dump({
            "image": pgm.name, "mode": "trinary", "resolution": float(self.resolution),
            "origin": [float(self.origin[0]), float(self.origin[1]), 0.0], "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.25}, sort_keys=False))
        return pgm, meta
