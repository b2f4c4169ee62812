"""Writing captures as ROS bags (ROS 1 ``.bag``, ROS 2 sqlite3 and mcap) with ``rosbags``: the
simulator's output for ROS tools, and the fixtures of the bag reader's tests."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import numpy as np

from octofuse._support.extras import require
from octofuse.poses import quaternion_of

SCAN = "sensor_msgs/msg/LaserScan"


def write_bag(path: str | os.PathLike, kind: str, rig, body_poses, captures: dict, stamps, *,
              tf_static: bool = True, depth_encoding: str = "16UC1",
              odom_topic: Optional[str] = None, cloud_from: Optional[str] = None,
              scan_msgtype: str = SCAN):
    """Writes a rig's captures (sensor name -> one capture per body pose) as a ROS bag.

    ``kind`` is "ros1" (a ``.bag`` file), "sqlite3" or "mcap" (ROS 2 bag folders). The bag
    holds map -> base_link on /tf (or an Odometry topic), base_link -> ``NAME_frame`` of each
    sensor on /tf_static, depth on /camera/depth/image_raw (16UC1 mm or 32FC1 m) with
    /camera/depth/camera_info, scans on /scan and, with ``cloud_from`` (a camera's name), its
    back-projected cloud on /points. Written beside ``path`` and renamed onto it at the end.
    """
    require("rosbags", "writing ROS bags")
    from rosbags.typesys import Stores, get_typestore

    ros1 = kind == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:
        from rosbags.typesys import get_types_from_msg
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                       "tf2_msgs/msg/TFMessage"))
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vec, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    Tr, TrS, TF = T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/TransformStamped"], T["tf2_msgs/msg/TFMessage"]

    def header(stamp, frame):
        t = Time(sec=int(stamp), nanosec=int(round((stamp % 1) * 1e9)))
        return Header(seq=0, stamp=t, frame_id=frame) if ros1 else Header(stamp=t, frame_id=frame)

    def transform(m, stamp, parent, child):
        q = quaternion_of(m)
        return TrS(header=header(stamp, parent), child_frame_id=child,
                   transform=Tr(translation=Vec(x=m[0, 3], y=m[1, 3], z=m[2, 3]),
                                rotation=Quat(x=q[0], y=q[1], z=q[2], w=q[3])))

    if kind not in ("ros1", "sqlite3", "mcap"):
        raise ValueError(f"bag kind must be ros1, sqlite3 or mcap, got {kind!r}")
    target = Path(path)
    if target.exists():
        raise FileExistsError(f"{target}: exists already")
    tmp = target.with_name(f".{target.name}.tmp{os.getpid()}")
    if ros1:
        from rosbags.rosbag1 import Writer
        writer = Writer(tmp)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        writer = Writer(tmp, version=9,
                        storage_plugin=StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    frames = {name: f"{name}_frame" for name in rig.sensors}
    with writer:
        conns = {}

        def conn(topic, msgtype):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            return conns[topic]

        def put(topic, msgtype, msg, stamp):
            writer.write(conn(topic, msgtype), int(stamp * 1e9), ser(msg, msgtype))

        t0 = stamps[0]
        static = TF(transforms=[transform(rig.mounts[n], t0, "base_link", frames[n]) for n in rig.sensors])
        put("/tf_static" if tf_static else "/tf", "tf2_msgs/msg/TFMessage", static, t0)
        for i, (body, stamp) in enumerate(zip(body_poses, stamps)):
            if odom_topic:
                Odom = T["nav_msgs/msg/Odometry"]
                PwC, Pose, Pt = T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"]
                TwC, Tw = T["geometry_msgs/msg/TwistWithCovariance"], T["geometry_msgs/msg/Twist"]
                q = quaternion_of(body)
                put(odom_topic, "nav_msgs/msg/Odometry", Odom(
                    header=header(stamp, "odom"), child_frame_id="base_link",
                    pose=PwC(pose=Pose(position=Pt(x=body[0, 3], y=body[1, 3], z=body[2, 3]),
                                       orientation=Quat(x=q[0], y=q[1], z=q[2], w=q[3])),
                             covariance=np.zeros(36)),
                    twist=TwC(twist=Tw(linear=Vec(x=0, y=0, z=0), angular=Vec(x=0, y=0, z=0)),
                              covariance=np.zeros(36))), stamp)
            else:
                put("/tf", "tf2_msgs/msg/TFMessage", TF(transforms=[transform(body, stamp, "map", "base_link")]), stamp)
            for name, items in captures.items():
                c = items[i]
                h = header(stamp, frames[name])
                if hasattr(c, "depth"):
                    cam = c.camera
                    Info, Roi = T["sensor_msgs/msg/CameraInfo"], T["sensor_msgs/msg/RegionOfInterest"]
                    k = np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1.0])
                    mats = dict(D=np.zeros(5), K=k, R=np.eye(3).ravel(), P=np.zeros(12)) if ros1 else \
                        dict(d=np.zeros(5), k=k, r=np.eye(3).ravel(), p=np.zeros(12))
                    put("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo",
                        Info(header=h, height=cam.height, width=cam.width, distortion_model="plumb_bob",
                             binning_x=0, binning_y=0,
                             roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False), **mats), stamp)
                    if depth_encoding == "16UC1":
                        img = np.round(c.depth * 1000).astype("<u2")
                    else:
                        img = c.depth.astype("<f4")
                    Image = T["sensor_msgs/msg/Image"]
                    put("/camera/depth/image_raw", "sensor_msgs/msg/Image",
                        Image(header=h, height=img.shape[0], width=img.shape[1], encoding=depth_encoding,
                              is_bigendian=0, step=img.shape[1] * img.itemsize,
                              data=np.frombuffer(img.tobytes(), np.uint8)), stamp)
                    if cloud_from == name:
                        v, u = np.nonzero(c.depth)
                        z = c.depth[v, u].astype(float)
                        pts = np.stack([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z], -1).astype("<f4")
                        PF, PC2 = T["sensor_msgs/msg/PointField"], T["sensor_msgs/msg/PointCloud2"]
                        fields = [PF(name=n, offset=4 * j, datatype=7, count=1) for j, n in enumerate("xyz")]
                        put("/points", "sensor_msgs/msg/PointCloud2",
                            PC2(header=h, height=1, width=len(pts), fields=fields, is_bigendian=False,
                                point_step=12, row_step=12 * len(pts),
                                data=np.frombuffer(pts.tobytes(), np.uint8), is_dense=True), stamp)
                else:
                    s = c.scanner
                    Scan = T[scan_msgtype]
                    put("/scan", scan_msgtype, Scan(
                        header=h, angle_min=s.angle_min,
                        angle_max=s.angle_min + (s.beams - 1) * s.angle_increment,
                        angle_increment=s.angle_increment, time_increment=0.0, scan_time=0.1,
                        range_min=s.min_range, range_max=s.max_range,
                        ranges=c.ranges.astype(np.float32), intensities=np.zeros(0, np.float32)), stamp)
    if not ros1:  # rosbag2 names its storage file after the folder
        for f in tmp.iterdir():
            if f.name.startswith(tmp.name):
                f.rename(tmp / f.name.replace(tmp.name, target.name, 1))
        meta = tmp / "metadata.yaml"
        meta.write_text(meta.read_text().replace(tmp.name, target.name))
    os.replace(tmp, target)
    return target
