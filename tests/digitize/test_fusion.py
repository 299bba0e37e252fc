import numpy as np

from digitize.fusion import VoxelMap


def test_voxel_means_do_not_depend_on_batching():
    rng = np.random.default_rng(0)
    points = rng.uniform(0, 1, (5000, 3))
    intensity = rng.uniform(0, 1, 5000)
    whole, pieces = VoxelMap(0.1, robot=2), VoxelMap(0.1, robot=2)
    whole.add(points, intensity)
    for chunk in np.array_split(np.arange(5000), 7):
        pieces.add(points[chunk], intensity[chunk])
        pieces._fold()
    a, fa = whole.cloud()
    b, fb = pieces.cloud()
    assert len(a) == len(whole) <= 1000
    assert np.allclose(a, b) and np.allclose(fa["intensity"], fb["intensity"])
    assert (fa["robot"] == 2).all()


def test_each_voxel_holds_the_mean_of_its_points():
    m = VoxelMap(0.5)
    m.add(np.array([[0.1, 0.1, 0.1], [0.3, 0.2, 0.1], [2.2, 0.1, 0.1]]), np.array([0.2, 0.4, 1.0]))
    points, fields = m.cloud()
    order = np.argsort(points[:, 0])
    assert np.allclose(points[order], [[0.2, 0.15, 0.1], [2.2, 0.1, 0.1]], atol=1e-6)
    assert np.allclose(fields["intensity"][order], [0.3, 1.0])


def test_open3d_cloud_keeps_intensity_and_robot():
    m = VoxelMap(0.05, robot=1)
    m.add(np.random.default_rng(1).uniform(0, 2, (1000, 3)), np.full(1000, 0.5))
    cloud = m.to_open3d()
    assert cloud.point.positions.shape[0] == len(m)
    assert np.allclose(cloud.point["intensity"].numpy(), 0.5)
    assert (cloud.point["robot"].numpy() == 1).all()


def test_each_voxel_remembers_when_it_was_first_seen_whatever_the_batching():
    m, shuffled = VoxelMap(0.5), VoxelMap(0.5)
    batches = [(np.array([[0.1, 0.1, 0.1]]), 2.0), (np.array([[0.2, 0.2, 0.1],
                                                              [3.1, 0.1, 0.1]]), 5.0),
               (np.array([[0.3, 0.1, 0.1], [3.2, 0.2, 0.1], [6.0, 0.0, 0.0]]), 9.0)]
    for points, t in batches:
        m.add(points, np.zeros(len(points)), t)
        m._fold()
    for points, t in reversed(batches):
        shuffled.add(points, np.zeros(len(points)), t)
    for cloud in (m, shuffled):
        points, fields = cloud.cloud()
        order = np.argsort(points[:, 0])
        assert fields["first_seen"][order].tolist() == [2.0, 5.0, 9.0]


def test_first_seen_counts_from_a_given_start_to_the_millisecond_on_any_clock():
    # A bag's stamps read like 1.7e9 s: as float32 that is 128 s coarse, so the export counts
    # from the run's start.
    m = VoxelMap(0.1)
    start = 1.7e9
    m.add(np.array([[0.05, 0.05, 0.05]]), np.array([0.5]), start + 0.3)
    m.add(np.array([[1.05, 0.05, 0.05]]), np.array([0.5]), start + 12.5)
    _, fields = m.cloud(since=start)
    assert np.allclose(np.sort(fields["first_seen"]), [0.3, 12.5], atol=1e-3)
    _, raw = m.cloud()              # on the bag's own clock, 12.2 s apart read the same
    assert np.ptp(raw["first_seen"].astype(np.float64)) == 0
