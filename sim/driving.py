"""How a robot follows its plan's path: pure pursuit, under the driving guard, with the ways
out of being held back (slowing, lining up, backing off to give way, creeping out of a wedge).

The `Agent` decides where to go; a `Driver` turns its path into (v, w) each step, and the
`DrivingGuard` says which of those moves are allowed.
"""

from __future__ import annotations

import math

import numpy as np

from sim.config import NavConfig, RobotConfig
from sim.guard import DrivingGuard


class Driver:
    """Robot `robot_id`'s path following; blocked for long, it gives way after (k + 1)
    `yield_s`, so that of two robots in each other's way one moves first."""

    def __init__(self, robot_id: int, *, nav: NavConfig, robot: RobotConfig,
                 guard: DrivingGuard):
        self.id, self.nav, self.robot, self.guard = robot_id, nav, robot, guard
        self.backing_until = -1.0
        self.backing = (-0.1, 0.0)   # (v, w) until then: backing off, or making room to turn
        self.wedged = False          # gave a goal up twice without moving: creep out
        self.blocked_since: float | None = None   # the guard has held it back since

    def back_off(self, now: float) -> None:
        """Back off for a second from `now` (a goal given up where it stands)."""
        self.backing_until, self.backing = now + 1.0, (-0.1, 0.0)

    def command(self, now: float, pose: tuple[float, float, float],
                path: np.ndarray | None) -> tuple[float, float]:
        """(v, w): follow `path` (world (K, 2); None or empty: stand) by pure pursuit; never a
        move that brings the body closer to what the 2D LiDAR sees (`DrivingGuard.safe`);
        backing off, once begun, goes on for its second."""
        if now < self.backing_until:
            return self.backing if self.guard.safe(now, *self.backing) else (0.0, 0.0)
        if path is None or len(path) == 0:
            return 0.0, 0.0
        v, w, err = self.steer(pose, path, self.nav.lookahead)
        if self.guard.safe(now, v, w):
            self.blocked_since = None
            return v, w
        # Blocked: slow down, or line up with the path where the body has room to turn, but do
        # not push on. Blocked for long (two robots each in the other's way), back off: robot k
        # after (k + 1) `yield_s`, so that one of them gives way first. Wedged (goals given up
        # twice where it stands) with room straight ahead, what holds it is beside it, a wall
        # a corner would swing into when turning on the spot: it creeps ahead instead, on a
        # gentle arc the way the path turns if there is room, and so gets room to turn.
        if self.blocked_since is None:
            self.blocked_since = now
        elif now - self.blocked_since > self.nav.yield_s * (self.id + 1):
            creep = self.wedged and self.guard.safe(now, 0.1, 0.0)
            moves = ((0.1, w / 4), (0.1, w / 8), (0.1, 0.0)) if creep else ((-0.1, 0.0),)
            k = self.guard.first_safe(now, moves)
            if k is not None:
                self.blocked_since = None
                self.backing_until, self.backing = now + 1.0, moves[k]
                return moves[k]
        # Pure pursuit cuts the path's bends, and so brings the body near the corner a bend
        # goes round (a door jamb): the path followed closely may be clear. Turning swings
        # the body's corners out: where a jamb stands beside a corner, straight ahead may
        # still be free and still brings the path nearer (it lies ahead).
        # Where the path lies behind and a jamb by a front corner holds every turn on the
        # spot, backing a little while turning makes the room to turn.
        v_close, w_close, _ = self.steer(pose, path, self.nav.lookahead_tight)
        behind = abs(err) >= math.pi / 2
        ahead, back = (0.0, -0.1) if behind else (max(v / 2, 0.05), 0.0)
        tries = [(v_try, w_try) for v_try, w_try in (
            (v / 2, w), (v_close, w_close), (v_close / 2, w_close), (0.0, w_close), (0.0, w),
            (ahead, 0.0), (back, w), (back, w / 2))
            if v_try > 0 or abs(w_try) >= 0.05]   # turning on the spot by a hair is standing still
        k = self.guard.first_safe(now, tries)
        if k is None:
            return 0.0, 0.0
        if tries[k][0] > 0:   # getting on, if slowly: no call to back off and give way
            self.blocked_since = None
        return tries[k]

    def steer(self, pose, path: np.ndarray, lookahead: float) -> tuple[float, float, float]:
        """Pure pursuit: (v, w) towards the path's point `lookahead` on, and the heading
        error; turning on the spot first when that is more than 0.6 rad off."""
        cfg = self.robot
        x, y, yaw = pose
        target = lookahead_point(path, np.array([x, y]), lookahead)
        err = math.remainder(math.atan2(target[1] - y, target[0] - x) - yaw, 2 * math.pi)
        w = max(-cfg.max_turn_rate, min(2.5 * err, cfg.max_turn_rate))
        v = 0.0
        if abs(err) <= 0.6:
            v = min(self.nav.speed, cfg.max_speed) * math.cos(err)
            v *= min(1.0, 0.3 + math.dist((x, y), path[-1]) / 0.5)
        return v, w, err


def lookahead_point(path: np.ndarray, xy: np.ndarray, distance: float) -> np.ndarray:
    """The first point of `path`, on from its nearest to `xy`, at least `distance` away."""
    gap = np.hypot(*(path - xy).T)
    k = int(np.argmin(gap))
    far = np.flatnonzero(gap[k:] >= distance)
    return path[k + far[0]] if len(far) else path[-1]
