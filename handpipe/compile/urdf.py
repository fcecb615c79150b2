"""HandSpec -> URDF text, with ElementTree, deterministic bytes.

Tree: root link ``palm``; per finger a revolute chain ``<f>_j1..<f>_jn``
over links ``<f>_l1..<f>_ln`` and a fixed joint to the tip link ``<f>_tip``.
Coupled joints carry ``<mimic>``; joint damping goes into ``<dynamics>``
(joint springs have no URDF element and live in the tendon table). Every
link, the tip included, has a real ``<inertial>`` (PyBullet would
give a link without one a mass of 1 kg). A ``<mujoco><compiler/></mujoco>``
block lets MuJoCo load the URDF as it is.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from handpipe.geometry import Inertial
from handpipe.kinematics import fixed_part, joint_origin, matrix_to_rpy, snap
from handpipe.resolve import HandSpec

#: Tip links carry this tiny inertia: a real one, far below any phalanx's.
TIP_MASS_KG = 1e-6
TIP_INERTIA_KG_M2 = 1e-12

#: Placeholder actuation limits until the tendon and hardware configs set them.
DEFAULT_EFFORT_NM = 10.0
DEFAULT_VELOCITY_RAD_S = 10.0


@dataclass(frozen=True)
class LinkGeometry:
    """What the URDF says about one link's geometry and mass."""

    visual: str  # mesh path relative to the URDF
    collision: str
    inertial: Inertial


def fmt(x: float) -> str:
    """Shortest exact decimal of a float, with tiny values and -0 printed as 0."""
    v = float(snap(np.array([x]))[0])
    return repr(v)


def _vec(v: np.ndarray) -> str:
    return " ".join(fmt(x) for x in v)


def _origin(parent: ET.Element, T: np.ndarray) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(T[:3, 3]), rpy=_vec(matrix_to_rpy(T[:3, :3])))


def _inertial(link: ET.Element, inertia: Inertial) -> None:
    el = ET.SubElement(link, "inertial")
    # PyBullet reads only the diagonal of <inertia>: write principal axes so nothing is lost.
    evals, evecs = np.linalg.eigh(inertia.inertia)
    off = np.abs(inertia.inertia - np.diag(np.diag(inertia.inertia))).max()
    if off <= 1e-9 * max(np.abs(evals).max(), 1e-30):
        rot, diag = np.eye(3), np.diag(inertia.inertia)
    else:
        rot, diag = evecs, evals
        if np.linalg.det(rot) < 0:
            rot[:, 2] *= -1
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rot, inertia.com
    _origin(el, T)
    ET.SubElement(el, "mass", value=fmt(inertia.mass))
    ET.SubElement(
        el, "inertia", ixx=fmt(diag[0]), ixy="0", ixz="0", iyy=fmt(diag[1]), iyz="0", izz=fmt(diag[2])
    )


def _link(robot: ET.Element, name: str, geom: LinkGeometry | None) -> None:
    link = ET.SubElement(robot, "link", name=name)
    if geom is None:
        tip = Inertial(TIP_MASS_KG, np.zeros(3), np.eye(3) * TIP_INERTIA_KG_M2)
        _inertial(link, tip)
        return
    _inertial(link, geom.inertial)
    for tag, path in (("visual", geom.visual), ("collision", geom.collision)):
        el = ET.SubElement(link, tag)
        _origin(el, np.eye(4))
        g = ET.SubElement(el, "geometry")
        ET.SubElement(g, "mesh", filename=path)


def urdf_text(hand: HandSpec, geometry: dict[str, LinkGeometry]) -> str:
    """The URDF of ``hand``; ``geometry`` maps every palm and finger link to its meshes."""
    robot = ET.Element("robot", name=hand.name)
    mj = ET.SubElement(robot, "mujoco")
    ET.SubElement(
        mj, "compiler", meshdir="meshes", strippath="true", fusestatic="false", discardvisual="false", balanceinertia="false"
    )
    _link(robot, hand.palm_link, geometry[hand.palm_link])
    ts = hand.tendon_set
    index = {j: k for k, j in enumerate(hand.joint_names)}
    mimic = {c.follower: c for c in ts.couplings}
    for f in hand.fingers:
        parent = hand.palm_link
        for k, (joint, link) in enumerate(zip(f.joint_names, f.link_names)):
            _link(robot, link, geometry[link])
            j = ET.SubElement(robot, "joint", name=joint, type="revolute")
            _origin(j, joint_origin(f.dh, k, f.base))
            ET.SubElement(j, "parent", link=parent)
            ET.SubElement(j, "child", link=link)
            ET.SubElement(j, "axis", xyz="0 0 1")
            lo, hi = f.joint_limits[k]
            ET.SubElement(
                j, "limit", lower=fmt(lo), upper=fmt(hi), effort=fmt(DEFAULT_EFFORT_NM), velocity=fmt(DEFAULT_VELOCITY_RAD_S)
            )
            qi = index[joint]
            if ts.joint_damping[qi] > 0:
                ET.SubElement(j, "dynamics", damping=fmt(ts.joint_damping[qi]), friction="0")
            if qi in mimic:
                c = mimic[qi]
                ET.SubElement(
                    j, "mimic", joint=hand.joint_names[c.leader], multiplier=fmt(c.ratio), offset=fmt(c.offset)
                )
            parent = link
        _link(robot, f.tip_name, None)
        tip = ET.SubElement(robot, "joint", name=f"{f.name}_tip_joint", type="fixed")
        _origin(tip, fixed_part(f.dh, f.n_joints - 1))
        ET.SubElement(tip, "parent", link=parent)
        ET.SubElement(tip, "child", link=f.tip_name)
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
