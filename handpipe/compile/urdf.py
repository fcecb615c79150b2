"""KinematicTree -> URDF text, with ElementTree, deterministic bytes.

Links and joints in tree order (each joint right after its child link), so a
DH hand reads palm, then finger by finger ``<f>_l1, <f>_j1, ..., <f>_tip,
<f>_tip_joint``. Coupled joints carry ``<mimic>``; joint damping goes into
``<dynamics>`` (joint springs have no URDF element and live in the tendon
table). Every link has a real ``<inertial>`` (PyBullet would give a link
without one a mass of 1 kg). Shapes: meshes (with ``scale``), boxes, spheres,
cylinders; a capsule, which URDF lacks, is written as its cylinder and two end
spheres. A ``<mujoco><compiler/></mujoco>`` block lets MuJoCo load the URDF as
it is.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Mapping, Optional

import numpy as np

from handpipe.model.geometry import Inertial
from handpipe.model.kinematics import matrix_to_rpy, snap
from handpipe.model.tree import Geom, KinematicTree, Link


def fmt(x: float) -> str:
    """Shortest exact decimal of a float, with tiny values and -0 printed as 0."""
    v = float(snap(np.array([x]))[0])
    return repr(v)


def _vec(v: np.ndarray) -> str:
    return " ".join(fmt(x) for x in v)


def _axis(v: np.ndarray) -> str:
    # Coordinate axes as integers ("0 0 1"), others as exact decimals.
    if all(float(a) in (-1.0, 0.0, 1.0) for a in v):
        return " ".join(str(int(a)) for a in v)
    return _vec(v)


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


def _shapes(g: Geom) -> list[tuple[np.ndarray, str, dict[str, str]]]:
    """(pose, URDF geometry tag, attributes) of one geom; a capsule becomes three shapes."""
    if g.kind == "box":
        return [(g.pose, "box", {"size": _vec(np.asarray(g.size))})]
    if g.kind == "sphere":
        return [(g.pose, "sphere", {"radius": fmt(g.size[0])})]
    if g.kind == "cylinder":
        return [(g.pose, "cylinder", {"radius": fmt(g.size[0]), "length": fmt(g.size[1])})]
    if g.kind == "capsule":
        r, length = g.size[0], g.size[1]
        out = [(g.pose, "cylinder", {"radius": fmt(r), "length": fmt(length)})]
        for s in (-1.0, 1.0):
            T = g.pose.copy()
            T[:3, 3] = g.pose[:3, 3] + g.pose[:3, 2] * s * length / 2
            out.append((T, "sphere", {"radius": fmt(r)}))
        return out
    return [(g.pose, "mesh", {})]


def _link(robot: ET.Element, link: Link, mesh_names: Mapping[str, str]) -> None:
    el = ET.SubElement(robot, "link", name=link.name)
    if link.inertial is not None:
        _inertial(el, link.inertial)
    for role in ("visual", "collision"):
        for g in link.geoms:
            if not getattr(g, role):
                continue
            for pose, tag, attrs in _shapes(g):
                e = ET.SubElement(el, role)
                _origin(e, pose)
                geo = ET.SubElement(e, "geometry")
                if tag == "mesh":
                    assert g.mesh is not None
                    attrs = {"filename": mesh_names.get(g.mesh, g.mesh)}
                    if tuple(g.scale) != (1.0, 1.0, 1.0):
                        attrs["scale"] = _vec(np.asarray(g.scale))
                ET.SubElement(geo, tag, attrib=attrs)


def urdf_text(tree: KinematicTree, mesh_names: Optional[Mapping[str, str]] = None) -> str:
    """The URDF of ``tree``; ``mesh_names`` maps a geom's mesh path to the filename to write
    (default: the path as it is)."""
    names = dict(mesh_names or {})
    robot = ET.Element("robot", name=tree.name)
    mj = ET.SubElement(robot, "mujoco")
    ET.SubElement(
        mj, "compiler", meshdir="meshes", strippath="true", fusestatic="false", discardvisual="false", balanceinertia="false"
    )
    links = {l.name: l for l in tree.links}
    _link(robot, links[tree.root], names)
    for j in tree.joints:
        _link(robot, links[j.child], names)
        el = ET.SubElement(robot, "joint", name=j.name, type=j.type)
        _origin(el, j.origin)
        ET.SubElement(el, "parent", link=j.parent)
        ET.SubElement(el, "child", link=j.child)
        if j.type == "fixed":
            continue
        ET.SubElement(el, "axis", xyz=_axis(j.axis))
        assert j.limits is not None, f"joint {j.name} has no limits"
        ET.SubElement(
            el, "limit", lower=fmt(j.limits[0]), upper=fmt(j.limits[1]), effort=fmt(j.effort), velocity=fmt(j.velocity)
        )
        if j.damping > 0:
            ET.SubElement(el, "dynamics", damping=fmt(j.damping), friction="0")
        if j.mimic is not None:
            leader, mult, off = j.mimic
            ET.SubElement(el, "mimic", joint=leader, multiplier=fmt(mult), offset=fmt(off))
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
