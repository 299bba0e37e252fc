"""One robot's driving guard: no command may bring its body closer to what its 2D LiDAR sees."""

import numpy as np
import pytest

from allocation import CostWeights
from digitize.trajectory import PoseHistory
from sim.agent import Agent, NavConfig
from sim.config import SimConfig


def _agent(scan, *, moved=0.0):
    """An agent at the origin facing +x whose last scan (taken at t = 0) is `scan`; by t = 1
    it has driven `moved` metres ahead."""
    motion = PoseHistory()
    motion.append(0.0, (0.0, 0.0, 0.0))
    motion.append(1.0, (moved, 0.0, 0.0))
    agent = Agent(0, start=(0.0, 0.0, 0.0), sim=SimConfig(), nav=NavConfig(), fidelity="fast",
                  collab=False, strategy="greedy", weights=CostWeights(), access_point=(0, 0),
                  energy_per_m=0.002, motion=motion)
    agent._scan_base = np.asarray(scan, float).reshape(-1, 2)
    agent._scan_stamp = 0.0
    return agent


def _wall(x, y0=-0.3, y1=0.3):
    return [(x, y) for y in np.linspace(y0, y1, 25)]


def test_a_wall_ahead_stops_driving_and_turning_but_not_backing_away():
    agent = _agent(_wall(0.2))            # 4 cm beyond the body's front
    assert not agent._safe(1.0, 0.3, 0.0)
    assert not agent._safe(1.0, 0.0, 1.5)  # a corner would swing into it
    assert agent._safe(1.0, -0.1, 0.0)


def test_what_is_out_of_the_way_does_not_stop_the_robot():
    agent = _agent(_wall(0.6) + [(-0.25, 0.0), (0.0, 0.4)])
    assert agent._safe(1.0, 0.3, 0.0)
    assert agent._safe(1.0, 0.0, 1.5)
    assert agent._safe(1.0, 0.3, 0.8)
    assert agent._safe(1.0, -0.1, 0.0)
    assert not _agent([(-0.2, 0.0)])._safe(1.0, -0.1, 0.0)  # it may not back into things


def test_a_turn_is_checked_along_its_arc():
    agent = _agent([(0.2, 0.16)])           # ahead and to the left, clear of the straight strip
    assert agent._safe(1.0, 0.3, 0.0)
    assert not agent._safe(1.0, 0.3, 1.5)   # the body would sweep into it turning left
    assert agent._safe(1.0, 0.3, -1.5)


@pytest.mark.parametrize("moved, safe", [(0.0, True), (0.1, False)])
def test_the_scan_is_moved_on_by_the_robots_own_motion(moved, safe):
    # 0.35 m ahead when scanned; after driving 0.1 m it is 0.25 m ahead, too close to go on.
    assert _agent(_wall(0.35), moved=moved)._safe(1.0, 0.3, 0.0) is safe
