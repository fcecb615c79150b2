"""A DH-template hand as a kinematic tree: one way to make a :class:`KinematicTree`.

Tree: the palm is the root; per finger a revolute chain ``<f>_j1..<f>_jn`` over
links ``<f>_l1..<f>_ln`` (each joint turns about its link frame's z, the DH
z_{k-1} axis) and a fixed joint ``<f>_tip_joint`` to the tip link ``<f>_tip``.
Link shapes are the generated phalanx and palm meshes
(:mod:`handpipe.model.geometry`), written by the build as ``meshes/<link>.stl``
(visual) and ``meshes/<link>_collision.stl`` (their convex hulls); inertias come
from those meshes and the hand's density. Tip links carry a tiny real inertia
(PyBullet would give a link without one a mass of 1 kg).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Mapping, Optional

import numpy as np

from handpipe.errors import BuildError
from handpipe.model.geometry import Inertial
from handpipe.model.kinematics import fixed_part, joint_origin
from handpipe.model.tree import Geom, Joint, KinematicTree, Link

if TYPE_CHECKING:
    import trimesh

    from handpipe.model.resolve import HandSpec

#: Tip links carry this tiny inertia: a real one, far below any phalanx's.
TIP_MASS_KG = 1e-6
TIP_INERTIA_KG_M2 = 1e-12
#: Folder of the generated meshes, relative to the build folder.
MESH_DIR = "meshes"


def tip_inertial() -> Inertial:
    """The tiny inertia of a frame-only link (a tip) [kg, kg m^2]."""
    return Inertial(TIP_MASS_KG, np.zeros(3), np.eye(3) * TIP_INERTIA_KG_M2)


def visual_mesh(link: str) -> str:
    """Where the build writes ``link``'s visual mesh, relative to the build folder."""
    return f"{MESH_DIR}/{link}.stl"


def collision_mesh_path(link: str) -> str:
    """Where the build writes ``link``'s convex collision mesh, relative to the build folder."""
    return f"{MESH_DIR}/{link}_collision.stl"


def link_meshes(hand: "HandSpec") -> "dict[str, trimesh.Trimesh]":
    """Visual mesh of every palm and finger link, in its link frame [m]."""
    from handpipe.model.geometry import link_mesh, palm_mesh

    meshes = {hand.palm_link: palm_mesh(hand)}
    for f in hand.dh_fingers:
        entry = hand.styles.get(f.style)
        for k, link in enumerate(f.link_names):
            meshes[link] = link_mesh(f, k, entry)
    return meshes


def link_inertials(hand: "HandSpec", meshes: "Optional[Mapping[str, trimesh.Trimesh]]" = None) -> dict[str, Inertial]:
    """Mass properties of every palm and finger link from its mesh and the hand's density."""
    from handpipe.model.geometry import inertial

    out = {}
    for link, mesh in (meshes if meshes is not None else link_meshes(hand)).items():
        try:
            out[link] = inertial(mesh, hand.density)
        except BuildError as e:
            raise BuildError(f"link {link!r}: {e}") from e
    return out


def dh_tree(hand: "HandSpec", inertials: Optional[Mapping[str, Inertial]] = None) -> KinematicTree:
    """The kinematic tree of a DH-template hand, with ``inertials`` per palm and finger link
    (default: computed from the generated meshes)."""
    inertials = inertials if inertials is not None else link_inertials(hand)
    ts = hand.tendon_set
    index = {j: k for k, j in enumerate(hand.joint_names)}
    mimic = {c.follower: c for c in ts.couplings}

    def meshed(name: str) -> Link:
        geoms = (
            Geom("mesh", np.eye(4), mesh=visual_mesh(name), collision=False),
            Geom("mesh", np.eye(4), mesh=collision_mesh_path(name), visual=False),
        )
        return Link(name, inertials[name], geoms)

    links = [meshed(hand.palm_link)]
    joints = []
    for f in hand.dh_fingers:
        parent = hand.palm_link
        for k, (joint, link) in enumerate(zip(f.joint_names, f.link_names)):
            links.append(meshed(link))
            qi = index[joint]
            c = mimic.get(qi)
            joints.append(
                Joint(
                    name=joint, type="revolute", parent=parent, child=link, origin=joint_origin(f.dh, k, f.base),
                    limits=(float(f.joint_limits[k][0]), float(f.joint_limits[k][1])),
                    damping=float(ts.joint_damping[qi]),
                    mimic=(hand.joint_names[c.leader], float(c.ratio), float(c.offset)) if c is not None else None,
                )
            )
            parent = link
        links.append(Link(f.tip_name, tip_inertial()))
        joints.append(Joint(f"{f.name}_tip_joint", "fixed", parent, f.tip_name, fixed_part(f.dh, f.n_joints - 1)))
    return KinematicTree(root=hand.palm_link, links=tuple(links), joints=tuple(joints), name=hand.name)
