"""The ground truth a mission is scored by: the fastest possible times."""

import math

import pytest

from sim.evaluation import fastest_possible
from sim.scene import Victim
from tests.helpers import box_room


def test_the_fastest_possible_times_drive_straight_to_the_victims():
    # A 10 m x 2 m hall with a victim at each end: its near edge is 1 m beyond x = 3.35 and
    # x = 6.65. One robot from the middle drives 1.65 m, then 3.3 m; two from 4.5 and 5.5, 1.15 m.
    victims = [Victim(position=(1.5, 1.0)), Victim(position=(8.5, 1.0))]
    hall = box_room(10, 2, victims=victims)
    grid_metric, speed = 1.0824, 0.3
    team, _ = fastest_possible(hall, [(4.5, 1.0), (5.5, 1.0)], radius=0.1, speed=speed)
    _, one = fastest_possible(hall, [(5.0, 1.0)], radius=0.1, speed=speed)
    assert team * speed * grid_metric == pytest.approx(1.15, abs=0.08)
    assert one * speed * grid_metric == pytest.approx(4.95, abs=0.08)
    walled = hall.model_copy(update={"walls": [*hall.walls, (4.0, 0, 4.0, 2)]})
    assert fastest_possible(walled, [(5.0, 1.0)], radius=0.1, speed=speed) == \
        (math.inf, math.inf)


def test_one_robot_takes_the_victims_in_the_best_order():
    # A 16 m hall, one robot at x = 6 and victims at 1.5, 10 and 14.5 (reached from 3.35, 8.15
    # and 12.65). Nearest first goes right (2.15 m), on to the far end and back: 15.95 m. Left
    # first is 2.65 m, then 9.3 m to the far end, past the middle one and round its body.
    victims = [Victim(position=(x, 1.0)) for x in (1.5, 10.0, 14.5)]
    hall = box_room(16, 2, victims=victims)
    grid_metric, speed = 1.0824, 0.3
    _, one = fastest_possible(hall, [(6.0, 1.0)], radius=0.1, speed=speed)
    assert one * speed * grid_metric == pytest.approx(12.05, abs=0.2)
