"""The procedural object set of Visual Dexterity: random convex shapes and primitive compounds.

*Visual Dexterity: In-hand Dexterous Manipulation from Depth* trains a downward-facing
three/four-finger hand to reorient many objects and tests it on objects it never saw. This
module makes such a set, deterministically from a seed (docs/objects.md):

- **convex** shapes: the convex hull of 8–20 points drawn from an anisotropic Gaussian;
- **compound** shapes: 2–3 primitives (box, capsule, ellipsoid; each a convex mesh) that
  overlap, so that the object is one connected piece;
- a **symmetric** set (cube, 32-gon cylinder, icosphere, square prism) that is never in the
  training split: a symmetric object's target orientation is ambiguous, so a candidate
  train/held-out shape whose :func:`symmetry_score` is below :data:`SYMMETRY_THRESHOLD` is
  redrawn.

Every shape is 1..:data:`MAX_PARTS` convex parts (:class:`ObjectPart`) in the object frame,
whose origin is the shape's centre of mass (parts of uniform density). Its largest
axis-aligned extent lies in :data:`SIZE_RANGE` (graspable by a ~10 cm three-finger hand).

MuJoCo side: :func:`add_to_spec` adds a shape as mesh geoms on a body. For a batch of worlds
that each hold a different shape, the env compiles *all* meshes into one model with
MAX_PARTS geom "slots" on the object body (:func:`add_object_slots`) and writes per-world
model fields::

    slots = add_object_slots(spec, body, shapes)
    model = spec.compile()
    table = shape_table(shapes, find_mesh_ids(model, shapes), model=model)
    widen_bounds(model, table, slots)
    batch = mujoco.batch.Batch(model, nsim)
    apply_to_batch(batch, table, shape_of_world, body.name, slots)

:func:`shape_table` reads the fields back from a small model compiled per shape, because
MuJoCo re-centres every mesh at its centre of mass and turns it to its principal axes (so a
geom's ``geom_pos``/``geom_quat`` are not the spec's), and :func:`apply_to_batch` (or
:func:`apply_to_model`) writes them and re-runs set_const. The MuJoCo behaviours this works
around are listed in docs/objects.md.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np
import trimesh
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection
from scipy.spatial.transform import Rotation

MAX_PARTS = 3
"""Most convex parts in one shape; the number of geom slots an object body gets."""
SIZE_RANGE = (0.05, 0.075)
"""Default range of a shape's largest axis-aligned extent, metres."""
DENSITY_RANGE = (300.0, 900.0)
"""Uniform range of the density, kg/m³."""
MASS_RANGE = (0.03, 0.3)
"""Masses are clipped to this range, kg."""
FRICTION_RANGE = (0.5, 1.2)
"""Uniform range of the sliding friction coefficient."""
TORSIONAL_FRICTION = 0.005
"""MuJoCo's default torsional friction, written with the sliding one."""
ROLLING_FRICTION = 0.0001
"""MuJoCo's default rolling friction, written with the sliding one."""
MIN_PART_VOLUME = 1e-7
"""A part with less volume (m³) is degenerate and its shape is redrawn."""
SYMMETRY_THRESHOLD = 0.02
"""A train/held-out candidate whose :func:`symmetry_score` is below this is redrawn.

The score is a mean surface distance relative to the shape's radius: the symmetric set
scores 0, unrejected draws at least about 0.01 (compounds) and 0.027 (convex); the
measured distributions are in docs/objects.md."""
MIN_SYMMETRY_ANGLE = 0.4
"""Rotations closer than this (rad) to the identity do not count as symmetries."""
SPLITS = ("train", "held-out", "symmetric", "all")
"""The values :func:`objects` accepts for ``split``."""
KINDS = ("convex", "compound", "primitive")
_MAX_ATTEMPTS = 200
_ICP_STEPS = 12
_NAMES_SHOWN = 6


# --------------------------------------------------------------------------- data classes


@dataclass(frozen=True, eq=False)
class ObjectPart:
    """One convex, watertight piece of a shape.

    vertices: [V, 3] float64, object frame, metres. faces: [F, 3] int64, outward-wound.
    Equality compares the arrays.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        v = np.array(self.vertices, dtype=np.float64)
        f = np.array(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(
                f"ObjectPart needs [V, 3] vertices and [F, 3] faces, got {v.shape} and {f.shape}"
            )
        v.flags.writeable = False
        f.flags.writeable = False
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ObjectPart):
            return NotImplemented
        return np.array_equal(self.vertices, other.vertices) and np.array_equal(
            self.faces, other.faces
        )

    def __hash__(self) -> int:
        return hash((self.vertices.tobytes(), self.faces.tobytes()))

    def to_trimesh(self) -> trimesh.Trimesh:
        """The part as a trimesh.Trimesh (a copy)."""
        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)

    @functools.cached_property
    def volume(self) -> float:
        """Volume, m³ (exact, of the closed mesh)."""
        return float(self.to_trimesh().volume)

    @functools.cached_property
    def centroid(self) -> np.ndarray:
        """Centre of mass at uniform density, [3]."""
        return np.asarray(self.to_trimesh().center_mass, dtype=np.float64)

    @functools.cached_property
    def _planes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The hull's distinct face planes: (normals [F, 3], offsets [F], areas [F])."""
        v = self.vertices
        tri = v[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = 0.5 * np.linalg.norm(n, axis=1)
        n = n / (2.0 * area[:, None])
        off = np.einsum("ij,ij->i", n, tri[:, 0])
        # coplanar triangles of a hull share a plane: keep one of each, summing the areas
        scale = max(float(np.abs(v).max()), 1e-12)
        key = np.round(np.column_stack([n, off / scale]), 7)
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        areas = np.bincount(inverse.ravel(), weights=area, minlength=len(first))
        order = np.argsort(first)
        return n[first[order]], off[first[order]], areas[order]

    @property
    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """(normals [F, 3], offsets [F]): inside iff ``normals @ x - offsets <= 0``."""
        return self._planes[0], self._planes[1]

    @functools.cached_property
    def _normals32(self) -> np.ndarray:
        return self.halfspaces[0].astype(np.float32)

    @functools.cached_property
    def _offsets32(self) -> np.ndarray:
        return self.halfspaces[1].astype(np.float32)

    def signed_distance_bound(self, points: np.ndarray) -> np.ndarray:
        """points: [N, 3] → [N]: max over face planes of the signed plane distance.

        Zero on the surface, negative inside (there it is minus the distance to the
        surface), positive outside (a lower bound of the distance).
        """
        n, off = self.halfspaces
        return (np.asarray(points) @ n.T - off).max(axis=1)


@dataclass(frozen=True)
class ObjectShape:
    """A rigid object: 1..MAX_PARTS convex parts in the object frame (origin at the centre of
    mass), with its mass and friction.

    name: e.g. "convex-007", "compound-012", "sym-cube". kind: "convex" | "compound" |
    "primitive". split: "train" | "held-out" | "symmetric". mass: kg (density × volume,
    clipped to MASS_RANGE). friction: sliding coefficient. symmetric: whether the shape is
    in the symmetric set. symmetry: its :func:`symmetry_score` at generation (lower is more
    symmetric).
    """

    name: str
    kind: str
    split: str
    parts: tuple[ObjectPart, ...]
    mass: float
    friction: float
    symmetric: bool
    symmetry: float = float("inf")

    def __post_init__(self) -> None:
        if not 1 <= len(self.parts) <= MAX_PARTS:
            raise ValueError(
                f"shape {self.name!r} has {len(self.parts)} parts; 1..{MAX_PARTS} are allowed"
            )
        if self.kind not in KINDS:
            raise ValueError(f"shape kind {self.kind!r} is not one of {KINDS}")
        if self.split not in SPLITS[:3]:
            raise ValueError(f"shape split {self.split!r} is not one of {SPLITS[:3]}")

    @property
    def vertices(self) -> np.ndarray:
        """All parts' vertices, [V, 3]."""
        return np.concatenate([p.vertices for p in self.parts])

    @property
    def radius(self) -> float:
        """Largest vertex distance from the object-frame origin (the centre of mass), m."""
        return float(np.linalg.norm(self.vertices, axis=1).max())

    @property
    def extent(self) -> np.ndarray:
        """Axis-aligned bounding-box size in the object frame, [3], m."""
        v = self.vertices
        return v.max(axis=0) - v.min(axis=0)

    @functools.cached_property
    def volume(self) -> float:
        """Volume of the union of the parts, m³.

        Exact: for several (overlapping) parts, inclusion–exclusion over the intersections of
        every subset of parts, each a convex polytope (scipy's HalfspaceIntersection). The
        sum of the part volumes would count the overlaps twice.
        """
        if len(self.parts) == 1:
            return self.parts[0].volume
        return _union_volume(self.parts)

    @property
    def part_masses(self) -> np.ndarray:
        """The mass split over the parts in proportion to their volumes, [P], kg."""
        vol = np.array([p.volume for p in self.parts])
        return self.mass * vol / vol.sum()

    def mesh(self) -> trimesh.Trimesh:
        """All parts concatenated (not merged: overlapping compounds keep inner faces)."""
        return trimesh.util.concatenate([p.to_trimesh() for p in self.parts])


# --------------------------------------------------------------------------- geometry helpers


def _intersection_volume(parts: Sequence[ObjectPart]) -> float:
    """Exact volume of the intersection of convex parts (0 if it is empty or flat)."""
    a = np.concatenate([p.halfspaces[0] for p in parts])
    b = np.concatenate([p.halfspaces[1] for p in parts])
    verts = np.concatenate([p.vertices for p in parts])
    scale = max(float(np.abs(verts).max()), 1e-12)
    # an interior point for qhull: the mean of the parts' vertices inside every part, if
    # that is strictly inside; else the Chebyshev centre (the deepest point), by a linear
    # program
    common = verts[(verts @ a.T - b).max(axis=1) <= 1e-12 * scale]
    if len(common) >= 4:
        x0 = common.mean(axis=0)
        if (a @ x0 - b).max() < -1e-6 * scale:
            hs = HalfspaceIntersection(np.column_stack([a, -b]), x0)
            return float(ConvexHull(hs.intersections).volume)
    res = linprog(
        c=[0.0, 0.0, 0.0, -1.0],
        A_ub=np.column_stack([a, np.ones(len(a))]),
        b_ub=b,
        bounds=[(None, None)] * 3 + [(0.0, None)],
        method="highs",
    )
    if res.status != 0 or res.x[3] < 1e-6:
        return 0.0
    hs = HalfspaceIntersection(np.column_stack([a, -b]), res.x[:3])
    return float(ConvexHull(hs.intersections).volume)


def _union_volume(parts: Sequence[ObjectPart]) -> float:
    """Exact volume of the union of convex parts, by inclusion–exclusion over the (convex)
    intersections of every subset."""
    total = 0.0
    for k in range(1, len(parts) + 1):
        for subset in itertools.combinations(parts, k):
            vol = subset[0].volume if k == 1 else _intersection_volume(subset)
            total += (-1) ** (k + 1) * vol
    return total


def _sample_parts(parts: Sequence[ObjectPart], n: int, rng: np.random.Generator) -> np.ndarray:
    """[n, 3] area-weighted samples on the union's surface (faces inside other parts cut)."""
    tris = [p.vertices[p.faces] for p in parts]
    owner = np.concatenate([np.full(len(t), i) for i, t in enumerate(tris)])
    tri = np.concatenate(tris)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    prob = area / area.sum()
    scale = max(
        float(np.linalg.norm(np.concatenate([p.vertices for p in parts]), axis=1).max()), 1e-9
    )
    out: list[np.ndarray] = []
    have = 0
    for _ in range(50):
        m = max(2 * (n - have), 64)
        f = rng.choice(len(tri), size=m, p=prob)
        r1, r2 = rng.random(m), rng.random(m)
        s = np.sqrt(r1)
        pts = (
            tri[f, 0] * (1 - s)[:, None]
            + tri[f, 1] * (s * (1 - r2))[:, None]
            + tri[f, 2] * (s * r2)[:, None]
        )
        if len(parts) > 1:  # drop points inside another part
            keep = np.ones(m, dtype=bool)
            for i, p in enumerate(parts):
                other = owner[f] != i
                keep &= ~(other & (p.signed_distance_bound(pts) < -1e-9 * scale))
            pts = pts[keep]
        out.append(pts)
        have += len(pts)
        if have >= n:
            break
    pts = np.concatenate(out)
    if len(pts) < n:  # SHOULD NOT OCCUR: the union's surface has positive area
        raise RuntimeError(f"could not sample {n} surface points")
    return pts[:n]


def surface_points(shape: ObjectShape, n: int, seed: int = 0) -> np.ndarray:
    """[n, 3] area-weighted random points on the surface of the union of the shape's parts,
    object frame, deterministic by seed. Points of a part's surface that lie inside another
    part are not on the union's surface and are never returned."""
    if n < 1:
        raise ValueError(f"surface_points needs n >= 1, got {n}")
    return _sample_parts(shape.parts, int(n), np.random.default_rng(seed))


# --------------------------------------------------------------------------- symmetry


def _cube_group() -> np.ndarray:
    """The 24 rotations mapping the coordinate axes onto themselves, [24, 3, 3]."""
    mats = []
    for perm in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (1, 0, 2), (0, 2, 1), (2, 1, 0)):
        for signs in np.ndindex(2, 2, 2):
            m = np.zeros((3, 3))
            for row, col in enumerate(perm):
                m[row, col] = 1.0 - 2.0 * signs[row]
            if np.linalg.det(m) > 0:
                mats.append(m)
    return np.array(mats)


_CUBE_GROUP = _cube_group()
# members that are not rotations about a coordinate axis (or the identity): 14 of 24
_OFF_AXIS = np.array([np.count_nonzero(np.isclose(np.diag(m), 1.0)) == 0 for m in _CUBE_GROUP])
# rotations by 2πj/k, k = 2..8, as distinct fractions j/k of a turn
_TURNS = np.array(sorted({j / k for k in range(2, 9) for j in range(1, k)}))


def _angle(rot: np.ndarray) -> np.ndarray:
    """[..., 3, 3] → [...] rotation angles, rad."""
    tr = np.trace(rot, axis1=-2, axis2=-1)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def _facet_frame(parts: Sequence[ObjectPart]) -> np.ndarray | None:
    """A frame whose first axis is the normal of the largest face plane and whose second is
    the next largest plane's normal (made orthogonal); None for a lack of planes. [3, 3]."""
    n = np.concatenate([p._planes[0] for p in parts])
    area = np.concatenate([p._planes[2] for p in parts])
    order = np.argsort(-area, kind="stable")
    first = n[order[0]]
    for i in order[1:]:
        second = n[i] - (n[i] @ first) * first
        if np.linalg.norm(second) > 0.3:
            second /= np.linalg.norm(second)
            return np.column_stack([first, second, np.cross(first, second)])
    return None


def _candidate_rotations(
    pts: np.ndarray, parts: Sequence[ObjectPart], rng: np.random.Generator, n_rot: int
) -> np.ndarray:
    """Rotations that could be symmetries of the parts, with surface samples pts: the cube
    group and the rotations by 2πj/k (k = 2..8) about the axes of three frames (the
    object frame, the principal axes of pts, and the frame of the two largest face planes,
    whose normals are symmetry axes of symmetric polyhedra), plus n_rot random ones.
    [C, 3, 3]."""
    _, vecs = np.linalg.eigh(np.cov(pts.T))
    if np.linalg.det(vecs) < 0:
        vecs[:, 0] *= -1
    frames = [np.eye(3), vecs]
    facet = _facet_frame(parts)
    if facet is not None:
        frames.append(facet)
    mats = []
    for frame in frames:
        # the cube group's rotations about the frame's axes come again below
        mats.append(frame @ _CUBE_GROUP[_OFF_AXIS] @ frame.T)
        for axis in frame.T:
            mats.append(Rotation.from_rotvec(np.outer(2 * np.pi * _TURNS, axis)).as_matrix())
    if n_rot > 0:
        mats.append(Rotation.random(n_rot, random_state=rng).as_matrix())
    rots = np.concatenate(mats)
    return rots[_angle(rots) > MIN_SYMMETRY_ANGLE]


def _kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion (R, t) minimising ||R src + t - dst||²."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, cd - rot @ cs


def _union_sdf_value(parts: Sequence[ObjectPart], x: np.ndarray) -> np.ndarray:
    """x: [N, 3] → [N] float32: min over parts of the face-plane bound
    (signed_distance_bound), zero on the union's surface, negative inside, positive outside.
    In float32 (about 1e-8 m here), for speed."""
    x = x.astype(np.float32)
    return np.min([(x @ p._normals32.T - p._offsets32).max(axis=1) for p in parts], axis=0)


def _union_sdf(parts: Sequence[ObjectPart], x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x: [N, 3] → (sdf [N], normal [N, 3]): _union_sdf_value and the normal of the face
    plane that attains it."""
    best = np.full(len(x), np.inf)
    normal = np.zeros((len(x), 3))
    for p in parts:
        n, off = p.halfspaces
        d = x @ n.T - off
        face = d.argmax(axis=1)
        sd = d[np.arange(len(x)), face]
        closer = sd < best
        best = np.where(closer, sd, best)
        normal[closer] = n[face[closer]]
    return best, normal


def _mismatch(
    parts: Sequence[ObjectPart],
    pts: np.ndarray,
    rots: np.ndarray,
    shift: np.ndarray,
    both: bool = True,
) -> np.ndarray:
    """How far R S + t is from the surface S, for surface samples pts ⊂ S: ½ (mean |sdf(R p +
    t)| + mean |sdf(Rᵀ (p - t))|), the second term measuring S against R S (both=False: the
    first term alone). rots: [C, 3, 3], shift: [C, 3] → [C]."""
    c, n = len(rots), len(pts)
    x = [np.einsum("cij,nj->cni", rots, pts) + shift[:, None, :]]
    if both:
        x.append(np.einsum("cji,cnj->cni", rots, pts[None] - shift[:, None, :]))
    sdf = _union_sdf_value(parts, np.concatenate(x).reshape(-1, 3))
    return np.abs(sdf).reshape(len(x), c, n).mean(axis=2).mean(axis=0)


def symmetry_score(
    shape: ObjectShape | Sequence[ObjectPart],
    rng: np.random.Generator | int | None = None,
    n_rot: int = 16,
    *,
    n_points: int = 256,
    n_refine: int = 4,
) -> float:
    """How close the shape comes to mapping onto itself under a rotation more than
    MIN_SYMMETRY_ANGLE (0.4 rad) from the identity: 0 for an exact symmetry.

    The mismatch of a rotation R is a symmetric Chamfer-type distance between the surface
    S and R S: at n_points area-weighted samples p of S, ½ (mean |sdf(R p)| + mean
    |sdf(Rᵀ p)|), where sdf is the union's face-plane signed distance bound, exactly 0 on S
    (so an exact symmetry scores 0, with no sampling floor as point-to-point Chamfer
    distances have). Rotations are about the parts' volume-weighted centroid (the
    object-frame origin). Candidates: the cube group (24) and the rotations by 2πj/k
    (k = 2..8) about the axes of three frames (the object frame, the principal axes of the
    samples, and the normals of the two largest face planes), and n_rot random rotations.
    The n_refine best, ranked on a quarter of the samples, are refined by point-to-plane ICP
    (a rigid motion, up to 12 steps) and dropped if they slide within 0.4 rad of the
    identity. Returns the least mismatch divided by the shape's radius (unitless).

    shape: an ObjectShape or its parts. rng: a Generator, or a seed for one (None: 0).
    """
    parts = shape.parts if isinstance(shape, ObjectShape) else tuple(shape)
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng or 0)
    vol = np.array([p.volume for p in parts])
    centre = (vol[:, None] * np.array([p.centroid for p in parts])).sum(axis=0) / vol.sum()
    parts = tuple(ObjectPart(p.vertices - centre, p.faces) for p in parts)
    radius = float(np.linalg.norm(np.concatenate([p.vertices for p in parts]), axis=1).max())
    pts = _sample_parts(parts, n_points, rng)
    rots = _candidate_rotations(pts, parts, rng, n_rot)
    probes = pts[: max(n_points // 4, 16)]
    coarse = _mismatch(parts, probes, rots, np.zeros((len(rots), 3)), both=False)
    best = math.inf
    for i in np.argsort(coarse)[:n_refine]:
        rot, t = rots[i], np.zeros(3)
        best = min(best, float(_mismatch(parts, pts, rot[None], t[None])[0]))
        if best == 0.0:
            break  # an exact symmetry among the candidates
        for _ in range(_ICP_STEPS):
            x = probes @ rot.T + t
            sdf, normal = _union_sdf(parts, x)
            new_rot, new_t = _kabsch(probes, x - sdf[:, None] * normal)
            step = np.abs(new_rot - rot).max() + np.abs(new_t - t).max() / radius
            rot, t = new_rot, new_t
            if step < 1e-6:
                break
        if _angle(rot) > MIN_SYMMETRY_ANGLE:  # else ICP slid back to the identity
            best = min(best, float(_mismatch(parts, pts, rot[None], t[None])[0]))
    return best / radius


# --------------------------------------------------------------------------- generation


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    return trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))


def _primitive(rng: np.random.Generator) -> trimesh.Trimesh:
    """A box, capsule or ellipsoid about unit size, randomly rotated, centred at its centroid."""
    kind = rng.integers(3)
    if kind == 0:
        mesh = trimesh.creation.box(extents=rng.uniform(0.3, 1.0, 3))
    elif kind == 1:
        radius = rng.uniform(0.15, 0.35)
        mesh = trimesh.creation.capsule(height=rng.uniform(0.3, 0.9), radius=radius, count=[8, 8])
    else:
        mesh = trimesh.creation.icosphere(subdivisions=1)
        mesh.apply_scale(rng.uniform(0.2, 0.5, 3))
    mesh = _hull(mesh.vertices @ Rotation.random(random_state=rng).as_matrix().T)
    return mesh.apply_translation(-mesh.center_mass)


def _draw_convex(rng: np.random.Generator) -> list[trimesh.Trimesh]:
    n = int(rng.integers(8, 21))
    sigma = rng.uniform(0.35, 1.0, 3)
    rot = Rotation.random(random_state=rng).as_matrix()
    return [_hull((rng.normal(size=(n, 3)) * sigma) @ rot.T)]


def _draw_compound(rng: np.random.Generator) -> list[trimesh.Trimesh]:
    meshes: list[trimesh.Trimesh] = []
    for _ in range(int(rng.integers(2, MAX_PARTS + 1))):
        prim = _primitive(rng)
        if meshes:
            # centre the new part inside an existing one (between a hull vertex and that
            # part's centroid), so the two overlap and the compound stays one piece
            host = meshes[int(rng.integers(len(meshes)))]
            vertex = host.vertices[int(rng.integers(len(host.vertices)))]
            centre = vertex + rng.uniform(0.2, 0.5) * (host.center_mass - vertex)
            prim.apply_translation(centre)
        meshes.append(prim)
    return meshes


def _normalise(meshes: list[trimesh.Trimesh], size: float) -> tuple[ObjectPart, ...] | None:
    """Centre convex hulls at their centre of mass (uniform density) and scale the largest
    extent to size; None if a part is degenerate."""
    if not all(m.is_watertight and m.volume > 0 for m in meshes):
        return None
    vol = np.array([m.volume for m in meshes])
    com = (vol[:, None] * np.array([m.center_mass for m in meshes])).sum(axis=0) / vol.sum()
    allv = np.concatenate([m.vertices for m in meshes]) - com
    scale = size / (allv.max(axis=0) - allv.min(axis=0)).max()
    if np.any(vol * scale**3 <= MIN_PART_VOLUME):
        return None
    # a similarity keeps a hull a hull and its faces outward
    return tuple(ObjectPart((m.vertices - com) * scale, m.faces) for m in meshes)


def _mass_friction(rng: np.random.Generator, volume: float) -> tuple[float, float]:
    density = rng.uniform(*DENSITY_RANGE)
    mass = float(np.clip(density * volume, *MASS_RANGE))
    return mass, float(rng.uniform(*FRICTION_RANGE))


def _generate(seed: int, index: int, split: str, size_range: tuple[float, float]) -> ObjectShape:
    """Shape number index of the set (train first, then held-out), from its own generator, so
    that it depends on (seed, index) only."""
    rng = np.random.default_rng([seed, index])
    kind = "convex" if index % 2 == 0 else "compound"
    draw = _draw_convex if kind == "convex" else _draw_compound
    for _ in range(_MAX_ATTEMPTS):
        parts = _normalise(draw(rng), rng.uniform(*size_range))
        if parts is None:
            continue
        score = symmetry_score(parts, rng)
        if score < SYMMETRY_THRESHOLD:
            continue  # too symmetric for training: redraw
        shape = ObjectShape(f"{kind}-{index:03d}", kind, split, parts, 0.0, 0.0, False, score)
        mass, friction = _mass_friction(rng, shape.volume)
        return ObjectShape(shape.name, kind, split, parts, mass, friction, False, score)
    raise RuntimeError(  # SHOULD NOT OCCUR
        f"no non-symmetric, non-degenerate {kind} shape after {_MAX_ATTEMPTS} draws "
        f"(seed {seed}, index {index})"
    )


def _symmetric_set(seed: int) -> tuple[ObjectShape, ...]:
    meshes = {
        "sym-cube": trimesh.creation.box(extents=(0.06, 0.06, 0.06)),
        "sym-cylinder": trimesh.creation.cylinder(radius=0.03, height=0.07, sections=32),
        "sym-sphere": trimesh.creation.icosphere(subdivisions=2, radius=0.033),
        "sym-square-prism": trimesh.creation.box(extents=(0.04, 0.04, 0.07)),
    }
    out = []
    for i, (name, mesh) in enumerate(meshes.items()):
        rng = np.random.default_rng([seed, 1_000_000, i])
        hull = _hull(mesh.vertices - mesh.center_mass)
        parts = (ObjectPart(hull.vertices, hull.faces),)
        score = symmetry_score(parts, rng)
        mass, friction = _mass_friction(rng, parts[0].volume)
        out.append(ObjectShape(name, "primitive", "symmetric", parts, mass, friction, True, score))
    return tuple(out)


def object_set(
    seed: int = 0,
    n_train: int = 60,
    n_held_out: int = 20,
    size_range: tuple[float, float] = SIZE_RANGE,
) -> tuple[ObjectShape, ...]:
    """Every shape of the set: n_train train shapes, n_held_out held-out shapes, then the four
    symmetric ones. Deterministic by its arguments, and cached per arguments (a call with
    the defaults spelled out returns the same tuple).

    Shapes alternate convex (even index) and compound (odd index); shape i is drawn from
    numpy.random.default_rng([seed, i]), so a larger set starts with the shapes of a smaller
    one with the same n_train.
    """
    if n_train < 0 or n_held_out < 0:
        raise ValueError(f"n_train and n_held_out must be >= 0, got {n_train}, {n_held_out}")
    lo, hi = (float(s) for s in size_range)
    if not 0 < lo <= hi:
        raise ValueError(f"size_range must be 0 < low <= high (metres), got {size_range}")
    return _object_set(int(seed), int(n_train), int(n_held_out), lo, hi)


@functools.lru_cache(maxsize=16)
def _object_set(
    seed: int, n_train: int, n_held_out: int, lo: float, hi: float
) -> tuple[ObjectShape, ...]:
    train = [_generate(seed, i, "train", (lo, hi)) for i in range(n_train)]
    held = [_generate(seed, n_train + j, "held-out", (lo, hi)) for j in range(n_held_out)]
    return (*train, *held, *_symmetric_set(seed))


def objects(
    split: str,
    seed: int = 0,
    n_train: int = 60,
    n_held_out: int = 20,
    size_range: tuple[float, float] = SIZE_RANGE,
) -> tuple[ObjectShape, ...]:
    """The shapes of one split ("train", "held-out", "symmetric") or of "all"."""
    if split not in SPLITS:
        raise ValueError(f"unknown object split {split!r}; allowed: {', '.join(SPLITS)}")
    shapes = object_set(seed, n_train, n_held_out, tuple(size_range))
    return shapes if split == "all" else tuple(s for s in shapes if s.split == split)


def get(name: str, seed: int = 0, n_train: int = 60, n_held_out: int = 20) -> ObjectShape:
    """The shape called name in object_set(seed, n_train, n_held_out)."""
    shapes = object_set(seed, n_train, n_held_out)
    for s in shapes:
        if s.name == name:
            return s
    names = [s.name for s in shapes]
    shown = names[:3] + names[-3:] if len(names) > _NAMES_SHOWN else names
    raise KeyError(
        f"unknown object {name!r} (seed {seed}); valid names are e.g. {', '.join(shown)} "
        f"({len(names)} in all: 'dexrl objects list')"
    )


def scaled(shape: ObjectShape, factor: float) -> ObjectShape:
    """The shape scaled by ``factor`` about its centre of mass, at the same density (mass ×
    factor³), named ``f"{name}@{factor:g}"``; factor 1 returns the shape itself. The scale
    randomisation's variants (``VisualSceneConfig.object_scales``): a world shows one of them,
    because a mesh's vertices are shared by all worlds of a batch and cannot be scaled per
    world. Its stable orientations are the shape's (uniform scaling keeps them)."""
    if not (math.isfinite(factor) and factor > 0):
        raise ValueError(f"scale factor must be finite and > 0, got {factor}")
    if factor == 1.0:
        return shape
    parts = tuple(ObjectPart(p.vertices * factor, p.faces) for p in shape.parts)
    return replace(shape, name=f"{shape.name}@{factor:g}", parts=parts,
                   mass=shape.mass * factor**3)  # fmt: skip


def stable_orientations(
    shape: ObjectShape, min_prob: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """The orientations (wxyz [K, 4], object frame → world) in which ``shape`` rests on a flat
    table, and their probabilities [K]: trimesh's ``compute_stable_poses`` of its convex hull
    about its centre of mass (the object frame's origin), those below ``min_prob`` dropped."""
    transforms, probs = trimesh.poses.compute_stable_poses(
        shape.mesh().convex_hull, center_mass=np.zeros(3), n_samples=1
    )
    keep = probs >= min_prob
    if not keep.any():
        keep = probs == probs.max()
    quats = np.zeros((int(keep.sum()), 4))
    for q, t in zip(quats, transforms[keep], strict=True):
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(t[:3, :3]).flatten())
    p = probs[keep]
    return quats, p / p.sum()


@functools.lru_cache(maxsize=16)
def stable_table(
    seed: int = 0, n_train: int = 60, n_held_out: int = 20
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`stable_orientations` of every shape of ``object_set(seed, …)``, padded to
    [S, K, 4] and [S, K] (probability 0 pads), cached (a few seconds for the 84 shapes)."""
    per = [stable_orientations(s) for s in object_set(seed, n_train, n_held_out)]
    k = max(len(p) for _, p in per)
    quats = np.zeros((len(per), k, 4))
    quats[..., 0] = 1
    probs = np.zeros((len(per), k))
    for i, (q, p) in enumerate(per):
        quats[i, : len(p)], probs[i, : len(p)] = q, p
    return quats, probs


def export(shape: ObjectShape, path: str | Path) -> Path:
    """Write the shape's parts (concatenated) as STL or OBJ, by the path's suffix."""
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if kind not in ("stl", "obj"):
        raise ValueError(f"export path {str(path)!r} must end in .stl or .obj")
    path.parent.mkdir(parents=True, exist_ok=True)
    shape.mesh().export(path, file_type=kind)
    return path


# --------------------------------------------------------------------------- MuJoCo


def mesh_name(shape: ObjectShape, part: int, prefix: str = "") -> str:
    """The mesh asset name of a shape's part: ``f"{prefix}{shape.name}/{part}"``."""
    return f"{prefix}{shape.name}/{part}"


def add_mesh_assets(spec: mujoco.MjSpec, shape: ObjectShape, prefix: str = "") -> list[str]:
    """Add the shape's parts to spec as mesh assets; return the mesh names (mesh_name).

    The meshes get ``inertia = mjMESH_INERTIA_CONVEX``: for a convex part that is its exact
    inertia, and it makes the compiler build every mesh's convex hull and polygons. MuJoCo
    builds those collision data only for meshes that a colliding geom uses, or that need the
    hull for their inertia, so without it a mesh that only a per-world geom_dataid points at
    could not collide.
    """
    names = []
    for k, part in enumerate(shape.parts):
        name = mesh_name(shape, k, prefix)
        mesh = spec.add_mesh(
            name=name,
            uservert=part.vertices.ravel().tolist(),
            userface=part.faces.ravel().astype(int).tolist(),
        )
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
        names.append(name)
    return names


def _friction(shape: ObjectShape) -> list[float]:
    return [shape.friction, TORSIONAL_FRICTION, ROLLING_FRICTION]


def add_to_spec(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    shape: ObjectShape,
    prefix: str = "",
    *,
    contype: int = 1,
    conaffinity: int = 1,
    rgba: Sequence[float] | None = None,
) -> list[str]:
    """Add the shape to body: its mesh assets and one mesh geom per part, with the shape's
    friction and its mass split over the parts by volume. Returns the geom names
    (``f"{prefix}{shape.name}/{k}"``, as the meshes)."""
    meshes = add_mesh_assets(spec, shape, prefix)
    names = []
    for mesh, mass in zip(meshes, shape.part_masses, strict=True):
        geom = body.add_geom(
            name=mesh,
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh,
            mass=float(mass),
            friction=_friction(shape),
            contype=contype,
            conaffinity=conaffinity,
        )
        if rgba is not None:
            geom.rgba = list(rgba)
        names.append(mesh)
    return names


def slot_name(prefix: str, slot: int) -> str:
    """The name of geom slot ``slot`` that add_object_slots adds."""
    return f"{prefix}slot{slot}"


def add_object_slots(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    shapes: Sequence[ObjectShape],
    prefix: str = "",
    *,
    contype: int = 1,
    conaffinity: int = 1,
) -> list[str]:
    """Add every shape's meshes to spec and MAX_PARTS colliding mesh geoms ("slots") to body;
    per-world shapes are then written with shape_table and apply_to_batch (or
    apply_to_model). Returns the slot geom names in slot order.

    As compiled, the slots show the first shape with the most parts; where it has fewer
    than MAX_PARTS parts, the spare slots repeat its part 0 (with no mass). Two compile-time
    choices matter for the swap, and a template built by hand needs them too: every slot is
    compiled to collide, because MuJoCo 4.0.1 refuses (in set_const) to turn on per world
    the collisions of a geom compiled with contype = conaffinity = 0 (shape_table turns off
    the slots a shape does not use); and the body gets ``simple = False``, because the
    compiler gives a "simple" body (inertial frame = body frame, as for a cube centred at
    its centre of mass) a diagonal mass-matrix pattern that no per-world field can widen.
    """
    if not shapes:
        raise ValueError("add_object_slots needs at least one shape")
    # a shape whose inertial frame is the body frame would make the compiler treat the body
    # as "simple", with a diagonal mass-matrix pattern that other shapes cannot use
    body.simple = False
    names = [s.name for s in shapes]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"add_object_slots needs distinct shape names; repeated: {twice}")
    for shape in shapes:
        add_mesh_assets(spec, shape, prefix)
    most = max(len(s.parts) for s in shapes)
    first = next(s for s in shapes if len(s.parts) == most)
    names = []
    for k in range(MAX_PARTS):
        used = k < len(first.parts)
        part = k if used else 0
        geom = body.add_geom(
            name=slot_name(prefix, k),
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh_name(first, part, prefix),
            mass=float(first.part_masses[part]) if used else 0.0,
            friction=_friction(first),
            contype=contype,
            conaffinity=conaffinity,
        )
        names.append(geom.name)
    return names


def find_mesh_ids(
    model: mujoco.MjModel, shapes: Sequence[ObjectShape], prefix: str = ""
) -> dict[str, int]:
    """mesh_name → mesh id in model, for every part of every shape (KeyError if missing)."""
    out = {}
    for shape in shapes:
        for k in range(len(shape.parts)):
            name = mesh_name(shape, k, prefix)
            mid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MESH, name)
            if mid < 0:
                raise KeyError(f"mesh {name!r} is not in the model (add_mesh_assets first)")
            out[name] = mid
    return out


_PALETTE = np.array(
    [
        [0.90, 0.45, 0.20],
        [0.25, 0.55, 0.85],
        [0.35, 0.70, 0.35],
        [0.80, 0.30, 0.55],
        [0.85, 0.75, 0.25],
        [0.45, 0.40, 0.80],
        [0.30, 0.70, 0.70],
        [0.65, 0.50, 0.35],
    ]
)
TABLE_GEOM_FIELDS = (
    "geom_dataid",
    "geom_pos",
    "geom_quat",
    "geom_size",
    "geom_rbound",
    "geom_aabb",
    "geom_friction",
    "geom_contype",
    "geom_conaffinity",
    "geom_rgba",
)
"""Per-slot model fields in a shape table, each [S, MAX_PARTS, ...]."""
TABLE_BODY_FIELDS = ("body_mass", "body_inertia", "body_ipos", "body_iquat")
"""Per-shape fields of the object body in a shape table, each [S, ...]."""


def compile_shape(shape: ObjectShape, prefix: str = "") -> mujoco.MjModel:
    """A model with just the shape, on a free body (id 1) at the origin."""
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="object")
    body.add_freejoint()
    add_to_spec(spec, body, shape, prefix)
    return spec.compile()


@functools.lru_cache(maxsize=512)
def _compiled_fields(shape: ObjectShape, prefix: str) -> dict[str, np.ndarray]:
    m = compile_shape(shape, prefix)
    n = len(shape.parts)
    out = {f: np.array(getattr(m, f)[:n]) for f in TABLE_GEOM_FIELDS}
    out.update({f: np.array(getattr(m, f)[1]) for f in TABLE_BODY_FIELDS})
    out["mesh_pos"] = np.array(m.mesh_pos[:n])
    out["mesh_quat"] = np.array(m.mesh_quat[:n])
    return out


def shape_table(
    shapes: Sequence[ObjectShape],
    mesh_ids: dict[str, int],
    *,
    prefix: str = "",
    model: mujoco.MjModel | None = None,
    contype: int = 1,
    conaffinity: int = 1,
) -> dict[str, np.ndarray]:
    """Per shape s and geom slot k, the model fields a world showing shape s needs.

    mesh_ids: mesh_name(shape, k, prefix) → mesh id in the big model (find_mesh_ids). Each
    shape is compiled on its own (cached) and its compiled fields read back: MuJoCo moves a
    mesh to its centre of mass and principal axes, so geom_pos/geom_quat are the mesh frame
    in the body frame, and body_ipos/iquat/mass/inertia the compiled inertia. Returns:

    - TABLE_GEOM_FIELDS, each [S, MAX_PARTS, ...] (MjModel's dtypes); unused slots repeat
      part 0's mesh and pose with contype = conaffinity = 0 and a transparent rgba;
    - TABLE_BODY_FIELDS, each [S, ...];
    - "geom_used" [S, MAX_PARTS] bool (the slot shows a part); "friction" [S] (the sliding
      friction, as in geom_friction[:, :, 0]); "names" [S] str.

    model: the big model, to check that each mesh compiled there as in the small model
    (same mesh_pos/mesh_quat); ValueError if not.
    """
    s_count = len(shapes)
    if s_count == 0:
        raise ValueError("shape_table needs at least one shape")
    table: dict[str, np.ndarray] = {}
    for s, shape in enumerate(shapes):
        f = _compiled_fields(shape, prefix)
        n = len(shape.parts)
        if s == 0:
            for name in TABLE_GEOM_FIELDS:
                table[name] = np.zeros((s_count, MAX_PARTS, *f[name].shape[1:]), f[name].dtype)
            for name in TABLE_BODY_FIELDS:
                table[name] = np.zeros((s_count, *f[name].shape), f[name].dtype)
            table["geom_used"] = np.zeros((s_count, MAX_PARTS), bool)
        ids = []
        for k in range(n):
            name = mesh_name(shape, k, prefix)
            if name not in mesh_ids:
                raise KeyError(f"mesh {name!r} has no id in mesh_ids (find_mesh_ids)")
            ids.append(mesh_ids[name])
            if model is not None and model.mesh_graphadr[ids[-1]] < 0:
                raise ValueError(
                    f"mesh {name!r} (id {ids[-1]}) has no convex hull in the model, so a geom "
                    "showing it cannot collide: add it with add_mesh_assets (convex inertia)"
                )
            if model is not None and not (
                np.allclose(model.mesh_pos[ids[-1]], f["mesh_pos"][k], atol=1e-9)
                and np.allclose(model.mesh_quat[ids[-1]], f["mesh_quat"][k], atol=1e-9)
            ):
                raise ValueError(
                    f"mesh {name!r} (id {ids[-1]}) compiled differently in the model than on "
                    "its own: was it added with add_mesh_assets and the default mesh options?"
                )
        slots = [k if k < n else 0 for k in range(MAX_PARTS)]
        for name in TABLE_GEOM_FIELDS:
            table[name][s] = f[name][slots]
        table["geom_dataid"][s] = [ids[k] for k in slots]
        used = np.arange(MAX_PARTS) < n
        table["geom_used"][s] = used
        table["geom_contype"][s] = np.where(used, contype, 0)
        table["geom_conaffinity"][s] = np.where(used, conaffinity, 0)
        table["geom_rgba"][s] = np.append(_PALETTE[s % len(_PALETTE)], 1.0)
        table["geom_rgba"][s, ~used, 3] = 0.0
        for name in TABLE_BODY_FIELDS:
            table[name][s] = f[name]
    table["friction"] = np.array([s.friction for s in shapes])
    table["names"] = np.array([s.name for s in shapes])
    return table


def _object_ids(
    model: mujoco.MjModel, body: int | str, geoms: Sequence[int | str], compiled: bool = True
) -> tuple[int, np.ndarray]:
    """The object body's id and its slot geom ids; compiled: model is as compiled (its
    collision bits are the compiler's)."""
    bid = (
        body if isinstance(body, int) else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    )
    if not 0 < bid < model.nbody:
        raise KeyError(f"object body {body!r} is not a body of the model")
    dofs = np.flatnonzero(model.dof_bodyid == bid)
    if model.body_simple[bid] or model.dof_simplenum[dofs].any():
        # a simple body gets a diagonal mass-matrix pattern (M_rownnz), which no per-world
        # field can widen again
        raise ValueError(
            f"object body {body!r} was compiled as a simple body (diagonal mass matrix); set "
            "body.simple = False in the spec (add_object_slots does)"
        )
    gids = []
    for g in geoms:
        gid = g if isinstance(g, int) else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g)
        if not 0 <= gid < model.ngeom or model.geom_bodyid[gid] != bid:
            raise KeyError(f"geom {g!r} is not a geom of object body {body!r}")
        if model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_MESH:
            raise ValueError(f"geom slot {g!r} must be a mesh geom")
        if compiled and not (model.geom_contype[gid] or model.geom_conaffinity[gid]):
            raise ValueError(
                f"geom slot {g!r} was compiled with contype = conaffinity = 0; MuJoCo cannot "
                "turn its collisions on per world: compile the slots colliding "
                "(add_object_slots)"
            )
        gids.append(gid)
    if len(gids) != MAX_PARTS:
        raise ValueError(f"the object body needs {MAX_PARTS} geom slots, got {len(gids)}")
    return bid, np.array(gids)


def _write(
    field: Callable[[str], np.ndarray],
    table: dict[str, np.ndarray],
    rows: np.ndarray,
    shape_ids: np.ndarray,
    bid: int,
    gids: np.ndarray,
) -> None:
    """Write table rows shape_ids into the model rows ``rows`` of each field(name)."""
    sel = np.ix_(rows, gids)
    for name in TABLE_GEOM_FIELDS:
        field(name)[sel] = table[name][shape_ids]
    # where the template's geom or inertial frame coincided with the body frame the compiler
    # flagged it "same frame", and kinematics would skip geom_pos/quat or body_ipos/iquat;
    # NONE is right for any shape (set_const recomputes the flags anyway in MuJoCo 4.0.1)
    field("geom_sameframe")[sel] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE
    field("body_sameframe")[rows, bid] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE
    for name in TABLE_BODY_FIELDS:
        field(name)[rows, bid] = table[name][shape_ids]
    # the body-level contact filter ORs its geoms' bits
    ct = np.bitwise_or.reduce(table["geom_contype"][shape_ids], axis=1)
    ca = np.bitwise_or.reduce(table["geom_conaffinity"][shape_ids], axis=1)
    field("body_contype")[rows, bid] = ct
    field("body_conaffinity")[rows, bid] = ca
    # the body's bounding-volume hierarchy (midphase) is not written: set_const rebuilds its
    # boxes from the geoms written here (tests/test_objects.py checks that it holds the shape)


def _check_ids(shape_ids: np.ndarray, table: dict[str, np.ndarray]) -> None:
    n = len(table["names"])
    if shape_ids.size and (shape_ids.min() < 0 or shape_ids.max() >= n):
        raise IndexError(
            f"shape ids must lie in 0..{n - 1}, got {shape_ids.min()}..{shape_ids.max()}"
        )


_AFTER_SET_CONST = ("geom_rbound",)
"""Table fields batch.set_const() puts back to the compiled model's values (MuJoCo 4.0.1):
apply_to_batch writes them after it."""


def widen_bounds(
    model: mujoco.MjModel, table: dict[str, np.ndarray], geoms: Sequence[int | str]
) -> None:
    """Raise the slots' compiled geom_rbound to the largest of the table's shapes, in place.

    Call it on the model before making a Batch of it: batch.set_const() puts geom_rbound back
    to the model's values, so a later set_const (after randomising masses, say) would leave
    a world with a bounding sphere too small for its shape, and the broadphase and the
    sphere filter would drop its contacts. With the widened bound they are only checked
    more often.
    """
    gids = [g if isinstance(g, int) else model.geom(g).id for g in geoms]
    if len(gids) != MAX_PARTS:
        raise ValueError(f"widen_bounds needs the {MAX_PARTS} geom slots, got {len(gids)}")
    need = table["geom_rbound"].max(axis=0)
    model.geom_rbound[gids] = np.maximum(model.geom_rbound[gids], need)


def check_slots(
    model: mujoco.MjModel, body: int | str, geoms: Sequence[int | str]
) -> tuple[int, np.ndarray]:
    """The object body's id and its slot geom ids, checked as apply_to_batch checks them (a
    non-simple body, MAX_PARTS colliding mesh slots): once, before :func:`swap_shapes`."""
    return _object_ids(model, body, geoms)


def swap_shapes(
    field: Callable[[str], np.ndarray],
    set_const: Callable[[np.ndarray], None],
    table: dict[str, np.ndarray],
    rows: np.ndarray,
    shape_ids: np.ndarray,
    bid: int,
    gids: np.ndarray,
    *,
    before_set_const: Callable[[], None] | None = None,
    verify: Callable[[str], np.ndarray] | None = None,
) -> None:
    """The swap, through any per-world field accessor (``field(name)`` → a writable [N, ...]
    array: ``Batch.expand``, ``Sim.model_field``, or a model's own arrays): write table rows
    ``shape_ids`` into worlds ``rows``, call ``before_set_const`` (e.g. to randomise the masses
    just written), run ``set_const(rows)``, write back what set_const resets (geom_rbound),
    and with ``verify`` (a read accessor) check that every table field kept its value."""
    rows = np.asarray(rows, dtype=np.int64)
    shape_ids = np.broadcast_to(np.asarray(shape_ids, dtype=np.int64), rows.shape)
    _check_ids(shape_ids, table)
    _write(field, table, rows, shape_ids, bid, gids)
    if before_set_const is not None:
        before_set_const()
    set_const(rows)
    sel = np.ix_(rows, gids)
    for name in _AFTER_SET_CONST:
        field(name)[sel] = table[name][shape_ids]
    if verify is not None:
        _verify(verify, table, rows, shape_ids, bid, gids)


def apply_to_batch(
    batch: mujoco.batch.Batch,
    table: dict[str, np.ndarray],
    shape_ids: Sequence[int] | np.ndarray,
    body: int | str,
    geoms: Sequence[int | str],
    ids: Sequence[int] | np.ndarray | None = None,
) -> None:
    """Make simulation ids[i] (default: all) show shape table row shape_ids[i].

    Expands and writes the table's fields for the object body and its MAX_PARTS geom slots
    (body: id or name; geoms: the slot ids or names, in slot order), clears the compiler's
    same-frame flags that held for the template shape, then runs set_const on those
    simulations: the masses feed body_subtreemass, dof_invweight0 and the rest, and
    set_const rebuilds the body's bounding-volume hierarchy from the new geoms. set_const
    also puts geom_rbound back to the compiled values, so that is written after it (see
    widen_bounds for later set_const calls), and every table field is read back. Refuses a
    model whose object body was compiled "simple" or whose slots were compiled without
    collisions (add_object_slots avoids both).

    The object's qpos is its body (object) frame, which the swap leaves alone; reset the
    simulations to start from the new shape's defaults.
    """
    bid, gids = _object_ids(batch.model, body, geoms)
    rows = np.arange(batch.nsim) if ids is None else np.asarray(ids, dtype=np.int64)

    def set_const(r: np.ndarray) -> None:
        batch.set_const(None if ids is None else r.astype(np.int32))

    swap_shapes(batch.expand, set_const, table, rows, shape_ids, bid, gids,
                verify=batch.expanded)  # fmt: skip


def _verify(
    field: Callable[[str], np.ndarray],
    table: dict[str, np.ndarray],
    rows: np.ndarray,
    shape_ids: np.ndarray,
    bid: int,
    gids: np.ndarray,
) -> None:
    """Read the table fields back after set_const; RuntimeError if one did not stick."""
    for name in TABLE_GEOM_FIELDS + TABLE_BODY_FIELDS:
        got = (
            field(name)[np.ix_(rows, gids)] if name.startswith("geom_") else field(name)[rows, bid]
        )
        if not np.array_equal(got, table[name][shape_ids]):
            # SHOULD NOT OCCUR: set_const put back a field it does not compute (as it does
            # geom_rbound); add it to _AFTER_SET_CONST
            raise RuntimeError(f"{name} of the object did not keep its table value")


def apply_to_model(
    model: mujoco.MjModel,
    table: dict[str, np.ndarray],
    shape_id: int,
    body: int | str,
    geoms: Sequence[int | str],
) -> None:
    """Make a single model show shape table row shape_id (as apply_to_batch, in place)."""
    bid, gids = _object_ids(model, body, geoms, compiled=False)

    def field(name: str) -> np.ndarray:
        return getattr(model, name)[None]  # a view: writes go to the model

    def set_const(_rows: np.ndarray) -> None:
        mujoco.mj_setConst(model, mujoco.MjData(model))

    swap_shapes(field, set_const, table, np.array([0]), np.array([int(shape_id)]), bid, gids,
                verify=field)  # fmt: skip
