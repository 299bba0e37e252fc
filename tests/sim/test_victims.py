"""The victims a robot knows of: its sightings, merged, and its teammates' reports."""

import numpy as np

from sim.victims import KnownVictims


def test_sightings_of_one_victim_are_one_track_at_their_pixel_weighted_mean():
    known = KnownVictims(0, merge_radius=1.2)
    first = known.sighted(np.array([1.0, 1.0]), 100, 2.0)
    assert first is not None and first.id == 0 and known.take_news() and not known.take_news()
    assert known.sighted(np.array([2.0, 1.0]), 300, 3.0) is None       # 1 m off: the same one
    assert len(known) == 1 and np.allclose(known[0].position, [1.75, 1.0])
    assert known[0].weight == 400 and known[0].seen_at == 2.0
    other = known.sighted(np.array([3.5, 1.0]), 50, 4.0)               # 1.75 m off: another
    assert other.id == 1 and len(known) == 2 and known.take_news()


def test_a_teammates_report_adds_what_is_new_marks_what_it_reached_and_is_not_sent_on():
    known = KnownVictims(0, merge_radius=1.2)
    known.sighted(np.array([1.0, 1.0]), 100, 2.0)
    sent = known.report()
    assert not known.changed and known.take_news()
    assert sent[0][3:] == (0, False, None)
    known.heard([((1.3, 1.1), 80.0, 2.5, 1, True, 1), ((6.0, 2.0), 60.0, 3.0, 1, False, None)])
    assert [v.reached_by for v in known] == [1, None] and known[0].reached
    assert np.allclose(known[0].position, [1.0, 1.0])   # a report does not move a track
    assert known[1].seen_by == 1 and known.take_news()
    assert not known.changed                            # the teammate's to send, not this one's
    known.reached(1)
    assert known.changed and known[1].reached_by == 0
