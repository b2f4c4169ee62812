"""ROS bags (ROS 1 ``.bag``, ROS 2 sqlite3 and mcap) read with ``rosbags`` — no ROS install.

Sensor messages become the same captures as every other dataset: ``sensor_msgs/Image``
depth (16UC1 millimetres, 32FC1 metres) with its ``sensor_msgs/CameraInfo``,
``sensor_msgs/LaserScan`` and ``sensor_msgs/PointCloud2``. Each is posed in the fixed frame
(``map``, else ``odom``, else the root of its frame's tree, unless named) by chaining the
``/tf`` and ``/tf_static`` transforms at the message's stamp (linear interpolation of
translations, slerp of rotations). A ``nav_msgs/Odometry`` or ``geometry_msgs/PoseStamped``
topic may give the base's pose instead; it joins the transform tree as the edge from its
header frame to its child frame (``base_frame`` for PoseStamped).

Topics are chosen by option; left out, a kind is read from its topic if there is exactly
one candidate (two depth-image topics, say, must be named).
"""

from __future__ import annotations

import bisect
import copy
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

import numpy as np

from octofuse.captures import CaptureError, DepthFrame, LaserScan, PointCloud
from octofuse._support.extras import require
from octofuse.datasets.registry import Dataloader
from octofuse.poses import pose_from_quaternion
from octofuse.sensors import KINECT_V1, DepthCamera, LaserScanner, camera_preset

IMAGE, INFO = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
SCAN, CLOUD = "sensor_msgs/msg/LaserScan", "sensor_msgs/msg/PointCloud2"
TF, ODOM, POSE = "tf2_msgs/msg/TFMessage", "nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped"


def _stamp(header) -> float:
    s = header.stamp
    return float(s.sec) + float(s.nanosec) * 1e-9


def _slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(d)
    return (math.sin((1 - a) * theta) * q0 + math.sin(a * theta) * q1) / math.sin(theta)


@dataclass
class _Edge:
    parent: str
    static: bool
    times: list
    translations: list
    rotations: list


class TransformBuffer:
    """Parent-child transforms over time; ``lookup`` chains them (tf2's buffer, simplified:
    one parent per frame, interpolation between stamps, a tolerance outside them)."""

    def __init__(self, tolerance: float = 0.05) -> None:
        self.edges: dict[str, _Edge] = {}
        self.tolerance = tolerance

    def add(self, parent: str, child: str, stamp: float, t, q, static: bool) -> None:
        parent, child = parent.lstrip("/"), child.lstrip("/")
        e = self.edges.get(child)
        if e is None or e.parent != parent:
            e = self.edges[child] = _Edge(parent, static, [], [], [])
        i = bisect.bisect(e.times, stamp)
        e.times.insert(i, stamp)
        e.translations.insert(i, np.asarray(t, float))
        e.rotations.insert(i, np.asarray(q, float))

    def _edge_at(self, child: str, stamp: float) -> np.ndarray:
        e = self.edges[child]
        if e.static or len(e.times) == 1:
            if not e.static and abs(e.times[0] - stamp) > self.tolerance:
                raise LookupError(f"transform {e.parent} -> {child} is known only at "
                                  f"{e.times[0]:.3f} s, not at {stamp:.3f} s")
            return pose_from_quaternion(e.translations[-1], e.rotations[-1])
        i = bisect.bisect(e.times, stamp)
        if i == 0 or i == len(e.times):
            j = 0 if i == 0 else len(e.times) - 1
            if abs(e.times[j] - stamp) > self.tolerance:
                raise LookupError(f"transform {e.parent} -> {child} is known from "
                                  f"{e.times[0]:.3f} to {e.times[-1]:.3f} s, not at {stamp:.3f} s")
            return pose_from_quaternion(e.translations[j], e.rotations[j])
        t0, t1 = e.times[i - 1], e.times[i]
        a = 0.0 if t1 == t0 else (stamp - t0) / (t1 - t0)
        t = (1 - a) * e.translations[i - 1] + a * e.translations[i]
        return pose_from_quaternion(t, _slerp(e.rotations[i - 1], e.rotations[i], a))

    def chain(self, frame: str) -> list:
        """Frames from ``frame`` up to its root."""
        out, seen = [frame.lstrip("/")], set()
        while out[-1] in self.edges and out[-1] not in seen:
            seen.add(out[-1])
            out.append(self.edges[out[-1]].parent)
        return out

    def lookup(self, target: str, source: str, stamp: float) -> np.ndarray:
        """The transform taking ``source``-frame points into ``target`` at ``stamp``."""
        target, source = target.lstrip("/"), source.lstrip("/")
        up_s, up_t = self.chain(source), self.chain(target)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            raise LookupError(f"no transform chain between frames {source!r} and {target!r}")

        def to_common(chain):
            m = np.eye(4)
            for f in chain[:chain.index(common)]:
                m = self._edge_at(f, stamp) @ m
            return m

        return np.linalg.inv(to_common(up_t)) @ to_common(up_s)


def _pick(topics: dict, msgtype: str, chosen: Optional[str], kind: str, path: Path) -> Optional[str]:
    if chosen is not None:
        if chosen not in topics:
            raise CaptureError(f"{path}: no topic {chosen!r} (topics: {', '.join(sorted(topics))})")
        if topics[chosen] != msgtype:
            raise CaptureError(f"{path}: topic {chosen!r} holds {topics[chosen]}, not {msgtype}")
        return chosen
    candidates = sorted(t for t, m in topics.items() if m == msgtype)
    if len(candidates) > 1:
        raise CaptureError(f"{path}: several {kind} topics ({', '.join(candidates)}): choose one")
    return candidates[0] if candidates else None


class RosBag:
    """Captures of a ROS 1 or ROS 2 bag, in time order.

    Args:
        path: a ``.bag`` file, or a ROS 2 bag folder (``metadata.yaml``) or its ``.db3``/``.mcap``.
        depth_topic, camera_info_topic, scan_topic, cloud_topic: topics to read (see the
            module docstring for detection); ``""`` skips a kind.
        pose_topic: an Odometry or PoseStamped topic giving the base's pose.
        fixed_frame: the world frame (default ``map``, else ``odom``, else the tree's root).
        base_frame: the child frame of PoseStamped poses.
        camera: ranges, noise and model of the depth camera (intrinsics come from CameraInfo).
        scanner_model: (prob_hit, prob_miss) of the laser, default OctoMap's.
    """

    def __init__(self, path: str | os.PathLike, depth_topic: Optional[str] = None,
                 camera_info_topic: Optional[str] = None, scan_topic: Optional[str] = None,
                 cloud_topic: Optional[str] = None, pose_topic: Optional[str] = None,
                 fixed_frame: Optional[str] = None, base_frame: str = "base_link",
                 camera: DepthCamera = KINECT_V1, tf_tolerance: float = 0.05) -> None:
        require("rosbags", "reading ROS bags")
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        p = Path(path)
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such bag")
        camera = camera_preset(camera)
        if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file():
            p = p.parent
        self.path, self.camera, self.base_frame = p, camera, base_frame
        self._reader_args = ([p], get_typestore(Stores.ROS2_HUMBLE))
        try:
            with AnyReader([p], default_typestore=self._reader_args[1]) as reader:
                topics = {c.topic: c.msgtype for c in reader.connections}
                self.depth_topic = None if depth_topic == "" else _pick(topics, IMAGE, depth_topic, "depth image", p)
                self.info_topic = None if not self.depth_topic else _pick(
                    topics, INFO, camera_info_topic, "camera info", p)
                self.scan_topic = None if scan_topic == "" else _pick(topics, SCAN, scan_topic, "laser scan", p)
                self.cloud_topic = None if cloud_topic == "" else _pick(topics, CLOUD, cloud_topic, "point cloud", p)
                if pose_topic is not None:
                    if pose_topic not in topics:
                        raise CaptureError(f"{p}: no topic {pose_topic!r}")
                    if topics[pose_topic] not in (ODOM, POSE):
                        raise CaptureError(f"{p}: topic {pose_topic!r} holds {topics[pose_topic]}, "
                                           f"not {ODOM} or {POSE}")
                if self.depth_topic and not self.info_topic:
                    raise CaptureError(f"{p}: depth topic {self.depth_topic!r} has no CameraInfo topic")
                if not (self.depth_topic or self.scan_topic or self.cloud_topic):
                    raise CaptureError(f"{p}: no depth image, laser scan or point cloud topic")
                self.tf = TransformBuffer(tf_tolerance)
                self.camera_info = None
                stamps = []  # bag time of every data message, in bag order
                wanted = [c for c in reader.connections
                          if c.msgtype == TF or c.topic in (pose_topic, self.info_topic)
                          or c.topic in (self.depth_topic, self.scan_topic, self.cloud_topic)]
                data_topics = (self.depth_topic, self.scan_topic, self.cloud_topic)
                for conn, bag_time, raw in reader.messages(connections=wanted):
                    if conn.topic in data_topics and conn.msgtype != TF:
                        stamps.append(bag_time)
                        continue
                    msg = reader.deserialize(raw, conn.msgtype)
                    if conn.msgtype == TF:
                        for tr in msg.transforms:
                            r = tr.transform.rotation
                            v = tr.transform.translation
                            self.tf.add(tr.header.frame_id, tr.child_frame_id, _stamp(tr.header),
                                        [v.x, v.y, v.z], [r.x, r.y, r.z, r.w],
                                        static=conn.topic.endswith("tf_static"))
                    elif conn.topic == pose_topic:
                        pose = msg.pose.pose if conn.msgtype == ODOM else msg.pose
                        child = msg.child_frame_id if conn.msgtype == ODOM else base_frame
                        q, v = pose.orientation, pose.position
                        self.tf.add(msg.header.frame_id, child, _stamp(msg.header),
                                    [v.x, v.y, v.z], [q.x, q.y, q.z, q.w], static=False)
                    elif conn.topic == self.info_topic and self.camera_info is None:
                        self.camera_info = msg
                self._stamps = stamps
                self._window = (0, len(stamps))
        except CaptureError:
            raise
        except Exception as e:  # rosbags' reader and deserializer errors
            raise CaptureError(f"{p}: cannot read bag ({type(e).__name__}: {e})") from None
        if self.depth_topic and self.camera_info is None:
            raise CaptureError(f"{p}: no message on camera info topic {self.info_topic!r}")
        frames = {f for e in self.tf.edges.values() for f in (e.parent,)} | set(self.tf.edges)
        self.fixed_frame = fixed_frame or next((f for f in ("map", "odom") if f in frames), None)

    def __len__(self) -> int:
        return self._window[1] - self._window[0]

    def window(self, start: int, stop: int) -> "RosBag":
        """Captures start..stop-1 only, read from the bag's time of the first (what a
        distributed run's task reads: a chunk of the bag, not all of it before)."""
        part = copy.copy(self)
        first, last = self._window
        part._window = (min(first + max(start, 0), last), min(first + max(stop, 0), last))
        return part

    def _pose(self, frame: str, stamp: float, topic: str) -> np.ndarray:
        fixed = self.fixed_frame or self.tf.chain(frame)[-1]
        try:
            return self.tf.lookup(fixed, frame, stamp)
        except LookupError as e:
            raise CaptureError(f"{self.path}: topic {topic!r}: cannot place frame {frame!r} in "
                               f"{fixed!r}: {e}") from None

    def _depth_camera(self) -> DepthCamera:
        info = self.camera_info
        k = np.asarray(getattr(info, "k", None) if hasattr(info, "k") else info.K, float)
        return self.camera.replace(name=info.header.frame_id or self.camera.name, width=int(info.width),
                                   height=int(info.height), fx=k[0], fy=k[4], cx=k[2], cy=k[5])

    def __iter__(self) -> Iterator:
        from rosbags.highlevel import AnyReader

        camera = self._depth_camera() if self.depth_topic else None
        topics = [t for t in (self.depth_topic, self.scan_topic, self.cloud_topic) if t]
        try:
            first, last = self._window
            if first >= last:
                return
            t0 = self._stamps[first]
            # data messages of the same bag time before `first` are skipped by count
            skip = first - bisect.bisect_left(self._stamps, t0)
            left = last - first
            with AnyReader(self._reader_args[0], default_typestore=self._reader_args[1]) as reader:
                conns = [c for c in reader.connections if c.topic in topics]
                for conn, _, raw in reader.messages(connections=conns, start=t0):
                    if skip:
                        skip -= 1
                        continue
                    if left == 0:
                        return
                    left -= 1
                    msg = reader.deserialize(raw, conn.msgtype)
                    stamp = _stamp(msg.header)
                    pose = self._pose(msg.header.frame_id, stamp, conn.topic)
                    if conn.topic == self.depth_topic:
                        yield DepthFrame(*self._depth(msg, camera, conn.topic), pose, stamp)
                    elif conn.topic == self.scan_topic:
                        ranges = np.asarray(msg.ranges, dtype=np.float64)
                        scanner = LaserScanner(msg.header.frame_id or "laser", len(ranges),
                                               float(msg.angle_min), float(msg.angle_increment),
                                               min_range=max(0.0, float(msg.range_min)),
                                               max_range=float(msg.range_max))
                        yield LaserScan(ranges, scanner, pose, stamp)
                    else:
                        pts = self._cloud(msg, conn.topic)
                        yield PointCloud(pts @ pose[:3, :3].T + pose[:3, 3], pose[:3, 3].copy(), stamp)
        except CaptureError:
            raise
        except Exception as e:
            raise CaptureError(f"{self.path}: cannot read bag ({type(e).__name__}: {e})") from None

    def _depth(self, msg, camera: DepthCamera, topic: str):
        enc = msg.encoding.lower()
        dtypes = {"16uc1": np.uint16, "mono16": np.uint16, "32fc1": np.float32}
        if enc not in dtypes:
            raise CaptureError(f"{self.path}: topic {topic!r}: depth encoding {msg.encoding!r} "
                               "is not 16UC1 (mm) or 32FC1 (m)")
        dt = np.dtype(dtypes[enc]).newbyteorder(">" if msg.is_bigendian else "<")
        data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        if step < w * dt.itemsize or len(data) < h * step:
            raise CaptureError(f"{self.path}: topic {topic!r}: image data is shorter than "
                               f"{h} rows of {step} bytes")
        img = data[: h * step].reshape(h, step)[:, : w * dt.itemsize].copy().view(dt).reshape(h, w)
        img = img.astype(dt.newbyteorder("="))
        cam = camera.replace(depth_scale=1000.0) if dt.kind == "u" else camera
        if (w, h) != (cam.width, cam.height):
            cam = cam.replace(width=w, height=h)
        return img, cam

    def _cloud(self, msg, topic: str) -> np.ndarray:
        fields = {f.name: f for f in msg.fields}
        if not {"x", "y", "z"} <= set(fields):
            raise CaptureError(f"{self.path}: topic {topic!r}: PointCloud2 has no x, y, z fields")
        types = {7: "f4", 8: "f8"}
        for n in "xyz":
            if fields[n].datatype not in types:
                raise CaptureError(f"{self.path}: topic {topic!r}: field {n} is not float32/64")
        order = ">" if msg.is_bigendian else "<"
        dtype = np.dtype({"names": list("xyz"),
                          "formats": [order + types[fields[n].datatype] for n in "xyz"],
                          "offsets": [fields[n].offset for n in "xyz"],
                          "itemsize": int(msg.point_step)})
        width, height, step = int(msg.width), int(msg.height), int(msg.point_step)
        row_step = int(msg.row_step) or width * step
        data = bytes(msg.data)
        if height and len(data) < (height - 1) * row_step + width * step:
            raise CaptureError(f"{self.path}: topic {topic!r}: cloud data shorter than "
                               f"{height} rows of {width} points")
        rows = [np.frombuffer(data, dtype=dtype, count=width, offset=r * row_step)
                for r in range(height)]
        pts = np.concatenate(rows) if rows else np.zeros(0, dtype)
        return np.stack([pts["x"], pts["y"], pts["z"]], -1).astype(np.float64)


def detect(path: Path) -> bool:
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.is_file() and path.suffix.lower() in (".bag", ".mcap", ".db3")


def open_bag(path: Path, **options) -> "RosBag":
    return RosBag(path, **options)


DATALOADER = Dataloader(
    "rosbag", "ROS 1 .bag and ROS 2 bags (sqlite3, mcap): depth images, scans, clouds, tf",
    "a .bag file or a ROS 2 bag folder (metadata.yaml); topics found or named with --*-topic",
    detect, open_bag, ("depth_topic", "camera_info_topic", "scan_topic", "cloud_topic",
                       "pose_topic", "fixed_frame", "camera"))
