"""Small scenes and worlds for the tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from sim.scene import Scene

REPO = Path(__file__).resolve().parent.parent
HOUSE = REPO / "data" / "scenes" / "house.yaml"
HOUSE_LOOP = REPO / "data" / "routes" / "house_loop.yaml"


def box_room(width: float = 4.0, depth: float = 3.0, *, robots=((2.0, 1.5, 0.0),),
             furniture=(), victims=()) -> Scene:
    """A closed rectangular room; inner wall faces at 0.05 and width - 0.05 (thickness 0.1)."""
    return Scene(name="box", wall_height=1.2, wall_thickness=0.1,
                 walls=[(0, 0, width, 0), (width, 0, width, depth), (width, depth, 0, depth),
                        (0, depth, 0, 0)],
                 furniture=list(furniture), victims=list(victims), access_point=(1.0, 1.0),
                 robots=list(robots))


def write_yaml(path: Path, data) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def house_dict() -> dict:
    return yaml.safe_load(HOUSE.read_text())


def wall(x: float, y0: float = -0.3, y1: float = 0.3) -> list[tuple[float, float]]:
    """A 2D scan, in a robot's base frame, of a wall across its way at x from y0 to y1."""
    return [(x, y) for y in np.linspace(y0, y1, 25)]


def trail_maps(house_points: np.ndarray):
    """Two robots' maps of the house (`house_points`: its surfaces sampled, world frame), robot
    0's with robot 1's body in it: rings 14 cm round where robot 1 drove from x = 4.6 to 7.0 m
    along y = 4.75 m (by its own track, in its own frame), each ring seen as robot 1 passed.
    Returns the maps, the tracks, T_a, T_b and how many points the trail holds."""
    from digitize.merge import RobotMap
    from digitize.trajectory import Trajectory, planar_matrix, poses_from_planar

    T_a, T_b = planar_matrix(0.5, 4.7, 0.0), planar_matrix(9.0, 1.0, 2.0)

    def part(lo, hi, T):
        inside = house_points[(house_points[:, 0] >= lo) & (house_points[:, 0] < hi)]
        return (inside - T[:3, 3]) @ T[:3, :3]

    a, b = part(-1, 7.5, T_a), part(4.0, 13, T_b)
    t = np.linspace(0.0, 10.0, 21)
    world = poses_from_planar(np.linspace(4.6, 7.0, 21), np.full(21, 4.75), np.zeros(21))
    angle, height = np.meshgrid(np.linspace(0, 2 * np.pi, 12, endpoint=False), [0.06, 0.12, 0.2])
    ring = np.column_stack([0.14 * np.cos(angle.ravel()), 0.14 * np.sin(angle.ravel()),
                            height.ravel()])
    trail = np.concatenate([ring + [*T[:2, 3], 0] for T in world])
    seen = np.repeat(t, len(ring))
    rng = np.random.default_rng(0)
    inside_a = (trail - T_a[:3, 3]) @ T_a[:3, :3]
    maps = [RobotMap(np.concatenate([a, inside_a]).astype(np.float32),
                     first_seen=np.concatenate([rng.uniform(0, 10, len(a)), seen])),
            RobotMap(b.astype(np.float32), first_seen=rng.uniform(0, 10, len(b)))]
    tracks = [Trajectory(t, np.repeat(np.eye(4)[None], 21, axis=0)),
              Trajectory(t, np.linalg.inv(T_b) @ world)]
    return maps, tracks, T_a, T_b, len(trail)
