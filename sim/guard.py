"""The driving guard: no command may bring a robot's body nearer than a gap to what its 2D
LiDAR sees, and farther still from what may be a robot able to set off.

A `DrivingGuard` keeps a robot's newest 2D scan, in the body's frame, moved on by dead
reckoning as the robot drives, and checks moves, (v, w) pairs, against it: the body's rectangle
at a few instants of the next `guard_s`. A point already too near may only get farther, so a
robot can always back away. Which scan points may be a robot, and so may set off, is worked
out as each scan comes in: those near where a teammate last said it was, those near where
something was seen moving (where the scan before saw free space), and those the body has come
too near to see. The `Driver` (sim/driving.py) steers; the guard says which of its moves are
allowed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from digitize.trajectory import PoseHistory
from sim.config import Lidar2DConfig, NavConfig, RobotConfig


class DrivingGuard:
    """One robot's guard. motion: the dead reckoning that moves a scan on to the present;
    where(t): the body's world pose (x, y, yaw) at t, to place teammates' bodies by; collab:
    whether the robot hears its teammates (alone, it tests every near point for moving)."""

    def __init__(self, *, nav: NavConfig, robot: RobotConfig, lidar: Lidar2DConfig,
                 motion: PoseHistory, where: Callable[[float], tuple[float, float, float]],
                 collab: bool):
        self.nav, self.robot, self.lidar = nav, robot, lidar
        self.motion, self._where, self.collab = motion, where, collab
        self._mates: Sequence[tuple[float, float]] = ()
        self._scan_base = np.empty((0, 2))   # the last 2D scan, base frame
        self._scan_stamp = 0.0
        self._scan_seen = np.zeros(0)   # when each of its points was first seen
        self._scan_mobile = np.zeros(0, bool)   # its points that may be a robot able to move
        self._scan_robot = np.zeros(0, bool)    # those, or a robot come too near to be seen
        # Its points any command could bring the body near, with their two flags (`_scan_near`).
        self._scan_close: tuple = (np.empty((0, 2)), np.zeros(0, bool), np.zeros(0, bool))
        self._scans: list[tuple[float, np.ndarray]] = []   # the scans before it (stamp, points)
        self._moved: list[tuple[float, np.ndarray]] = []   # (stamp, points) seen moving
        self._near_cache: tuple = (None, None, None)
        self._guard_t = np.linspace(0, nav.guard_s, 5)   # the instants a move is checked at
        # Scan points farther than this cannot come within the gap while a move is checked; a
        # teammate coming on at full speed (`safe`), from twice as far beyond.
        self._guard_reach = robot.radius + nav.safety_gap + robot.max_speed * nav.guard_s + 0.1
        self._lidar_xy = tuple(lidar.mount[:2])
        self._sample_angle = 2 * math.pi / lidar.samples   # between 2D readings, rad
        self._blind_radius = lidar.min_range + 0.01
        self._moving_reach = self._guard_reach + 2 * robot.max_speed * nav.guard_s

    def take_scan(self, points: np.ndarray, stamp: float, *,
                  measured: np.ndarray | None = None,
                  mates: Sequence[tuple[float, float]] = ()) -> None:
        """The newest 2D scan, (N, 2) in the base frame at `stamp`, for the driving guard.
        measured: the same points in the base frame of their own instants (default `points`),
        from which the LiDAR's minimum range is measured. mates: where each teammate last
        said it was, world (x, y) (none for a robot alone).

        A point the body has come so near since it was seen that it lies inside the LiDAR's
        minimum range is not in the scan any more: the last scan's such points (moved on by
        dead reckoning) are kept in it, for up to `blind_memory_s` since first seen, and may be
        a robot. A robot alone sees no teammate standing still otherwise: its points did not
        move between scans.

        Which points may be a robot that can set off at any moment, standing still or not
        (`safe` keeps farther from them): those within `moved_reach` of a teammate's body
        where it last said it was, and those near where something was seen moving
        (`_mates_moving`: near a teammate, within `mate_reach` of its body, for its word may be
        half a second old) within `moved_memory_s`.
        Two robots that faced each other standing still took each other for walls, and both
        set off at once.

        A reading under the minimum range is invalid, as a driver's range_min says, and is
        dropped: the range noise puts some there from a face just beyond it, and kept they
        would pass for blind points, be renewed by every scan, and could hold the body beside
        that face for good (one robot stood so for six minutes)."""
        self._mates = mates
        lx, ly = self._lidar_xy
        min2 = self.lidar.min_range ** 2
        measured = points if measured is None else measured
        points = np.compress((measured[:, 0] - lx) ** 2 + (measured[:, 1] - ly) ** 2 >= min2,
                             points, axis=0)
        blind = np.zeros(0, int)
        if len(self._scan_base) and stamp > self._scan_stamp:
            last = self._moved_on(self._scan_base, self._scan_stamp, stamp)
            r2 = (last[:, 0] - lx) ** 2 + (last[:, 1] - ly) ** 2
            fresh = stamp - self._scan_seen <= self.nav.blind_memory_s
            blind = np.flatnonzero((r2 < min2) & fresh)
            points = np.concatenate([last[blind], points])
        self._scan_seen = np.concatenate([self._scan_seen[blind],
                                          np.full(len(points) - len(blind), stamp)])
        self._scan_base, self._scan_stamp = points, stamp
        self._scans = [(t, q) for t, q in self._scans if stamp - t <= 2 * self.nav.moving_s]
        r2 = np.einsum("ij,ij->i", points, points)
        close = np.flatnonzero(r2 < self._moving_reach ** 2)   # what the moving tests look at
        mate = self._mate_distance(points, close, stamp) - self.robot.radius
        moving = self._mates_moving(mate <= self.nav.mate_reach, close)
        self._moved = [(t, q) for t, q in self._moved if stamp - t <= self.nav.moved_memory_s]
        if moving.any():
            self._moved.append((stamp, points[moving]))
        self._scan_mobile = (mate <= self.nav.moved_reach) | \
            self._near_moved(points, close, stamp)
        self._scan_robot = self._scan_mobile.copy()
        self._scan_robot[:len(blind)] = True
        self._scans.append((stamp, points))
        near = (r2 < self._guard_reach ** 2) | (self._scan_mobile & (r2 < self._moving_reach ** 2))
        self._scan_close = (points[near], self._scan_mobile[near], self._scan_robot[near])

    def _mate_distance(self, points: np.ndarray, close: np.ndarray, stamp: float) -> np.ndarray:
        """(N,) how far each scan point of `close` (the indices within the reach of the
        guard's moving test) lies from where the nearest teammate last said it was (inf for
        the others)."""
        dist = np.full(len(points), np.inf)
        if not self.collab or not self._mates or not len(close):
            return dist
        x, y, yaw = self._where(stamp)
        c, s = math.cos(yaw), math.sin(yaw)
        px, py = points[close, 0], points[close, 1]
        dist[close] = np.sqrt(nearest_dist2(x + c * px - s * py, y + s * px + c * py,
                                            self._mates))
        return dist

    def _mates_moving(self, near_mate: np.ndarray, close: np.ndarray) -> np.ndarray:
        """(N,) bool: the newest scan's points, near the body, that may be a teammate on the
        move: near where a teammate last said it was (`near_mate`; for a robot alone, or one
        that hears no teammate, which does not know where the others are, any of `close`, the
        indices within the moving test's reach), where the scan `moving_s` before saw free
        space (`_seen_through`; both in the body's frame at the newest scan). A wall, or a
        teammate standing still, was there before."""
        p, stamp = self._scan_base, self._scan_stamp
        moving = np.zeros(len(p), bool)
        older = [(t, q) for t, q in self._scans if stamp - t >= self.nav.moving_s]
        if not older:
            return moving
        # Hearing no teammate (alone, or out of range), any near point may be one.
        near = np.flatnonzero(near_mate) if self.collab and self._mates else close
        if not len(near):
            return moving
        t, q = older[-1]
        moving[near] = self._seen_through(p[near], self._moved_on(q, t, stamp),
                                          self._moved_on(np.array([self._lidar_xy]), t, stamp)[0])
        return moving

    def _seen_through(self, p: np.ndarray, q: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """(N,) bool: which points `p` lie where an older scan, points `q` measured from
        `origin` (all in one frame), saw free space: every one of its rays within `moving_gap`
        of a point's bearing (at least two samples either side) reached more than
        `moving_gap` farther, or none returned. A face coming into view past an edge was behind
        what the older scan saw, and a wall seen again is where it was: neither is moving."""
        gap = self.nav.moving_gap
        p, q = p - origin, q - origin
        pr, qr = np.hypot(p[:, 0], p[:, 1]), np.hypot(q[:, 0], q[:, 1])
        keep = qr <= pr.max(initial=0.0) + gap        # farther returns cannot hide a point
        q, qr = q[keep], qr[keep]
        if not len(q):
            return np.ones(len(p), bool)
        qb = np.arctan2(q[:, 1], q[:, 0])
        order = np.argsort(qb)
        qb, qr = qb[order], qr[order]
        qb, qr = np.concatenate([qb - 2 * math.pi, qb, qb + 2 * math.pi]), np.tile(qr, 3)
        pb = np.arctan2(p[:, 1], p[:, 0])
        half = np.maximum(gap / np.maximum(pr, gap), 2 * self._sample_angle)
        lo, hi = np.searchsorted(qb, pb - half), np.searchsorted(qb, pb + half, side="right")
        k = lo[:, None] + np.arange(int((hi - lo).max(initial=0)))
        ranges = np.where(k < hi[:, None], qr[np.minimum(k, len(qr) - 1)], np.inf)
        return ranges.min(axis=1, initial=np.inf) > pr + gap

    def _near_moved(self, points: np.ndarray, close: np.ndarray, stamp: float) -> np.ndarray:
        """(N,) bool: which scan points of `close` (as for `_mate_distance`) lie within
        `moved_reach` of a point seen moving in the last `moved_memory_s` (this scan's moving
        points among them)."""
        near = np.zeros(len(points), bool)
        if not self._moved or not len(close):
            return near
        seen = np.concatenate([self._moved_on(q, t, stamp) for t, q in self._moved])
        dx, dy = points[close, :1] - seen[:, 0], points[close, 1:] - seen[:, 1]
        near[close] = (dx ** 2 + dy ** 2).min(axis=1) <= self.nav.moved_reach ** 2
        return near

    def _scan_near(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last 2D scan's points that any command could bring the body near within
        `guard_s`, in the body's frame at `now` (dead-reckoned on since the scan), which of
        them may be a robot able to set off (`take_scan`), and which may be a robot at all
        (those, or a robot come too near to be seen). What the quick test of every move
        checked at `now` needs of them (`_surely_clear`) is kept beside them."""
        key = (now, self._scan_stamp, len(self._scan_base))
        if self._near_cache[0] != key:
            p, mobile, robot = self._scan_close
            nearest = math.inf
            if len(p):
                p = self._moved_on(p, self._scan_stamp, now)
                nearest = math.sqrt(np.einsum("ij,ij->i", p, p).min())
            self._near_cache = (key, (p, mobile, robot),
                                (nearest, bool(mobile.any()), bool(robot.any())))
        return self._near_cache[1]

    def _moved_on(self, points: np.ndarray, since: float, now: float) -> np.ndarray:
        """Points (N, 2) in the body's frame at `since`, in its frame at `now` (dead
        reckoning)."""
        dx, dy, dyaw = self.motion.relative_one(since, now)
        c, s = math.cos(dyaw), math.sin(dyaw)
        return (points - (dx, dy)) @ np.array([[c, -s], [s, c]])

    def _surely_clear(self, now: float, v: float) -> bool:
        """`safe`'s quick test, on the scan points of `_scan_near(now)`: none lies nearer
        than what the body can reach within `guard_s` at speed v (its circumscribed circle,
        carried at most |v| t on), plus the widest gap, nor the LiDAR within its blind radius
        of a robot's point. Then no corner of the body can come too close at any instant, and
        most checks end here."""
        cfg, t = self.robot, self._guard_t
        nearest, any_mobile, any_robot = self._near_cache[2]
        widest = self.nav.safety_gap + \
            (cfg.max_speed * (now - self._scan_stamp + t[-1]) if any_mobile else 0.0)
        clear = nearest - abs(v) * t[-1] - 1e-9
        return clear - cfg.radius >= widest and (
            not any_robot or clear - math.hypot(*self._lidar_xy) >= self._blind_radius)

    def safe(self, now: float, v: float, w: float) -> bool:
        """Does the body, driven at (v, w) for the next `guard_s`, keep `safety_gap` from every
        point of the last 2D scan (moved into the body's present frame by dead reckoning), and
        more from what may be a robot able to set off? A point already closer may only get
        farther: the robot can always back away."""
        return self.first_safe(now, ((v, w),)) == 0

    def first_safe(self, now: float, moves) -> int | None:
        """The index of the first of `moves` ((v, w) pairs) that `safe` allows, or None. A
        blocked robot tries up to eight: those the quick test does not settle before the first
        it passes are checked in full together."""
        p, mobile, robot = self._scan_near(now)
        easy, hard = None, []
        for k, (v, w) in enumerate(moves):
            if (v == 0 and w == 0) or len(p) == 0 or self._surely_clear(now, v):
                easy = k
                break
            hard.append(k)
        if hard:
            clear = self._moves_clear(now, p, mobile, robot, [moves[k] for k in hard])
            for k, ok in zip(hard, clear, strict=True):
                if ok:
                    return k
        return easy

    def _moves_clear(self, now: float, p: np.ndarray, mobile: np.ndarray, robot: np.ndarray,
                     moves: list[tuple[float, float]]) -> list[bool]:
        """`safe`'s full check of each of `moves` ((v, w) pairs), all at once: the body's
        rectangle at the checked instants against every point of `p`."""
        cfg, gap = self.robot, self.nav.safety_gap
        t = self._guard_t
        _, any_mobile, any_robot = self._near_cache[2]
        v = np.array([m[0] for m in moves])[:, None]
        w = np.array([m[1] for m in moves])[:, None]
        th = w * t                                      # (moves, instants)
        arc = np.abs(w) > 1e-6
        radius = np.divide(v, w, out=np.zeros_like(v), where=arc)
        ox = np.where(arc, radius * np.sin(th), v * t)
        oy = np.where(arc, radius * (1 - np.cos(th)), 0.0)
        c, s = np.cos(th)[..., None], np.sin(th)[..., None]
        qx = c * (p[:, 0] - ox[..., None]) + s * (p[:, 1] - oy[..., None])
        qy = -s * (p[:, 0] - ox[..., None]) + c * (p[:, 1] - oy[..., None])
        # Signed distance to the body's rectangle (negative inside).
        ex, ey = np.abs(qx) - cfg.length / 2, np.abs(qy) - cfg.width / 2
        d = np.where((ex > 0) & (ey > 0), np.hypot(ex, ey), np.maximum(ex, ey))
        closer = (d[:, 1:] < gap) & (d[:, 1:] < d[:, :1] - 1e-3)
        if any_mobile:
            # A robot, standing still or not, may come on at full speed, since the scan and
            # while this move lasts: the gap to it grows by that much, for a move that brings
            # the body's centre nearer it. Its own guard keeps it from coming on so to this
            # body (a robot to it too), so turning on the spot beside it is let be.
            age = now - self._scan_stamp
            wide = gap + cfg.max_speed * (age + t[1:, None])
            centre = np.hypot(qx[..., mobile], qy[..., mobile])
            closer[..., mobile] |= (d[:, 1:, mobile] < wide) & \
                (centre[:, 1:] < centre[:, :1] - 1e-3)
        blocked = closer.reshape(len(moves), -1).any(axis=1)
        if any_robot and not blocked.all():
            # Nearer the LiDAR than its minimum range, a point is no longer seen. A wall's
            # face is still seen where a corner would swing into it, a robot's corner not:
            # a robot crept past a teammate 4 cm from its side, and turned into it.
            r = np.hypot(qx[..., robot] - self._lidar_xy[0], qy[..., robot] - self._lidar_xy[1])
            closer = (r[:, 1:] < self._blind_radius) & (r[:, 1:] < r[:, :1] - 1e-3)
            blocked |= closer.reshape(len(moves), -1).any(axis=1)
        return (~blocked).tolist()


def nearest_dist2(x: np.ndarray, y: np.ndarray,
                  positions: Sequence[tuple[float, float]]) -> np.ndarray:
    """(N,) the squared distance from each world point (x, y) to the nearest of `positions`
    (where teammates last said they were; inf with none)."""
    dist2 = np.full(len(x), np.inf)
    for px, py in positions:
        dist2 = np.minimum(dist2, (x - px) ** 2 + (y - py) ** 2)
    return dist2
