"""The radio: link quality from distance and walls, and a message bus that delivers, delays or
loses what the robots send by that quality.

Propagation is part of the simulated world (like the LiDAR's rays), so it may use the scene's
walls. The robots only see what the bus hands them and the link level their own radio reports.

Link level L in [0, 1]: the received power between `sensitivity_dbm` (0) and `good_dbm` (1),
from log-distance path loss plus `wall_loss_db` per wall crossed. A message gets through with
probability min(1, L / reliable_above) and takes `latency_s` plus its size over a bandwidth
that shrinks with L. Robots without a direct link relay through the access point when both of
them reach it (two hops, each hop's chance and delay).
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.config import RadioConfig
from sim.scene import Scene, rasterize_boxes, scene_boxes

ACCESS_POINT = "ap"
_STEP = 0.05  # m between samples along a link when counting walls


class Radio:
    """Link levels between points of one scene."""

    def __init__(self, scene: Scene, config: RadioConfig, *, resolution: float = 0.05):
        self.config = config
        (x0, y0), (x1, y1) = scene.bounds()
        self.origin = np.array([x0 - 1.0, y0 - 1.0])
        self.resolution = resolution
        shape = (int(math.ceil((y1 - y0 + 2) / resolution)),
                 int(math.ceil((x1 - x0 + 2) / resolution)))
        walls = [b for b in scene_boxes(scene, include_floor=False) if b.material == "wall"]
        self.walls = rasterize_boxes(walls, shape, resolution, tuple(self.origin))
        for part in scene.meshes:
            if part.material == "wall":
                self.walls |= part.floor_plan(shape, resolution, self.origin,
                                              top=scene.wall_height)

    def walls_between(self, a, b) -> int:
        """Walls the straight line from a to b crosses (runs of wall cells along it)."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(int(math.ceil(np.linalg.norm(b - a) / _STEP)), 1)
        xy = a + np.linspace(0, 1, n + 1)[:, None] * (b - a)
        cells = np.floor((xy - self.origin) / self.resolution).astype(np.int64)
        h, w = self.walls.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < w) & (cells[:, 1] >= 0) & (cells[:, 1] < h)
        on = np.zeros(len(xy), bool)
        on[inside] = self.walls[cells[inside, 1], cells[inside, 0]]
        return int(np.count_nonzero(on[1:] & ~on[:-1]) + on[0])

    def rssi_dbm(self, a, b) -> float:
        cfg = self.config
        d = max(float(np.hypot(b[0] - a[0], b[1] - a[1])), 1.0)
        loss = cfg.loss_1m_db + 10 * cfg.exponent * math.log10(d) + \
            cfg.wall_loss_db * self.walls_between(a, b)
        return cfg.tx_power_dbm - loss

    def level(self, a, b) -> float:
        cfg = self.config
        x = (self.rssi_dbm(a, b) - cfg.sensitivity_dbm) / (cfg.good_dbm - cfg.sensitivity_dbm)
        return float(np.clip(x, 0.0, 1.0))

    def delivery(self, level: float) -> float:
        """Chance a message gets through one hop at link `level`."""
        return float(min(1.0, level / self.config.reliable_above)) if level > 0 else 0.0

    def delay(self, level: float, size: int) -> float:
        return self.config.latency_s + size / (self.config.bandwidth_bps * max(level, 0.05))


@dataclass(order=True)
class _Queued:
    due: float
    order: int
    message: Message = field(compare=False)


@dataclass
class Message:
    src: int | str
    dst: int | str
    kind: str
    payload: Any
    size: int
    sent: float


class MessageBus:
    """The network every robot talks to: `send` now, `receive` what has arrived by `now`.

    Node positions (robots and the access point) are set each tick with `move`; failed robots
    are `silence`d (they neither send nor receive).
    """

    def __init__(self, radio: Radio, access_point, *, rng: np.random.Generator):
        self.radio = radio
        self.rng = rng
        self.positions: dict[int | str, tuple[float, float]] = {ACCESS_POINT: tuple(access_point)}
        self.silent: set[int | str] = set()
        self._queue: list[_Queued] = []
        self._order = itertools.count()
        self._links: dict[tuple, float] = {}
        self.sent = self.delivered = self.lost = 0
        self.bytes_sent = 0

    def move(self, node: int, position) -> None:
        position = (float(position[0]), float(position[1]))
        if self.positions.get(node) == position:
            return
        self.positions[node] = position
        # A link depends on its two ends only: the others keep their levels.
        self._links = {key: level for key, level in self._links.items() if node not in key}

    @property
    def in_flight(self) -> int:
        """Messages sent and not yet delivered or lost (sent = delivered + lost + in_flight)."""
        return len(self._queue)

    def silence(self, node: int) -> None:
        self.silent.add(node)

    def link(self, a, b) -> float:
        """The link level between nodes a and b right now."""
        key = (a, b) if str(a) <= str(b) else (b, a)
        if key not in self._links:
            self._links[key] = self.radio.level(self.positions[a], self.positions[b])
        return self._links[key]

    def uplink(self, node: int) -> float:
        """What the robot's radio reports: its best link to the access point or a teammate."""
        others = [n for n in self.positions if n != node and n not in self.silent]
        return max((self.link(node, n) for n in others), default=0.0)

    def send(self, now: float, src: int, dst: int | str, kind: str, payload, *, size: int
             ) -> None:
        """Queue a message; it arrives after its delay, or never."""
        if src in self.silent:
            return
        self.sent += 1
        self.bytes_sent += size
        chance, delay = self._route(src, dst, size)
        if chance <= 0 or self.rng.random() >= chance:
            self.lost += 1
            return
        heapq.heappush(self._queue, _Queued(now + delay, next(self._order),
                                            Message(src, dst, kind, payload, size, now)))

    def broadcast(self, now: float, src: int, kind: str, payload, *, size: int) -> None:
        for dst in self.positions:
            if dst != src and dst != ACCESS_POINT:
                self.send(now, src, dst, kind, payload, size=size)

    def receive(self, now: float) -> list[Message]:
        """Messages that have arrived by `now` at nodes that still listen, in arrival order."""
        out = []
        while self._queue and self._queue[0].due <= now:
            message = heapq.heappop(self._queue).message
            if message.dst in self.silent:
                self.lost += 1
                continue
            self.delivered += 1
            out.append(message)
        return out

    def _route(self, src, dst, size: int) -> tuple[float, float]:
        """(chance, delay) of the better of the direct link and the relay through the AP."""
        radio = self.radio
        direct = self.link(src, dst)
        best = (radio.delivery(direct), radio.delay(direct, size))
        if dst != ACCESS_POINT and ACCESS_POINT not in (src,):
            up, down = self.link(src, ACCESS_POINT), self.link(ACCESS_POINT, dst)
            relay = (radio.delivery(up) * radio.delivery(down),
                     radio.delay(up, size) + radio.delay(down, size))
            if relay[0] > best[0]:
                best = relay
        return best
