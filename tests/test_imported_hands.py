"""Imported hands (Aero Hand Open and Shadow from MJCF, Allegro from URDF) against the files they
came from: link frames, tendon lengths and moment arms at random postures, by MuJoCo and
Pinocchio on the originals and on what handpipe builds from them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handpipe.compile.build import MJCF_NAME, build
from handpipe.errors import ConfigError
from handpipe.model.imported import handpipe_name
from handpipe.model.resolve import load_hand
from handpipe.model.tendons import TendonKinematics

mujoco = pytest.importorskip("mujoco")
pin = pytest.importorskip("pinocchio")

HANDS = Path(__file__).resolve().parent.parent / "configs" / "hands"
MODELS = HANDS / "models"
ORIGINAL = {
    "aero_hand": MODELS / "aero_hand_open" / "right_hand.xml",
    "shadow_hand": MODELS / "shadow_hand" / "hand" / "reach.xml",
    "allegro_hand": MODELS / "allegro_hand" / "allegro_hand_right.urdf",
}
N_POSTURES = 50
# ``built(name)``: a shipped hand and its build, from conftest (built once per session).


def postures(hand, n: int = N_POSTURES, seed: int = 3) -> np.ndarray:
    lim = hand.joint_limits
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], size=(n, hand.n_joints))


class MjFrames:
    """Body frames relative to one body, from a MuJoCo model, joints set by handpipe name."""

    def __init__(self, model, palm: str):
        self.m, self.d = model, mujoco.MjData(model)
        self.body = {handpipe_name(model.body(b).name): b for b in range(model.nbody)}
        self.qadr = {handpipe_name(model.joint(j).name): model.jnt_qposadr[j] for j in range(model.njnt)}
        self.palm = self.body[palm]

    def frames(self, joint_names, q) -> dict[str, np.ndarray]:
        self.d.qpos[:] = self.m.qpos0
        for name, v in zip(joint_names, q):
            self.d.qpos[self.qadr[name]] = v
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_comPos(self.m, self.d)
        mujoco.mj_tendon(self.m, self.d)

        def T(b: int) -> np.ndarray:
            out = np.eye(4)
            out[:3, :3], out[:3, 3] = self.d.xmat[b].reshape(3, 3), self.d.xpos[b]
            return out

        inv = np.linalg.inv(T(self.palm))
        return {name: inv @ T(b) for name, b in self.body.items()}


def assert_frames_equal(got: dict, want: dict, names, tol: float = 1e-9) -> None:
    for n in names:
        np.testing.assert_allclose(got[n][:3, 3], want[n][:3, 3], atol=tol, err_msg=f"{n} position [m]")
        np.testing.assert_allclose(got[n][:3, :3], want[n][:3, :3], atol=tol, err_msg=f"{n} rotation")


@pytest.mark.parametrize("name", ["aero_hand", "shadow_hand"])
def test_mjcf_hand_link_frames_equal_mujoco_on_the_original(built, name):
    hand, art = built(name)
    original = MjFrames(mujoco.MjModel.from_xml_path(str(ORIGINAL[name])), hand.palm_link)
    rebuilt = MjFrames(mujoco.MjModel.from_xml_path(str(art.out_dir / MJCF_NAME)), hand.palm_link)
    pinocchio = hand.kinematics()
    bodies = [n for n in hand.link_names[1:] if n in original.body]  # tip links from sites are handpipe's own
    assert len(bodies) >= 20
    for q in postures(hand):
        want = original.frames(hand.joint_names, q)
        assert_frames_equal(hand.fk(q), want, bodies)  # handpipe's own tree FK (numpy)
        assert_frames_equal(pinocchio.fk(q), want, bodies)  # Pinocchio on the URDF handpipe wrote
        assert_frames_equal(rebuilt.frames(hand.joint_names, q), want, bodies)  # MuJoCo on the MJCF handpipe wrote


def test_site_tips_sit_at_the_original_sites(built):
    hand, _ = built("aero_hand")
    m = mujoco.MjModel.from_xml_path(str(ORIGINAL["aero_hand"]))
    frames = MjFrames(m, hand.palm_link)
    d = frames.d
    for q in postures(hand, 10):
        frames.frames(hand.joint_names, q)
        T_palm = np.eye(4)
        T_palm[:3, :3], T_palm[:3, 3] = d.xmat[frames.palm].reshape(3, 3), d.xpos[frames.palm]
        got = hand.fk(q)
        for finger in hand.fingers:
            want = np.linalg.inv(T_palm) @ np.append(d.site_xpos[m.site(finger.tip_name).id], 1.0)
            np.testing.assert_allclose(got[finger.tip_name][:3, 3], want[:3], atol=1e-9)


def test_allegro_link_frames_equal_pinocchio_on_the_original_urdf(built):
    hand, art = built("allegro_hand")
    model = pin.buildModelFromUrdf(str(ORIGINAL["allegro_hand"]))
    data = model.createData()
    rebuilt = MjFrames(mujoco.MjModel.from_xml_path(str(art.out_dir / MJCF_NAME)), hand.palm_link)
    by_name = {handpipe_name(f.name): i for i, f in enumerate(model.frames)}
    qadr = {handpipe_name(model.names[j]): model.joints[j].idx_q for j in range(1, model.njoints)}
    links = [n for n in hand.link_names[1:] if n in by_name and n in rebuilt.body]
    assert len(links) >= 20
    for q in postures(hand):
        qp = np.zeros(model.nq)
        for n, v in zip(hand.joint_names, q):
            qp[qadr[n]] = v
        pin.framesForwardKinematics(model, data, qp)
        root = data.oMf[by_name[hand.palm_link]].homogeneous
        want = {n: np.linalg.inv(root) @ data.oMf[by_name[n]].homogeneous for n in links}
        assert_frames_equal(hand.fk(q), want, links)
        assert_frames_equal(hand.kinematics().fk(q), want, links)
        assert_frames_equal(rebuilt.frames(hand.joint_names, q), want, links)


def test_aero_tendon_lengths_and_moment_arms_equal_mujoco_on_the_original(built):
    """Spatial tendons through sites and around cylinder wraps with side sites: l(q) and R(q) = -dl/dq."""
    hand, art = built("aero_hand")
    kin = TendonKinematics(hand)
    for path, label in ((ORIGINAL["aero_hand"], "original"), (art.out_dir / MJCF_NAME, "rebuilt")):
        m = mujoco.MjModel.from_xml_path(str(path))
        frames = MjFrames(m, hand.palm_link)
        tid = {handpipe_name(m.tendon(t).name): t for t in range(m.ntendon)}
        dof = [m.jnt_dofadr[m.joint(j).id] for j in range(m.njnt)]
        jcol = {handpipe_name(m.joint(j).name): dof[j] for j in range(m.njnt)}
        cols = [jcol[n] for n in hand.joint_names]
        rows = [tid[t] for t in hand.tendon_names]
        wraps = sum(1 for t in hand.tendons for w in t.wraps)
        assert len(rows) == 16 and wraps >= 30, (len(rows), wraps)
        for q in postures(hand):
            frames.frames(hand.joint_names, q)
            L, R = kin.evaluate(q)
            J = frames.d.ten_J.reshape(m.ntendon, m.nv) if frames.d.ten_J.size == m.ntendon * m.nv else None
            if J is None:  # sparse tendon Jacobian
                J = np.zeros((m.ntendon, m.nv))
                mujoco.mju_sparse2dense(J, frames.d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
            np.testing.assert_allclose(L, frames.d.ten_length[rows], atol=1e-9, err_msg=f"lengths vs MuJoCo ({label})")
            np.testing.assert_allclose(R, -J[np.ix_(rows, cols)], atol=1e-9, err_msg=f"moment arms vs MuJoCo ({label})")


def test_imported_hand_rebuilds_the_same_from_resolved_yaml(built, tmp_path):
    for name in ("aero_hand", "allegro_hand"):
        hand, art = built(name)
        again = build(load_hand(art.resolved), tmp_path / name)
        for rel in ("hand.urdf", MJCF_NAME, "tendons.csv", "tendons.json"):
            assert (again.out_dir / rel).read_bytes() == (art.out_dir / rel).read_bytes(), (name, rel)


def test_non_physical_inertias_are_refused_at_their_lines_unless_balanced(tmp_path):
    text = (HANDS / "allegro_hand.yaml").read_text().replace("balance_inertia: true", "balance_inertia: false")
    text = text.replace("models/", str(MODELS) + "/")
    (tmp_path / "h.yaml").write_text(text)
    with pytest.raises(ConfigError) as e:
        load_hand(tmp_path / "h.yaml")
    lines = ORIGINAL["allegro_hand"].read_text().splitlines()
    assert len(e.value.issues) == 13
    for issue in e.value.issues:
        assert issue.file == ORIGINAL["allegro_hand"] and "A + B < C" in issue.message
        link = issue.message.split("'")[1]
        opening = next(l for l in reversed(lines[: issue.line]) if "<link name=" in l)  # the element holding the line
        assert handpipe_name(opening.split('"')[1]) == link
    hand = load_hand(HANDS / "allegro_hand.yaml")
    balanced = [n for n in hand.imported.notes if "balanced to" in n.message]
    assert len(balanced) == 13
    for link in hand.tree.links:
        if link.inertial is not None:
            a, b, c = np.sort(np.linalg.eigvalsh(link.inertial.inertia))
            assert a + b >= c * (1 - 1e-12)


AERO_CURLED = """
name: aero_release
units: mm
angles: deg
model:
  mjcf: {mjcf}
  palm: palm
  fingers: {{thumb: th_tip, index: if_tip, middle: mf_tip, ring: rf_tip, pinky: pf_tip}}
reference_posture: curled
postures:
  curled: {{thumb: [30, 20, 30, 30], index: [60, 50, 50], middle: [60, 50, 50], ring: [60, 50, 50], pinky: [60, 50, 50]}}
"""

AERO_RELEASE = """
name: aero_release
hand: hand.yaml
units: mm
angles: deg
physics: {dt: 0.001, substeps: 2, duration: 1.0, gravity: [0, 0, 0], seed: 0}
scene:
  hand_pose: {xyz: [0, 0, 300]}
drive:
  mode: tendon
  keyframes:
    - {t: 0.0, pull: {}}
outputs: {rate: 200}
"""


def test_aero_springs_open_the_released_hand_and_its_couplings_hold(tmp_path):
    """Curled, motors slack, no gravity: the spring tendons extend the PIP and DIP joints to their
    stops (MuJoCo's own model does the same), PIP = DIP and thumb MCP = IP hold at every sample,
    every physics check passes, and the springs pull with k (l - springlength) at MuJoCo's
    tendon lengths of the final posture."""
    from handpipe.simulate.experiment import load_experiment
    from handpipe.simulate.stage import run_simulation
    from handpipe.trajectory import read_parquet

    (tmp_path / "hand.yaml").write_text(AERO_CURLED.format(mjcf=ORIGINAL["aero_hand"]))
    (tmp_path / "exp.yaml").write_text(AERO_RELEASE)
    exp = load_experiment(tmp_path / "exp.yaml")
    art = run_simulation(exp, tmp_path / "run")
    checks = art.metrics["physics"]["checks"]
    assert all(c["passed"] for c in checks.values() if c["threshold"] is not None), checks
    assert art.passed
    traj = read_parquet(art.trajectory)
    q = {j: np.asarray(traj.columns[f"q/{j}"]) for j in exp.hand.joint_names}
    for f in ("index", "middle", "ring", "pinky"):
        pip, dip = q[f"right_{f}_pip"], q[f"right_{f}_dip"]
        assert np.degrees(pip[0]) == pytest.approx(50.0) and np.degrees(abs(pip[-1])) < 1.0  # opened to the stop
        assert np.degrees(np.abs(pip - dip)).max() < 0.5  # the PIP = DIP equality
    assert np.degrees(np.abs(q["right_thumb_mcp"] - q["right_thumb_ip"])).max() < 0.5
    # Nothing drives the MCPs once the PIPs sit on their stops (their springs push toward flexion,
    # slowly): before the engine held joints on their stops in its own step, the torques it computed
    # for a PIP accelerating into its stop spun the MCP open at 1.1 rad/s.
    for f in ("index", "middle", "ring", "pinky"):
        assert abs(traj.columns[f"qd/right_{f}_mcp_flex"][-1]) < 0.05
    assert np.degrees(q["right_thumb_mcp"][-1]) < 1.0

    m = mujoco.MjModel.from_xml_path(str(ORIGINAL["aero_hand"]))
    frames = MjFrames(m, "palm")
    frames.frames(exp.hand.joint_names, [q[j][-1] for j in exp.hand.joint_names])
    for name in ("if_spring0", "mf_spring0", "rf_spring0", "pf_spring0", "th_spring1"):
        t = m.tendon(name).id
        want = m.tendon_stiffness[t] * (frames.d.ten_length[t] - m.tendon_lengthspring[t][1])
        assert want > 10.0  # the preloaded distal springs hold the open finger against its stops
        # The reported tension is the one the implicit step applies, k (l + dt dl/dt') at the step's
        # end velocity (the spring pressing the phalanx on its stop): measured 0.08 % off for the
        # fingers' distal springs, 0.4 % for the thumb's.
        assert traj.columns[f"tension/{name}"][-1] == pytest.approx(want, rel=1e-2)


BAD_MJCF = """<mujoco model="bad">
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.02 0.02 0.01"/>
      <body name="l1" pos="0 0 0.03">
        <joint name="j1" type="ball"/>
        <geom type="capsule" size="0.005 0.01"/>
        <body name="l2" pos="0 0 0.03">
          <joint name="j2" axis="1 0 0" range="0 1.5"/>
          <joint name="j3" axis="0 1 0" range="0 1.5"/>
          <geom type="capsule" size="0.005 0.01"/>
          <body name="l3" pos="0 0 0.03">
            <joint name="j4" axis="1 0 0" range="0 1.5"/>
            <geom type="capsule" size="0.005 0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <weld body1="palm" body2="l3"/>
    <joint joint1="j4" joint2="j2" polycoef="0 1 0.5 0 0"/>
  </equality>
</mujoco>
"""


def _line(text: str, marker: str) -> int:
    return next(k + 1 for k, l in enumerate(text.splitlines()) if marker in l)


def test_what_cannot_be_imported_is_refused_at_its_lines_in_one_pass(tmp_path, capsys):
    from handpipe.cli import main

    (tmp_path / "bad.xml").write_text(BAD_MJCF)
    (tmp_path / "hand.yaml").write_text("name: bad\nunits: mm\nangles: deg\nmodel: {mjcf: bad.xml}\n")
    assert main(["build", str(tmp_path / "hand.yaml"), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    xml = tmp_path / "bad.xml"
    for marker, words in (('name="j1" type="ball"', "ball joint"), ('<body name="l2"', "2 joints"),
                          ("<weld", "joint equalities"), ('polycoef="0 1 0.5', "not linear")):
        assert f"{xml}:{_line(BAD_MJCF, marker)}: " in err and words in err, (marker, err)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("edits, words, marker", [
    ([('<site site="s1"/>', '<site site="nosuch"/>')], "site 'nosuch' not found", '<site site="nosuch"/>'),
    ([("<worldbody>", '<asset><mesh name="m" file="m.stl"/></asset>\n  <worldbody>'),
      ('<geom type="box" size="0.02 0.02 0.01"/>', '<geom type="mesh" mesh="m"/>')], "m.stl", 'file="m.stl"'),
])
def test_a_model_mujoco_refuses_is_an_error_at_its_line(tmp_path, capsys, edits, words, marker):
    from handpipe.cli import main

    text = """<mujoco model="m">
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.02 0.02 0.01"/>
      <site name="s0"/>
      <body name="l1" pos="0 0 0.03">
        <joint name="j1" axis="1 0 0" range="0 1"/>
        <geom type="capsule" size="0.005 0.01"/>
        <site name="s1" pos="0 0 0.01"/>
      </body>
    </body>
  </worldbody>
  <tendon><spatial name="t"><site site="s0"/><site site="s1"/></spatial></tendon>
</mujoco>
"""
    for edit in edits:
        text = text.replace(*edit)
    (tmp_path / "m.xml").write_text(text)
    (tmp_path / "hand.yaml").write_text("name: m\nunits: mm\nangles: deg\nmodel: {mjcf: m.xml}\n")
    assert main(["build", str(tmp_path / "hand.yaml"), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'm.xml'}:{_line(text, marker)}: " in err and words in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


def test_joint_anchors_off_the_body_origin_move_the_link_frame_onto_the_axis(tmp_path):
    """A hinge with pos != 0: the link frame sits on the axis; body frames (frame @ T(-pos))
    equal MuJoCo's, and so do the tendon length and moment arm through a site on that body."""
    text = """<mujoco model="offset">
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.02 0.02 0.01"/>
      <site name="s0" pos="0.01 -0.01 0"/>
      <body name="l1" pos="0 0 0.03" euler="0.1 0.2 0.3">
        <joint name="j1" pos="0.004 -0.002 0.01" axis="1 0.2 0" range="-1 1.5"/>
        <geom type="capsule" size="0.005 0.01" pos="0 0 0.01"/>
        <site name="s1" pos="0.003 -0.008 0.02"/>
        <body name="l2" pos="0 0 0.03">
          <joint name="j2" pos="0 0.003 -0.004" axis="1 0 0" range="0 1.5"/>
          <geom type="capsule" size="0.005 0.01"/>
          <site name="tip" pos="0 -0.006 0.02"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon><spatial name="t" stiffness="100" springlength="0.05"><site site="s0"/><site site="s1"/><site site="tip"/></spatial></tendon>
</mujoco>
"""
    (tmp_path / "o.xml").write_text(text)
    (tmp_path / "hand.yaml").write_text("name: o\nunits: mm\nangles: deg\nmodel: {mjcf: o.xml, fingers: {f: tip}}\n")
    hand = load_hand(tmp_path / "hand.yaml")
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "o.xml"))
    frames = MjFrames(m, "palm")
    kin = TendonKinematics(hand)
    anchor = {"l1": m.jnt_pos[0], "l2": m.jnt_pos[1]}
    for q in postures(hand, 20):
        want = frames.frames(hand.joint_names, q)
        got = hand.fk(q)
        for link, p in anchor.items():
            back = np.eye(4)
            back[:3, 3] = -p
            assert_frames_equal({link: got[link] @ back}, want, [link])
        L, R = kin.evaluate(q)
        J = np.zeros((m.ntendon, m.nv))
        mujoco.mju_sparse2dense(J, frames.d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        np.testing.assert_allclose(L, frames.d.ten_length, atol=1e-12)
        np.testing.assert_allclose(R, -J, atol=1e-12)
