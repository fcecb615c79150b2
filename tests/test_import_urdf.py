"""URDF import: the Allegro hand against the file itself and Pinocchio, computed inertias against
analytic formulas, refusals at their lines, mimic and continuous joints."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handpipe.compile.urdf import urdf_text
from handpipe.config.tendon import Coupling
from handpipe.errors import ConfigError
from handpipe.model.dh_tree import tip_inertial
from handpipe.model.import_urdf import import_urdf

pin = pytest.importorskip("pinocchio")

ROOT = Path(__file__).resolve().parent.parent
ALLEGRO = ROOT / "configs" / "hands" / "models" / "allegro_hand" / "allegro_hand_right.urdf"


def line_of(text: str, marker: str) -> int:
    """1-based line of the only line of ``text`` holding ``marker``."""
    hits = [k + 1 for k, line in enumerate(text.splitlines()) if marker in line]
    assert len(hits) == 1, (marker, hits)
    return hits[0]


@pytest.fixture(scope="module")
def allegro():
    return import_urdf(ALLEGRO)


def test_allegro_joints_links_and_notes(allegro):
    root = ET.parse(ALLEGRO).getroot()
    file_limits = {
        j.get("name"): (float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
        for j in root.findall("joint") if j.get("type") == "revolute"
    }
    tree = allegro.tree
    assert allegro.format == "urdf" and tree.root == "base_link"
    assert len(tree.movable) == 16
    assert {j.name: j.limits for j in tree.movable} == file_limits
    model = pin.buildModelFromUrdf(str(ALLEGRO))
    for j in tree.movable:
        iq = model.joints[model.getJointId(j.name)].idx_q
        assert j.limits == (model.lowerPositionLimit[iq], model.upperPositionLimit[iq])
        assert j.effort == 10.0 and j.velocity == 3.14
    assert sorted(l.name for l in tree.links) == sorted(l.get("name") for l in root.findall("link"))
    assert all(l.inertial is not None and l.inertial.mass > 0 for l in tree.links)

    # Written inertials are kept exactly, off-diagonals included.
    el = next(l for l in root.findall("link") if l.get("name") == "link_1.0").find("inertial")
    a = {k: float(v) for k, v in el.find("inertia").attrib.items()}
    want = np.array([[a["ixx"], a["ixy"], a["ixz"]], [a["ixy"], a["iyy"], a["iyz"]], [a["ixz"], a["iyz"], a["izz"]]])
    got = tree.link("link_1.0").inertial
    assert got.mass == 0.065 and np.array_equal(got.inertia, want) and np.array_equal(got.com, np.zeros(3))
    assert np.array_equal(tree.link("link_3.0").inertial.com, [0.0, 0.0, 0.01335])

    # The links without <inertial> are pure frames: the tip inertia, listed in one note.
    bare = [l.get("name") for l in root.findall("link") if l.find("inertial") is None]
    assert bare == ["palm", "wrist"]
    for name in bare:
        assert tree.link(name).inertial.mass == tip_inertial().mass and tree.link(name).geoms == ()
    summary = [n for n in allegro.notes if "pure frames" in n.message]
    assert len(summary) == 1 and all(name in summary[0].message for name in bare)
    # Their 13 non-physical inertias (A + B < C) are refused or balanced by the hand import: tests/test_imported_hands.py.
    text = ALLEGRO.read_text()
    # Places, shapes and files.
    assert allegro.place("link", "link_3.0_tip").line == line_of(text, '<link name="link_3.0_tip">')
    assert allegro.place("joint", "joint_12.0").line == line_of(text, '<joint name="joint_12.0"')
    assert allegro.place("link", "palm").file == ALLEGRO
    base = tree.link("base_link").geoms
    assert [g.kind for g in base] == ["mesh", "box", "box", "box"]
    assert base[0].visual and not base[0].collision and Path(base[0].mesh) == ALLEGRO.parent / "meshes/visual/base_link.obj"
    assert base[1].collision and not base[1].visual and base[1].size == (0.0414, 0.112, 0.0448)
    assert np.array_equal(base[1].pose[:3, 3], [-0.009, 0.0, -0.023])
    meshes = sorted(p.relative_to(ALLEGRO.parent).as_posix() for p in (ALLEGRO.parent / "meshes").rglob("*.*"))
    assert allegro.files[0] == ALLEGRO
    assert sorted(p.relative_to(ALLEGRO.parent).as_posix() for p in allegro.files[1:]) == meshes


def _pin_frames(model, q_by_name: dict[str, float], links) -> dict[str, np.ndarray]:
    data = model.createData()
    q = pin.neutral(model)
    for name, v in q_by_name.items():
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 2:  # Pinocchio's continuous joint: (cos, sin)
            q[joint.idx_q:joint.idx_q + 2] = math.cos(v), math.sin(v)
        else:
            q[joint.idx_q] = v
    pin.framesForwardKinematics(model, data, q)
    return {l: data.oMf[model.getFrameId(l, pin.BODY)].homogeneous for l in links}


def test_allegro_fk_matches_pinocchio_and_round_trip(allegro):
    tree = allegro.tree
    original = pin.buildModelFromUrdf(str(ALLEGRO))
    written = pin.buildModelFromXML(urdf_text(tree))
    assert written.nq == original.nq == 16
    rng = np.random.default_rng(7)
    links = tree.link_names
    for _ in range(50):
        q = {j.name: float(rng.uniform(*j.limits)) for j in tree.movable}
        ours = tree.fk(q)
        for model in (original, written):
            ref = _pin_frames(model, q, links)
            for name in links:
                assert np.abs(ours[name][:3, 3] - ref[name][:3, 3]).max() < 1e-9, name
                assert np.abs(ours[name][:3, :3] - ref[name][:3, :3]).max() < 1e-9, name


BOX_URDF = """<?xml version="1.0"?>
<robot name="one">
  <link name="body">
    <collision>
      <origin xyz="{xyz}" rpy="{rpy}"/>
      <geometry><box size="0.02 0.03 0.04"/></geometry>
    </collision>
    <visual><geometry><sphere radius="0.5"/></geometry></visual>
  </link>
</robot>
"""


@pytest.mark.parametrize("xyz, rpy", [("0 0 0", "0 0 0"), ("0.01 -0.02 0.03", "0.3 -0.5 1.1")])
@pytest.mark.parametrize("density", [1200.0, 2700.0])
def test_computed_box_inertia(tmp_path, xyz, rpy, density):
    path = tmp_path / "box.urdf"
    path.write_text(BOX_URDF.format(xyz=xyz, rpy=rpy))
    m = import_urdf(path, density=density)
    got = m.tree.link("body").inertial
    x, y, z = 0.02, 0.03, 0.04
    mass = density * x * y * z
    R = Rotation.from_euler("xyz", [float(v) for v in rpy.split()]).as_matrix()  # URDF rpy: extrinsic x, y, z
    want = R @ (mass / 12 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])) @ R.T
    assert got.mass == pytest.approx(mass, rel=1e-9)
    assert np.allclose(got.inertia, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    assert np.allclose(got.com, [float(v) for v in xyz.split()], rtol=0, atol=1e-15)
    (note,) = [n for n in m.notes if "computed" in n.message]
    assert "'body'" in note.message and f"{mass:.6g} kg" in note.message and f"{density:g} kg/m^3" in note.message
    assert "collision" in note.message and note.where.line == 3


def test_computed_inertia_of_a_scaled_mesh_and_two_shapes(tmp_path):
    import trimesh

    trimesh.creation.box(extents=[0.01, 0.03, 0.04]).export(tmp_path / "cube.stl")
    (tmp_path / "two.urdf").write_text("""<robot name="two">
  <link name="body">
    <collision><origin xyz="0.1 0 0"/><geometry><mesh filename="package://mypkg/cube.stl" scale="2 1 1"/></geometry></collision>
    <collision><origin xyz="-0.1 0 0"/><geometry><sphere radius="0.01"/></geometry></collision>
  </link>
</robot>
""")
    m = import_urdf(tmp_path / "two.urdf", density=1000.0)
    got = m.tree.link("body").inertial
    mb, ms = 1000.0 * 0.02 * 0.03 * 0.04, 1000.0 * 4 / 3 * math.pi * 1e-6
    mass = mb + ms
    com_x = (0.1 * mb - 0.1 * ms) / mass
    sphere = 0.4 * ms * 0.01**2
    shift = mb * (0.1 - com_x) ** 2 + ms * (0.1 + com_x) ** 2  # parallel axes, off along x
    want = np.diag([mb / 12 * (0.03**2 + 0.04**2) + sphere,
                    mb / 12 * (0.02**2 + 0.04**2) + sphere + shift,
                    mb / 12 * (0.02**2 + 0.03**2) + sphere + shift])
    # The STL holds float32 vertices (0.01 m is stored to ~1e-9 m): agreement to 1e-6, not 1e-9.
    assert got.mass == pytest.approx(mass, rel=1e-6)
    assert got.com == pytest.approx([com_x, 0.0, 0.0], abs=1e-8)
    assert np.allclose(got.inertia, want, rtol=1e-6, atol=1e-6 * want.max())
    assert m.tree.link("body").geoms[0].scale == (2.0, 1.0, 1.0)
    assert m.files == (tmp_path / "two.urdf", tmp_path / "cube.stl")


REFUSED = """<?xml version="1.0"?>
<robot name="bad">
  <link name="world"/>
  <link name="base">
    <visual>
      <geometry>
        <mesh filename="meshes/missing.stl"/>
      </geometry>
    </visual>
  </link>
  <joint name="free" type="floating">
    <parent link="world"/>
    <child link="base"/>
  </joint>
  <link name="stray"/>
  <link name="finger"/>
  <joint name="j1" type="revolute">
    <parent link="base"/>
    <child link="finger"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>
"""


def test_refusals_all_at_once_at_their_lines(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text(REFUSED)
    with pytest.raises(ConfigError) as e:
        import_urdf(path)
    issues = e.value.issues
    assert len(issues) == 3
    assert all(i.file == path.absolute() for i in issues)
    by_line = {i.line: i.message for i in issues}
    mesh, free, stray = (line_of(REFUSED, s) for s in ("missing.stl", 'name="free"', 'name="stray"'))
    assert set(by_line) == {mesh, free, stray}
    assert "not found" in by_line[mesh] and str(tmp_path / "meshes" / "missing.stl") in by_line[mesh]
    assert "floating" in by_line[free] and "'free'" in by_line[free]
    assert "second root" in by_line[stray] and "'stray'" in by_line[stray]
    assert f"{path.absolute()}:{stray}:" in str(e.value)


def test_unreadable_mesh_is_refused(tmp_path):
    (tmp_path / "junk.stl").write_bytes(b"solid nothing here\nthis is not an stl\n")
    path = tmp_path / "junk.urdf"
    path.write_text('<robot name="r">\n<link name="a">\n<visual><geometry><mesh filename="junk.stl"/></geometry></visual>\n'
                    "</link>\n</robot>\n")
    with pytest.raises(ConfigError) as e:
        import_urdf(path)
    (issue,) = e.value.issues
    assert issue.line == 3 and "trimesh cannot read" in issue.message and "junk.stl" in issue.message


MIMIC = """<robot name="m">
  <link name="palm"/>
  <link name="a"/>
  <link name="b"/>
  <link name="c"/>
  <joint name="j3" type="continuous">
    <parent link="b"/>
    <child link="c"/>
    <axis xyz="0 2 0"/>
  </joint>
  <joint name="j2" type="revolute">
    <origin xyz="0 0 0.05" rpy="0 0.2 0"/>
    <parent link="a"/>
    <child link="b"/>
    <limit lower="0" upper="1.2" effort="2" velocity="4"/>
    <dynamics damping="0.03"/>
    <mimic joint="j1" multiplier="0.5" offset="0.1"/>
  </joint>
  <joint name="j1" type="prismatic">
    <parent link="palm"/>
    <child link="a"/>
    <limit lower="-0.01" upper="0.02" effort="5" velocity="0.1"/>
  </joint>
</robot>
"""


def test_mimic_continuous_and_order(tmp_path):
    path = tmp_path / "mimic.urdf"
    path.write_text(MIMIC)
    m = import_urdf(path)
    tree = m.tree
    assert tree.root == "palm" and [j.name for j in tree.joints] == ["j1", "j2", "j3"]  # sorted parent first
    assert m.couplings == (Coupling(joint="j2", follows="j1", ratio=0.5, offset=0.1),)
    j1, j2, j3 = tree.joints
    assert j2.mimic == ("j1", 0.5, 0.1) and j2.damping == 0.03 and (j2.effort, j2.velocity) == (2.0, 4.0)
    assert j1.type == "prismatic" and j1.limits == (-0.01, 0.02) and np.array_equal(j1.axis, [1.0, 0.0, 0.0])
    assert j3.type == "revolute" and j3.limits == (-math.pi, math.pi) and np.array_equal(j3.axis, [0.0, 1.0, 0.0])
    (note,) = [n for n in m.notes if "continuous" in n.message]
    assert "'j3'" in note.message and note.where.line == line_of(MIMIC, 'name="j3"')
    assert [n for n in m.notes if "pure frames" in n.message][0].message.endswith("palm, a, b, c")
    # The tree's frames equal Pinocchio's on the file (mimic loaded as an ordinary joint) and on the round trip.
    q = {"j1": 0.013, "j2": 0.7, "j3": -2.5}
    ours = tree.fk(q)
    for model in (pin.buildModelFromUrdf(str(path)), pin.buildModelFromXML(urdf_text(tree))):
        ref = _pin_frames(model, q, tree.link_names)
        for name in tree.link_names:
            assert np.abs(ours[name] - ref[name]).max() < 1e-12, name
