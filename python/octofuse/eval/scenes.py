"""Ground-truth scenes: solids built from boxes and cylinders, named objects, an evaluation
box, and trajectories; their triangle mesh (``.ply``) and ground-truth voxel grids.

A scene is saved as ``NAME.json`` (objects, evaluation box, trajectories, rig) beside
``NAME.ply`` (the triangle mesh, for Open3D, MeshLab and the simulator). Scene geometry is
laid out in round numbers and then shifted by ``GRID_OFFSET`` so that no surface lies on a
voxel boundary at 0.05, 0.1 or 0.2 m (float32 ray hits on a boundary fall either side).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from octofuse.grid2d import FREE, OCCUPIED, UNKNOWN
from octofuse._support.extras import require
from octofuse._support.files import write_atomic
from octofuse.poses import planar_pose

GRID_OFFSET = np.array([0.013, 0.017, 0.011])


@dataclass(frozen=True)
class Box:
    """An axis-aligned solid box [lo, hi] (metres)."""

    lo: tuple
    hi: tuple

    def __post_init__(self):
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
            raise ValueError(f"box needs lo < hi in every axis, got {self.lo}, {self.hi}")

    def shifted(self, d) -> "Box":
        return Box(tuple(np.add(self.lo, d)), tuple(np.add(self.hi, d)))

    def contains(self, p: np.ndarray) -> np.ndarray:
        return np.all((p >= self.lo) & (p <= self.hi), axis=-1)

    def overlaps(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Whether boxes [lo, hi] (arrays (..., 3)) share volume with this one."""
        return np.all((hi > self.lo) & (lo < self.hi), axis=-1)

    def bounds(self):
        return np.asarray(self.lo, float), np.asarray(self.hi, float)

    def mesh(self):
        lo, hi = self.bounds()
        v = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])])
        quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
        tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
        return v, np.array(tris)

    def to_json(self):
        return {"type": "box", "lo": list(self.lo), "hi": list(self.hi)}


@dataclass(frozen=True)
class Cylinder:
    """A vertical solid cylinder: centre (x, y), radius, from z0 to z1 (metres)."""

    center: tuple
    radius: float
    z0: float
    z1: float
    segments: int = 32

    def __post_init__(self):
        if self.radius <= 0 or self.z1 <= self.z0:
            raise ValueError("cylinder needs radius > 0 and z1 > z0")

    def shifted(self, d) -> "Cylinder":
        return Cylinder((self.center[0] + d[0], self.center[1] + d[1]), self.radius,
                        self.z0 + d[2], self.z1 + d[2], self.segments)

    def contains(self, p: np.ndarray) -> np.ndarray:
        r2 = (p[..., 0] - self.center[0]) ** 2 + (p[..., 1] - self.center[1]) ** 2
        return (r2 <= self.radius ** 2) & (p[..., 2] >= self.z0) & (p[..., 2] <= self.z1)

    def overlaps(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        cx = np.clip(self.center[0], lo[..., 0], hi[..., 0])
        cy = np.clip(self.center[1], lo[..., 1], hi[..., 1])
        d2 = (cx - self.center[0]) ** 2 + (cy - self.center[1]) ** 2
        return (d2 < self.radius ** 2) & (hi[..., 2] > self.z0) & (lo[..., 2] < self.z1)

    def bounds(self):
        c, r = self.center, self.radius
        return np.array([c[0] - r, c[1] - r, self.z0]), np.array([c[0] + r, c[1] + r, self.z1])

    def mesh(self):
        n = self.segments
        a = np.arange(n) * 2 * math.pi / n
        ring = np.stack([self.center[0] + self.radius * np.cos(a),
                         self.center[1] + self.radius * np.sin(a)], -1)
        v = np.vstack([np.c_[ring, np.full(n, self.z0)], np.c_[ring, np.full(n, self.z1)],
                       [[*self.center, self.z0], [*self.center, self.z1]]])
        tris = []
        for i in range(n):
            j = (i + 1) % n
            tris += [(i, j, n + j), (i, n + j, n + i), (2 * n, j, i), (2 * n + 1, n + i, n + j)]
        return v, np.array(tris)

    def to_json(self):
        return {"type": "cylinder", "center": list(self.center), "radius": self.radius,
                "z0": self.z0, "z1": self.z1, "segments": self.segments}


@dataclass(frozen=True, eq=False)
class Surface:
    """A triangle mesh taken as a surface (a user's scan or CAD model): it has no inside,
    so its ground truth is the voxels it passes through, found by sampling every triangle
    at a quarter of the voxel size (a voxel the surface clips by less than that can be
    missed)."""

    vertices: np.ndarray  # (V, 3)
    triangles: np.ndarray  # (T, 3) int

    def __post_init__(self):
        v, t = np.asarray(self.vertices, float), np.asarray(self.triangles, np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3 or len(t) == 0:
            raise ValueError("a surface needs (V, 3) vertices and (T, 3) triangles")
        if t.min() < 0 or t.max() >= len(v) or not np.all(np.isfinite(v)):
            raise ValueError("surface triangles index missing vertices, or vertices are not finite")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "triangles", t)

    def shifted(self, d) -> "Surface":
        return Surface(self.vertices + np.asarray(d, float), self.triangles)

    def contains(self, p: np.ndarray) -> np.ndarray:
        return np.zeros(np.asarray(p).shape[:-1], bool)

    def bounds(self):
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def mesh(self):
        return self.vertices, self.triangles

    def samples(self, spacing: float) -> np.ndarray:
        """Points covering every triangle at most ``spacing`` apart."""
        a, b, c = (self.vertices[self.triangles[:, i]] for i in range(3))
        longest = np.max([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                          np.linalg.norm(a - c, axis=1)], axis=0)
        out = []
        for n in np.unique(np.maximum(1, np.ceil(longest / spacing)).astype(int)):
            sel = np.ceil(np.maximum(longest, 1e-12) / spacing).clip(1).astype(int) == n
            i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
            keep = i + j <= n
            u, v = (i[keep] / n)[:, None], (j[keep] / n)[:, None]
            pa, pb, pc = a[sel][:, None], b[sel][:, None], c[sel][:, None]
            out.append((pa + u[None] * (pb - pa) + v[None] * (pc - pa)).reshape(-1, 3))
        return np.vstack(out)

    def to_json(self):
        return {"type": "surface", "vertices": self.vertices.round(9).tolist(),
                "triangles": self.triangles.tolist()}


Solid = Union[Box, Cylinder, Surface]


def solid_from_json(d: dict) -> Solid:
    if d.get("type") == "box":
        return Box(tuple(d["lo"]), tuple(d["hi"]))
    if d.get("type") == "cylinder":
        return Cylinder(tuple(d["center"]), float(d["radius"]), float(d["z0"]), float(d["z1"]),
                        int(d.get("segments", 32)))
    if d.get("type") == "surface":
        return Surface(np.asarray(d["vertices"], float), np.asarray(d["triangles"], np.int64))
    raise ValueError(f"unknown solid type {d.get('type')!r}")


@dataclass
class SceneObject:
    """A named object made of solids (a wall with a door is three boxes)."""

    name: str
    kind: str
    solids: list


@dataclass
class Scene:
    """Named objects, an evaluation box and body trajectories (4x4 world-from-body)."""

    name: str
    objects: list
    eval_box: Box
    trajectories: dict = field(default_factory=dict)
    rig: str = "kinect+urg04lx"
    description: str = ""

    def object(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"scene {self.name!r} has no object {name!r}")

    @property
    def solids(self) -> list:
        return [s for o in self.objects for s in o.solids]

    def mesh(self):
        """(vertices (V,3), triangles (T,3), object index per triangle (T,))."""
        verts, tris, labels = [], [], []
        offset = 0
        for i, o in enumerate(self.objects):
            for s in o.solids:
                v, t = s.mesh()
                verts.append(v)
                tris.append(t + offset)
                labels.append(np.full(len(t), i))
                offset += len(v)
        return np.vstack(verts), np.vstack(tris).astype(np.int32), np.concatenate(labels)

    def inside(self, p: np.ndarray) -> np.ndarray:
        """Whether points lie inside (or on) any solid."""
        p = np.asarray(p, float)
        out = np.zeros(p.shape[:-1], bool)
        for s in self.solids:
            out |= s.contains(p)
        return out

    # -- files ------------------------------------------------------------------------
    def to_json(self) -> dict:
        return {
            "octofuse_scene": 1, "name": self.name, "description": self.description,
            "rig": self.rig, "eval_box": {"lo": list(self.eval_box.lo), "hi": list(self.eval_box.hi)},
            "objects": [{"name": o.name, "kind": o.kind, "solids": [s.to_json() for s in o.solids]}
                        for o in self.objects],
            "trajectories": {k: np.asarray(v).round(9).tolist() for k, v in self.trajectories.items()},
        }

    def save(self, folder: str | os.PathLike) -> Path:
        """Writes ``NAME.json`` and ``NAME.ply`` into ``folder``; returns the json path."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        text = json.dumps(self.to_json(), indent=1)
        write_atomic(folder / f"{self.name}.json", lambda t: t.write_text(text))
        v, t, labels = self.mesh()
        write_atomic(folder / f"{self.name}.ply", lambda tmp: _write_mesh_ply(tmp, v, t, labels))
        return folder / f"{self.name}.json"

    @classmethod
    def from_json(cls, d: dict) -> "Scene":
        if d.get("octofuse_scene") != 1:
            raise ValueError("not an octofuse scene (no 'octofuse_scene': 1)")
        objects = [SceneObject(o["name"], o.get("kind", ""), [solid_from_json(s) for s in o["solids"]])
                   for o in d["objects"]]
        eb = d["eval_box"]
        trajectories = {k: np.asarray(v, float).reshape(-1, 4, 4) for k, v in d.get("trajectories", {}).items()}
        return cls(d["name"], objects, Box(tuple(eb["lo"]), tuple(eb["hi"])), trajectories,
                   d.get("rig", "kinect+urg04lx"), d.get("description", ""))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Scene":
        """Reads ``NAME.json`` (or the bundled scene called NAME)."""
        p = Path(path)
        if not p.suffix and not p.exists() and str(path) in BUILDERS:
            return bundled(str(path))
        if p.suffix == ".ply":
            if not p.with_suffix(".json").is_file():
                return cls.from_mesh(p)
            p = p.with_suffix(".json")
        if not p.is_file():
            known = ", ".join(sorted(BUILDERS))
            raise FileNotFoundError(f"{p}: no such scene (bundled scenes: {known})")
        try:
            return cls.from_json(json.loads(p.read_text()))
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{p}: bad scene file ({e})") from None


    @classmethod
    def from_mesh(cls, path: str | os.PathLike, eval_box: Optional[Box] = None,
                  name: Optional[str] = None) -> "Scene":
        """A scene of one surface read from a triangle mesh (any format Open3D reads); the
        evaluation box defaults to the mesh's bounds grown by 0.1 m, so that the voxels of
        surfaces on the bounds are scored (at resolutions up to 0.2 m). It has no
        trajectories: give poses."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such mesh")
        o3d = require("open3d", "mesh scenes")
        mesh = o3d.io.read_triangle_mesh(str(p))
        v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
        if len(t) == 0:
            raise ValueError(f"{p}: no triangles could be read")
        surface = Surface(v.copy(), t.copy())
        lo, hi = surface.bounds()
        box_ = eval_box or Box(tuple(lo - 0.1), tuple(hi + 0.1))
        return cls(name or p.stem, [SceneObject(p.stem, "surface", [surface])], box_, {}, "kinect+urg04lx",
                   f"triangle mesh {p.name}")


def _write_mesh_ply(path: Path, v: np.ndarray, t: np.ndarray, labels: np.ndarray) -> None:
    header = (f"ply\nformat binary_little_endian 1.0\ncomment octofuse scene mesh\n"
              f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
              f"element face {len(t)}\nproperty list uchar int vertex_indices\n"
              f"property int object\nend_header\n").encode()
    faces = np.empty(len(t), dtype=[("n", "u1"), ("i", "<i4", 3), ("object", "<i4")])
    faces["n"], faces["i"], faces["object"] = 3, t, labels
    path.write_bytes(header + v.astype("<f4").tobytes() + faces.tobytes())


# -- ground truth ------------------------------------------------------------------------
@dataclass
class GroundTruth:
    """A voxel grid aligned with OctoMap's (voxel k spans [k·res, (k+1)·res)) over a scene's
    evaluation box: ``state`` is 1 where a surface passes through the voxel, 0 where the
    voxel lies wholly in free space, -1 inside solids (not scored). ``label`` is the index of
    the object whose surface passes through an occupied voxel (-1 elsewhere)."""

    resolution: float
    index_lo: np.ndarray  # voxel index of grid cell [0, 0, 0]
    state: np.ndarray  # int8 (nx, ny, nz)
    label: np.ndarray  # int16 (nx, ny, nz)
    object_names: list

    def centers(self, mask: Optional[np.ndarray] = None) -> np.ndarray:
        idx = np.argwhere(self.state >= -1 if mask is None else mask)
        return (idx + self.index_lo + 0.5) * self.resolution

    @property
    def occupied(self) -> np.ndarray:
        return self.state == 1

    @property
    def free(self) -> np.ndarray:
        return self.state == 0

    def object_mask(self, name: str) -> np.ndarray:
        return self.label == self.object_names.index(name)


def voxelize(scene: Scene, resolution: float, subsamples: int = 3) -> GroundTruth:
    """Ground truth of ``scene`` at ``resolution`` over its evaluation box (cells whose
    centres lie in the box).

    A voxel is occupied when it shares volume with a solid but is not wholly inside the
    union of solids (tested on subsamples³ points including its corners, so faces shared by
    touching solids, as in a wall around a door, are not surfaces); free when it shares no
    volume with any solid.
    """
    res = float(resolution)
    lo, hi = scene.eval_box.bounds()
    i0 = np.ceil(lo / res - 0.5).astype(int)
    i1 = np.floor(hi / res - 0.5).astype(int)
    shape = tuple(i1 - i0 + 1)
    state = np.zeros(shape, np.int8)
    label = np.full(shape, -1, np.int16)
    touched = np.zeros(shape, bool)
    f = np.linspace(0.0, 1.0, subsamples)
    sub = np.stack(np.meshgrid(f, f, f, indexing="ij"), -1).reshape(-1, 3)
    surface_hits = []  # (object index, cell indices) of sampled surfaces
    for obj_index, obj in enumerate(scene.objects):
        for solid in obj.solids:
            if isinstance(solid, Surface):
                idx = np.floor(solid.samples(res / 4) / res).astype(int) - i0
                idx = idx[np.all((idx >= 0) & (idx < np.array(shape)), axis=1)]
                surface_hits.append((obj_index, np.unique(idx, axis=0)))
                continue
            slo, shi = solid.bounds()
            a = np.maximum(np.floor(slo / res).astype(int) - i0, 0)
            b = np.minimum(np.ceil(shi / res).astype(int) - i0, np.array(shape))
            if np.any(b <= a):
                continue
            idx = np.stack(np.meshgrid(*[np.arange(a[k], b[k]) for k in range(3)],
                                       indexing="ij"), -1).reshape(-1, 3)
            vlo = (idx + i0) * res
            hit = solid.overlaps(vlo, vlo + res)
            idx, vlo = idx[hit], vlo[hit]
            new = ~touched[tuple(idx.T)]
            touched[tuple(idx.T)] = True
            # label: the first object whose solid reaches the voxel
            label[tuple(idx[new].T)] = obj_index
    cand = np.argwhere(touched)
    if len(cand):
        pts = ((cand + i0)[:, None, :] + sub[None]) * res
        all_inside = scene.inside(pts.reshape(-1, 3)).reshape(len(cand), -1).all(axis=1)
        state[tuple(cand[all_inside].T)] = -1
        state[tuple(cand[~all_inside].T)] = 1
        label[tuple(cand[all_inside].T)] = -1
    for obj_index, idx in surface_hits:
        cells = tuple(idx.T)
        label[cells] = np.where(state[cells] == 1, label[cells], obj_index)
        state[cells] = 1
    return GroundTruth(res, i0, state, label, [o.name for o in scene.objects])


# -- builders ----------------------------------------------------------------------------
def box(lo, hi) -> Box:
    return Box(tuple(map(float, lo)), tuple(map(float, hi)))


def wall_x(x0, x1, y, thickness, height, openings=()) -> list:
    """A wall along x from x0 to x1 centred on y, with openings (x_centre, width, top)."""
    return _wall(0, x0, x1, y, thickness, height, openings)


def wall_y(y0, y1, x, thickness, height, openings=()) -> list:
    """A wall along y from y0 to y1 centred on x, with openings (y_centre, width, top)."""
    return _wall(1, y0, y1, x, thickness, height, openings)


def _wall(axis, a0, a1, c, thickness, height, openings) -> list:
    parts, start = [], a0
    for centre, width, top in sorted(openings):
        s, e = centre - width / 2, centre + width / 2
        if s > start:
            parts.append((start, s, 0.0, height))
        if top < height:
            parts.append((s, e, top, height))
        start = e
    if start < a1:
        parts.append((start, a1, 0.0, height))
    out = []
    for s, e, z0, z1 in parts:
        if axis == 0:
            out.append(box((s, c - thickness / 2, z0), (e, c + thickness / 2, z1)))
        else:
            out.append(box((c - thickness / 2, s, z0), (c + thickness / 2, e, z1)))
    return out


def desk(x, y, w, d, h=0.75, top=0.04, leg=0.05) -> list:
    """A desk with its top's corner at (x, y), w along x, d along y, four legs."""
    parts = [box((x, y, h - top), (x + w, y + d, h))]
    for lx, ly in ((x, y), (x + w - leg, y), (x, y + d - leg), (x + w - leg, y + d - leg)):
        parts.append(box((lx, ly, 0.0), (lx + leg, ly + leg, h - top)))
    return parts


def shelf(x, y, w, d, h, shelves=4, board=0.03) -> list:
    """An open shelf: two sides, a back along the far y side, and boards."""
    parts = [box((x, y, 0), (x + board, y + d, h)), box((x + w - board, y, 0), (x + w, y + d, h)),
             box((x + board, y + d - board, 0), (x + w - board, y + d, h))]
    for i in range(shelves):
        z = i * (h - board) / max(shelves - 1, 1)
        parts.append(box((x + board, y, z), (x + w - board, y + d - board, z + board)))
    return parts


def chair(x, y, s=0.45, seat=0.45, back=0.9, leg=0.04) -> list:
    parts = [box((x, y, seat - 0.04), (x + s, y + s, seat)),
             box((x, y + s - 0.04, seat), (x + s, y + s, back))]
    for lx, ly in ((x, y), (x + s - leg, y), (x, y + s - leg), (x + s - leg, y + s - leg)):
        parts.append(box((lx, ly, 0), (lx + leg, ly + leg, seat - 0.04)))
    return parts


def _shift(objects, trajectories, eval_box, d=GRID_OFFSET):
    objects = [SceneObject(o.name, o.kind, [s.shifted(d) for s in o.solids]) for o in objects]
    moved = {}
    for k, poses in trajectories.items():
        poses = np.array(poses, float)
        poses[:, :3, 3] += d
        moved[k] = poses
    return objects, moved, eval_box.shifted(d)


# Evaluation boxes reach to the middle of walls and floor: a box face on a wall's surface
# would take or leave its surface voxels depending on which side of the voxel centre it is.
def _room(lx, ly, h, t, door_walls) -> list:
    """Floor, ceiling-less walls of a room [0, lx] x [0, ly] with door openings per wall."""
    objs = [SceneObject("floor", "floor", [box((-t, -t, -0.1), (lx + t, ly + t, 0.0))])]
    objs.append(SceneObject("wall_south", "wall", wall_x(-t, lx + t, -t / 2, t, h, door_walls.get("south", ()))))
    objs.append(SceneObject("wall_north", "wall", wall_x(-t, lx + t, ly + t / 2, t, h, door_walls.get("north", ()))))
    objs.append(SceneObject("wall_west", "wall", wall_y(0, ly, -t / 2, t, h, door_walls.get("west", ()))))
    objs.append(SceneObject("wall_east", "wall", wall_y(0, ly, lx + t / 2, t, h, door_walls.get("east", ()))))
    return objs


def kinect_laser_room() -> Scene:
    """The Kinect paper's set-up: a 5 x 5 m room with a door and a corridor opening, a desk,
    a shelf, a chair, a cabinet, a box and a bin; the rig (laser 6 cm above the camera,
    camera 0.30 m high) faces +x from (1.4, 2.5); a post 0.38 m in front of it (10 x 10 x
    40 cm) sits in the laser's plane (0.36 m) and inside the camera's minimum range."""
    lx, ly, h, t = 5.0, 5.0, 2.6, 0.15
    objs = _room(lx, ly, h, t, {"east": [(3.6, 1.0, 2.1)], "north": [(4.0, 1.2, 2.6)]})
    objs += [
        SceneObject("near_obstacle", "box", [box((1.78, 2.45, 0.0), (1.88, 2.55, 0.40))]),
        SceneObject("desk", "desk", desk(3.2, 0.3, 1.4, 0.7)),
        SceneObject("shelf", "shelf", shelf(0.5, 4.55, 1.2, 0.4, 1.8)),
        SceneObject("chair", "chair", chair(2.8, 1.3)),
        SceneObject("bin", "cylinder", [Cylinder((4.3, 4.3), 0.2, 0.0, 0.6)]),
        SceneObject("cabinet", "box", [box((4.4, 1.6, 0.0), (4.9, 2.4, 1.2))]),
        SceneObject("box_left", "box", [box((2.6, 3.8, 0.0), (3.2, 4.3, 0.5))]),
    ]
    start = planar_pose(1.4, 2.5, 0.0)
    sweep = np.stack([planar_pose(1.4, 2.5, yaw) for yaw in np.radians(np.arange(-30, 31, 10))])
    objects, trajs, eval_box = _shift(
        objs, {"start": start[None], "sweep": sweep}, box((-t / 2, -t / 2, -t / 2), (lx + t / 2, ly + t / 2, h)))
    return Scene("kinect_laser_room", objects, eval_box, trajs, "kinect+urg04lx",
                 kinect_laser_room.__doc__.split("\n")[0])


def xtion_lab() -> Scene:
    """The Xtion paper's lab: 5.0 m x 7.06 m, desks and shelves along the walls, a door, and a
    trajectory along the middle corridor (+y) ending turned 45 degrees towards the east wall,
    which holds a door."""
    lx, ly, h, t = 5.0, 7.06, 2.7, 0.15
    objs = _room(lx, ly, h, t, {"east": [(5.6, 0.9, 2.1)], "south": [(2.5, 1.0, 2.1)]})
    objs += [
        SceneObject("desk_w1", "desk", desk(0.2, 0.8, 0.8, 1.6)),
        SceneObject("desk_w2", "desk", desk(0.2, 3.0, 0.8, 1.6)),
        SceneObject("desk_e1", "desk", desk(4.0, 0.8, 0.8, 1.6)),
        SceneObject("desk_e2", "desk", desk(4.0, 3.0, 0.8, 1.6)),
        SceneObject("shelf_w", "shelf", shelf(0.1, 5.2, 0.5, 1.6, 2.0)),
        SceneObject("shelf_n", "shelf", shelf(1.5, 6.5, 2.0, 0.45, 1.8)),
        SceneObject("chair_w", "chair", chair(1.1, 1.4)),
        SceneObject("chair_e", "chair", chair(3.45, 3.5)),
        SceneObject("bin", "cylinder", [Cylinder((4.6, 6.6), 0.2, 0.0, 0.5)]),
    ]
    corridor = [planar_pose(2.5, y, math.pi / 2) for y in np.arange(0.8, 5.6, 0.4)]
    corridor += [planar_pose(2.5, 5.6, math.pi / 2 - k * math.pi / 16) for k in range(1, 5)]
    objects, trajs, eval_box = _shift(objs, {"corridor": np.stack(corridor),
                                              "door_view": corridor[-1][None]},
                                      box((-t / 2, -t / 2, -t / 2), (lx + t / 2, ly + t / 2, h)))
    return Scene("xtion_lab", objects, eval_box, trajs, "xtion+patrolbot",
                 xtion_lab.__doc__.split("\n")[0])


def corridor() -> Scene:
    """Two parallel walls 2 m apart and 10 m long, with the rig driving down the middle."""
    length, width, h, t = 10.0, 2.0, 2.5, 0.15
    objs = [SceneObject("floor", "floor", [box((0, -t, -0.1), (length, width + t, 0.0))]),
            SceneObject("wall_right", "wall", [box((0, -t, 0), (length, 0, h))]),
            SceneObject("wall_left", "wall", [box((0, width, 0), (length, width + t, h))])]
    drive = np.stack([planar_pose(x, width / 2, 0.0) for x in np.arange(0.5, 6.6, 0.5)])
    objects, trajs, eval_box = _shift(objs, {"drive": drive},
                                      box((0, -t / 2, -t / 2), (length, width + t / 2, h)))
    return Scene("corridor", objects, eval_box, trajs, "kinect+urg04lx",
                 corridor.__doc__.split("\n")[0])


BUILDERS = {"kinect_laser_room": kinect_laser_room, "xtion_lab": xtion_lab, "corridor": corridor}


def bundled(name: str) -> Scene:
    """A bundled scene, built in code (identical to ``data/scenes/NAME.json``)."""
    if name not in BUILDERS:
        raise ValueError(f"unknown scene {name!r}; bundled: {', '.join(BUILDERS)}")
    return BUILDERS[name]()


def write_bundled(folder: str | os.PathLike, names: Sequence[str] = tuple(BUILDERS)) -> list:
    """Writes the bundled scenes' ``.json`` and ``.ply`` files into ``folder``."""
    return [bundled(n).save(folder) for n in names]


if __name__ == "__main__":
    # python3 -m octofuse.eval.scenes [FOLDER]: regenerates data/scenes (run from the repository)
    import sys

    for p in write_bundled(sys.argv[1] if len(sys.argv) > 1 else "data/scenes"):
        print(f"wrote {p} and {p.with_suffix('.ply')}")


def project_ground_truth(gt: GroundTruth, z_min: float, z_max: float) -> GroundTruth:
    """The 2D ground truth of a band: occupied where any cell of the column in the band is,
    free where all its scored cells are free, not scored otherwise."""
    r = gt.resolution
    kz = np.arange(gt.state.shape[2]) + gt.index_lo[2]
    zc = (kz + 0.5) * r
    band = (zc >= z_min) & (zc <= z_max)
    s = gt.state[:, :, band]
    occupied = (s == OCCUPIED).any(axis=-1)
    free = ~occupied & (s == FREE).any(axis=-1) & ((s == FREE) | (s == UNKNOWN)).all(axis=-1)
    state = np.where(occupied, OCCUPIED, np.where(free, FREE, UNKNOWN)).astype(np.int8)
    lab = np.where(s == OCCUPIED, gt.label[:, :, band], -1)
    label = np.where(occupied, lab.max(axis=-1), -1).astype(np.int16)
    return GroundTruth(r, gt.index_lo[:2].copy(), state, label, list(gt.object_names))
