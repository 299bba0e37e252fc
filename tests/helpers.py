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
