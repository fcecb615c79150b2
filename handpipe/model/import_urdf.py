"""Read a URDF hand model into handpipe's :class:`~handpipe.model.tree.KinematicTree`.

Kept as written (SI, URDF conventions): every link and joint by its name; a link's
``<inertial>`` (mass, COM, the full inertia tensor with its off-diagonals, turned by the
inertial origin's rpy into the link axes); every ``<visual>`` and ``<collision>`` shape
(box, sphere, cylinder, capsule, mesh with its ``scale``; a visual's material colour as
``rgba``); joint origins, axes (normalised; URDF's default 1 0 0), limits, effort,
velocity and ``<dynamics damping>``; ``<mimic>`` as a :class:`~handpipe.config.tendon.Coupling`
and on :attr:`Joint.mimic`. Mesh files are named by absolute path: ``filename`` is relative
to the URDF's folder; ``package://pkg/rest`` is looked up as ``pkg/rest`` or ``rest`` in the
URDF's folder, or ``rest`` in a folder named ``pkg`` above it.

Computed, with a warning at the link's line: the inertia of a link without ``<inertial>``
(or with mass 0), from its collision shapes (else its visual ones) at ``density``: primitives
analytically, meshes by trimesh (the mesh's volume, or its convex hull when it is not
closed), several shapes summed (overlaps count twice). Never PyBullet's 1 kg default.

Warned about (:class:`~handpipe.model.imported.ImportNote`): a continuous joint, which
becomes a revolute joint limited to [-pi, pi]; joint friction, ``<calibration>``,
``<safety_controller>``, textures and elements handpipe has no place for
(``<transmission>``, ``<gazebo>``, ...), which are left out.

Refused (one :class:`~handpipe.errors.ConfigError` holding every problem, each at its
file:line): floating and planar joints, unknown joint types, a mesh file that does not
exist or that trimesh cannot read, unreadable numbers, joints naming unknown links, a link
with two parents, more than one root link (a link that is no joint's child), a revolute or
prismatic joint without ``<limit>``, a ``<mimic>`` of an unknown joint.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from handpipe.config.tendon import Coupling
from handpipe.errors import BuildError, ConfigError, Issue
from handpipe.model.dh_tree import tip_inertial
from handpipe.model.geometry import Inertial, box_inertial, inertial
from handpipe.model.imported import ImportedModel, ImportNote, XmlPlace, element_lines, xml_issue
from handpipe.model.kinematics import pose_matrix
from handpipe.model.tree import Geom, GeomKind, Joint, KinematicTree, Link

if TYPE_CHECKING:
    import trimesh

_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
_LEFT_OUT = {
    "robot": {"link", "joint", "material"},
    "link": {"inertial", "visual", "collision"},
    "joint": {"origin", "parent", "child", "axis", "limit", "dynamics", "mimic"},
}


@dataclass
class _Reader:
    """One pass over a URDF: the element lines and what was found wrong or changed."""

    path: Path
    lines: dict[int, int]
    issues: list[Issue] = field(default_factory=list)
    notes: list[ImportNote] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    meshes: dict[Path, Optional["trimesh.Trimesh"]] = field(default_factory=dict)

    def at(self, el: ET.Element) -> XmlPlace:
        return XmlPlace(self.path, self.lines.get(id(el), 1))

    def refuse(self, el: ET.Element, message: str) -> None:
        self.issues.append(xml_issue(self.at(el), message, self.path))

    def note(self, el: ET.Element, message: str) -> None:
        self.notes.append(ImportNote(self.at(el), message))

    def floats(self, el: Optional[ET.Element], attr: str, default: Sequence[float]) -> tuple[float, ...]:
        """``len(default)`` numbers of attribute ``attr`` (``default`` when absent or wrong)."""
        text = el.get(attr) if el is not None else None
        if el is None or text is None:
            return tuple(default)
        try:
            values = tuple(float(v) for v in text.split())
        except ValueError:
            values = ()
        if len(values) != len(default) or not all(math.isfinite(v) for v in values):
            n = len(default)
            self.refuse(el, f"<{el.tag} {attr}={text!r}>: expected {n} finite number{'s' if n > 1 else ''}")
            return tuple(default)
        return values

    def number(self, el: Optional[ET.Element], attr: str, default: float) -> float:
        return self.floats(el, attr, (default,))[0]

    def origin(self, el: ET.Element) -> np.ndarray:
        o = el.find("origin")
        return pose_matrix(self.floats(o, "xyz", (0.0, 0.0, 0.0)), self.floats(o, "rpy", (0.0, 0.0, 0.0)))


def import_urdf(path: Path, density: float = 1200.0) -> ImportedModel:
    """Read the URDF at ``path``; links without ``<inertial>`` get inertias at ``density`` [kg/m^3].

    A link without ``<inertial>`` and without any shape (a pure frame, e.g. a fingertip or a
    mount point) gets the tiny tip inertia of :func:`handpipe.model.dh_tree.tip_inertial`:
    nothing is approximated there, so it has no warning of its own; one summary note lists
    these links.

    Raises:
        ConfigError: every refusal of the module docstring, one issue each, at file:line.
    """
    if not (math.isfinite(density) and density > 0):
        raise ValueError(f"density must be a positive number of kg/m^3, not {density}")
    path = Path(path).absolute()
    try:
        root_el = ET.parse(path).getroot()
        lines = {id(e): line for e, (_, _, line) in zip(root_el.iter(), element_lines(path))}
    except ET.ParseError as e:
        raise ConfigError([Issue(("model",), f"not well-formed XML: {e}", file=path, line=e.position[0])]) from e
    except OSError as e:
        raise ConfigError([Issue(("model",), f"cannot read the URDF: {e}", file=path)]) from e
    r = _Reader(path, lines, files=[path])
    if root_el.tag != "robot":
        r.refuse(root_el, f"the root element is <{root_el.tag}>, a URDF's is <robot>")
        raise ConfigError(r.issues)
    materials = _materials(root_el, r)
    _notes_left_out(root_el, r)

    links: dict[str, Link] = {}
    places: dict[tuple[str, str], XmlPlace] = {}
    link_els: dict[str, ET.Element] = {}
    frames: list[str] = []
    for el in root_el.findall("link"):
        name = el.get("name")
        if not name:
            r.refuse(el, "<link> without a name: give it name=\"...\"")
            continue
        if name in link_els:
            r.refuse(el, f"a second link called {name!r} (the first is at line {r.at(link_els[name]).line}): rename one")
            continue
        link_els[name] = el
        places[("link", name)] = r.at(el)
        links[name] = _link(el, name, r, materials, density, frames)
    if frames:
        r.notes.append(ImportNote(r.at(root_el), f"links without <inertial> and without shapes (pure frames) get the tiny "
                                  f"tip inertia ({tip_inertial().mass:g} kg): {', '.join(frames)}"))

    joints: list[Joint] = []
    couplings: list[Coupling] = []
    parent_of: dict[str, str] = {}
    joint_els: dict[str, ET.Element] = {}
    for el in root_el.findall("joint"):
        name = el.get("name")
        if not name:
            r.refuse(el, "<joint> without a name: give it name=\"...\"")
            continue
        if name in joint_els:
            r.refuse(el, f"a second joint called {name!r} (the first is at line {r.at(joint_els[name]).line}): rename one")
            continue
        joint_els[name] = el
        places[("joint", name)] = r.at(el)
        parent, child = _end(el, "parent"), _end(el, "child")
        for role, link in (("parent", parent), ("child", child)):
            if link not in link_els:
                r.refuse(el, f"joint {name!r}: {role} link {link!r} is not a <link> of the file" if link
                         else f"joint {name!r} has no <{role} link=\"...\"/>")
        if child in parent_of:
            r.refuse(el, f"joint {name!r}: link {child!r} is already the child of joint {parent_of[child]!r}; a link has one parent")
        elif child:
            parent_of[child] = name
        j = _joint(el, name, parent, child, r)
        if j is not None:
            joints.append(j)
            if j.mimic is not None:
                # model_construct: the file's joint names are kept as they are (URDF names may hold
                # dots or capitals, which a config Name may not); bounds are checked on resolve.
                couplings.append(Coupling.model_construct(joint=j.name, follows=j.mimic[0], ratio=j.mimic[1], offset=j.mimic[2]))
    movable = {j.name for j in joints if j.type != "fixed"}
    for j in joints:
        if j.mimic is not None and j.mimic[0] not in movable:
            r.refuse(joint_els[j.name], f"joint {j.name!r}: <mimic joint={j.mimic[0]!r}> is not a revolute, continuous "
                     "or prismatic joint of the file")

    roots = [n for n in link_els if n not in parent_of]
    if not roots and link_els:
        r.refuse(root_el, "every link is a joint's child (the joints form a loop): a URDF is a tree from one root link")
    elif not link_els:
        r.refuse(root_el, "the URDF has no <link>")
    for extra in roots[1:]:
        r.refuse(link_els[extra], f"link {extra!r} is a second root (no joint's child; the first root is {roots[0]!r}): "
                 "connect it to the tree with a joint, or remove it")
    if r.issues:
        raise ConfigError(r.issues)

    ordered = _tree_order(roots[0], joints)
    if len(ordered) < len(joints):
        lost = sorted(set(link_els) - {roots[0]} - {j.child for j in ordered})
        raise ConfigError([xml_issue(r.at(link_els[n]), f"link {n!r} is not reachable from the root {roots[0]!r} "
                                     "(its joints form a loop)", path) for n in lost])
    tree = KinematicTree(root=roots[0], links=tuple(links[n] for n in (roots[0], *(j.child for j in ordered))),
                         joints=tuple(ordered), name=root_el.get("name") or "hand")
    return ImportedModel(tree=tree, format="urdf", source=path, files=tuple(dict.fromkeys(r.files)), places=places,
                         couplings=tuple(couplings), notes=tuple(r.notes))


def _notes_left_out(robot: ET.Element, r: _Reader) -> None:
    """A note for every element handpipe does not represent (named in the module docstring)."""
    for el in robot:
        if el.tag not in _LEFT_OUT["robot"]:
            r.note(el, f"<{el.tag}> is left out: handpipe has no place for it")
        elif el.tag in ("link", "joint"):
            for sub in el:
                if sub.tag not in _LEFT_OUT[el.tag]:
                    r.note(sub, f"{el.tag} {el.get('name')!r}: <{sub.tag}> is left out: handpipe has no place for it")


def _materials(robot: ET.Element, r: _Reader) -> dict[str, Optional[tuple[float, float, float, float]]]:
    """The robot's named materials: name -> rgba (None without a colour)."""
    out: dict[str, Optional[tuple[float, float, float, float]]] = {}
    for el in robot.findall("material"):
        out[el.get("name", "")] = _rgba(el, r)
    return out


def _rgba(material: ET.Element, r: _Reader) -> Optional[tuple[float, float, float, float]]:
    texture = material.find("texture")
    if texture is not None:
        r.note(texture, "the texture is left out (handpipe keeps a material's colour only)")
    color = material.find("color")
    if color is None:
        return None
    c = r.floats(color, "rgba", (0.5, 0.5, 0.5, 1.0))
    return (c[0], c[1], c[2], c[3])


def _link(el: ET.Element, name: str, r: _Reader, materials: dict[str, Optional[tuple[float, float, float, float]]],
          density: float, frames: list[str]) -> Link:
    geoms: list[Geom] = []
    for role in ("visual", "collision"):
        for g_el in el.findall(role):
            g = _geom(g_el, role == "visual", r, materials)
            if g is not None:
                geoms.append(g)
    inert = el.find("inertial")
    value = _inertial(inert, name, r) if inert is not None else None
    if value is not None and value.mass > 0:
        return Link(name, value, tuple(geoms))
    if not geoms:
        if inert is None:
            frames.append(name)
        else:
            r.note(el, f"link {name!r} has mass 0 and no shapes: it gets the tiny tip inertia ({tip_inertial().mass:g} kg)")
        return Link(name, tip_inertial(), tuple(geoms))
    shapes = [g for g in geoms if g.collision] or geoms
    try:
        parts = [_shape_inertial(g, r.meshes.get(Path(g.mesh)) if g.mesh else None, density) for g in shapes]
    except BuildError as e:
        r.refuse(el, f"link {name!r} has no <inertial> and its shapes give none ({e}): give it an <inertial>")
        return Link(name, tip_inertial(), tuple(geoms))
    if any(p is None for p in parts):  # a mesh that could not be read, refused at its line
        return Link(name, tip_inertial(), tuple(geoms))
    total = _combine([p for p in parts if p is not None])
    which = "collision" if shapes[0].collision else "visual"
    kinds = ", ".join(g.kind for g in shapes)
    why = "no <inertial>" if inert is None else "an <inertial> of mass 0"
    r.note(el, f"link {name!r} has {why}: its mass {total.mass:.6g} kg and inertia are computed from its {which} "
           f"shapes ({kinds}) at density {density:g} kg/m^3 (not PyBullet's 1 kg default); give an <inertial> to "
           "use measured values")
    return Link(name, total, tuple(geoms))


def _inertial(el: ET.Element, link: str, r: _Reader) -> Optional[Inertial]:
    mass_el, tensor = el.find("mass"), el.find("inertia")
    if mass_el is None:
        r.refuse(el, f"link {link!r}: <inertial> without <mass value=\"...\"/>")
        return None
    mass = r.number(mass_el, "value", 0.0)
    if mass < 0:
        r.refuse(mass_el, f"link {link!r}: mass {mass} kg is negative")
        return None
    ixx, ixy, ixz, iyy, iyz, izz = (r.number(tensor, a, 0.0) for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
    about_com = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    # A non-physical inertia (A + B < C) is checked, and refused or balanced, by the import of the hand
    # (handpipe.model.import_hand), for URDF and MJCF alike.
    T = r.origin(el)
    R = T[:3, :3]
    return Inertial(mass=mass, com=T[:3, 3].copy(), inertia=R @ about_com @ R.T)


def _geom(el: ET.Element, visual: bool, r: _Reader,
          materials: dict[str, Optional[tuple[float, float, float, float]]]) -> Optional[Geom]:
    pose = r.origin(el)
    geometry = el.find("geometry")
    shape = geometry[0] if geometry is not None and len(geometry) else None
    if shape is None:
        r.refuse(el, f"<{el.tag}> without a shape: give it <geometry> with a box, sphere, cylinder or mesh")
        return None
    rgba = None
    mat = el.find("material") if visual else None
    if mat is not None:
        rgba = _rgba(mat, r) if mat.find("color") is not None or mat.find("texture") is not None else None
        rgba = rgba if rgba is not None else materials.get(mat.get("name", ""))
    kind: GeomKind
    mesh: Optional[str] = None
    scale = (1.0, 1.0, 1.0)
    if shape.tag == "box":
        kind, size = "box", r.floats(shape, "size", (0.0, 0.0, 0.0))
    elif shape.tag == "sphere":
        kind, size = "sphere", (r.number(shape, "radius", 0.0),)
    elif shape.tag in ("cylinder", "capsule"):
        kind = "cylinder" if shape.tag == "cylinder" else "capsule"
        size = (r.number(shape, "radius", 0.0), r.number(shape, "length", 0.0))
    elif shape.tag == "mesh":
        kind, size = "mesh", ()
        s = r.floats(shape, "scale", (1.0, 1.0, 1.0))
        scale = (s[0], s[1], s[2])
        file = _mesh_file(shape, r)
        if file is None:
            return None
        mesh = str(file)
    else:
        r.refuse(shape, f"unknown shape <{shape.tag}>: URDF's are box, sphere, cylinder and mesh")
        return None
    if kind != "mesh" and not all(v > 0 for v in size):
        r.refuse(shape, f"<{shape.tag}> needs positive sizes, not {size}")
        return None
    return Geom(kind, pose, size, mesh=mesh, scale=scale, visual=visual, collision=not visual, name=el.get("name"), rgba=rgba)


def _mesh_file(shape: ET.Element, r: _Reader) -> Optional[Path]:
    """The absolute path of a ``<mesh filename>``, its mesh read (cached); None (refused) when missing or unreadable."""
    name = shape.get("filename", "")
    folder = r.path.parent
    if name.startswith("package://"):
        pkg, _, rest = name[len("package://"):].partition("/")
        tried = [folder / pkg / rest, folder / rest] + [a / rest for a in folder.parents if a.name == pkg]
    else:
        tried = [folder / (name[len("file://"):] if name.startswith("file://") else name)]
    found = next((p for p in tried if p.is_file()), None)
    if not name or found is None:
        looked = " or ".join(str(p) for p in tried)
        r.refuse(shape, f"mesh file {name!r} not found (looked for {looked}): put the mesh there, or give its path "
                 "relative to the URDF's folder" if name else "<mesh> without filename=\"...\"")
        return None
    found = found.absolute()
    if found not in r.meshes:
        r.meshes[found] = _load_mesh(found, shape, r)
    if r.meshes[found] is None:
        return None
    r.files.append(found)
    if found.suffix.lower() == ".obj":
        r.files.extend(_mtl_files(found))
    return found


def _load_mesh(file: Path, shape: ET.Element, r: _Reader) -> Optional["trimesh.Trimesh"]:
    import trimesh

    try:
        mesh = trimesh.load_mesh(str(file))
    except Exception as e:  # trimesh raises a variety of parser errors
        mesh, why = None, f"{type(e).__name__}: {e}"
    else:
        why = "it holds no triangles"
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        r.refuse(shape, f"trimesh cannot read the mesh {file} ({why}): export it again as STL or OBJ")
        return None
    return mesh


def _mtl_files(obj: Path) -> list[Path]:
    """The material files an OBJ names (``mtllib``), and ``<stem>.mtl`` beside it, that exist."""
    names = [line.split(None, 1)[1].strip() for line in obj.read_text(errors="replace").splitlines()
             if line.startswith("mtllib ") and len(line.split(None, 1)) == 2]
    found = [obj.parent / n for n in names] + [obj.with_suffix(".mtl")]
    return [p.absolute() for p in dict.fromkeys(found) if p.is_file()]


def _end(joint: ET.Element, role: str) -> str:
    """The link named by a joint's ``<parent>`` or ``<child>`` ("" when absent)."""
    end = joint.find(role)
    return end.get("link", "") if end is not None else ""


def _joint(el: ET.Element, name: str, parent: str, child: str, r: _Reader) -> Optional[Joint]:
    kind = el.get("type", "")
    if kind in ("floating", "planar"):
        r.refuse(el, f"joint {name!r} is {kind}: handpipe's hands are fixed at their root and move by revolute and "
                 "prismatic joints; make it fixed (the hand's mount goes in the hand config) or remove it")
        return None
    if kind not in _JOINT_TYPES:
        r.refuse(el, f"joint {name!r} has type {kind!r}: URDF's are {', '.join(_JOINT_TYPES)}, floating, planar")
        return None
    origin = r.origin(el)
    if kind == "fixed":
        return Joint(name, "fixed", parent, child, origin)
    axis_el = el.find("axis")
    axis = np.array(r.floats(axis_el, "xyz", (1.0, 0.0, 0.0)))
    norm = float(np.linalg.norm(axis))
    if norm == 0.0:
        r.refuse(axis_el if axis_el is not None else el, f"joint {name!r}: the axis is 0 0 0: give a direction")
        return None
    limit = el.find("limit")
    if limit is None and kind != "continuous":
        r.refuse(el, f"joint {name!r} ({kind}) has no <limit>: URDF requires <limit lower=\"...\" upper=\"...\" "
                 "effort=\"...\" velocity=\"...\"/> on revolute and prismatic joints")
        return None
    if kind == "continuous":
        r.note(el, f"joint {name!r} is continuous: handpipe makes it a revolute joint limited to [-pi, pi]")
        limits = (-math.pi, math.pi)
    else:
        limits = (r.number(limit, "lower", 0.0), r.number(limit, "upper", 0.0))
        if limits[0] > limits[1]:
            r.refuse(el, f"joint {name!r}: lower limit {limits[0]} is above upper limit {limits[1]}")
            return None
    dyn = el.find("dynamics")
    if dyn is not None and r.number(dyn, "friction", 0.0) != 0.0:
        r.note(dyn, f"joint {name!r}: the friction {dyn.get('friction')} is left out (handpipe models tendon friction)")
    mimic_el = el.find("mimic")
    mimic = None
    if mimic_el is not None:
        leader = mimic_el.get("joint", "")
        mimic = (leader, r.number(mimic_el, "multiplier", 1.0), r.number(mimic_el, "offset", 0.0))
    return Joint(name, "prismatic" if kind == "prismatic" else "revolute", parent, child, origin, axis=axis / norm,
                 limits=limits, damping=r.number(dyn, "damping", 0.0), effort=r.number(limit, "effort", 10.0),
                 velocity=r.number(limit, "velocity", 10.0), mimic=mimic)


def _tree_order(root: str, joints: list[Joint]) -> list[Joint]:
    """The joints depth first from ``root`` (children in file order): every parent before its children."""
    children: dict[str, list[Joint]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    out: list[Joint] = []
    stack = list(reversed(children.get(root, [])))
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(reversed(children.get(j.child, [])))
    return out


def _shape_inertial(g: Geom, mesh: Optional["trimesh.Trimesh"], density: float) -> Optional[Inertial]:
    """Mass properties of one solid shape in the link frame at ``density`` (None: its mesh is unreadable)."""
    if g.kind == "box":
        return box_inertial(density * float(np.prod(g.size)), g.size, g.pose)
    R = g.pose[:3, :3]
    if g.kind == "sphere":
        r = g.size[0]
        m = density * 4.0 / 3.0 * math.pi * r**3
        return Inertial(m, g.pose[:3, 3].copy(), np.eye(3) * 0.4 * m * r * r)
    if g.kind in ("cylinder", "capsule"):
        r, h = g.size
        mc = density * math.pi * r * r * h
        I = np.diag([mc * (3 * r * r + h * h) / 12, mc * (3 * r * r + h * h) / 12, mc * r * r / 2])
        m = mc
        if g.kind == "capsule":  # two hemispheres, each COM 3r/8 beyond its end of the cylinder
            mh = density * 2.0 / 3.0 * math.pi * r**3
            d = h / 2 + 3 * r / 8
            side = 2 * mh * (83.0 / 320.0 * r * r + d * d)
            I = I + np.diag([side, side, 2 * mh * 0.4 * r * r])
            m = mc + 2 * mh
        return Inertial(m, g.pose[:3, 3].copy(), R @ I @ R.T)
    if mesh is None:
        return None
    placed = mesh.copy()
    placed.apply_transform(g.pose @ np.diag([*g.scale, 1.0]))
    return inertial(placed, density)


def _combine(parts: list[Inertial]) -> Inertial:
    """One body of several (parallel-axis theorem): mass, COM and inertia about the COM."""
    m = sum(p.mass for p in parts)
    com = sum((p.mass * p.com for p in parts), np.zeros(3)) / m
    I = np.zeros((3, 3))
    for p in parts:
        d = p.com - com
        I += p.inertia + p.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return Inertial(float(m), com, I)
