"""MJCF hand models in: MuJoCo compiles the file, handpipe reads the compiled model.

MuJoCo's own compiler resolves what makes MJCF hard to read by hand (includes,
default classes, ``childclass``, angle units, euler/axis-angle/quaternion
orientations, mesh directories and scales), so values come from the
:class:`mujoco.MjModel` and only the line numbers from the XML (for messages).

Kept (in the tree, :mod:`handpipe.model.tree`): bodies as links (a joint's
anchor ``pos`` moves the link frame onto the axis), hinge and slide joints
with ranges and damping, fixed bodies as fixed joints, inertias, geoms (box,
sphere, cylinder, capsule, mesh: the file with its scale, in its original
frame), sites. Kept as hand config sections (SI): joint springs
(``stiffness``, ``springref``), joint equalities (``polycoef`` linear: a
coupling), spatial tendons through sites and around cylinder/sphere wraps with
side sites (path tendons), fixed tendons that an actuator drives (pulley
tendons, moment arm = -coef), fixed tendons held to a constant length between
two joints (a coupling), tendon stiffness/springlength/damping, position and
motor actuators on tendons (handpipe actuators, see :func:`_tendon_actuator`),
contact excludes.

Warned about (:class:`~handpipe.model.imported.ImportNote`, at the XML line):
joint armature and frictionloss, tendon frictionloss, fixed tendons that
nothing drives (dropped: their length range restates joint limits), actuators
on joints (handpipe drives joints through tendons, or in an experiment's joint
mode), a spring tendon that MuJoCo would let push. Refused (one
:class:`~handpipe.errors.ConfigError` with every problem): ball and free joints,
a body with several joints, pulley branches in a spatial tendon, a
non-linear equality, equalities other than joint ones, names that collide once
made handpipe names.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Optional

import numpy as np

from handpipe.config.tendon import Actuator, Coupling, JointProps, Tendon, ViaPoint
from handpipe.errors import ConfigError, Issue
from handpipe.model.geometry import Inertial
from handpipe.model.imported import ImportedModel, ImportNote, XmlPlace, element_lines, handpipe_name, xml_issue
from handpipe.model.tree import Geom, GeomKind, Joint, KinematicTree, Link, Site

#: MuJoCo geom types handpipe keeps, by mjtGeom value.
_GEOMS: dict[int, GeomKind] = {6: "box", 2: "sphere", 5: "cylinder", 3: "capsule", 7: "mesh"}
#: Tags whose ``name`` a message may point at, and the kind they are keyed by in ``places``.
_KINDS = {"body": "body", "joint": "joint", "geom": "geom", "site": "site", "spatial": "tendon", "fixed": "tendon",
          "position": "actuator", "motor": "actuator", "general": "actuator", "velocity": "actuator",
          "intvelocity": "actuator", "muscle": "actuator", "cylinder": "actuator", "damper": "actuator",
          "adhesion": "actuator", "mesh": "mesh"}


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = (float(v) for v in q / np.linalg.norm(q))
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _pose(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = _quat_matrix(np.asarray(quat, float)), np.asarray(pos, float)
    return T


def _shift(p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


class _Places:
    """Line numbers of named elements across the file and its includes."""

    def __init__(self, files: list[Path]):
        self.by: dict[tuple[str, str], XmlPlace] = {}
        self.unnamed: dict[str, list[XmlPlace]] = {}  # "equality": every equality element, in order
        for f in files:
            for tag, attrs, line in element_lines(f):
                kind = _KINDS.get(tag)
                # Equalities in document order (MuJoCo's order), named or not: <connect>, <weld>, and
                # <joint>, <tendon>, <flex> carrying their equality attributes. An include's elements
                # count after the including file's: exact while a model keeps its equalities in one file.
                equality = tag in ("connect", "weld") or (tag == "joint" and "joint1" in attrs) or (
                    tag == "tendon" and "tendon1" in attrs) or (tag == "flex" and "flex" in attrs)
                if equality:
                    kind = None
                    self.unnamed.setdefault("equality", []).append(XmlPlace(f, line))
                if kind and "name" in attrs:
                    self.by.setdefault((kind, attrs["name"]), XmlPlace(f, line))

    def get(self, kind: str, name: str) -> Optional[XmlPlace]:
        return self.by.get((kind, name))


def _included(path: Path) -> list[Path]:
    """The file and every file it includes (recursively), in reading order."""
    out = [path]
    for tag, attrs, _ in element_lines(path):
        if tag == "include" and "file" in attrs:
            out += _included((path.parent / attrs["file"]).resolve())
    return out


def import_mjcf(path: Path) -> ImportedModel:
    """Read the MJCF hand ``path`` (see the module docstring for what is kept, warned and refused).

    Raises:
        ConfigError: the file does not load in MuJoCo (its message, at the file), or it has
            elements handpipe cannot represent (one issue per element, at its line).
    """
    import mujoco

    path = Path(path).resolve()
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        m = spec.compile()
    except Exception as e:  # MuJoCo raises ValueError with its own "Error: ...\nElement ..., line N" text
        text = " ".join(str(e).split())
        line = re.search(r"line (\d+)", text)
        where = re.search(r"file '?([^',]+\.xml)'?", text)
        file = Path(where.group(1)) if where and Path(where.group(1)).is_file() else path
        at = int(line.group(1)) if line else None
        opened = re.search(r"opening file '([^']+)'", text)
        if at is None and opened:  # a missing asset: the element that names it
            for f in _included(path):
                hit = next((ln for _, attrs, ln in element_lines(f) if attrs.get("file") == opened.group(1)), None)
                if hit is not None:
                    file, at = f, hit
                    break
            text += "; the path is relative to the file's meshdir (or its folder)"
        raise ConfigError([Issue(("model", "mjcf"), f"MuJoCo cannot load this MJCF: {text}", file=file, line=at)]) from e
    files = _included(path)
    places = _Places(files)
    return _Reader(m, spec, path, files, places).read()


class _Reader:
    def __init__(self, m: Any, spec: Any, path: Path, files: list[Path], places: _Places):
        import mujoco

        self.mj, self.m, self.spec, self.path, self.places = mujoco, m, spec, path, places
        self.files = list(files)
        self.issues: list[Issue] = []
        self.notes: list[ImportNote] = []
        self.names: dict[tuple[int, int], str] = {}
        self.lost: dict[str, list[tuple[str, Optional[XmlPlace]]]] = {}
        self.idle_fixed: list[tuple[str, Optional[XmlPlace]]] = []

    # ------------------------------------------------------------------ names and places
    def raw(self, obj: int, i: int) -> str:
        return self.mj.mj_id2name(self.m, obj, i) or ""

    def where(self, kind: str, name: str) -> Optional[XmlPlace]:
        return self.places.get(kind, name)

    def refuse(self, where: Optional[XmlPlace], message: str) -> None:
        self.issues.append(xml_issue(where, message, self.path))

    def note(self, where: Optional[XmlPlace], message: str) -> None:
        self.notes.append(ImportNote(where, message))

    def name(self, obj: int, i: int, prefix: str) -> str:
        key = (obj, i)
        if key not in self.names:
            raw = self.raw(obj, i)
            self.names[key] = handpipe_name(raw) if raw else f"{prefix}{i}"
        return self.names[key]

    # ------------------------------------------------------------------ the whole model
    def read(self) -> ImportedModel:
        mj, m = self.mj, self.m
        OBJ = mj.mjtObj
        body_names = [self.name(OBJ.mjOBJ_BODY, b, "body") for b in range(m.nbody)]
        body_names[0] = "world"
        self._unique(body_names, "body", OBJ.mjOBJ_BODY)
        anchor = np.zeros((m.nbody, 3))  # each link frame sits at its joint's anchor in the body frame
        links: list[Link] = [Link("world", None)]
        joints: list[Joint] = []
        sites: list[Site] = []
        joint_names = [self.name(OBJ.mjOBJ_JOINT, j, "joint") for j in range(m.njnt)]
        self._unique(joint_names, "joint", OBJ.mjOBJ_JOINT)
        props: dict[str, JointProps] = {}
        for b in range(1, m.nbody):
            raw = self.raw(OBJ.mjOBJ_BODY, b)
            here = self.where("body", raw)
            nj, j0 = int(m.body_jntnum[b]), int(m.body_jntadr[b])
            if nj > 1:
                self.refuse(here, f"body {raw!r} has {nj} joints; handpipe needs one joint per body: split it into nested bodies")
                continue
            parent = int(m.body_parentid[b])
            T_body = _pose(m.body_pos[b], m.body_quat[b])
            if nj == 1:
                anchor[b] = m.jnt_pos[j0]
            origin = _shift(-anchor[parent]) @ T_body @ _shift(anchor[b])
            links.append(self._link(b, body_names[b], anchor[b]))
            if nj == 0:
                joints.append(Joint(f"{body_names[b]}_fixed", "fixed", body_names[parent], body_names[b], origin))
                continue
            joints.append(self._joint(j0, joint_names[j0], body_names[parent], body_names[b], origin, props))
        for s in range(m.nsite):
            b = int(m.site_bodyid[s])
            if b == 0:
                continue
            pose = _shift(-anchor[b]) @ _pose(m.site_pos[s], m.site_quat[s])
            sites.append(Site(self.name(OBJ.mjOBJ_SITE, s, "site"), body_names[b], pose))
        for what, where in self.lost.items():  # one note per kind of loss, not one per joint
            self.note(where[0][1], f"joint damping kept, but {what} of joints {', '.join(r for r, _ in where)} "
                      "not modelled (handpipe's dynamics have no rotor inertia or joint dry friction)")
        self.body_names, self.anchor = body_names, anchor
        couplings = self._equalities(joint_names)
        tendons, actuators, tendon_couplings = self._tendons(joint_names)
        self._springs_that_push()
        if self.idle_fixed:
            self.note(self.idle_fixed[0][1], f"{len(self.idle_fixed)} fixed tendons that no actuator drives and that have no spring left out "
                      f"(their length ranges only limit joints): {', '.join(r for r, _ in self.idle_fixed)}")
        self._joint_actuators(joint_names)
        excludes = tuple((handpipe_name(e.bodyname1), handpipe_name(e.bodyname2)) for e in self.spec.excludes)
        if self.issues:
            raise ConfigError(self.issues)
        tree = KinematicTree(root="world", links=tuple(links), joints=tuple(joints), sites=tuple(sites), name=handpipe_name(self.spec.modelname or "hand"))
        places = {}
        for (kind, raw), place in self.places.by.items():
            places[(kind, handpipe_name(raw))] = place
        return ImportedModel(
            tree=tree, format="mjcf", source=self.path, files=tuple(dict.fromkeys(self.files)), places=places,
            couplings=couplings + tendon_couplings, joints=props, tendons=tendons, actuators=actuators,
            excludes=excludes, notes=tuple(self.notes),
        )

    def _unique(self, names: list[str], kind: str, obj: int) -> None:
        seen: dict[str, int] = {}
        for i, n in enumerate(names):
            if n in seen and i:
                a, b = self.raw(obj, seen[n]), self.raw(obj, i)
                self.refuse(self.where(kind, b), f"{kind}s {a!r} and {b!r} both become {n!r} as handpipe names; rename one")
            seen.setdefault(n, i)
        renamed = [f"{self.raw(obj, i)} -> {n}" for i, n in enumerate(names) if i and self.raw(obj, i) and self.raw(obj, i) != n]
        if renamed:
            self.note(None, f"{len(renamed)} {kind} names made handpipe names (lower case, '_' for other characters), e.g. {', '.join(renamed[:3])}")

    # ------------------------------------------------------------------ links
    def _link(self, b: int, name: str, anchor: np.ndarray) -> Link:
        m = self.m
        back = _shift(-anchor)
        inertial = None
        if m.body_mass[b] > 0:
            T = back @ _pose(m.body_ipos[b], m.body_iquat[b])
            R = T[:3, :3]
            inertial = Inertial(float(m.body_mass[b]), T[:3, 3].copy(), R @ np.diag(m.body_inertia[b]) @ R.T)
        geoms = []
        for g in range(int(m.body_geomadr[b]), int(m.body_geomadr[b]) + int(m.body_geomnum[b])):
            geom = self._geom(g, back)
            if geom is not None:
                geoms.append(geom)
        return Link(name, inertial, tuple(geoms))

    def _geom(self, g: int, back: np.ndarray) -> Optional[Geom]:
        m, OBJ = self.m, self.mj.mjtObj
        raw = self.raw(OBJ.mjOBJ_GEOM, g)
        kind = _GEOMS.get(int(m.geom_type[g]))
        if kind is None:
            self.note(self.where("geom", raw), f"geom {raw or g} of type {int(m.geom_type[g])} (plane, ellipsoid, hfield, sdf) left out")
            return None
        pose = back @ _pose(m.geom_pos[g], m.geom_quat[g])
        size = m.geom_size[g]
        collides = bool(m.geom_contype[g] or m.geom_conaffinity[g])
        rgba = tuple(float(c) for c in m.geom_rgba[g])
        name = handpipe_name(raw) if raw else None
        if kind == "box":
            return Geom("box", pose, tuple(2.0 * float(s) for s in size), collision=collides, name=name, rgba=rgba)  # type: ignore[arg-type]
        if kind == "sphere":
            return Geom("sphere", pose, (float(size[0]),), collision=collides, name=name, rgba=rgba)  # type: ignore[arg-type]
        if kind in ("cylinder", "capsule"):
            return Geom(kind, pose, (float(size[0]), 2.0 * float(size[1])), collision=collides, name=name, rgba=rgba)  # type: ignore[arg-type]
        # A mesh: MuJoCo moved the vertices to their centre of mass and principal axes and put
        # the inverse into the geom's pose; undo it to use the file as it is, with its scale.
        k = int(m.geom_dataid[g])
        mesh = self.spec.meshes[k]
        meshdir = Path(self.spec.meshdir) if self.spec.meshdir else Path()
        file = (self.path.parent / meshdir / mesh.file).resolve()
        self.files.append(file)
        pose = pose @ np.linalg.inv(_pose(m.mesh_pos[k], m.mesh_quat[k]))
        return Geom("mesh", pose, mesh=str(file), scale=tuple(float(s) for s in m.mesh_scale[k]), collision=collides, name=name, rgba=rgba)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ joints
    def _joint(self, j: int, name: str, parent: str, child: str, origin: np.ndarray, props: dict[str, JointProps]) -> Joint:
        m = self.m
        raw = self.raw(self.mj.mjtObj.mjOBJ_JOINT, j)
        here = self.where("joint", raw)
        jtype = int(m.jnt_type[j])
        kind = {3: "revolute", 2: "prismatic"}.get(jtype)
        if kind is None:
            self.refuse(here, f"joint {raw!r} is a {'free' if jtype == 0 else 'ball'} joint; handpipe hands have hinge and slide joints")
            kind = "revolute"
        dof = int(m.jnt_dofadr[j])
        if m.jnt_limited[j]:
            limits = (float(m.jnt_range[j][0]), float(m.jnt_range[j][1]))
        else:
            limits = (-np.pi, np.pi) if kind == "revolute" else (-1.0, 1.0)
            self.note(here, f"joint {raw!r} has no range; given {limits[0]:.4g}..{limits[1]:.4g} {'rad' if kind == 'revolute' else 'm'}")
        damping = float(m.dof_damping[dof])
        stiffness = float(m.jnt_stiffness[j])
        rest = float(m.qpos_spring[int(m.jnt_qposadr[j])])
        if stiffness > 0 or damping > 0:
            props[name] = JointProps(stiffness=stiffness, rest=rest, damping=damping)
        lost = [f"{what} {float(v):g}" for what, v in (("armature", m.dof_armature[dof]), ("frictionloss", m.dof_frictionloss[dof])) if v > 0]
        if lost:
            self.lost.setdefault(" and ".join(lost), []).append((raw, here))
        axis = np.asarray(m.jnt_axis[j], float)
        return Joint(name, kind, parent, child, origin, axis / np.linalg.norm(axis), limits, damping)  # type: ignore[arg-type]

    def _equalities(self, joint_names: list[str]) -> tuple[Coupling, ...]:
        m = self.m
        out = []
        unnamed = self.places.unnamed.get("equality", [])
        for e in range(m.neq):
            here = unnamed[e] if e < len(unnamed) else None
            if int(m.eq_type[e]) != 2:  # mjEQ_JOINT
                self.refuse(here, "only joint equalities (couplings) can be imported; connect/weld/tendon/flex equalities cannot")
                continue
            a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
            c = np.asarray(m.eq_data[e][:5], float)
            if b < 0:
                self.refuse(here, "a joint equality with one joint fixes it at a constant; give the joint a narrow range instead")
                continue
            if np.any(np.abs(c[2:]) > 0):
                self.refuse(here, f"joint equality polycoef {c.tolist()} is not linear; handpipe couplings are q1 = offset + ratio q2")
                continue
            # MuJoCo: q1 - ref1 = c0 + c1 (q2 - ref2); refs are 0 for hinges (qpos0).
            ref1, ref2 = float(m.qpos0[int(m.jnt_qposadr[a])]), float(m.qpos0[int(m.jnt_qposadr[b])])
            offset = float(c[0] + ref1 - c[1] * ref2)
            out.append(Coupling(joint=joint_names[a], follows=joint_names[b], ratio=float(c[1]), offset=offset))
        return tuple(out)

    # ------------------------------------------------------------------ tendons and actuators
    def _tendons(self, joint_names: list[str]) -> tuple[tuple[Tendon, ...], dict[str, Actuator], tuple[Coupling, ...]]:
        m, OBJ = self.m, self.mj.mjtObj
        by_tendon: dict[int, list[int]] = {}
        for a in range(m.nu):
            if int(m.actuator_trntype[a]) == 3:  # mjTRN_TENDON
                by_tendon.setdefault(int(m.actuator_trnid[a][0]), []).append(a)
        tendons: list[Tendon] = []
        actuators: dict[str, Actuator] = {}
        couplings: list[Coupling] = []
        for t in range(m.ntendon):
            raw = self.raw(OBJ.mjOBJ_TENDON, t)
            here = self.where("tendon", raw)
            name = self.name(OBJ.mjOBJ_TENDON, t, "tendon")
            adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
            types = [int(x) for x in m.wrap_type[adr : adr + num]]
            acts = by_tendon.get(t, [])
            if len(acts) > 1:
                self.refuse(here, f"tendon {raw!r} is driven by {len(acts)} actuators; handpipe tendons have one")
                continue
            if types and all(x == 1 for x in types):  # mjWRAP_JOINT: a fixed tendon
                tendon = self._fixed(t, raw, name, here, joint_names, adr, num, bool(acts), couplings)
            else:
                tendon = self._spatial(t, raw, name, here, adr, num, types, bool(acts))
            if tendon is None:
                continue
            if acts:
                tendon, act = self._tendon_actuator(acts[0], tendon, t)
                if act is not None:
                    actuators[tendon.actuator or tendon.name] = act
            else:  # a spring no actuator drives: an actuator of its own that no motor pulls
                actuators[tendon.name] = Actuator(passive=True)
            tendons.append(tendon)
        return tuple(tendons), actuators, tuple(couplings)

    def _elastic(self, t: int, raw: str, here: Optional[XmlPlace]) -> dict[str, Any]:
        """Stiffness, rest length and damping of tendon ``t`` as Tendon fields."""
        m = self.m
        out: dict[str, Any] = {"damping": float(m.tendon_damping[t])}
        k = float(m.tendon_stiffness[t])
        if k > 0:
            lo, hi = (float(x) for x in m.tendon_lengthspring[t])
            out["stiffness"], out["rest_length"] = k, hi
            if hi > lo:
                self.note(here, f"tendon {raw!r}: spring dead band {lo:g}..{hi:g} m; handpipe's tendon pulls beyond {hi:g} and is slack below")
            else:
                out["pushes"] = True  # MuJoCo's spring pushes below its spring length, as pushes: true does
        if m.tendon_frictionloss[t] > 0:
            self.note(here, f"tendon {raw!r}: frictionloss {float(m.tendon_frictionloss[t]):g} N not imported (give 'friction' on its eyelets or a sheath)")
        return out

    def _fixed(
        self, t: int, raw: str, name: str, here: Optional[XmlPlace], joint_names: list[str], adr: int, num: int,
        driven: bool, couplings: list[Coupling],
    ) -> Optional[Tendon]:
        from handpipe.config.tendon import Pulley

        m = self.m
        ids = [int(x) for x in m.wrap_objid[adr : adr + num]]
        coef = [float(x) for x in m.wrap_prm[adr : adr + num]]
        lo, hi = (float(x) for x in m.tendon_range[t])
        if not driven and num == 2 and m.tendon_limited[t] and m.tendon_stiffness[t] == 0:
            # sum c_i q_i held in a narrow band around 0: a coupling q_0 = -(c_1 / c_0) q_1.
            span = max(abs(c) for c in coef) * np.pi
            if hi - lo < 0.1 * span and lo <= 0 <= hi:
                couplings.append(Coupling(joint=joint_names[ids[0]], follows=joint_names[ids[1]], ratio=-coef[1] / coef[0], offset=0.0))
                self.note(here, f"fixed tendon {raw!r} (length range {lo:g}..{hi:g}: slack {np.degrees((hi - lo) / 2 / abs(coef[0])):.3g} deg) imported as the exact coupling "
                                f"{joint_names[ids[0]]} = {-coef[1] / coef[0]:.6g} {joint_names[ids[1]]}")
                return None
        if not driven and m.tendon_stiffness[t] == 0:
            self.idle_fixed.append((raw, here))
            return None
        pulleys = tuple(
            Pulley(joint=joint_names[j], radius=abs(c), side="flexor" if c < 0 else "extensor") for j, c in zip(ids, coef)
        )
        # MuJoCo: l = sum c_j q_j; handpipe: l = free_length - sum(+-r_j q_j), so +-r_j = -c_j: the same law.
        fields = self._elastic(t, raw, here)
        free = 0.1
        if "rest_length" in fields:
            fields["rest_length"] = fields["rest_length"] + free
        return Tendon(name=name, pulleys=pulleys, free_length=free, **fields)

    def _spatial(
        self, t: int, raw: str, name: str, here: Optional[XmlPlace], adr: int, num: int, types: list[int], driven: bool
    ) -> Optional[Tendon]:
        m, OBJ = self.m, self.mj.mjtObj
        path: list[ViaPoint] = []
        for k in range(num):
            kind, obj = types[k], int(m.wrap_objid[adr + k])
            if kind == 3:  # mjWRAP_SITE
                b = int(m.site_bodyid[obj])
                xyz = m.site_pos[obj] - self.anchor[b]  # site_quat is irrelevant for a point
                path.append(ViaPoint(link=self._body(b), xyz=tuple(float(v) for v in xyz)))  # type: ignore[arg-type]
            elif kind in (4, 5):  # mjWRAP_SPHERE, mjWRAP_CYLINDER
                b = int(m.geom_bodyid[obj])
                centre = m.geom_pos[obj] - self.anchor[b]
                R = _quat_matrix(m.geom_quat[obj])
                side_id = int(m.wrap_prm[adr + k])
                side = None
                if side_id >= 0:
                    if int(m.site_bodyid[side_id]) != b:
                        self.refuse(here, f"tendon {raw!r}: side site {self.raw(OBJ.mjOBJ_SITE, side_id)!r} is on another body than its wrap geom")
                        return None
                    side = tuple(float(v) for v in m.site_pos[side_id] - self.anchor[b])
                path.append(ViaPoint(
                    link=self._body(b), xyz=tuple(float(v) for v in centre), wrap="cylinder" if kind == 5 else "sphere",  # type: ignore[arg-type]
                    radius=float(m.geom_size[obj][0]), axis=tuple(float(v) for v in R[:, 2]) if kind == 5 else None,  # type: ignore[arg-type]
                    side=side,  # type: ignore[arg-type]
                ))
            else:
                what = {2: "a pulley (a branching tendon)", 1: "a joint"}.get(kind, f"wrap type {kind}")
                self.refuse(here, f"tendon {raw!r}: element {k + 1} is {what}; handpipe spatial tendons go through sites and around wrap geoms")
                return None
        if not driven and m.tendon_stiffness[t] == 0 and not m.tendon_limited[t]:
            self.note(here, f"tendon {raw!r}: no actuator, spring or length limit, so it exerts no force in MuJoCo "
                      "(it only measures a length); left out (handpipe's inextensible tendons hold their rest length)")
            return None
        extra: dict[str, Any] = {}
        if m.tendon_limited[t] and m.tendon_stiffness[t] == 0 and not driven:
            extra["rest_length"] = float(m.tendon_range[t][1])  # an inextensible tendon: its longest length
        try:
            return Tendon(name=name, path=tuple(path), **self._elastic(t, raw, here), **extra)
        except ValueError as e:
            self.refuse(here, f"tendon {raw!r}: {e}")
            return None

    def _body(self, b: int) -> str:
        return self.body_names[b]

    def _tendon_actuator(self, a: int, tendon: Tendon, t: int) -> tuple[Tendon, Optional[Actuator]]:
        """A MuJoCo actuator on a tendon as a handpipe actuator pulling it.

        ``position`` (kp, ctrlrange [l_min, l_max]): MuJoCo pulls with ``kp (l - ctrl)`` (and pushes
        when l < ctrl, which a tendon cannot). In handpipe the tendon becomes elastic with stiffness
        kp and rest length l_max at zero pull-in, the pull-in u = l_max - ctrl (0..l_max - l_min):
        the same force wherever MuJoCo's pulls. ``motor`` (a force): an inextensible tendon whose
        actuator limits the force to the actuator's force range.
        """
        m, OBJ = self.m, self.mj.mjtObj
        raw = self.raw(OBJ.mjOBJ_ACTUATOR, a)
        here = self.where("actuator", raw)
        name = self.name(OBJ.mjOBJ_ACTUATOR, a, "actuator")
        gain, bias = m.actuator_gainprm[a], m.actuator_biasprm[a]
        gear = float(m.actuator_gear[a][0])
        if gear != 1.0:
            self.note(here, f"actuator {raw!r}: gear {gear:g} taken as the tendon's gain")
        fmax = None
        if m.actuator_forcelimited[a]:
            fmax = float(max(abs(m.actuator_forcerange[a][0]), abs(m.actuator_forcerange[a][1])))
        kp = float(gain[0])
        is_position = abs(float(bias[1]) + kp) <= 1e-12 * max(kp, 1.0) and kp > 0 and float(bias[2]) <= 0
        if is_position:
            lo, hi = (float(x) for x in m.actuator_ctrlrange[a]) if m.actuator_ctrllimited[a] else (None, None)
            if lo is None or hi is None:
                self.refuse(here, f"actuator {raw!r}: a position actuator on a tendon needs a ctrlrange (the lengths it commands)")
                return tendon, None
            if tendon.stiffness is not None:
                self.refuse(here, f"actuator {raw!r}: tendon {tendon.name!r} has a spring and a position actuator; handpipe has one elasticity per tendon")
                return tendon, None
            kv = -float(bias[2])
            if kv > 0:
                self.note(here, f"actuator {raw!r}: kv {kv:g} taken as the tendon's damping")
            tendon = tendon.model_copy(update={
                "actuator": name, "stiffness": kp, "rest_length": hi, "damping": tendon.damping + kv, "gain": gear,
            })
            self.note(here, f"actuator {raw!r} (position, kp {kp:g} N/m, lengths {lo:g}..{hi:g} m) -> tendon {tendon.name!r} "
                            f"of stiffness {kp:g} N/m, rest length {hi:g} m, pull-in 0..{hi - lo:g} m")
            return tendon, Actuator(min_pull=0.0, max_pull=(hi - lo) / gear, max_force=fmax)
        if float(bias[1]) == 0 and float(bias[2]) == 0:
            tendon = tendon.model_copy(update={"actuator": name, "gain": gear})
            self.note(here, f"actuator {raw!r} (force) -> actuator {name!r} pulling inextensible tendon {tendon.name!r}; use it force-controlled")
            return tendon, Actuator(max_force=fmax)
        self.refuse(here, f"actuator {raw!r}: gain {list(gain[:3])} / bias {list(bias[:3])} is neither a position nor a motor actuator")
        return tendon, None

    def _springs_that_push(self, samples: int = 256) -> None:
        """Note every spring tendon that is shorter than its spring length somewhere in the joint
        ranges: it pushes there (imported as a push-pull element, ``pushes: true``), unlike a
        tendon proper (postures sampled uniformly within the joint ranges, MuJoCo's own lengths)."""
        mj, m = self.mj, self.m
        springs = [t for t in range(m.ntendon) if m.tendon_stiffness[t] > 0]
        if not springs:
            return
        d = mj.MjData(m)
        rng = np.random.default_rng(0)
        shorter = np.zeros(len(springs), dtype=int)
        least = np.full(len(springs), np.inf)
        lo = np.array([m.tendon_lengthspring[t][0] for t in springs])
        for _ in range(samples):
            d.qpos[:] = m.qpos0
            for j in range(m.njnt):
                if int(m.jnt_type[j]) in (2, 3) and m.jnt_limited[j]:
                    d.qpos[m.jnt_qposadr[j]] = rng.uniform(*m.jnt_range[j])
            mj.mj_kinematics(m, d)
            mj.mj_comPos(m, d)
            mj.mj_tendon(m, d)
            L = d.ten_length[springs]
            shorter += L < lo
            least = np.minimum(least, L)
        for k, t in enumerate(springs):
            if shorter[k]:
                raw = self.raw(self.mj.mjtObj.mjOBJ_TENDON, t)
                self.note(self.where("tendon", raw), f"spring tendon {raw!r} is shorter than its spring length {lo[k]:g} m in "
                          f"{100 * shorter[k] / samples:.0f} % of postures (down to {least[k]:g} m), where it pushes: imported "
                          "as a push-pull spring element (pushes: true), not a tendon that only pulls")

    def _joint_actuators(self, joint_names: list[str]) -> None:
        m, OBJ = self.m, self.mj.mjtObj
        on_joints = [a for a in range(m.nu) if int(m.actuator_trntype[a]) == 0]
        if on_joints:
            raws = [self.raw(OBJ.mjOBJ_ACTUATOR, a) for a in on_joints]
            joints = [joint_names[int(m.actuator_trnid[a][0])] for a in on_joints]
            self.note(self.where("actuator", raws[0]), f"{len(raws)} actuators drive joints directly ({', '.join(f'{r} on {j}' for r, j in zip(raws, joints))}): "
                      "left out; handpipe drives joints in an experiment's joint mode (or add a tendon for a joint)")
        others = [a for a in range(m.nu) if int(m.actuator_trntype[a]) not in (0, 3)]
        for a in others:
            raw = self.raw(OBJ.mjOBJ_ACTUATOR, a)
            self.refuse(self.where("actuator", raw), f"actuator {raw!r} acts on a site or body; handpipe actuators pull tendons")
