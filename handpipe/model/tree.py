"""The hand as a general kinematic tree: links, joints, geometry, inertias, sites.

Every hand becomes one :class:`KinematicTree`, whatever it was written as: a
DH-template hand (:mod:`handpipe.model.dh_tree`) or a published URDF / MJCF
model (:mod:`handpipe.model.import_urdf`, :mod:`handpipe.model.import_mjcf`).
The compilers (:mod:`handpipe.compile.urdf`, ``mjcf``) and the kinematics
(:class:`handpipe.model.kinematics.PinocchioHand`) read this tree, never a
hand format.

Conventions (URDF's): a link has a frame; a joint's ``origin`` is the pose of
its child link's frame in its parent link's frame at q = 0; the joint turns
(revolute) or slides (prismatic) the child about/along ``axis``, a unit vector
in the child frame through the child frame's origin. All values SI (m, rad,
kg, kg m^2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Mapping, Optional

import numpy as np

from handpipe.model.geometry import Inertial

JointType = Literal["revolute", "prismatic", "fixed"]
GeomKind = Literal["box", "sphere", "cylinder", "capsule", "mesh"]


@dataclass(frozen=True)
class Geom:
    """One shape on a link, in the link frame.

    ``size`` [m]: box (x, y, z) full extents; sphere (radius,); cylinder and capsule
    (radius, length of the straight part), along the shape's z; mesh: unused (the
    file's own units times ``scale``). ``mesh`` is a path, relative to the build folder
    for generated meshes (``meshes/<link>.stl``) or absolute for an imported file.
    """

    kind: GeomKind
    pose: np.ndarray
    size: tuple[float, ...] = ()
    mesh: Optional[str] = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    visual: bool = True
    collision: bool = True
    name: Optional[str] = None
    rgba: Optional[tuple[float, float, float, float]] = None


@dataclass(frozen=True)
class Link:
    """A rigid body: its mass properties and shapes, in its own frame."""

    name: str
    inertial: Optional[Inertial]
    geoms: tuple[Geom, ...] = ()


@dataclass(frozen=True)
class Joint:
    """A joint between two links (URDF conventions, see the module docstring).

    Attributes:
        origin: parent_T_child at q = 0 (4x4, m).
        axis: unit axis in the child frame (revolute, prismatic); unused for fixed.
        limits: (lower, upper) [rad or m]; None for fixed joints.
        damping: viscous damping [N m s/rad or N s/m].
        effort, velocity: URDF actuation limits [N m, rad/s].
        mimic: (leader joint, multiplier, offset [rad]): q = multiplier * q_leader + offset.
    """

    name: str
    type: JointType
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    limits: Optional[tuple[float, float]] = None
    damping: float = 0.0
    effort: float = 10.0
    velocity: float = 10.0
    mimic: Optional[tuple[str, float, float]] = None


@dataclass(frozen=True)
class Site:
    """A named frame fixed on a link (a MuJoCo site): via points, sensors, markers."""

    name: str
    link: str
    pose: np.ndarray


@dataclass(frozen=True)
class KinematicTree:
    """Links and the joints between them, from one root link (the palm: the hand frame).

    ``joints`` are in topological order (a joint's parent link is the root or the child
    of an earlier joint); every link but the root is the child of exactly one joint.
    """

    root: str
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    sites: tuple[Site, ...] = ()
    name: str = "hand"

    def __post_init__(self) -> None:
        names = [l.name for l in self.links]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"duplicate link names: {', '.join(dup)}")
        known = {self.root}
        for j in self.joints:
            if j.parent not in known:
                raise ValueError(f"joint {j.name!r}: parent link {j.parent!r} is not the root or an earlier joint's child")
            if j.child in known:
                raise ValueError(f"joint {j.name!r}: link {j.child!r} already has a parent")
            known.add(j.child)
        if known != set(names):
            raise ValueError(f"links without a joint to the root: {', '.join(sorted(set(names) - known))}")

    @property
    def link_names(self) -> tuple[str, ...]:
        """Every link, the root first, then in joint order."""
        return (self.root, *(j.child for j in self.joints))

    @property
    def movable(self) -> tuple[Joint, ...]:
        """The revolute and prismatic joints, in tree order."""
        return tuple(j for j in self.joints if j.type != "fixed")

    def link(self, name: str) -> Link:
        """The link called ``name``."""
        for l in self.links:
            if l.name == name:
                return l
        raise KeyError(f"no link {name!r}")

    def joint_into(self, link: str) -> Optional[Joint]:
        """The joint whose child is ``link`` (None for the root)."""
        for j in self.joints:
            if j.child == link:
                return j
        return None

    def path(self, tip: str) -> tuple[Joint, ...]:
        """The joints from the root to ``tip``, root first."""
        out: list[Joint] = []
        link = tip
        while link != self.root:
            j = self.joint_into(link)
            if j is None:
                raise KeyError(f"no link {tip!r}")
            out.append(j)
            link = j.parent
        return tuple(reversed(out))

    def fk(self, q: Mapping[str, float]) -> dict[str, np.ndarray]:
        """Every link frame in the root frame (4x4) for joint values ``q`` by name [rad, m]
        (joints left out at 0); numpy, independent of Pinocchio."""
        out = {self.root: np.eye(4)}
        for j in self.joints:
            out[j.child] = out[j.parent] @ j.origin @ joint_motion(j, float(q.get(j.name, 0.0)))
        return out

    def site_frames(self, frames: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every site's frame (4x4, root frame) from the link frames of :meth:`fk`."""
        return {s.name: frames[s.link] @ s.pose for s in self.sites}

    def subtree(self, root: str) -> set[str]:
        """Names of ``root`` and every link below it."""
        keep = {root}
        for j in self.joints:
            if j.parent in keep:
                keep.add(j.child)
        return keep

    def leaves(self) -> tuple[str, ...]:
        """Links that are no joint's parent, in tree order."""
        parents = {j.parent for j in self.joints}
        return tuple(n for n in self.link_names if n not in parents)


def joint_motion(j: Joint, q: float) -> np.ndarray:
    """The 4x4 motion of joint ``j`` at ``q`` in its child frame: a rotation about or a
    translation along its axis (identity for a fixed joint)."""
    T = np.eye(4)
    if j.type == "fixed":
        return T
    if j.type == "prismatic":
        T[:3, 3] = j.axis * q
        return T
    k = j.axis
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    T[:3, :3] = np.eye(3) + np.sin(q) * K + (1.0 - np.cos(q)) * (K @ K)
    return T


def physical(inertial: Inertial, rtol: float = 1e-9) -> bool:
    """Whether an inertia is a real body's: principal moments >= 0 and each pair's sum >= the third."""
    a, b, c = np.sort(np.linalg.eigvalsh(inertial.inertia))
    tol = rtol * max(float(c), 1e-30)
    return bool(a >= -tol and a + b >= c - tol)


def balanced(inertial: Inertial) -> Inertial:
    """A non-physical inertia made physical as MuJoCo's ``balanceinertia`` does: the principal
    moments replaced by their mean (the axes and the mass kept)."""
    w, V = np.linalg.eigh(inertial.inertia)
    mean = float(np.mean(w))
    return Inertial(inertial.mass, inertial.com.copy(), V @ np.diag([mean] * 3) @ V.T)


def tree_masses(tree: KinematicTree) -> dict[str, float]:
    """Mass of every link [kg] (0 for a link without an inertial)."""
    return {l.name: (l.inertial.mass if l.inertial is not None else 0.0) for l in tree.links}


def mesh_files(tree: KinematicTree) -> tuple[Path, ...]:
    """Every absolute mesh file the tree's geoms name (imported meshes), sorted."""
    return tuple(sorted({Path(g.mesh) for l in tree.links for g in l.geoms if g.mesh and Path(g.mesh).is_absolute()}))
