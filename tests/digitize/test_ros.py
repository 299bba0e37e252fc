"""ROS 2 recordings (digitize.ros) read back with rosbags' own reader, and scan-to-PCD from a bag
(digitize.bag_scan) against the simulator path it must reproduce."""

import subprocess
import sys

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from scipy.spatial import cKDTree

from digitize.bag_scan import scan_bag
from digitize.grid import FREE, OCCUPIED, OccupancyGrid
from digitize.pcd import read_pcd
from digitize.ros import BagError, BagReader
from digitize.surface import SurfaceError, read_surface_input, reconstruct_surface
from digitize.trajectory import read_tum
from sim.config import SimConfig
from sim.lidar import mount_transform
from sim.route import Route
from sim.scan import run_scan
from sim.scene import Furniture
from tests.helpers import box_room
from tests.test_cli_scan import assert_replay_hint

ROUTE = Route(speed=0.25, waypoints=[(1.0, 1.5), (3.0, 1.5), (3.0, 2.2)])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A short scan in a closed room, recorded with --mcap, its 3D frames also as PCD files."""
    out = tmp_path_factory.mktemp("scan")
    result = run_scan(scene=box_room(robots=[(1.0, 1.5, 0.0)]), route=ROUTE, config=SimConfig(),
                      out=out, frames=True, mcap=True)
    return result


def read_back(path):
    """Every message of the bag, deserialized by rosbags: {topic: [(log_ns, msg), ...]}."""
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        messages = {t: [] for t in types}
        for connection, ns, raw in reader.messages():
            messages[connection.topic].append(
                (ns, reader.deserialize(raw, connection.msgtype)))
    return types, messages


def stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def cloud_array(msg):
    dtype = np.dtype({"names": [f.name for f in msg.fields],
                      "formats": [{7: "<f4", 4: "<u2"}[f.datatype] for f in msg.fields],
                      "offsets": [f.offset for f in msg.fields], "itemsize": msg.point_step})
    return np.asarray(msg.data, np.uint8).view(dtype)


def test_a_scan_recording_has_the_topics_types_and_counts_of_the_run(recorded):
    types, messages = read_back(recorded.out / "run.mcap")
    assert types == {"/robot_0/points": "sensor_msgs/msg/PointCloud2",
                     "/robot_0/scan": "sensor_msgs/msg/LaserScan",
                     "/robot_0/odom": "nav_msgs/msg/Odometry",
                     "/robot_0/wheel_odom": "nav_msgs/msg/Odometry",
                     "/tf": "tf2_msgs/msg/TFMessage", "/map": "nav_msgs/msg/OccupancyGrid"}
    assert len(messages["/robot_0/points"]) == recorded.frames_3d
    assert len(messages["/robot_0/scan"]) == recorded.frames_2d
    estimate = read_tum(recorded.out / "trajectory_est.tum")
    assert len(messages["/robot_0/odom"]) == len(estimate) == len(messages["/tf"])
    assert {m.header.frame_id for _, m in messages["/robot_0/points"]} == {"robot_0/lidar_3d"}
    assert {m.header.frame_id for _, m in messages["/robot_0/scan"]} == {"robot_0/lidar_2d"}
    for _, m in messages["/robot_0/odom"]:
        assert (m.header.frame_id, m.child_frame_id) == ("robot_0/odom", "robot_0/base_link")
    # Stamps are simulated time; every sweep is logged once it has ended.
    for ns, m in messages["/robot_0/points"]:
        assert 0 <= stamp(m) < recorded.sim_time_s and ns >= stamp(m) * 1e9


def test_the_cloud_messages_hold_the_frames_the_run_measured(recorded):
    _, messages = read_back(recorded.out / "run.mcap")
    msg = messages["/robot_0/points"][0][1]
    assert [(f.name, f.datatype) for f in msg.fields] == [
        ("x", 7), ("y", 7), ("z", 7), ("intensity", 7), ("ring", 4), ("time", 7)]
    cloud = cloud_array(msg)
    frame = read_pcd(recorded.out / "frames" / "000000.pcd")
    assert msg.width == len(frame) and msg.height == 1
    assert np.array_equal(np.stack([cloud["x"], cloud["y"], cloud["z"]], axis=1), frame.points)
    assert np.array_equal(cloud["intensity"], frame.fields["intensity"])
    assert np.array_equal(cloud["ring"], frame.fields["beam"])
    assert np.allclose(cloud["time"], frame.fields["t"], atol=1e-6)


def test_the_laser_scan_sees_the_wall_ahead(recorded):
    _, messages = read_back(recorded.out / "run.mcap")
    scan = messages["/robot_0/scan"][0][1]
    cfg = SimConfig().lidar_2d
    assert len(scan.ranges) == cfg.samples and scan.angle_min == 0.0
    assert scan.angle_increment == pytest.approx(2 * np.pi / cfg.samples)
    # The robot starts at x = 1.0 facing +x; the east wall's face is at x = 3.95.
    assert scan.ranges[0] == pytest.approx(3.95 - 1.0 - cfg.mount[0], abs=0.05)
    # The room is closed: every direction returns, within the room's diagonal.
    assert np.isfinite(scan.ranges).mean() > 0.95 and np.nanmax(scan.ranges) < 5.0


def test_the_transform_tree_places_the_run_in_the_map(recorded):
    _, messages = read_back(recorded.out / "run.mcap")
    cfg = SimConfig()
    last = messages["/tf"][-1][1].transforms
    edges = {(t.header.frame_id, t.child_frame_id): t.transform for t in last}
    assert set(edges) == {("map", "robot_0/odom"), ("robot_0/odom", "robot_0/base_link"),
                          ("robot_0/base_link", "robot_0/lidar_2d"),
                          ("robot_0/base_link", "robot_0/lidar_3d")}
    mount = edges[("robot_0/base_link", "robot_0/lidar_3d")]
    T = mount_transform(cfg.lidar_3d.mount, cfg.lidar_3d.mount_pitch_deg)
    assert [mount.translation.x, mount.translation.y, mount.translation.z] == \
        pytest.approx(T[:3, 3].tolist())
    start = edges[("map", "robot_0/odom")].translation
    assert (start.x, start.y) == pytest.approx((1.0, 1.5))
    # map -> odom -> base_link at the end is where the trajectory estimate ends.
    odom = edges[("robot_0/odom", "robot_0/base_link")].translation
    estimate = read_tum(recorded.out / "trajectory_est.tum")
    assert (start.x + odom.x, start.y + odom.y) == pytest.approx(
        tuple(estimate.poses[-1, :2, 3]), abs=1e-6)


def test_the_map_message_is_the_map_the_run_wrote(recorded):
    _, messages = read_back(recorded.out / "run.mcap")
    msg = messages["/map"][-1][1]
    grid = OccupancyGrid.load(recorded.out / "map.yaml")
    assert (msg.info.height, msg.info.width) == grid.shape
    assert msg.info.resolution == pytest.approx(grid.resolution)
    assert (msg.info.origin.position.x, msg.info.origin.position.y) == pytest.approx(grid.origin)
    assert np.array_equal(np.asarray(msg.data).reshape(grid.shape), grid.data)


def test_scan_from_the_bag_gives_the_simulator_paths_map(recorded, tmp_path):
    result = scan_bag(bag=recorded.out / "run.mcap", points_topic="/robot_0/points",
                      scan_topic="/robot_0/scan", odom_topic="/robot_0/wheel_odom",
                      out=tmp_path)
    assert result.frame_id == "map" and result.frames == recorded.frames_3d
    assert result.cloud == "static"
    sim_est, bag_est = (read_tum(p / "trajectory_est.tum") for p in (recorded.out, tmp_path))
    assert np.allclose(sim_est.stamps, bag_est.stamps, atol=1e-6)
    assert np.abs(sim_est.poses[:, :3, 3] - bag_est.poses[:, :3, 3]).max() < 0.01
    sim_cloud, bag_cloud = (read_pcd(p / "scan.pcd").points for p in (recorded.out, tmp_path))
    d, _ = cKDTree(sim_cloud).query(bag_cloud)
    assert len(bag_cloud) == pytest.approx(len(sim_cloud), rel=0.02)
    assert np.median(d) < 0.005 and np.percentile(d, 95) < 0.03
    a, b = (OccupancyGrid.load(p / "map.yaml") for p in (recorded.out, tmp_path))
    assert a.shape == b.shape
    known = (a.data != -1) | (b.data != -1)
    assert (a.data[known] == b.data[known]).mean() > 0.97
    assert ((b.data == OCCUPIED).sum(), (b.data == FREE).sum()) == pytest.approx(
        ((a.data == OCCUPIED).sum(), (a.data == FREE).sum()), rel=0.05)
    # `mustaksheef mesh` of the bag's scan turns normals to its 3D LiDAR, as its /tf has it.
    used = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert used["lidar_3d_height"] == pytest.approx(SimConfig().lidar_3d.mount[2])
    cloud = read_surface_input(tmp_path)
    assert cloud.oriented_by == "the track at first_seen"
    assert np.allclose(cloud.viewpoints[:, 2], bag_est.poses[0, 2, 3] + used["lidar_3d_height"])


def test_a_bag_s_3d_rays_clear_below_its_own_2d_lidar(tmp_path):
    # A robot whose RPLiDAR sits at 0.08 m, beside a box 0.12 m high: the 3D rays that pass
    # over the box lower than 0.15 m (the default) cleared 30 of its cells in the bag's grid,
    # which the simulator path, knowing the mount, kept.
    config = SimConfig()
    config = config.model_copy(update={"lidar_2d": config.lidar_2d.model_copy(
        update={"mount": (0.0, 0.0, 0.08)})})
    room = box_room(robots=[(1.0, 1.5, 0.0)],
                    furniture=[Furniture(center=(2.0, 2.4), size=(0.5, 0.4, 0.12))])
    run_scan(scene=room, route=ROUTE, config=config, out=tmp_path / "sim", mcap=True)
    scan_bag(bag=tmp_path / "sim" / "run.mcap", points_topic="/robot_0/points",
             scan_topic="/robot_0/scan", odom_topic="/robot_0/wheel_odom", out=tmp_path / "bag")
    used = yaml.safe_load((tmp_path / "bag" / "config.yaml").read_text())
    assert used["free_below"] == pytest.approx(0.08)
    a, b = (OccupancyGrid.load(tmp_path / p / "map.yaml") for p in ("sim", "bag"))
    assert a.shape == b.shape
    assert (a.data != b.data).sum() <= 15   # 42 with the default height, 6 here
    assert abs(int((a.data == OCCUPIED).sum()) - int((b.data == OCCUPIED).sum())) <= 5


def _copy_bag(source, folder, change):
    """The bag at `source` written again to `folder` (MCAP), each message passed through
    change(topic, index on its topic, msg), which may alter it in place."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store, counts = get_typestore(Stores.ROS2_HUMBLE), {}
    with AnyReader([source]) as reader, \
            Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        for connection, ns, raw in reader.messages():
            topic = connection.topic
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, connection.msgtype,
                                                           typestore=store)
            counts[topic] = counts.get(topic, 0) + 1
            msg = reader.deserialize(raw, connection.msgtype)
            change(topic, counts[topic], msg)
            writer.write(connections[topic], ns, store.serialize_cdr(msg, connection.msgtype))
    return folder / f"{folder.name}.mcap"


def test_poses_that_are_no_rigid_motion_are_skipped_with_a_warning(recorded, tmp_path, caplog):
    # A node that publishes before it is initialized sends the all-zero quaternion; scipy
    # raised on it, and a NaN position ended in numpy's "negative dimensions".
    def spoil(topic, k, msg):
        if topic == "/tf" and k == 3:
            rotation = msg.transforms[0].transform.rotation
            rotation.x = rotation.y = rotation.z = rotation.w = 0.0
        elif topic == "/robot_0/wheel_odom" and k == 5:
            rotation = msg.pose.pose.orientation
            rotation.x = rotation.y = rotation.z = rotation.w = 0.0
        elif topic == "/robot_0/wheel_odom" and k == 9:
            msg.pose.pose.position.x = float("nan")

    bad = _copy_bag(recorded.out / "run.mcap", tmp_path / "bad", spoil)
    with caplog.at_level("WARNING", logger="digitize.ros"):
        result = scan_bag(bag=bad, points_topic="/robot_0/points",
                          odom_topic="/robot_0/wheel_odom", out=tmp_path / "out")
    said = " ".join(r.getMessage() for r in caplog.records)
    assert "/robot_0/wheel_odom: skipped 2 poses" in said and "/tf: skipped 1 poses" in said
    assert result.frames == recorded.frames_3d
    sim_est, bag_est = (read_tum(p / "trajectory_est.tum") for p in (recorded.out,
                                                                     tmp_path / "out"))
    assert np.abs(sim_est.poses[:, :3, 3] - bag_est.poses[:, :3, 3]).max() < 0.02


def test_scans_without_timing_take_their_period_from_the_gap_between_them(recorded, tmp_path,
                                                                         caplog):
    # Some drivers send scan_time and time_increment 0. Every beam was then at the scan's
    # stamp, undeskewed: on this route the 2D map's path was 3.3 cm off the truth (RMS),
    # against 1.2 cm with the timing.
    def untime(topic, k, msg):
        if topic == "/robot_0/scan":
            msg.scan_time = msg.time_increment = 0.0

    untimed = _copy_bag(recorded.out / "run.mcap", tmp_path / "untimed", untime)
    runs = {}
    for name, bag in (("timed", recorded.out / "run.mcap"), ("untimed", untimed)):
        with caplog.at_level("WARNING", logger="digitize.ros"):
            scan_bag(bag=bag, points_topic=None, scan_topic="/robot_0/scan",
                     odom_topic="/robot_0/wheel_odom", out=tmp_path / name)
        runs[name] = read_tum(tmp_path / name / "trajectory_est.tum")
    assert sum("scans carry no timing" in r.getMessage() for r in caplog.records) == 1
    assert np.allclose(runs["timed"].stamps, runs["untimed"].stamps)
    assert np.abs(runs["timed"].poses - runs["untimed"].poses).max() < 1e-4


@pytest.mark.parametrize("field", ["timestamp ns", "timestamp us", "offset_time"])
def test_per_point_times_of_other_drivers_give_the_same_scan(recorded, tmp_path, field):
    # Livox writes absolute nanoseconds (or microseconds) in `timestamp`, or nanoseconds from
    # the stamp in `offset_time`; read as absolute seconds, they had put every point 1e9 s
    # away from its frame.
    name = field.split()[0]
    kind = {"timestamp": ("<f8", 8), "offset_time": ("<u4", 6)}[name]

    def retime(topic, k, msg):
        if topic != "/robot_0/points":
            return
        old = cloud_array(msg)
        new = np.empty(len(old), [("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                  ("intensity", "<f4"), (name, kind[0])])
        for f in ("x", "y", "z", "intensity"):
            new[f] = old[f]
        new[name] = {"timestamp ns": (stamp(msg) + old["time"].astype(np.float64)) * 1e9,
                     "timestamp us": (stamp(msg) + old["time"].astype(np.float64)) * 1e6,
                     "offset_time": np.rint(old["time"].astype(np.float64) * 1e9)}[field]
        point_field = type(msg.fields[0])
        msg.fields = [point_field(name=f, offset=new.dtype.fields[f][1],
                                  datatype=kind[1] if f == name else 7, count=1)
                      for f in new.dtype.names]
        msg.point_step, msg.row_step = new.dtype.itemsize, new.dtype.itemsize * len(new)
        msg.height, msg.width, msg.data = 1, len(new), new.view(np.uint8)

    bag = _copy_bag(recorded.out / "run.mcap", tmp_path / "retimed", retime)
    runs = {}
    for label, path in (("time", recorded.out / "run.mcap"), (field, bag)):
        scan_bag(bag=path, points_topic="/robot_0/points", odom_topic="/robot_0/wheel_odom",
                 out=tmp_path / label.replace(" ", "_"))
        runs[label] = read_tum(tmp_path / label.replace(" ", "_") / "trajectory_est.tum")
    # (The times agree to 1e-6 s; ICP on the last bits of them moves a pose by up to 0.6 mm.)
    assert np.abs(runs["time"].poses - runs[field].poses).max() < 0.002


def test_a_sqlite3_bag_reads_like_the_mcap(recorded, tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    path = tmp_path / "bag"
    with AnyReader([recorded.out / "run.mcap"]) as reader, \
            Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        out = {}
        for c in reader.connections:
            out[c.id] = writer.add_connection(c.topic, c.msgtype,
                                              typestore=get_typestore(Stores.ROS2_HUMBLE))
        for c, ns, raw in reader.messages():
            writer.write(out[c.id], ns, raw)
    a = scan_bag(bag=path, points_topic="/robot_0/points", scan_topic="/robot_0/scan",
                 odom_topic="/robot_0/wheel_odom", out=tmp_path / "a")
    sim_est, bag_est = (read_tum(p / "trajectory_est.tum") for p in (recorded.out, a.out))
    assert np.abs(sim_est.poses[:, :3, 3] - bag_est.poses[:, :3, 3]).max() < 0.01


def test_without_odometry_the_lidar_alone_follows_the_route(recorded, tmp_path):
    result = scan_bag(bag=recorded.out / "run.mcap", points_topic="/robot_0/points",
                      out=tmp_path)
    truth = read_tum(recorded.out / "trajectory_gt.tum")
    est = read_tum(tmp_path / "trajectory_est.tum")
    # No odometry topic: the map is in the first base pose's frame (the
    # robot started at (1.0, 1.5) facing +x), the base found as the sensors' parent in /tf.
    assert result.frame_id == "odom"
    # Without scans nothing tells what moved: scan.pcd holds every return, and says so.
    assert result.cloud == "every-return" and result.left_out == 0
    assert np.allclose(est.poses[0, :3, 3], 0, atol=1e-6)
    moved = truth.poses[-1, :2, 3] - [1.0, 1.5]
    # KISS-ICP as shipped falls short in this small room, where the tilted LiDAR sees mostly
    # floor (0.26 m of 2.1 m when written); without moving at all it would be 2.1 m off.
    assert np.linalg.norm(est.poses[-1, :2, 3] - moved) < 0.5
    assert result.points > 10_000


def test_a_2d_lidar_alone_maps_the_room(recorded, tmp_path):
    # A robot with the RPLiDAR only: its scans are the frames, with the wheels as the prior.
    result = scan_bag(bag=recorded.out / "run.mcap", points_topic=None,
                      scan_topic="/robot_0/scan", odom_topic="/robot_0/wheel_odom", out=tmp_path)
    assert result.frame_id == "map" and result.frames == recorded.frames_2d
    truth = read_tum(recorded.out / "trajectory_gt.tum")
    est = read_tum(tmp_path / "trajectory_est.tum")
    xy = np.column_stack([np.interp(est.stamps, truth.stamps, truth.poses[:, k, 3])
                          for k in (0, 1)])
    inside = (est.stamps >= truth.stamps[0]) & (est.stamps <= truth.stamps[-1])
    assert np.abs(est.poses[inside, :2, 3] - xy[inside]).max() < 0.05
    cloud = read_pcd(tmp_path / "scan.pcd").points
    height = SimConfig().lidar_2d.mount[2]
    assert np.allclose(cloud[:, 2], height, atol=1e-4)    # the scan plane's cloud
    # Its walls are the 3D run's walls at that height.
    sim_cloud = read_pcd(recorded.out / "scan.pcd").points
    d, _ = cKDTree(sim_cloud).query(cloud)
    assert np.median(d) < 0.02
    grid = OccupancyGrid.load(tmp_path / "map.yaml")
    assert (grid.data == OCCUPIED).sum() > 100 and (grid.data == FREE).sum() > 1000
    # One slice of points has no surface to mesh.
    with pytest.raises(SurfaceError, match="one level slice"):
        reconstruct_surface(cloud)


def test_unknown_topics_and_wrong_types_name_what_the_bag_has(recorded):
    bag = recorded.out / "run.mcap"
    with pytest.raises(BagError, match=r"--points-topic /points: no such topic; the bag has "
                                       r"/map \(nav_msgs/msg/OccupancyGrid\), "):
        BagReader(bag, points_topic="/points")
    with pytest.raises(BagError, match=r"--odom-topic /robot_0/scan is sensor_msgs/msg/"
                                       r"LaserScan, not nav_msgs/msg/Odometry"):
        BagReader(bag, points_topic="/robot_0/points", odom_topic="/robot_0/scan")


def test_broken_and_empty_bags_get_a_clear_error(recorded, tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    broken = tmp_path / "broken.mcap"
    broken.write_bytes((recorded.out / "run.mcap").read_bytes()[:5000])
    with pytest.raises(BagError, match="broken.mcap: cannot read"):
        BagReader(broken, points_topic="/robot_0/points")
    with pytest.raises(BagError, match="no such bag"):
        BagReader(tmp_path / "missing.mcap", points_topic="/p")
    with Writer(tmp_path / "empty", version=9, storage_plugin=StoragePlugin.MCAP):
        pass
    with pytest.raises(BagError, match="the bag has no topics"):
        BagReader(tmp_path / "empty" / "empty.mcap", points_topic="/p")
    # A topic without messages: nothing to digitize, and no output files.
    with Writer(tmp_path / "silent", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        from rosbags.typesys import Stores, get_typestore

        w.add_connection("/points", "sensor_msgs/msg/PointCloud2",
                         typestore=get_typestore(Stores.ROS2_HUMBLE))
    out = tmp_path / "out"
    with pytest.raises(BagError, match="/points has no messages"):
        scan_bag(bag=tmp_path / "silent" / "silent.mcap", points_topic="/points", out=out)
    assert not out.exists()   # it had been left, empty


def test_the_cli_scans_a_bag_and_says_how_to_replay_it(recorded, tmp_path):
    out = tmp_path / "from bag"
    result = subprocess.run([sys.executable, "-m", "digitize.cli", "scan", "--bag",
                             str(recorded.out / "run.mcap"), "--scan-topic", "/robot_0/scan",
                             "--odom-topic", "/robot_0/wheel_odom", "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert f"PCD: {out / 'scan.pcd'}" in result.stdout
    assert_replay_hint(result.stdout, out)


def test_the_cli_answers_bad_bag_input_in_one_line(recorded, tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "digitize.cli", "scan", *map(str, args)],
                              capture_output=True, text=True, timeout=120)

    bag = recorded.out / "run.mcap"
    for args, expected in [
        (["--bag", bag, "--out", tmp_path / "a"], "--bag needs --points-topic (PointCloud2)"),
        (["--bag", bag, "--scan-topic", "/robot_0/scan", "--out", tmp_path / "e"],
         "2D scans alone need an odometry topic"),
        (["--bag", bag, "--points-topic", "/nope", "--out", tmp_path / "b"],
         "--points-topic /nope: no such topic"),
        (["--bag", bag, "--points-topic", "/robot_0/points", "--scene", "x.yaml", "--out",
          tmp_path / "c"], "--scene does not go with --bag"),
        # Taken and ignored before: a bag's run has its own odometry and no simulation.
        (["--bag", bag, "--points-topic", "/robot_0/points", "--config", "sim.yaml", "--out",
          tmp_path / "f"], "--config does not go with --bag"),
        (["--bag", bag, "--points-topic", "/robot_0/points", "--seed", 0, "--out",
          tmp_path / "g"], "--seed does not go with --bag"),
        (["--bag", bag, "--points-topic", "/robot_0/points", "--cloud", "all", "--out",
          tmp_path / "h"], "--cloud: 'all' is not one of static, every-return"),
        (["--out", tmp_path / "d"], "--scene is required (or --bag"),
    ]:
        result = run(*args)
        assert result.returncode == 2, (args, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and expected in lines[0], result.stderr
