"""ROS 2 messages in and out, with rosbags (pure Python, no ROS install).

`McapRecorder` writes a run as one MCAP file of ROS 2 messages that Foxglove, RViz (through
`ros2 bag play`) and Rerun open. `BagReader` reads LiDAR sweeps, odometry and transforms back
from a ROS 2 bag (MCAP or sqlite3) or a ROS 1 bag, as `digitize.frames.Sweep` objects the
odometry and fusion take like the simulator's.

Frames: `map` (the world), `robot_<k>/odom`, `robot_<k>/base_link`, `robot_<k>/lidar_2d` and
`robot_<k>/lidar_3d`. Stamps are simulated time. A sweep's header.stamp is the time of its first
point; it is logged when it ends, as a driver publishes it.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from digitize.atomic import temporary_dir_for
from digitize.errors import MustaksheefError
from digitize.grid import OccupancyGrid
from digitize.trajectory import PoseHistory, planar_matrix

log = logging.getLogger(__name__)

POINTS, SCAN, ODOM = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/LaserScan",
                      "nav_msgs/msg/Odometry")
TF, GRID, POSES = "tf2_msgs/msg/TFMessage", "nav_msgs/msg/OccupancyGrid", \
    "geometry_msgs/msg/PoseArray"
# The 3D cloud's fields: x y z intensity as the viewers expect, plus the ring (beam) and
# each point's time from header.stamp, as velodyne_pointcloud names them, for deskewing.
_CLOUD_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"),
                         ("ring", "<u2"), ("time", "<f4")], align=False)


class BagError(MustaksheefError):
    """A bag that cannot be read, or that lacks the topics or types asked for."""


@functools.cache
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def frame_id(robot: int, name: str) -> str:
    return f"robot_{robot}/{name}"


# --- Writing ------------------------------------------------------------------------------

class McapRecorder:
    """Writes ROS 2 messages to `path` (one .mcap file, zstd chunks). Use as a context manager:
    the file appears under its name only when the recording closes without error.

    scan_columns: samples per turn of the 2D LiDAR (the LaserScan's length).
    """

    def __init__(self, path: str | os.PathLike, *, scan_columns: int):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        self.path = Path(path)
        self.scan_columns = scan_columns
        self._tmp = temporary_dir_for(self.path)
        stem = self.path.stem
        self._writer = Writer(self._tmp / stem, version=Writer.VERSION_LATEST,
                              storage_plugin=StoragePlugin.MCAP)
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._file = self._tmp / stem / f"{stem}.mcap"
        self._connections: dict[str, object] = {}
        self._mounts: dict[int, dict[str, np.ndarray]] = {}
        self._last_odom: dict[tuple[int, str], tuple[float, np.ndarray]] = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> McapRecorder:
        self._writer.open()
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self._writer.close()
            os.replace(self._file, self.path)
        else:
            with contextlib.suppress(Exception):
                self._writer.close()
        shutil.rmtree(self._tmp, ignore_errors=True)

    def _write(self, topic: str, msgtype: str, msg, log_time: float) -> None:
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                                   typestore=_typestore())
        data = _typestore().serialize_cdr(msg, msgtype)
        self._writer.write(self._connections[topic], _ns(log_time), data)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def sweep(self, robot: int, frame) -> None:
        """A finished LiDAR sweep (`digitize.frames.Sweep`, points in the sensor frame): the 2D
        one as /robot_k/scan (LaserScan), the 3D one as /robot_k/points (PointCloud2)."""
        self._mounts.setdefault(robot, {})[frame.sensor] = np.asarray(frame.T_robot_sensor)
        header = _header(frame.stamp, frame_id(robot, frame.sensor))
        if frame.sensor == "lidar_2d":
            msg = _laser_scan(frame, header, self.scan_columns)
            self._write(f"/robot_{robot}/scan", SCAN, msg, frame.stamp + frame.period)
        else:
            msg = _point_cloud(frame, header)
            self._write(f"/robot_{robot}/points", POINTS, msg, frame.stamp + frame.period)

    def odometry(self, robot: int, stamp: float, T_odom_base: np.ndarray, *,
                 T_map_odom: np.ndarray | None = None, topic: str = "odom") -> None:
        """The robot's pose in its odometry frame as /robot_k/<topic> (Odometry, twist from the
        previous pose). With T_map_odom, also /tf: map -> odom -> base_link -> each LiDAR."""
        ts = _typestore().types
        T = np.asarray(T_odom_base, dtype=np.float64)
        last = self._last_odom.get((robot, topic))
        self._last_odom[(robot, topic)] = (stamp, T)
        twist = ts["geometry_msgs/msg/Twist"](linear=_vector(0, 0, 0), angular=_vector(0, 0, 0))
        if last is not None and stamp > last[0]:
            delta = np.linalg.inv(last[1]) @ T
            dt = stamp - last[0]
            twist = ts["geometry_msgs/msg/Twist"](
                linear=_vector(*(delta[:3, 3] / dt)),
                angular=_vector(0, 0, math.atan2(delta[1, 0], delta[0, 0]) / dt))
        msg = ts[ODOM](
            header=_header(stamp, frame_id(robot, "odom")),
            child_frame_id=frame_id(robot, "base_link"),
            pose=ts["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(T),
                                                             covariance=np.zeros(36)),
            twist=ts["geometry_msgs/msg/TwistWithCovariance"](twist=twist,
                                                              covariance=np.zeros(36)))
        self._write(f"/robot_{robot}/{topic}", ODOM, msg, stamp)
        if T_map_odom is not None:
            edges = [("map", frame_id(robot, "odom"), T_map_odom),
                     (frame_id(robot, "odom"), frame_id(robot, "base_link"), T)]
            edges += [(frame_id(robot, "base_link"), frame_id(robot, sensor), mount)
                      for sensor, mount in sorted(self._mounts.get(robot, {}).items())]
            self._write("/tf", TF, ts[TF](transforms=[
                ts["geometry_msgs/msg/TransformStamped"](
                    header=_header(stamp, parent), child_frame_id=child,
                    transform=_transform(T_edge)) for parent, child, T_edge in edges]), stamp)

    def odometry_history(self, robot: int, history: PoseHistory, *,
                         topic: str = "wheel_odom") -> None:
        """Every sample of a planar history not yet written, as /robot_k/<topic>."""
        times = history.times
        last = self._last_odom.get((robot, topic))
        new = times[int(np.searchsorted(times, last[0], side="right")):] if last else times
        for t, (x, y, yaw) in zip(new, history.at(new), strict=True):
            self.odometry(robot, float(t), planar_matrix(x, y, yaw), topic=topic)

    def grid(self, stamp: float, grid: OccupancyGrid, *, topic: str = "/map") -> None:
        """An occupancy grid in the map frame (values -1/0/100, row = y, as ROS has them)."""
        ts = _typestore().types
        h, w = grid.shape
        origin = planar_matrix(grid.origin[0], grid.origin[1], 0.0)
        info = ts["nav_msgs/msg/MapMetaData"](
            map_load_time=_time(stamp), resolution=float(grid.resolution), width=w, height=h,
            origin=_pose(origin))
        msg = ts[GRID](header=_header(stamp, "map"), info=info,
                       data=np.ascontiguousarray(grid.data, dtype=np.int8).reshape(-1))
        self._write(topic, GRID, msg, stamp)

    def victims(self, stamp: float, positions: np.ndarray) -> None:
        """Victims as detected, (N, 2) in the map frame, as /victims (PoseArray)."""
        ts = _typestore().types
        poses = [_pose(planar_matrix(float(x), float(y), 0.0))
                 for x, y in np.asarray(positions, dtype=np.float64).reshape(-1, 2)]
        self._write("/victims", POSES, ts[POSES](header=_header(stamp, "map"), poses=poses),
                    stamp)


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _time(t: float):
    ns = _ns(t)
    return _typestore().types["builtin_interfaces/msg/Time"](sec=ns // 10**9,
                                                            nanosec=ns % 10**9)


def _header(t: float, frame: str):
    return _typestore().types["std_msgs/msg/Header"](stamp=_time(t), frame_id=frame)


def _vector(x, y, z):
    return _typestore().types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _quaternion(T: np.ndarray):
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return _typestore().types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _pose(T: np.ndarray):
    ts = _typestore().types
    return ts["geometry_msgs/msg/Pose"](position=ts["geometry_msgs/msg/Point"](
        x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])), orientation=_quaternion(T))


def _transform(T: np.ndarray):
    return _typestore().types["geometry_msgs/msg/Transform"](
        translation=_vector(*T[:3, 3]), rotation=_quaternion(T))


def _laser_scan(frame, header, columns: int):
    """One turn as ranges per azimuth column (inf where nothing came back, as REP 117 says)."""
    step = frame.period / columns
    col = np.rint((np.asarray(frame.times) - frame.stamp) / step).astype(np.int64)
    ok = (col >= 0) & (col < columns)
    ranges = np.full(columns, np.inf, np.float32)
    intensities = np.zeros(columns, np.float32)
    points = np.asarray(frame.points, dtype=np.float32)
    ranges[col[ok]] = np.linalg.norm(points[ok], axis=1)
    intensities[col[ok]] = np.asarray(frame.intensity, dtype=np.float32)[ok]
    increment = 2 * math.pi / columns
    return _typestore().types[SCAN](
        header=header, angle_min=0.0, angle_max=increment * (columns - 1),
        angle_increment=increment, time_increment=step, scan_time=frame.period,
        range_min=float(np.min(ranges[col[ok]])) if ok.any() else 0.0,
        range_max=float(np.max(ranges[col[ok]])) if ok.any() else 0.0,
        ranges=ranges, intensities=intensities)


def _point_cloud(frame, header):
    n = len(frame.points)
    cloud = np.empty(n, _CLOUD_DTYPE)
    points = np.asarray(frame.points, dtype=np.float32)
    cloud["x"], cloud["y"], cloud["z"] = points[:, 0], points[:, 1], points[:, 2]
    cloud["intensity"] = frame.intensity
    cloud["ring"] = getattr(frame, "beam", np.zeros(n, np.uint16))
    cloud["time"] = np.asarray(frame.times) - frame.stamp
    ts = _typestore().types
    field = ts["sensor_msgs/msg/PointField"]
    kinds = {"<f4": field.FLOAT32, "<u2": field.UINT16}
    fields = [field(name=name, offset=_CLOUD_DTYPE.fields[name][1],
                    datatype=kinds[_CLOUD_DTYPE.fields[name][0].str], count=1)
              for name in _CLOUD_DTYPE.names]
    return ts[POINTS](header=header, height=1, width=n, fields=fields, is_bigendian=False,
                      point_step=_CLOUD_DTYPE.itemsize, row_step=_CLOUD_DTYPE.itemsize * n,
                      data=cloud.view(np.uint8), is_dense=True)


# --- Reading ------------------------------------------------------------------------------

@dataclass
class BagSweep:
    """A sweep read from a bag, in the shape `digitize.frames.FrameAssembler` takes."""

    sensor: str
    stamp: float
    period: float
    points: np.ndarray
    times: np.ndarray
    intensity: np.ndarray
    T_robot_sensor: np.ndarray
    frame: str


# PointField datatypes to numpy, by sensor_msgs/PointField's constants (1..8).
_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


class BagReader:
    """Sweeps and odometry from a bag. Checks at open that each topic exists with the right
    type; BagError (listing the bag's topics) if not."""

    def __init__(self, path: str | os.PathLike, *, points_topic: str | None,
                 scan_topic: str | None = None, odom_topic: str | None = None):
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        try:
            self._reader = AnyReader([self.path], default_typestore=_typestore())
            self._reader.open()
        except Exception as exc:  # rosbags raises several unrelated types for broken files
            raise BagError(f"{self.path}: cannot read the bag: {exc}") from None
        self.topics = {c.topic: c.msgtype for c in self._reader.connections}
        if not self.topics:
            self.close()
            raise BagError(f"{self.path}: the bag has no topics")
        self.points_topic, self.scan_topic, self.odom_topic = points_topic, scan_topic, \
            odom_topic
        for flag, topic, kind in (("--points-topic", points_topic, POINTS),
                                  ("--scan-topic", scan_topic, SCAN),
                                  ("--odom-topic", odom_topic, ODOM)):
            if topic is None:
                continue
            if topic not in self.topics:
                self.close()
                raise BagError(f"{self.path}: {flag} {topic}: no such topic; the bag has "
                               f"{self.describe()}")
            if self.topics[topic] != kind:
                self.close()
                raise BagError(f"{self.path}: {flag} {topic} is {self.topics[topic]}, "
                               f"not {kind}")
        self._tree = _TransformTree()
        self._mounts: dict[tuple[str | None, str], np.ndarray] = {}
        self._warned: set[str] = set()

    def _warn_once(self, what: str, message: str, *args) -> None:
        """One warning per bag for each kind of input it reads around (`what`)."""
        if what not in self._warned:
            self._warned.add(what)
            log.warning("%s: " + message, self.path, *args)

    def describe(self) -> str:
        return ", ".join(f"{t} ({k})" for t, k in sorted(self.topics.items()))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _messages(self, topics):
        connections = [c for c in self._reader.connections if c.topic in topics]
        names = ", ".join(sorted(topics))
        try:
            for connection, _, raw in self._reader.messages(connections=connections):
                yield connection.topic, self._reader.deserialize(raw, connection.msgtype)
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"{self.path}: cannot read {names}: {exc}") from None

    def odometry(self) -> tuple[PoseHistory, str, str]:
        """First pass: the odometry topic as a planar history (odom frame), its frame ids
        (odom, base), and every transform in /tf and /tf_static."""
        history, frames, previous = PoseHistory(), ("", ""), -math.inf
        topics = {t for t in ("/tf", "/tf_static") if t in self.topics}
        if self.odom_topic is not None:
            topics.add(self.odom_topic)
        # A pose that is no rigid motion (NaN, or the all-zero quaternion a node publishes
        # before it is initialized) is skipped, as a sweep's NaN points are, and counted.
        skipped = dict.fromkeys(topics, 0)
        for topic, msg in self._messages(topics):
            if topic != self.odom_topic:
                for tf in msg.transforms:
                    edge = _rigid(tf.transform.rotation, tf.transform.translation)
                    if edge is None:
                        skipped[topic] += 1
                    else:
                        self._tree.add(tf.header.frame_id, tf.child_frame_id, edge)
                continue
            t = _seconds(msg.header.stamp)
            if t <= previous:
                continue  # out of order or repeated stamps: the history must increase
            T = _rigid(msg.pose.pose.orientation, msg.pose.pose.position)
            if T is None:
                skipped[topic] += 1
                continue
            previous = t
            history.append(t, (T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])))
            frames = (msg.header.frame_id, msg.child_frame_id)
        for topic, count in skipped.items():
            if count:
                log.warning("%s: %s: skipped %d poses with NaN or infinite values or a "
                            "zero quaternion", self.path, topic, count)
        if self.odom_topic is not None and len(history) < 2:
            raise BagError(f"{self.path}: --odom-topic {self.odom_topic}: fewer than two "
                           "messages")
        return history, frames[0], frames[1]

    def transform(self, target: str, source: str) -> np.ndarray | None:
        """T_target_source from the bag's transforms (read by `odometry`), or None."""
        return self._tree.lookup(target, source)

    def sweeps(self, *, base_frame: str | None = None) -> Iterator[BagSweep]:
        """Second pass: every 2D scan and 3D cloud, in the order they were logged. Points stay
        in their sensor frame; T_robot_sensor is the sensor's pose in `base_frame` (identity
        when the bag has no transform to it)."""
        topics = {t for t in (self.points_topic, self.scan_topic) if t is not None}
        pending: BagSweep | None = None   # a cloud waits for the next to know its period
        held = held_mount = None   # so does a scan without timing (scan_time, time_increment 0)
        period_3d = period_2d = last_scan = None
        for topic, msg in self._messages(topics):
            mount = self._mount(base_frame, msg.header.frame_id)
            if topic == self.scan_topic:
                stamp = _seconds(msg.header.stamp)
                if last_scan is not None and stamp > last_scan:
                    gap = stamp - last_scan
                    period_2d = gap if period_2d is None or gap < 3 * period_2d else period_2d
                last_scan = stamp
                if held is not None:
                    yield _scan_sweep(held, held_mount, period_2d)
                    held = None
                untimed = msg.scan_time <= 0 and msg.time_increment == 0
                if untimed:
                    self._warn_once("untimed scans", "%s: scans carry no timing; each one's "
                                    "turn is taken to last the gap between scans", topic)
                if untimed and period_2d is None:
                    held, held_mount = msg, mount
                else:
                    yield _scan_sweep(msg, mount, period_2d)
                continue
            cloud = _cloud_sweep(msg, mount, self.path, self._warn_once)
            if pending is not None:
                gap = cloud.stamp - pending.stamp
                period_3d = gap if period_3d is None or gap < 3 * period_3d else period_3d
                pending.period = max(period_3d, pending.period)
                yield pending
            pending = cloud
        if held is not None:
            yield _scan_sweep(held, held_mount, period_2d)
        if pending is not None:
            pending.period = max(period_3d or 0.0, pending.period)
            yield pending

    def mount(self, topic: str, *, base_frame: str | None = None) -> np.ndarray:
        """T_base_sensor of the sensor on `topic` (its first message's frame), as `sweeps`
        places its points; call `odometry` first, which reads the transforms."""
        for _, msg in self._messages({topic}):
            return self._mount(base_frame, msg.header.frame_id)
        raise BagError(f"{self.path}: {topic} has no messages")

    def _mount(self, base_frame: str | None, sensor_frame: str) -> np.ndarray:
        """T_base_sensor. Without a base frame given: the nearest `base_link` above the sensor
        in the transform tree, or the sensor itself."""
        key = (base_frame, sensor_frame)
        if key not in self._mounts:
            self._mounts[key] = self._find_mount(base_frame, sensor_frame)
        return self._mounts[key]

    def _find_mount(self, base_frame: str | None, sensor_frame: str) -> np.ndarray:
        if base_frame is None:
            base_frame = self._tree.ancestor(sensor_frame, "base_link") or sensor_frame
        if base_frame == sensor_frame:
            return np.eye(4)
        T = self.transform(base_frame, sensor_frame)
        if T is None:
            log.warning("%s: no transform from %s to %s; the sensor is taken to sit at the "
                        "base", self.path, base_frame, sensor_frame)
            return np.eye(4)
        return T


class _TransformTree:
    """A transform tree from (parent, child, T_parent_child) edges; the last one of each edge
    wins. Lookups walk both frames up to their common root."""

    def __init__(self):
        self._parent: dict[str, tuple[str, np.ndarray]] = {}

    def add(self, parent: str, child: str, T: np.ndarray) -> None:
        self._parent[child.lstrip("/")] = (parent.lstrip("/"), T)

    def _to_root(self, frame: str) -> tuple[str, np.ndarray]:
        T, seen = np.eye(4), set()
        while frame in self._parent and frame not in seen:
            seen.add(frame)
            parent, T_edge = self._parent[frame]
            T, frame = T_edge @ T, parent
        return frame, T

    def ancestor(self, frame: str, name: str) -> str | None:
        """The nearest frame above `frame` called `name` (or `<prefix>/name`), if any."""
        frame, seen = frame.lstrip("/"), set()
        while frame in self._parent and frame not in seen:
            seen.add(frame)
            frame = self._parent[frame][0]
            if frame == name or frame.endswith("/" + name):
                return frame
        return None

    def lookup(self, target: str, source: str) -> np.ndarray | None:
        root_t, T_root_target = self._to_root(target.lstrip("/"))
        root_s, T_root_source = self._to_root(source.lstrip("/"))
        if root_t != root_s:
            return None
        return np.linalg.inv(T_root_target) @ T_root_source


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _rigid(rotation, translation) -> np.ndarray | None:
    """(4, 4) from a geometry_msgs quaternion and point or vector; None when they are not a
    rigid motion (a value not finite, a quaternion of zero length)."""
    from scipy.spatial.transform import Rotation

    q = np.array([rotation.x, rotation.y, rotation.z, rotation.w], dtype=np.float64)
    p = np.array([translation.x, translation.y, translation.z], dtype=np.float64)
    if not (np.isfinite(q).all() and np.isfinite(p).all()) or np.linalg.norm(q) < 1e-9:
        return None
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q).as_matrix()
    T[:3, 3] = p
    return T


def _scan_sweep(msg, T_robot_sensor: np.ndarray, gap: float | None = None) -> BagSweep:
    """LaserScan to points and their times. Without time_increment, a rotating scanner is
    taken to turn a full circle in scan_time (or, without that too, in `gap`, the time since
    the scan before): each beam |angle_increment| / 2 pi of it after the one before."""
    ranges = np.asarray(msg.ranges, dtype=np.float64)
    n = len(ranges)
    angles = msg.angle_min + msg.angle_increment * np.arange(n)
    stamp = _seconds(msg.header.stamp)
    increment = msg.time_increment
    period = msg.scan_time if msg.scan_time > 0 else abs(increment) * n
    if period <= 0 and gap is not None:
        period = gap
    if increment == 0 and period > 0:   # a negative one (a scanner turning back) stands
        increment = period * abs(msg.angle_increment) / (2 * math.pi)
    times = stamp + increment * np.arange(n)
    keep = np.isfinite(ranges) & (ranges >= msg.range_min) & (ranges <= msg.range_max) & \
        (ranges > 0)
    intensity = np.asarray(msg.intensities, dtype=np.float32)
    if len(intensity) != n:
        intensity = np.zeros(n, np.float32)
    r, a = ranges[keep], angles[keep]
    points = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(len(r))], axis=1)
    return BagSweep("lidar_2d", stamp, float(period), points.astype(np.float32), times[keep],
                    intensity[keep], T_robot_sensor, msg.header.frame_id)


def _absolute_times(raw: np.ndarray, stamp: float, warn) -> np.ndarray:
    """Per-point absolute times in whichever unit puts them within a second of the cloud's
    stamp (drivers write seconds or nanoseconds, some microseconds); else all at the stamp."""
    if not len(raw):
        return raw
    middle = float(np.median(raw))
    for scale in (1.0, 1e-3, 1e-6, 1e-9):
        if abs(middle * scale - stamp) < 1.0:
            return raw * scale
    warn("timestamps", "a cloud's timestamp field (median %g) is no time near its stamp "
         "(%.3f s) in s, ms, us or ns; its points are taken at the stamp", middle, stamp)
    return np.full(len(raw), stamp)


def _cloud_sweep(msg, T_robot_sensor: np.ndarray, path: Path, warn) -> BagSweep:
    """PointCloud2 to points, intensity and per-point times. Time fields understood: `time`
    (float, seconds from header.stamp; Velodyne), `t` (uint32 ns from header.stamp; Ouster),
    `offset_time` (uint32 ns from header.stamp; Livox), `timestamp` (absolute, in seconds,
    milli-, micro- or nanoseconds, whichever puts it at header.stamp; Hesai, Livox). Without
    one, every point is at header.stamp."""
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype in _FIELD_TYPES and f.count == 1:
            names.append(f.name)
            formats.append(order + _FIELD_TYPES[f.datatype])
            offsets.append(f.offset)
    if not {"x", "y", "z"} <= set(names):
        raise BagError(f"{path}: {msg.header.frame_id} cloud has no x, y, z fields "
                       f"(fields: {', '.join(f.name for f in msg.fields)})")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets,
                      "itemsize": msg.point_step})
    raw = np.asarray(msg.data, dtype=np.uint8)
    rows = raw[:msg.height * msg.row_step].reshape(msg.height, msg.row_step)
    cloud = np.ascontiguousarray(rows[:, :msg.width * msg.point_step]).view(dtype).reshape(-1)
    stamp = _seconds(msg.header.stamp)
    points = np.stack([cloud["x"], cloud["y"], cloud["z"]], axis=1).astype(np.float32)
    if "time" in names:
        times = stamp + cloud["time"].astype(np.float64)
    elif "t" in names:
        times = stamp + cloud["t"].astype(np.float64) * 1e-9
    elif "offset_time" in names:
        times = stamp + cloud["offset_time"].astype(np.float64) * 1e-9
    elif "timestamp" in names:
        times = _absolute_times(cloud["timestamp"].astype(np.float64), stamp, warn)
    else:
        times = np.full(len(cloud), stamp)
    intensity = cloud["intensity"].astype(np.float32) if "intensity" in names else \
        np.zeros(len(cloud), np.float32)
    span = float(times.max() - stamp) if len(times) else 0.0
    return BagSweep("lidar_3d", stamp, span, points, times, intensity, T_robot_sensor,
                    msg.header.frame_id)
