"""The build stage: HandSpec -> a folder of artifacts.

``hand.urdf``, ``meshes/<link>.stl`` (visual) and ``meshes/<link>_collision.stl``
(convex), ``tendons.csv`` and ``tendons.json`` (the tendon table), ``hand.mjcf.xml``
(MuJoCo, native tendons; see :mod:`handpipe.compile.mjcf`), ``resolved.yaml`` (the config in SI with every default filled in),
``links.json`` (each link's meshes and inertia under a geometry hash, so that a later build can reuse them)
and ``build.json`` (input hash, versions, counts, DH tables, masses, the routing warnings of
:mod:`handpipe.model.routing_checks`). The
folder is assembled under a temporary name and swapped in whole, so a failed
build leaves the previous output (or nothing) behind.
"""

from __future__ import annotations

import hashlib
import json
import platform
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np
import yaml

from handpipe import __version__, atomic
from handpipe.compile.mjcf import mjcf_text
from handpipe.compile.tendon_table import CSV_NAME, JSON_NAME, structure_report, tendon_csv, tendon_json
from handpipe.compile.urdf import urdf_text
from handpipe.errors import BuildError
from handpipe.model.dh_tree import MESH_DIR, collision_mesh_path, dh_tree, link_meshes, visual_mesh
from handpipe.model.geometry import Inertial
from handpipe.model.resolve import FingerSpec, HandSpec, config_to_plain, resolved_config
from handpipe.model.routing_checks import routing_warnings

if TYPE_CHECKING:
    from handpipe.model.statics import FingerStructure
    from handpipe.model.tendons import TendonKinematics

URDF_NAME = "hand.urdf"
MJCF_NAME = "hand.mjcf.xml"
RESOLVED_NAME = "resolved.yaml"
BUILD_JSON = "build.json"
LINKS_JSON = "links.json"
#: Sections of the resolved hand config that do not shape a link's mesh or inertia.
NON_GEOMETRIC = ("postures", "joint_defaults", "joints", "couplings", "actuators", "tendons")


@dataclass(frozen=True)
class BuildArtifacts:
    """Where a build put its files, and what it counted."""

    out_dir: Path
    urdf: Path
    resolved: Path
    build_json: Path
    meshes: tuple[Path, ...]
    summary: dict
    meshes_reused: bool = False

    @property
    def mesh_dir(self) -> Path:
        return self.out_dir / MESH_DIR


@dataclass(frozen=True)
class LinkGeometry:
    """What the build records about one link's generated meshes and mass (``links.json``)."""

    visual: str  # mesh path relative to the build folder
    collision: str
    inertial: Inertial


def input_hash(hand: HandSpec) -> str:
    """SHA-256 over the resolved config and the bytes of every STL it uses."""
    h = hashlib.sha256(json.dumps(config_to_plain(resolved_config(hand)), sort_keys=True).encode())
    _add_style_files(h, hand)
    return h.hexdigest()


def _add_style_files(h: "hashlib._Hash", hand: HandSpec) -> None:
    """Feed the bytes of every STL the hand's styles use (an imported hand: every file its model
    read) into ``h``."""
    if hand.imported is not None:
        for path in hand.imported.model.files:
            h.update(str(path).encode())
            h.update(path.read_bytes())
    for name in sorted(hand.styles):
        for key, path in sorted(hand.styles[name].files.items()):
            h.update(f"{name}/{key}".encode())
            h.update(path.read_bytes())


def geometry_hash(hand: HandSpec) -> str:
    """SHA-256 over what the meshes and inertias are made from (tendons, springs and postures left out)."""
    doc = config_to_plain(resolved_config(hand))
    for key in NON_GEOMETRIC:
        doc.pop(key, None)
    h = hashlib.sha256(json.dumps(doc, sort_keys=True).encode())
    _add_style_files(h, hand)
    return h.hexdigest()


def links_json(geometry: dict[str, LinkGeometry], key: str) -> str:
    """``links.json``: each link's mesh files and inertia [kg, m, kg m^2], under its geometry hash."""
    links = {
        name: {"visual": g.visual, "collision": g.collision, "mass": g.inertial.mass,
               "com": [float(x) for x in g.inertial.com], "inertia": np.asarray(g.inertial.inertia, float).tolist()}
        for name, g in geometry.items()
    }
    return json.dumps({"geometry_sha256": key, "links": links}, indent=2) + "\n"


def reuse_links(previous: Path, key: str) -> "Optional[tuple[dict[str, LinkGeometry], dict[str, bytes], dict[str, float]]]":
    """The meshes and inertias of an earlier build with the same geometry hash, or None.

    None as well when that build is incomplete or a mesh file no longer matches
    the hash build.json recorded for it: a reused mesh is never one that changed.
    """
    try:
        doc = json.loads((previous / LINKS_JSON).read_text())
        recorded = json.loads((previous / BUILD_JSON).read_text())["files_sha256"]
    except (OSError, ValueError, KeyError):
        return None
    if doc.get("geometry_sha256") != key:
        return None
    geometry: dict[str, LinkGeometry] = {}
    files: dict[str, bytes] = {}
    masses: dict[str, float] = {}
    for name, e in doc["links"].items():
        for rel in (e["visual"], e["collision"]):
            try:
                data = (previous / rel).read_bytes()
            except OSError:
                return None
            if hashlib.sha256(data).hexdigest() != recorded.get(rel):
                return None
            files[rel] = data
        props = Inertial(mass=float(e["mass"]), com=np.asarray(e["com"], float), inertia=np.asarray(e["inertia"], float))
        geometry[name] = LinkGeometry(visual=e["visual"], collision=e["collision"], inertial=props)
        masses[name] = props.mass
    return geometry, files, masses


def compile_links(hand: HandSpec) -> tuple[dict[str, LinkGeometry], dict[str, bytes], dict[str, float]]:
    """Meshes and inertias of every palm and finger link.

    Returns:
        geometry per link (for the URDF), STL bytes per relative path, mass per link [kg].
    """
    from handpipe.model.geometry import collision_mesh, inertial, stl_bytes

    geometry: dict[str, LinkGeometry] = {}
    files: dict[str, bytes] = {}
    masses = {}
    for link, mesh in link_meshes(hand).items():
        visual, collision = visual_mesh(link), collision_mesh_path(link)
        try:
            props = inertial(mesh, hand.density)
        except BuildError as e:
            raise BuildError(f"link {link!r}: {e}") from e
        geometry[link] = LinkGeometry(visual=visual, collision=collision, inertial=props)
        files[visual] = stl_bytes(mesh)
        files[collision] = stl_bytes(collision_mesh(mesh))
        masses[link] = props.mass
    return geometry, files, masses


def build(hand: HandSpec, out_dir: Path, reuse_meshes_from: Optional[Path] = None) -> BuildArtifacts:
    """Compile ``hand`` into ``out_dir`` (replaced atomically as a whole).

    ``reuse_meshes_from``: an earlier build folder; when its geometry hash equals
    this hand's, its meshes and inertias are taken instead of made again
    (``BuildArtifacts.meshes_reused``); the folder is the same bytes either way.

    Raises:
        BuildError: a mesh, inertia or the URDF could not be made, or ``out_dir``
            holds something that is not an earlier build.
    """
    out_dir = Path(out_dir)
    reused = None
    if hand.imported is not None:
        urdf, files, masses = _imported_files(hand)
    else:
        key = geometry_hash(hand)
        reused = reuse_links(Path(reuse_meshes_from), key) if reuse_meshes_from is not None else None
        geometry, files, masses = reused if reused is not None else compile_links(hand)
        files[LINKS_JSON] = links_json(geometry, key).encode()
        urdf = urdf_text(dh_tree(hand, {name: g.inertial for name, g in geometry.items()}))
    files[URDF_NAME] = urdf.encode()
    structure, kin = _tendon_tables(hand, urdf, files)
    files[MJCF_NAME] = mjcf_text(hand, urdf, {rel: data for rel, data in files.items() if rel.startswith(MESH_DIR)}).encode()
    resolved = config_to_plain(resolved_config(hand))
    files[RESOLVED_NAME] = (
        "# The hand config with every default filled in, in SI units (m, rad). Written by handpipe build.\n"
        + yaml.safe_dump(resolved, sort_keys=False, width=120)
    ).encode()
    summary = _summary(hand, masses, files)
    summary["tendons"] = {
        "count": len(hand.tendons),
        "actuators": list(hand.actuator_names),
        "structure": structure_report(structure),
    }
    # Routes that are valid but probably not what was meant (handpipe.model.routing_checks): warned, never refused.
    summary["routing_warnings"] = [w.as_dict() for w in routing_warnings(hand, kin)]
    files[BUILD_JSON] = (json.dumps(summary, indent=2) + "\n").encode()
    try:
        with atomic.staged_dir(out_dir, BUILD_JSON) as tmp:
            (tmp / MESH_DIR).mkdir()  # also for a hand without meshes (primitive shapes only)
            for rel, data in files.items():
                path = tmp / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
    except (OSError, FileExistsError) as e:
        raise BuildError(f"cannot write the build to {out_dir}: {e}") from e
    return BuildArtifacts(
        out_dir=out_dir,
        urdf=out_dir / URDF_NAME,
        resolved=out_dir / RESOLVED_NAME,
        build_json=out_dir / BUILD_JSON,
        meshes=tuple(sorted(out_dir / rel for rel in files if rel.startswith(MESH_DIR))),
        summary=summary,
        meshes_reused=reused is not None,
    )


def _imported_files(hand: HandSpec) -> tuple[str, dict[str, bytes], dict[str, float]]:
    """URDF text, mesh files (copied from the imported model, by unique base name) and link
    masses of an imported hand."""
    from handpipe.model.tree import mesh_files, tree_masses

    from handpipe.model.geometry import link_visual_mesh, stl_bytes

    tree = hand.tree
    names: dict[str, str] = {}
    files: dict[str, bytes] = {}
    # Each link's visual shapes as meshes/<link>.stl in its frame (as a DH build has them): what
    # the rerun log draws. The URDF and MJCF use the model's own files and primitives.
    for link in tree.links:
        mesh = link_visual_mesh(link)
        if mesh is not None:
            files[visual_mesh(link.name)] = stl_bytes(mesh)
    for path in mesh_files(tree):
        stem, n = path.name, 1
        while f"{MESH_DIR}/{stem}" in files:  # two files of one name in different folders
            n += 1
            stem = f"{path.stem}_{n}{path.suffix}"
        rel = f"{MESH_DIR}/{stem}"
        try:
            files[rel] = path.read_bytes()
        except OSError as e:
            raise BuildError(f"cannot read the mesh {path} of the imported model: {e}") from e
        names[str(path)] = rel
    return urdf_text(tree, names), files, tree_masses(tree)


def _tendon_tables(hand: HandSpec, urdf: str, files: dict[str, bytes]) -> "tuple[list[FingerStructure], TendonKinematics]":
    """Add tendons.csv and tendons.json (moment arms at the reference posture) to ``files``; the
    structure report, and the tendon kinematics of the built URDF (for the routing checks)."""
    from handpipe.model.kinematics import PinocchioHand
    from handpipe.model.statics import Statics
    from handpipe.model.tendons import TendonKinematics

    kin = TendonKinematics(hand, PinocchioHand.from_urdf_text(urdf, hand.joint_names, hand.link_names))
    lengths, R = kin.evaluate(hand.tendon_set.reference)
    structure = Statics(kin).structure()
    files[CSV_NAME] = tendon_csv(hand, lengths, R).encode()  # type: ignore[arg-type]
    files[JSON_NAME] = tendon_json(hand, lengths, R, structure).encode()  # type: ignore[arg-type]
    return structure, kin


def _summary(hand: HandSpec, masses: dict[str, float], files: dict[str, bytes]) -> dict:
    import trimesh

    n_links = len(hand.link_names)
    return {
        "hand": hand.name,
        "handpipe_version": __version__,
        "input_sha256": input_hash(hand),
        "source": str(hand.source) if hand.source else None,
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "trimesh": trimesh.__version__},
        "counts": {
            "fingers": len(hand.fingers),
            "joints": hand.n_joints,
            "links": n_links,
            "tip_frames": len(hand.fingers),
            # the mesh files the URDF and MJCF use (an imported hand's meshes/<link>.stl are for the rerun log only)
            "meshes": len(set(re.findall(r'filename="(meshes/[^"]+)"', files[URDF_NAME].decode()))),
        },
        "mass_kg": {"total": sum(masses.values()), **masses},
        "fingers": {
            f.name: {
                "type": f.type,
                "joints": list(f.joint_names),
                "motion": list(f.dh.motion),
                "dh_a_alpha_d_theta": f.dh.as_array().tolist(),
                "size_m": f.size.tolist(),
                "joint_limits_rad": f.joint_limits.tolist(),
            }
            for f in hand.dh_fingers
        } | {
            f.name: {"type": "imported", "joints": list(f.joint_names), "tip": f.tip_name, "joint_limits_rad": f.joint_limits.tolist()}
            for f in hand.fingers if not isinstance(f, FingerSpec)
        },
        "postures": sorted(hand.postures),
        "import": None if hand.imported is None else {
            "source": str(hand.imported.model.source), "format": hand.imported.model.format,
            "files": [str(p) for p in hand.imported.model.files],
            "notes": [{"where": str(n.where) if n.where else None, "message": n.message} for n in hand.imported.notes],
        },
        "files_sha256": {rel: hashlib.sha256(data).hexdigest() for rel, data in sorted(files.items())},
    }
