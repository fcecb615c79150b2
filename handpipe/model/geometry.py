"""Meshes with trimesh: phalanx shapes, user STL styles, the palm, inertias.

Every phalanx shape is first made in a canonical frame (length along +x from
0 to L, height along y, width along z, both centred) and then placed in its
link frame, where the phalanx runs from the joint axis along the DH
segment (a, 0, d). :class:`Solid` is the paper's Solid class: a mesh that can
be read from STL, added to another (``+``), resized and moved to another frame.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from handpipe.errors import BuildError

if TYPE_CHECKING:
    import trimesh

    from handpipe.model.resolve import FingerSpec, HandSpec
    from handpipe.model.templates import StyleEntry
    from handpipe.model.tree import Geom, Link

#: Knuckle (zero-length link) diameter as a fraction of min(width, height).
KNUCKLE_FRACTION = 0.9
#: Procedural shape for phalanx types that an STL style has no file for.
FALLBACK_STYLE = "capsule"


class Solid:
    """A closed triangle mesh in metres (the paper's Solid), backed by trimesh."""

    def __init__(self, mesh: "trimesh.Trimesh"):
        self.mesh = mesh

    @classmethod
    def from_stl(cls, path: Path | str) -> "Solid":
        """Read an STL file (any unit; resize it afterwards)."""
        return cls(load_stl(Path(path)))

    def __add__(self, other: "Solid") -> "Solid":
        """Composite of two solids (the paper's overloaded ``plus``)."""
        return Solid(_concatenate([self.mesh, other.mesh]))

    def resize(self, size: Sequence[float]) -> "Solid":
        """Scale so that the bounding box has extents ``size`` [m], keeping its minimum corner."""
        return Solid(fit_box(self.mesh, np.zeros(3), np.asarray(size, dtype=float)))

    def transformed(self, T: np.ndarray) -> "Solid":
        """The solid in another frame: vertices mapped by the 4x4 ``T``."""
        mesh = self.mesh.copy()
        mesh.apply_transform(np.asarray(T, dtype=float))
        return Solid(mesh)

    @property
    def extents(self) -> np.ndarray:
        """Bounding box size [m]."""
        return np.asarray(self.mesh.extents)

    @property
    def volume(self) -> float:
        """Enclosed volume [m^3]."""
        return float(self.mesh.volume)

    def save(self, path: Path | str) -> None:
        """Write a binary STL."""
        Path(path).write_bytes(stl_bytes(self.mesh))


def _concatenate(meshes: "Sequence[trimesh.Trimesh]") -> "trimesh.Trimesh":
    """One mesh of several (trimesh.util.concatenate, which is typed to return any geometry: it
    also joins paths and scenes; of meshes it makes a mesh)."""
    import trimesh

    mesh = trimesh.util.concatenate(list(meshes))
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


@functools.lru_cache(maxsize=64)
def _load_stl_cached(path: str, mtime_ns: int) -> "trimesh.Trimesh":
    import trimesh

    try:
        mesh = trimesh.load_mesh(path, file_type="stl")
    except Exception as e:  # trimesh raises a variety of parser errors
        raise BuildError(f"cannot read STL {path}: {e}") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise BuildError(f"STL {path} holds no triangles")
    return mesh


def load_stl(path: Path) -> "trimesh.Trimesh":
    """Read an STL (cached by path and modification time); returns a copy."""
    return _load_stl_cached(str(path), path.stat().st_mtime_ns).copy()


def fit_box(mesh: "trimesh.Trimesh", lo: np.ndarray, size: np.ndarray) -> "trimesh.Trimesh":
    """Scale and move ``mesh`` so its bounding box is ``[lo, lo + size]``."""
    mesh = mesh.copy()
    bmin, bmax = mesh.bounds
    extent = np.where(bmax - bmin > 0, bmax - bmin, 1.0)
    T = np.eye(4)
    T[:3, :3] = np.diag(size / extent)
    T[:3, 3] = lo - bmin * size / extent
    mesh.apply_transform(T)
    return mesh


def _along_x() -> np.ndarray:
    """Rotation taking trimesh's primitives (built along z) to lie along x."""
    return np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def canonical_shape(style: str, entry: "Optional[StyleEntry]", phalanx_type: str, length: float, width: float, height: float) -> "trimesh.Trimesh":
    """A phalanx in its canonical frame: x in [0, length], centred in y (height) and z (width).

    A zero ``length`` makes a knuckle centred on the origin.
    """
    knuckle = length <= 0.0
    stl = entry.file_for(phalanx_type) if entry is not None else None
    if entry is not None and stl is not None:
        mesh = load_stl(stl)
        perm = {"x": [0, 1, 2], "y": [1, 2, 0], "z": [2, 0, 1]}[entry.axis]
        mesh.vertices = mesh.vertices[:, perm]
        if knuckle:
            s = KNUCKLE_FRACTION * min(width, height)
            return fit_box(mesh, np.full(3, -s / 2), np.full(3, s))
        return fit_box(mesh, np.array([0.0, -height / 2, -width / 2]), np.array([length, height, width]))
    if entry is not None:
        style = FALLBACK_STYLE  # an STL style without a file for this phalanx type
    # With its cache: trimesh's primitives carry their own face normals, which the STL keeps
    # (recomputed ones differ in the last bits and would change the meshes' bytes).
    return _procedural_shape(style, float(length), float(width), float(height)).copy(include_cache=True)


@functools.lru_cache(maxsize=256)
def _procedural_shape(style: str, length: float, width: float, height: float) -> "trimesh.Trimesh":
    """A procedural phalanx (:func:`canonical_shape`), made once per shape (never changed: callers
    get copies): trimesh's primitives cost ~1 ms each, and a fit rebuilds the same links at every
    evaluation."""
    return _procedural_mesh(style, length, width, height)


def _procedural_mesh(style: str, length: float, width: float, height: float) -> "trimesh.Trimesh":
    import trimesh

    knuckle = length <= 0.0
    if knuckle:
        s = KNUCKLE_FRACTION * min(width, height)
        if style == "box":
            return trimesh.creation.box(extents=[s, s, s])
        return trimesh.creation.icosphere(subdivisions=2, radius=s / 2)
    if style == "box":
        mesh = trimesh.creation.box(extents=[length, height, width])
        mesh.apply_translation([length / 2, 0.0, 0.0])
        return mesh
    if style == "cylinder":
        mesh = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=24)
        mesh.apply_transform(_along_x())
        return fit_box(mesh, np.array([0.0, -height / 2, -width / 2]), np.array([length, height, width]))
    if style == "capsule":
        cap = min(min(width, height) / 2, length / 2)
        mesh = trimesh.creation.capsule(height=max(length - 2 * cap, 0.0) / cap, radius=1.0, count=[16, 16])
        mesh.apply_transform(_along_x())
        return fit_box(mesh, np.array([0.0, -height / 2, -width / 2]), np.array([length, height, width]))
    raise BuildError(f"unknown procedural style {style!r}")


def link_mesh(finger: "FingerSpec", k: int, entry: "Optional[StyleEntry]") -> "trimesh.Trimesh":
    """Mesh of finger link k in its link frame [m]: the phalanx along (a_k, 0, d_k)."""
    a, d = float(finger.dh.a[k]), float(finger.dh.d[k])
    length = float(np.hypot(a, d))
    mesh = canonical_shape(finger.style, entry, finger.phalanx_types[k], length, finger.width, finger.height)
    if length > 0 and d != 0.0:
        phi = -np.arctan2(d, a)
        c, s = np.cos(phi), np.sin(phi)
        mesh.apply_transform(np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]]))
    elif length > 0 and a < 0:
        mesh.apply_transform(np.diag([-1.0, 1.0, -1.0, 1.0]))
    return mesh


#: Smallest area of the palm's outline [m^2] (1 mm^2): below it the prism is flat and has no hull.
MIN_PALM_AREA_M2 = 1e-6


def palm_outline(hand: "HandSpec") -> np.ndarray:
    """(N, 2) points [m] in the palm plate's x-z plane whose convex hull is the palm's outline.

    Every finger's base cross-section (width x height, grown by the margin),
    plus the same outline carried ``palm.length`` below the lowest base of the fingers in
    ``palm.length_from`` (by default every finger but the thumbs: a thumb mounted low must not
    carry the palm below itself), toward the wrist. The plate is the hand's x-z plane unless
    ``palm.rpy`` turns it.
    """
    R = hand.palm.rotation
    m = hand.palm.margin
    pts2 = []
    counted: list[float] = []
    for f in hand.dh_fingers:  # (a DH hand's: an imported hand has no generated palm)
        hw, hh = f.width / 2 + m, f.height / 2 + m
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                p = f.mount[:3, :3] @ np.array([sx * hw, sy * hh, 0.0]) + f.mount[:3, 3]
                pp = R.T @ p
                pts2.append((pp[0], pp[2]))
                if not hand.palm.length_from or f.name in hand.palm.length_from:
                    counted.append(float(pp[2]))
    outline = np.array(pts2)
    if hand.palm.length > 0:
        z_wrist = min(counted) - hand.palm.length
        wrist = np.array([[outline[:, 0].min(), z_wrist], [outline[:, 0].max(), z_wrist]])
        outline = np.vstack([outline, wrist])
    return outline


def palm_problem(hand: "HandSpec") -> str:
    """Why the palm cannot be made ("" if it can): its outline encloses (almost) no area.

    Checked when a hand is resolved, so that a hand that validates also builds:
    fingers whose bases all lie in a line across the plate (e.g. side by side
    on a plate left unturned) with ``palm.length: 0`` give a flat prism.
    """
    from scipy.spatial import ConvexHull, QhullError

    try:
        area = float(ConvexHull(palm_outline(hand)).volume)  # a 2-D hull's "volume" is its area
    except QhullError:  # every point on one line
        area = 0.0
    if area >= MIN_PALM_AREA_M2:
        return ""
    return (f"the palm's outline in its plate (the x-z plane turned by palm.rpy) is flat ({area * 1e6:.3g} mm^2 "
            "across the finger bases): give palm.length > 0, or turn the plate with palm.rpy so that the finger "
            "bases span it")


def palm_mesh(hand: "HandSpec") -> "trimesh.Trimesh":
    """The palm: a prism over the convex hull of :func:`palm_outline`, thickness along the plate's y."""
    import trimesh

    R = hand.palm.rotation
    outline = palm_outline(hand)
    t = hand.palm.thickness / 2
    prism = np.array([[x, y, z] for x, z in outline for y in (-t, t)])
    try:
        mesh = trimesh.convex.convex_hull(prism @ R.T)
    except Exception as e:  # qhull on degenerate input
        raise BuildError(
            f"cannot make the palm of hand {hand.name!r} (is its outline flat? give palm.length > 0): {e}"
        ) from e
    return _canonical_order(mesh)


def _canonical_order(mesh: "trimesh.Trimesh") -> "trimesh.Trimesh":
    """Sort vertices so that the file does not depend on qhull's visiting order."""
    import trimesh

    order = np.lexsort(np.round(mesh.vertices, 12).T[::-1])
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    faces = inverse[mesh.faces]
    faces = faces[np.lexsort(np.sort(faces, axis=1).T[::-1])]
    return trimesh.Trimesh(vertices=mesh.vertices[order], faces=faces, process=False)


def collision_mesh(mesh: "trimesh.Trimesh") -> "trimesh.Trimesh":
    """A simple convex collision shape: the convex hull of the visual mesh."""
    return _canonical_order(mesh.convex_hull)


@dataclass(frozen=True)
class Inertial:
    """Rigid-body inertia of a link, in its link frame.

    Attributes:
        mass: [kg].
        com: centre of mass [m].
        inertia: 3x3 inertia about the COM, link axes [kg m^2].
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray


def box_inertial(mass: float, extents: Sequence[float], pose: np.ndarray) -> Inertial:
    """Inertial of a solid box of full ``extents`` [m] at ``pose`` in the link frame."""
    x, y, z = (float(e) for e in extents)
    I = mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])
    R = pose[:3, :3]
    return Inertial(mass=mass, com=pose[:3, 3].copy(), inertia=R @ I @ R.T)


#: Mass properties already computed, by the mesh's vertices, faces and density (a fit rebuilds
#: the same link meshes for every parameter vector; trimesh's volume checks and integrals were
#: two thirds of the rebuild). Bounded: a sweep over link sizes makes a new mesh per point.
_INERTIALS: "dict[bytes, Inertial]" = {}
_INERTIALS_MAX = 512


def inertial(mesh: "trimesh.Trimesh", density: float) -> Inertial:
    """Mass properties from the mesh volume and a density [kg/m^3].

    A mesh that is not closed uses its convex hull, so that every link gets a
    real, positive inertia.
    """
    import hashlib

    v = np.ascontiguousarray(mesh.vertices, dtype=float)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    key = hashlib.blake2b(v.tobytes() + b"|" + f.tobytes() + b"|" + np.float64(density).tobytes(), digest_size=20).digest()
    got = _INERTIALS.get(key)
    if got is None:
        got = _mesh_inertial(mesh, density)
        if len(_INERTIALS) >= _INERTIALS_MAX:
            _INERTIALS.pop(next(iter(_INERTIALS)))  # the oldest
        _INERTIALS[key] = got
    # copies: a caller may change its arrays
    return Inertial(mass=got.mass, com=got.com.copy(), inertia=got.inertia.copy())


def _mesh_inertial(mesh: "trimesh.Trimesh", density: float) -> Inertial:
    """:func:`inertial`, computed."""
    solid = mesh if mesh.is_volume else mesh.convex_hull
    solid = solid.copy()
    solid.density = density
    props = solid.mass_properties
    inertia = np.asarray(props.inertia, dtype=float)
    if props.mass <= 0 or np.any(np.linalg.eigvalsh(inertia) <= 0):
        raise BuildError("a link mesh has no positive volume or inertia")
    return Inertial(mass=float(props.mass), com=np.asarray(props.center_mass, dtype=float), inertia=inertia)


def stl_bytes(mesh: "trimesh.Trimesh") -> bytes:
    """Binary STL of a mesh, byte-identical for identical meshes."""
    import trimesh

    return trimesh.exchange.stl.export_stl(mesh)


def shape_mesh(g: "Geom") -> "trimesh.Trimesh":
    """The triangle mesh of one tree shape, in its link frame [m] (primitives tessellated,
    a mesh file loaded and scaled)."""
    import trimesh

    if g.kind == "box":
        m = trimesh.creation.box(extents=g.size)
    elif g.kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=2, radius=g.size[0])
    elif g.kind == "cylinder":
        m = trimesh.creation.cylinder(radius=g.size[0], height=g.size[1], sections=24)
    elif g.kind == "capsule":
        m = trimesh.creation.capsule(radius=g.size[0], height=g.size[1], count=[16, 12])
    else:
        assert g.mesh is not None
        loaded = trimesh.load(g.mesh, force="mesh")
        m = loaded.copy()
        m.apply_scale(np.asarray(g.scale, dtype=float))
    m.apply_transform(g.pose)
    return m


def link_visual_mesh(link: "Link") -> "Optional[trimesh.Trimesh]":
    """A link's visual shapes as one mesh in its frame (its collision shapes when it has no
    visual one; None for a frame-only link)."""
    shapes = [g for g in link.geoms if g.visual] or [g for g in link.geoms if g.collision]
    if not shapes:
        return None
    return _canonical_order(_concatenate([shape_mesh(g) for g in shapes]))
