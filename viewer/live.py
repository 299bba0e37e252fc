"""A mission watched while it runs: `LiveView` is the `watch` hook of `sim.mission.run_mission`.

It keeps its own pace, by wall clock: the robots and the status every `period_s` (so the page
is about that far behind), the maps (grid, clouds and trajectories, the costly part) every
`map_period_s`; each part, after an update, waits at least `budget` times as long again as it
took (19: each at most 5 % of the mission's time, 10 % together). The mission's end is always
shown whole.
"""

from __future__ import annotations

import time

from viewer.scene import Cloud, MissionScene, RobotState, Status


class LiveView:
    def __init__(self, server, robots: int, *, title: str = "mission, live",
                 period_s: float = 0.2, map_period_s: float = 1.0, budget: float = 19.0):
        self.scene = MissionScene(server, robots, title=title)
        self.period_s, self.map_period_s, self.budget = period_s, map_period_s, budget
        self._next = self._next_map = 0.0
        self.updates = self.map_updates = 0
        self.seconds = 0.0                      # wall time spent updating

    def __call__(self, t: float, snapshot) -> None:
        now = time.perf_counter()
        final = getattr(snapshot, "done", False)
        if now < self._next and not final:
            return
        # 1. The light part: bodies, goals, paths, status.
        maps_due = now >= self._next_map or final
        robots = snapshot.robots(t, trajectories=maps_due)
        self.scene.update_robots([RobotState(**r) for r in robots], trajectories=maps_due)
        self.scene.update_status(Status(**snapshot.status(t)))
        light = time.perf_counter()
        self._next = now + max(self.period_s, (1 + self.budget) * (light - now))
        # 2. The maps, on their own pace and budget: grid, victims, clouds, trajectories.
        if maps_due:
            grid = snapshot.grid()
            if grid is not None:
                self.scene.update_grid(grid, {r["id"]: r["pose"][:2] for r in robots})
            self.scene.update_victims(snapshot.victims())
            self.scene.update_clouds({k: Cloud(points, fields["intensity"])
                                      for k, (points, fields) in snapshot.clouds().items()})
            self.map_updates += 1
            done = time.perf_counter()
            self._next_map = now + max(self.map_period_s, (1 + self.budget) * (done - now))
        self.seconds += time.perf_counter() - now
        self.updates += 1
