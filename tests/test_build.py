"""The build stage: deterministic bytes, resolved config round trip, atomic output."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from conftest import HANDS_DIR, SHIPPED_HANDS
from handpipe.compile.build import build
from handpipe.errors import BuildError
from handpipe.model.resolve import load_hand


def tree_digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("hand", SHIPPED_HANDS)
def test_build_twice_is_byte_identical(tmp_path, hand):
    spec = load_hand(HANDS_DIR / f"{hand}.yaml")
    a = build(spec, tmp_path / "a")
    b = build(load_hand(HANDS_DIR / f"{hand}.yaml"), tmp_path / "b")
    da, db = tree_digest(a.out_dir), tree_digest(b.out_dir)
    assert da == db
    named = set(re.findall(r'filename="(meshes/[^"]+)"', a.urdf.read_text()))
    assert "hand.urdf" in da and named <= set(da) and len(named) == a.summary["counts"]["meshes"]
    if spec.imported is None:  # every mesh a DH build writes is one the URDF uses
        assert sum(k.startswith("meshes/") for k in da) == len(named)
    # build.json lists the hash of every file it wrote, and they are the files on disk.
    for rel, digest in a.summary["files_sha256"].items():
        assert da[rel] == digest


@pytest.mark.parametrize("hand", SHIPPED_HANDS)
def test_resolved_yaml_rebuilds_the_same_hand(tmp_path, built, hand):
    spec, art = built(hand)
    resolved = yaml.safe_load(art.resolved.read_text())
    assert resolved["units"] == "m" and resolved["angles"] == "rad"
    assert all("joint_limits" in f and "width" in f for f in resolved["fingers"])
    again = build(load_hand(art.resolved), tmp_path / "again")
    assert again.urdf.read_bytes() == art.urdf.read_bytes()
    for table in ("tendons.csv", "tendons.json"):
        assert (again.out_dir / table).read_bytes() == (art.out_dir / table).read_bytes()
    assert tree_digest(again.mesh_dir) == tree_digest(art.mesh_dir)
    assert again.summary["input_sha256"] == art.summary["input_sha256"]


def test_build_json_counts(built):
    spec, art = built("human_hand")
    summary = json.loads(art.build_json.read_text())
    assert summary["counts"] == {"fingers": 5, "joints": 20, "links": 26, "tip_frames": 5, "meshes": 42}
    assert summary["fingers"]["index"]["dh_a_alpha_d_theta"][1][0] == pytest.approx(0.0501)
    assert set(summary["postures"]) == {"open", "fist", "point", "pinch", "spread", "cylinder"}


def test_link_meshes_have_phalanx_dimensions_and_real_inertia(built):
    spec, art = built("gripper3")
    f = spec.finger("left")
    for k, link in enumerate(f.link_names):
        mesh = trimesh.load_mesh(art.mesh_dir / f"{link}.stl")
        # box style, a along x: the mesh is exactly length x height x width, from the joint axis out.
        np.testing.assert_allclose(mesh.bounds, [[0, -f.height / 2, -f.width / 2], [f.lengths[k], f.height / 2, f.width / 2]], atol=1e-12)
        # URDF mass = density x box volume, the analytic value.
        assert art.summary["mass_kg"][link] == pytest.approx(spec.density * f.lengths[k] * f.width * f.height, rel=1e-9)
        collision = trimesh.load_mesh(art.mesh_dir / f"{link}_collision.stl")
        assert collision.is_convex and collision.is_watertight


def test_box_inertia_in_urdf_is_analytic(built):
    import xml.etree.ElementTree as ET

    spec, art = built("gripper3")
    f = spec.finger("right")
    L, w, h = f.lengths[0], f.width, f.height
    m = spec.density * L * w * h
    link = ET.parse(art.urdf).getroot().find("link[@name='right_l1']")
    inertia = {k: float(v) for k, v in link.find("inertial/inertia").attrib.items()}
    # Box about its centre: Ixx = m(h^2 + w^2)/12 (x along the length), etc.
    assert inertia["ixx"] == pytest.approx(m * (h**2 + w**2) / 12, rel=1e-9)
    assert inertia["iyy"] == pytest.approx(m * (L**2 + w**2) / 12, rel=1e-9)
    assert inertia["izz"] == pytest.approx(m * (L**2 + h**2) / 12, rel=1e-9)
    com = [float(v) for v in link.find("inertial/origin").attrib["xyz"].split()]
    np.testing.assert_allclose(com, [L / 2, 0, 0], atol=1e-12)


def test_failed_build_leaves_no_output(tmp_path, monkeypatch):
    spec = load_hand(HANDS_DIR / "paper_hand.yaml")
    import handpipe.compile.build as b

    def boom(*args, **kwargs):
        raise BuildError("injected failure while writing the URDF")

    monkeypatch.setattr(b, "urdf_text", boom)
    with pytest.raises(BuildError):
        build(spec, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert list(tmp_path.iterdir()) == []  # no temp folders left either


def test_rebuild_replaces_previous_build_but_refuses_foreign_folder(tmp_path):
    spec = load_hand(HANDS_DIR / "paper_hand.yaml")
    out = tmp_path / "out"
    build(spec, out)
    (out / "stale.txt").write_text("from an earlier build")
    build(spec, out)
    assert not (out / "stale.txt").exists()
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("do not delete")
    with pytest.raises(BuildError, match="refusing to overwrite"):
        build(spec, foreign)
    assert (foreign / "thesis.tex").read_text() == "do not delete"


def test_palm_adapts_to_fingers(tmp_path):
    from handpipe import Finger, Hand, translation
    from handpipe.model.geometry import palm_mesh

    base = Finger([0.03, 0.03, 0.02]).base
    two = Hand([Finger([0.03, 0.03, 0.02], base=translation("x", x) @ base) for x in (-0.01, 0.01)])
    four = Hand([Finger([0.03, 0.03, 0.02], base=translation("x", x) @ base) for x in (-0.03, -0.01, 0.01, 0.03)])
    w = 0.08 / 8  # default width of an 8 cm finger
    e2, e4 = palm_mesh(two.spec).extents, palm_mesh(four.spec).extents
    # Across the fingers the palm spans the outer finger edges exactly; thickness = finger height.
    assert e2[0] == pytest.approx(0.02 + w) and e4[0] == pytest.approx(0.06 + w)
    assert e2[1] == pytest.approx(0.08 / 6) and e4[1] == pytest.approx(0.08 / 6)
    # Default palm length: the longest finger.
    assert e4[2] == pytest.approx(0.08)
    thick = Hand([Finger([0.03, 0.03, 0.02])], palm={"thickness": 0.03, "margin": 0.002, "length": 0.05})
    ex = palm_mesh(thick.spec).extents
    assert ex[1] == pytest.approx(0.03) and ex[0] == pytest.approx(w + 0.004) and ex[2] == pytest.approx(0.05)
