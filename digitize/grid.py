"""2D occupancy grids with ROS `nav_msgs/OccupancyGrid` values, saved as nav2 map.pgm + map.yaml."""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from digitize.atomic import atomic_open, write_text
from digitize.errors import MapFileError
from digitize.yamlio import load_yaml

log = logging.getLogger(__name__)

UNKNOWN, FREE, OCCUPIED = -1, 0, 100
# nav2 map_server's trinary image values.
_PGM_FREE, _PGM_OCCUPIED, _PGM_UNKNOWN = 254, 0, 205
# Loaders take a cell as free when (255 - value) / 255 < free_thresh; unknown's 205 gives 0.196..,
# so with nav2's default of 0.25 unknown space would load as free. ROS map_saver writes 0.196.
_FREE_THRESH = 0.196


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

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: which world points (N, 2) fall on a cell of the grid."""
        return self.located(xy)[2]

    def at(self, xy: np.ndarray) -> np.ndarray:
        """(N,) the grid's values at world points (N, 2); UNKNOWN off the grid."""
        row, col, inside = self.located(xy)
        out = np.full(len(inside), UNKNOWN, dtype=np.int8)
        out[inside] = self.data[row[inside].astype(np.intp), col[inside].astype(np.intp)]
        return out

    def located(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rows and columns of world points (N, 2), as floats (whole numbers, so compared
        exactly, and no integer overflow far off the grid), and which of them fall on it: one
        pass, where `at` worked the cells out twice (a teammate's camera record is read at
        every free cell of the team's grid)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        col = np.floor((xy[:, 0] - self.origin[0]) / self.resolution)
        row = np.floor((xy[:, 1] - self.origin[1]) / self.resolution)
        h, w = self.data.shape
        return row, col, (row >= 0) & (row < h) & (col >= 0) & (col < w)

    def count_known(self) -> int:
        """How many cells are free or occupied."""
        return int(np.count_nonzero(self.data != UNKNOWN))

    def cropped(self, *, margin: int = 0) -> OccupancyGrid:
        """The grid cut down to its known cells' bounding box plus `margin` cells, within its
        own bounds (itself when nothing is known)."""
        known = self.data != UNKNOWN
        if not known.any():
            return self
        rows, cols = np.nonzero(known.any(axis=1))[0], np.nonzero(known.any(axis=0))[0]
        h, w = self.data.shape
        r0, r1 = max(rows[0] - margin, 0), min(rows[-1] + 1 + margin, h)
        c0, c1 = max(cols[0] - margin, 0), min(cols[-1] + 1 + margin, w)
        return OccupancyGrid(self.data[r0:r1, c0:c1].copy(), self.resolution,
                             (self.origin[0] + c0 * self.resolution,
                              self.origin[1] + r0 * self.resolution))

    def centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World x (W,) and y (H,) of the cell centres."""
        h, w = self.data.shape
        xs = self.origin[0] + (np.arange(w) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(h) + 0.5) * self.resolution
        return xs, ys

    def around(self, xy, reach: float) -> tuple[tuple[slice, slice], np.ndarray]:
        """The cells whose centres lie within `reach` of the world point `xy` = (x, y) along
        each axis: their window, as (rows, cols) slices of `data`, and each one's centre
        distance to `xy`, (h, w). Only that window can hold the cells within `reach` of it."""
        x, y = xy
        xs, ys = self.centers()
        c0, c1 = np.searchsorted(xs, [x - reach, x + reach])
        r0, r1 = np.searchsorted(ys, [y - reach, y + reach])
        window = (slice(r0, r1), slice(c0, c1))
        return window, self.distances(window, xy)

    def distances(self, window: tuple[slice, slice], xy) -> np.ndarray:
        """(h, w): the distance from the world point `xy` to each cell centre of `window`
        ((rows, cols) slices of `data`, as `around` gives)."""
        h, w = self.data.shape
        rows, cols = np.arange(*window[0].indices(h)), np.arange(*window[1].indices(w))
        gx, gy = np.meshgrid(self.origin[0] + (cols + 0.5) * self.resolution,
                             self.origin[1] + (rows + 0.5) * self.resolution)
        return np.hypot(gx - xy[0], gy - xy[1])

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
            # Rounded to the nanometre: an origin summed from cells reads -0.5500000000000007.
            "origin": [round(float(self.origin[0]), 9), round(float(self.origin[1]), 9), 0.0],
            "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": _FREE_THRESH}, sort_keys=False))
        return pgm, meta

    @classmethod
    def load(cls, meta: str | os.PathLike) -> OccupancyGrid:
        """Read a nav2 map (`meta` the YAML, its image beside it) written by `save`, or any
        trinary one: dark cells occupied, light ones free, the rest unknown."""
        import cv2

        meta = Path(meta)
        info = load_yaml(meta, MapFileError)
        missing = [k for k in ("image", "resolution", "origin") if k not in info]
        if missing:
            raise MapFileError(f"{meta}: not a nav2 map: no {', '.join(missing)} (a map.yaml "
                               "names its image, resolution and origin)")
        origin = info["origin"]
        if not isinstance(origin, list) or len(origin) not in (2, 3):
            raise MapFileError(f"{meta}: origin: expected [x, y, yaw], got {origin!r}")
        resolution = _map_number(meta, "resolution", info["resolution"])
        x0, y0, *yaw = (_map_number(meta, "origin", v) for v in origin)
        occupied = _map_number(meta, "occupied_thresh", info.get("occupied_thresh", 0.65))
        free = _map_number(meta, "free_thresh", info.get("free_thresh", _FREE_THRESH))
        if not (math.isfinite(resolution) and resolution > 0):
            raise MapFileError(f"{meta}: resolution: {resolution:g} is not a positive number")
        if not (math.isfinite(x0) and math.isfinite(y0)):
            raise MapFileError(f"{meta}: origin: ({x0:g}, {y0:g}) is not a finite position")
        if yaw and yaw[0]:   # as most of nav2 does; said, since the map then lies turned
            log.warning("%s: origin yaw %s ignored: the map is read unrotated", meta, yaw[0])
        image = cv2.imread(str(meta.parent / str(info["image"])), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise MapFileError(f"{meta}: image {info['image']!r} cannot be read")
        p = (255 - np.flipud(image).astype(np.float64)) / 255  # occupancy probability
        if info.get("negate"):
            p = 1 - p
        data = np.full(image.shape, UNKNOWN, np.int8)
        data[p > occupied] = OCCUPIED
        data[p < free] = FREE
        return cls(data, resolution, (x0, y0))


def _map_number(meta: Path, name: str, value) -> float:
    """A map.yaml's field `name` as a float, or one line naming the file and the field."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MapFileError(f"{meta}: {name}: {value!r} is not a number")
    return float(value)


class LogOddsGrid:
    """A growing 2D log-odds occupancy grid, updated from rays (sensor origin -> hit).

    Cells along each ray become more likely free, the end cell more likely occupied; all rays of
    one update are traced together with numpy (no per-cell Python loop), and each cell is
    updated at most once per update.

    A cell's value (`to_grid`) has hysteresis: it becomes occupied when its log-odds reach
    `occupied_above` and free when they fall to `free_below`, and keeps the last of the two in
    between. A known cell never turns unknown again: a cell on an obstacle's face, grazed by
    some rays and hit by others, would otherwise flicker between occupied and unknown, and
    every flicker is a frontier that comes and goes.
    """

    def __init__(self, *, resolution: float = 0.05, hit: float = 0.85, miss: float = -0.4,
                 clamp: tuple[float, float] = (-2.0, 3.5), occupied_above: float = 0.6,
                 free_below: float = -0.6, chunk: float = 8.0):
        self.resolution = resolution
        if not clamp[0] <= 0 <= clamp[1]:
            raise ValueError(f"clamp {clamp}: must hold 0, the log-odds of an unseen cell")
        self.hit, self.miss, self.clamp = hit, miss, clamp
        self.occupied_above, self.free_below = occupied_above, free_below
        self._chunk = max(int(chunk / resolution), 16)  # growth step, cells
        self.origin = np.zeros(2)
        self.log_odds = np.zeros((0, 0), dtype=np.float32)
        self._value = np.zeros((0, 0), dtype=np.int8)   # ROS values, kept by `_settle`
        self._known = 0   # cells of `_value` not UNKNOWN, kept by `_settle`

    def update(self, origins: np.ndarray, ends: np.ndarray, *, hits: np.ndarray | None = None
               ) -> None:
        """Rays from `origins` (N, 2) to `ends` (N, 2), world metres. hits: (N,) bool, whether
        the ray ended on an obstacle (default all); a ray that did not is free to its end."""
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
        ends = np.asarray(ends, dtype=np.float64).reshape(-1, 2)
        if len(ends) == 0:
            return
        hits = np.ones(len(ends), bool) if hits is None else np.asarray(hits, bool)
        self._fit(origins, ends)
        # 1. Sample every ray at steps of 3/4 cell, all rays at once (one axis at a time, each
        # ray's values repeated over its samples: repeating is cheaper than indexing), in place
        # where the arithmetic allows. Rays from one origin (a 2D scan) add it as a scalar.
        step = self.resolution * 0.75
        span = (ends - origins).astype(np.float32)
        n = np.maximum(np.ceil(np.hypot(span[:, 0], span[:, 1]) / step).astype(np.int64), 1)
        frac = np.arange(n.sum(), dtype=np.float32)
        frac -= np.repeat((np.cumsum(n) - n).astype(np.float32), n)
        frac /= np.repeat(n.astype(np.float32), n)
        starts = origins[:1] if (origins == origins[0]).all() else origins
        col, row = (self._sample(starts[:, a].astype(np.float32), span[:, a], n, frac, a)
                    for a in (0, 1))
        # 2. The cells the rays pass through are free, the end cells of hits are occupied;
        # a mask over the cells updates each cell once, whatever number of rays touched it.
        # Only touched cells change, so only they are clamped (all cells stay within it).
        flat = self.log_odds.reshape(-1)
        free = np.zeros(flat.size, dtype=bool)
        # 32-bit indices scatter twice as fast, and hold any grid under 2^31 cells.
        index = np.int32 if flat.size < 2 ** 31 else np.int64
        cell = row.astype(index)
        cell *= self.log_odds.shape[1]
        cell += col.astype(index)
        free[cell] = True
        occupied = self._flat(np.compress(hits, ends, axis=0))
        free[occupied] = False
        free = np.flatnonzero(free)
        low, high = np.float32(self.clamp[0]), np.float32(self.clamp[1])
        flat[free] = np.maximum(flat[free] + np.float32(self.miss), low)
        flat[occupied] = np.minimum(flat[occupied] + np.float32(self.hit), high)
        self._settle(free)
        self._settle(occupied)

    def _sample(self, start: np.ndarray, span: np.ndarray, n: np.ndarray, frac: np.ndarray,
                axis: int) -> np.ndarray:
        """Cell coordinates (float64) along `axis` of rays from `start` (float32; one value
        for all rays, or one per ray) on by `span`, at `frac` of the way (each ray's `n`
        samples in turn)."""
        x = np.repeat(span, n)
        x *= frac
        x += start if len(start) == 1 else np.repeat(start, n)
        x = np.subtract(x, self.origin[axis], dtype=np.float64)
        x /= self.resolution
        return x

    def _settle(self, cells: np.ndarray) -> None:
        """The values of changed cells (flat indices): occupied or free once past a threshold,
        as they were in between."""
        odds, value = self.log_odds.reshape(-1)[cells], self._value.reshape(-1)
        for to, past in ((OCCUPIED, odds >= self.occupied_above),
                         (FREE, odds <= self.free_below)):
            past = cells[past]
            new = past[value[past] == UNKNOWN]
            if len(new):   # the hits' cells may come more than once
                self._known += len(np.unique(new))
            value[past] = to

    def _flat(self, xy: np.ndarray) -> np.ndarray:
        cells = ((xy - self.origin) / self.resolution).astype(np.int64)  # >= 0 inside the grid
        return cells[:, 1] * self.log_odds.shape[1] + cells[:, 0]

    def _fit(self, *xys: np.ndarray) -> None:
        """Grow the grid (by whole chunks) until it holds every point of each (N, 2) of `xys`."""
        # Per column: a reduction along axis 0 of an (N, 2) array is strided and slower.
        lo = [min(xy[:, a].min() for xy in xys) for a in (0, 1)]
        hi = [max(xy[:, a].max() for xy in xys) for a in (0, 1)]
        h, w = self.log_odds.shape
        (x0, y0), r = self.origin.tolist(), self.resolution
        if h and lo[0] >= x0 and lo[1] >= y0 and (hi[0] - x0) / r < w and (hi[1] - y0) / r < h:
            return   # it fits already (the test below, in Python floats)
        lo, hi = np.array(lo), np.array(hi)
        if h == 0:
            self.origin = np.floor(lo / self.resolution) * self.resolution - \
                self._chunk * self.resolution
        cells_lo = np.floor((lo - self.origin) / self.resolution).astype(int)
        cells_hi = np.floor((hi - self.origin) / self.resolution).astype(int)
        pad_lo = np.where(cells_lo < 0, (-cells_lo // self._chunk + 1) * self._chunk, 0)
        pad_hi = np.where(cells_hi >= (w, h), ((cells_hi - (w, h)) // self._chunk + 1) *
                          self._chunk, 0)
        if pad_lo.any() or pad_hi.any() or self.log_odds.size == 0:
            grown = np.zeros((h + pad_lo[1] + pad_hi[1], w + pad_lo[0] + pad_hi[0]),
                             dtype=np.float32)
            grown[pad_lo[1]:pad_lo[1] + h, pad_lo[0]:pad_lo[0] + w] = self.log_odds
            self.log_odds = grown
            value = np.full(grown.shape, UNKNOWN, dtype=np.int8)
            value[pad_lo[1]:pad_lo[1] + h, pad_lo[0]:pad_lo[0] + w] = self._value
            self._value = value
            self.origin = self.origin - pad_lo * self.resolution

    def known(self, flat: np.ndarray) -> np.ndarray:
        """(K,) bool: which cells (flat indices into `log_odds`) are free or occupied, as
        `to_grid` calls them, without building the whole grid."""
        return self._value.reshape(-1)[flat] != UNKNOWN

    def count_known(self) -> int:
        """How many cells are free or occupied (as `to_grid` calls them)."""
        return self._known

    def to_grid(self) -> OccupancyGrid:
        """ROS values: 100 where occupied, 0 where free, -1 where not yet known (see the class
        for when a cell is which)."""
        return OccupancyGrid(data=self._value.copy(), resolution=self.resolution,
                             origin=(float(self.origin[0]), float(self.origin[1])))
