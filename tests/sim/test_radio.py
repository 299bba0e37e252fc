"""The radio model and the message bus: walls and distance cost link, poor links lose messages."""

import numpy as np
import pytest

from sim.config import RadioConfig
from sim.radio import ACCESS_POINT, MessageBus, Radio
from tests.helpers import box_room


def _two_rooms():
    scene = box_room(10, 4)
    return scene.model_copy(update={"walls": [*scene.walls, (5, 0, 5, 4)]})


def test_walls_between_counts_each_wall_crossed():
    radio = Radio(_two_rooms(), RadioConfig())
    assert radio.walls_between((1, 2), (4, 2)) == 0
    assert radio.walls_between((1, 2), (9, 2)) == 1
    assert radio.walls_between((1, 2), (12, 2)) == 2     # out through the east wall as well
    assert radio.walls_between((9, 2), (1, 2)) == 1      # symmetric


def test_link_level_falls_with_distance_and_walls():
    radio = Radio(_two_rooms(), RadioConfig(loss_1m_db=70.0))
    same_room = [radio.level((0.5, 2), (x, 2)) for x in (2.5, 3.5, 4.5)]
    assert same_room[0] > same_room[1] > same_room[2] > 0
    # 4 m either way: along the first room, or through the wall between the rooms.
    assert radio.level((3, 2), (7, 2)) < radio.level((0.5, 0.5), (4.5, 0.5))
    loud = RadioConfig(wall_loss_db=60.0)
    assert Radio(_two_rooms(), loud).level((1, 2), (9, 2)) == 0.0


def test_bus_delivers_after_the_delay_and_counts_losses():
    bus = MessageBus(Radio(_two_rooms(), RadioConfig()), (1, 1), rng=np.random.default_rng(0))
    bus.move(0, (1, 2))
    bus.move(1, (3, 2))
    bus.send(0.0, 0, 1, "state", {"x": 1}, size=100)
    assert bus.receive(0.0) == [] and bus.in_flight == 1   # latency
    (message,) = bus.receive(1.0)
    assert (message.src, message.dst, message.kind, message.payload) == (0, 1, "state", {"x": 1})
    assert (bus.sent, bus.delivered, bus.lost, bus.in_flight) == (1, 1, 0, 0)


def test_out_of_range_messages_are_lost_unless_the_access_point_relays_them():
    deaf = RadioConfig(wall_loss_db=60.0)
    bus = MessageBus(Radio(_two_rooms(), deaf), (1.0, 3.0), rng=np.random.default_rng(0))
    bus.move(0, (1, 1))
    bus.move(1, (9, 1))
    assert bus.link(0, 1) == 0.0 and bus.link(1, ACCESS_POINT) == 0.0
    for k in range(20):
        bus.send(float(k), 0, 1, "state", {}, size=10)
    assert bus.receive(100.0) == [] and bus.lost == 20
    # A doorway in the dividing wall, and the access point in it: two hops get through.
    scene = _two_rooms()
    scene = scene.model_copy(update={"walls": [*scene.walls[:-1], (5, 0, 5, 2.5)]})
    relayed = MessageBus(Radio(scene, deaf), (5.0, 3.3), rng=np.random.default_rng(0))
    relayed.move(0, (1, 1))
    relayed.move(1, (9, 1))
    assert relayed.link(0, 1) == 0.0 and relayed.link(0, ACCESS_POINT) > 0
    relayed.send(0.0, 0, 1, "state", {}, size=10)
    assert len(relayed.receive(10.0)) == 1


def test_silenced_robots_neither_send_nor_receive():
    bus = MessageBus(Radio(_two_rooms(), RadioConfig()), (1, 1), rng=np.random.default_rng(0))
    bus.move(0, (1, 2))
    bus.move(1, (2, 2))
    bus.silence(1)
    bus.send(0.0, 1, 0, "state", {}, size=10)
    bus.send(0.0, 0, 1, "state", {}, size=10)
    assert bus.receive(5.0) == []
    assert bus.sent == 1 and bus.lost == 1


def test_delivery_chance_and_delay_follow_the_link_level():
    radio = Radio(_two_rooms(), RadioConfig(reliable_above=0.5))
    assert radio.delivery(0.0) == 0.0
    assert radio.delivery(0.25) == pytest.approx(0.5)
    assert radio.delivery(0.9) == 1.0
    assert radio.delay(0.2, 10_000) > radio.delay(1.0, 10_000) > radio.delay(1.0, 10)


def test_a_move_changes_the_links_of_the_robot_that_moved_only():
    radio = Radio(_two_rooms(), RadioConfig(loss_1m_db=70.0))
    bus = MessageBus(radio, (1, 1), rng=np.random.default_rng(0))
    for node, xy in enumerate([(1, 2), (3, 2), (4, 1)]):
        bus.move(node, xy)
    before = {pair: bus.link(*pair) for pair in ((0, 1), (1, 2), (0, 2), (2, ACCESS_POINT))}
    bus.move(2, (9, 2))                                  # into the other room
    assert bus.link(0, 1) == before[(0, 1)]
    for pair in ((1, 2), (0, 2), (2, ACCESS_POINT)):
        assert bus.link(*pair) == radio.level(bus.positions[pair[0]], bus.positions[pair[1]])
        assert bus.link(*pair) < before[pair]
