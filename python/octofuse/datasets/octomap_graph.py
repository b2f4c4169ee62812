"""OctoMap scan graphs (``.graph``): the binary files of OctoMap's ``ScanGraph``, which its
``graph2tree`` tool builds trees from (``log2graph`` writes them from text logs).

The layout (little-endian, as OctoMap writes it): a uint32 node count; per node its point
cloud (a uint32 point count, then the points), its pose (a vector, then a quaternion) and a
uint32 id; then a uint32 edge count and per edge two uint32 node ids, a pose and a float64
weight. A vector is an int32 3 and three float64; a quaternion an int32 4 and four float64
``u x y z``. OctoMap keeps every value as float32.

Each node is one scan in its sensor's frame. graph2tree moves the points into the world by
the node's pose and the sensor to the pose's translation, all in float32 (OctoMap's
``Quaternion::rotate``, ``q * (0, v) * q⁻¹``, in its order of operations), and inserts each
scan with ``insertPointCloud``. :func:`graph2tree_scan` does the same arithmetic in numpy
float32, so a graph's captures give the very tree graph2tree writes. Edges (pose
constraints between nodes) play no part in the tree; they are checked for length only.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Iterator

import numpy as np

from octofuse.captures import CaptureError, PointCloud
from octofuse.datasets.registry import Dataloader
from octofuse._support.files import write_bytes_atomic

F32 = np.float32
POINT = np.dtype([("tag", "<i4"), ("xyz", "<f8", 3)])  # an OctoMap Vector3 on disk: 28 bytes
POSE = np.dtype([("vtag", "<i4"), ("t", "<f8", 3), ("qtag", "<i4"), ("q", "<f8", 4)])  # 64
NODE_TAIL = POSE.itemsize + 4  # a node's pose and id after its points
EDGE_BYTES = 4 + 4 + POSE.itemsize + 8
CHUNK_POINTS = 1 << 20  # points read at a time while checking a file

# -- OctoMap's float32 pose arithmetic --------------------------------------------------------
def _multiply(a, b):
    """OctoMap's ``Quaternion::operator*`` (u, x, y, z), each term rounded to float32 in its
    order."""
    au, ax, ay, az = a
    bu, bx, by, bz = b
    return (au * bu - ax * bx - ay * by - az * bz,
            ay * bz - by * az + au * bx + bu * ax,
            az * bx - bz * ax + au * by + bu * ay,
            ax * by - bx * ay + au * bz + bu * az)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """OctoMap's ``Quaternion::rotate``: (N, 3) float32 vectors by the float32 quaternion
    ``q`` (u, x, y, z), as ``q * (0, v) * q.inv()``, unnormalised."""
    u, x, y, z = (F32(c) for c in q)
    v = np.asarray(v, dtype=F32)
    zero = np.zeros(len(v), dtype=F32)
    with np.errstate(all="ignore"):  # overflow gives inf, as in C++
        left = _multiply((u, x, y, z), (zero, v[:, 0], v[:, 1], v[:, 2]))
        _, rx, ry, rz = _multiply(left, (u, -x, -y, -z))
    return np.stack([rx, ry, rz], axis=1).astype(F32, copy=False)


def _normalized(q: np.ndarray) -> np.ndarray:
    """OctoMap's ``Quaternion::normalized``: float32 squares summed in double, the float32
    norm, each component divided in float32."""
    n = 0.0
    for c in q:
        n += float(F32(c) * F32(c))
    length = F32(math.sqrt(n))
    return q if length <= 0 else (q / length).astype(F32)


def octomath_quaternion(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """OctoMap's ``Quaternion(roll, pitch, yaw)`` (u, x, y, z) float32: a rotation matrix in
    double (yaw about z, then pitch about y, then roll about x), its quaternion rounded."""
    sroll, spitch, syaw = math.sin(roll), math.sin(pitch), math.sin(yaw)
    croll, cpitch, cyaw = math.cos(roll), math.cos(pitch), math.cos(yaw)
    m00, m01, m02 = cyaw * cpitch, cyaw * spitch * sroll - syaw * croll, \
        cyaw * spitch * croll + syaw * sroll
    m10, m11, m12 = syaw * cpitch, syaw * spitch * sroll + cyaw * croll, \
        syaw * spitch * croll - cyaw * sroll
    m20, m21, m22 = -spitch, cpitch * sroll, cpitch * croll
    u = F32(math.sqrt(max(0.0, 1 + m00 + m11 + m22)) / 2.0)
    x = F32(math.sqrt(max(0.0, 1 + m00 - m11 - m22)) / 2.0)
    y = F32(math.sqrt(max(0.0, 1 - m00 + m11 - m22)) / 2.0)
    z = F32(math.sqrt(max(0.0, 1 - m00 - m11 + m22)) / 2.0)
    return np.array([u, x if m21 - m12 >= 0 else -x, y if m02 - m20 >= 0 else -y,
                     z if m10 - m01 >= 0 else -z], dtype=F32)


def graph2tree_scan(points: np.ndarray, translation: np.ndarray,
                    rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A node's sensor-frame points (N, 3) and its pose (float32 translation, quaternion
    u x y z) as graph2tree places them: the world-frame float32 points and the sensor
    origin. graph2tree sends the translation through the pose's inverse and back; that is
    the translation itself (rotation is odd: rotate(-t) = -rotate(t), so the terms cancel
    exactly) unless the rotation overflows, where it is not finite (refused by the
    readers) as in graph2tree."""
    t = np.asarray(translation, dtype=F32)
    q = np.asarray(rotation, dtype=F32)
    with np.errstate(all="ignore"):
        world = rotate(q, points) + t
        inverse_q = _normalized(np.array([q[0], -q[1], -q[2], -q[3]], dtype=F32))
        inverse_t = rotate(inverse_q, -t[None])[0]
        in_sensor = rotate(inverse_q, t[None])[0] + inverse_t
        origin = rotate(q, in_sensor[None])[0] + t
    return world.astype(F32, copy=False), origin.astype(F32)


# -- the file -----------------------------------------------------------------------------
class OctomapGraph:
    """The scans of an OctoMap scan graph file, as world-frame point clouds.

    The whole structure (counts, lengths, tags, poses) is checked when the file is opened;
    the points are read per scan. Non-finite points are kept (insertion drops and counts
    them, as OctoMap skips them); a non-finite pose is an error.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such scan graph")
        self._nodes: list[tuple[int, int, np.ndarray, np.ndarray]] = []  # offset, n, t, q
        with open(self.path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            self._read_structure(f, size)

    def _fail(self, problem: str) -> CaptureError:
        return CaptureError(f"{self.path}: not a valid OctoMap scan graph: {problem}")

    def _read_structure(self, f, size: int) -> None:
        def read(n: int, what: str) -> bytes:
            data = f.read(n)
            if len(data) != n:
                raise self._fail(f"the file ends inside {what}")
            return data

        count = int.from_bytes(read(4, "the node count"), "little")
        if count * (4 + NODE_TAIL) + 4 > size - 4:
            raise self._fail(f"{count} nodes announced, the file's {size} bytes hold at most "
                             f"{max(size - 8, 0) // (4 + NODE_TAIL)}")
        for i in range(count):
            offset = f.tell()
            n = int.from_bytes(read(4, f"node {i}'s point count"), "little")
            if n * POINT.itemsize + NODE_TAIL > size - offset - 4:
                raise self._fail(f"node {i} announces {n} points, the {size - offset - 4} "
                                 "bytes left hold at most "
                                 f"{max(size - offset - 4 - NODE_TAIL, 0) // POINT.itemsize}")
            for start in range(0, n, CHUNK_POINTS):  # the size tags: a misread shows there
                part = min(CHUNK_POINTS, n - start)
                block = read(part * POINT.itemsize, f"node {i}'s points")
                tags = np.frombuffer(block, POINT)["tag"]
                bad = np.flatnonzero(tags != 3)
                if bad.size:
                    raise self._fail(f"node {i}'s point {start + bad[0]} has the size tag "
                                     f"{tags[bad[0]]}, not 3")
            pose = np.frombuffer(read(POSE.itemsize, f"node {i}'s pose"), POSE)[0]
            read(4, f"node {i}'s id")
            self._check_pose(pose, f"node {i}'s pose")
            with np.errstate(over="ignore"):
                t, q = pose["t"].astype(F32), pose["q"].astype(F32)
            if not (np.isfinite(t).all() and np.isfinite(q).all()):
                raise self._fail(f"node {i}'s pose is not finite in float32 (translation "
                                 f"{pose['t'].tolist()}, quaternion {pose['q'].tolist()})")
            self._nodes.append((offset + 4, n, t, q))
        edges = int.from_bytes(read(4, "the edge count"), "little")
        left = size - f.tell()
        if edges * EDGE_BYTES != left:
            raise self._fail(f"{edges} edges announced ({edges * EDGE_BYTES} bytes), "
                             f"{left} bytes follow the nodes")
        for i in range(edges):
            data = read(EDGE_BYTES, f"edge {i}")
            self._check_pose(np.frombuffer(data[8:8 + POSE.itemsize], POSE)[0],
                             f"edge {i}'s constraint")

    def _check_pose(self, pose, what: str) -> None:
        if pose["vtag"] != 3 or pose["qtag"] != 4:
            raise self._fail(f"{what} has the size tags {pose['vtag']}, {pose['qtag']} "
                             "(a pose is a 3-vector and a 4-quaternion)")

    def __len__(self) -> int:
        return len(self._nodes)

    def poses(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Every node's float32 (translation, quaternion u x y z), in file order."""
        return [(t.copy(), q.copy()) for _, _, t, q in self._nodes]

    def scan(self, i: int) -> np.ndarray:
        """Node ``i``'s points (N, 3) float32 in its sensor's frame."""
        offset, n, _, _ = self._nodes[i]
        with open(self.path, "rb") as f:
            f.seek(offset)
            data = f.read(n * POINT.itemsize)
        if len(data) != n * POINT.itemsize:
            raise self._fail(f"node {i}'s points were cut off since the file was opened")
        records = np.frombuffer(data, POINT)
        with np.errstate(over="ignore"):  # beyond float32: inf, as OctoMap's cast gives
            return records["xyz"].astype(F32)

    def __iter__(self) -> Iterator[PointCloud]:
        for i, (_, _, t, q) in enumerate(self._nodes):
            world, origin = graph2tree_scan(self.scan(i), t, q)
            if not np.isfinite(origin).all():
                raise self._fail(f"node {i}'s pose puts its sensor at {origin.tolist()}")
            yield PointCloud(world, origin.astype(np.float64))


def write_scan_graph(path: str | os.PathLike, scans) -> Path:
    """Writes an OctoMap scan graph (atomically) of ``scans``: (points (N, 3) in the
    sensor's frame, translation (3), quaternion u x y z (4)) per node, ids 0, 1, ...; no
    edges (graph2tree and this reader use none)."""
    parts = []
    for i, (points, translation, rotation) in enumerate(scans):
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        nodes = np.zeros(len(points), POINT)
        nodes["tag"], nodes["xyz"] = 3, points
        pose = np.zeros(1, POSE)
        pose["vtag"], pose["t"], pose["qtag"], pose["q"] = 3, translation, 4, rotation
        parts += [np.uint32(len(points)).tobytes(), nodes.tobytes(), pose.tobytes(),
                  np.uint32(i).tobytes()]
    data = np.uint32(len(parts) // 4).tobytes() + b"".join(parts) + np.uint32(0).tobytes()
    return write_bytes_atomic(Path(path), data)


def detect(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() == ".graph"


DATALOADER = Dataloader(
    "octomap_graph", "OctoMap scan graphs (point clouds with 6D poses), as graph2tree reads them",
    "a .graph file (OctoMap's binary ScanGraph, e.g. from log2graph)", detect, OctomapGraph)
