"""Every shipped hand's URDF loads in Pinocchio, PyBullet, MuJoCo and check_urdf,
and all of them agree with handpipe's own DH kinematics."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from conftest import SHIPPED_HANDS

N_POSTURES = 100
POS_TOL_M = 1e-6
ROT_TOL_RAD = 1e-6


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle [rad] of the rotation between two rotation matrices."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    # arccos is ill-conditioned near 1; the skew part gives the small angle accurately.
    S = Ra.T @ Rb
    s = np.linalg.norm([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2.0
    return float(np.arctan2(s, c))


def random_postures(spec, n=N_POSTURES, seed=0):
    rng = np.random.default_rng(seed)
    lim = spec.joint_limits
    return rng.uniform(lim[:, 0], lim[:, 1], size=(n, len(lim)))


@pytest.mark.parametrize("hand", SHIPPED_HANDS)
def test_check_urdf_accepts(built, hand):
    assert shutil.which("check_urdf"), "check_urdf missing: install Debian liburdfdom-tools (.ci/setup does)"
    spec, art = built(hand)
    out = subprocess.run(["check_urdf", str(art.urdf)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Successfully Parsed XML" in out.stdout
    assert f"robot name is: {spec.name}" in out.stdout
    # check_urdf prints one "child(k):  <link>" line per child link.
    assert len(re.findall(r"child\(\d+\)", out.stdout)) == len(spec.frame_names)


@pytest.mark.parametrize("hand", SHIPPED_HANDS)
def test_pinocchio_fk_matches_dh(built, hand):
    from handpipe.model.kinematics import PinocchioHand

    spec, art = built(hand)
    ph = PinocchioHand.from_urdf(art.urdf, spec.joint_names, spec.frame_names)
    assert ph.model.nq == spec.n_joints
    np.testing.assert_allclose(ph.model.lowerPositionLimit[ph._q_index], spec.joint_limits[:, 0])
    worst_p = worst_r = 0.0
    for q in random_postures(spec):
        a, b = spec.fk(q), ph.fk(q)
        for name in spec.frame_names:
            worst_p = max(worst_p, np.linalg.norm(a[name][:3, 3] - b[name][:3, 3]))
            worst_r = max(worst_r, rotation_angle(a[name][:3, :3], b[name][:3, :3]))
    assert worst_p < POS_TOL_M and worst_r < ROT_TOL_RAD, (worst_p, worst_r)
    # Many postures in one call: the same frames as handpipe's own (numpy, per posture) DH/tree FK.
    Q = random_postures(spec)
    batch = ph.fk_batch(Q)
    assert batch.shape == (len(Q), len(spec.frame_names), 4, 4)
    worst = max(np.abs(batch[k, f] - spec.fk(q)[name]).max() for k, q in enumerate(Q) for f, name in enumerate(ph.frame_names))
    assert worst < 1e-9, worst


@pytest.mark.parametrize("hand", SHIPPED_HANDS)
def test_batched_placements_and_jacobians_match_pinocchio(built, hand):
    """placements_batch's two backends (numpy over postures, Pinocchio posture by posture) and
    jacobian_batch against Pinocchio's own frame Jacobians, and the twists against finite
    differences of the frames' motion."""
    import pinocchio as pin

    spec, _ = built(hand)
    ph = spec.kinematics()
    Q = random_postures(spec)
    assert len(Q) >= ph.SMALL_BATCH  # (the numpy pass)
    fids = list(ph._frame_ids)
    rot, pos, tw = ph.placements_batch(Q, fids)
    rot1, pos1, tw1 = ph.placements_batch(Q[:1], fids)  # one posture: through Pinocchio
    assert np.abs(rot[:1] - rot1).max() < 1e-12 and np.abs(pos[:1] - pos1).max() < 1e-12 and np.abs(tw[:1] - tw1).max() < 1e-12
    worst = 0.0
    for k, q in enumerate(Q):
        qp = ph.to_pinocchio_q(q)
        for f, name in zip(fids, ph.frame_names):
            J = pin.computeFrameJacobian(ph.model, ph.data, qp, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, ph._q_index]
            Jb = ph.jacobian_batch(Q[k : k + 2], name)[0]
            worst = max(worst, float(np.abs(J - Jb).max()))
    assert worst < 1e-12, worst
    # Twist columns by finite differences: a point p on a frame moves at sum_j A_j (v_j + w_j x p).
    A = ph.supports(fids)
    h = 1e-6
    q = Q[0]
    for j in range(spec.n_joints):
        dq = np.zeros(spec.n_joints)
        dq[j] = h
        _, p_plus, _ = ph.placements_batch(np.array([q + dq] * ph.SMALL_BATCH), fids)
        _, p_minus, _ = ph.placements_batch(np.array([q - dq] * ph.SMALL_BATCH), fids)
        fd = (p_plus[0] - p_minus[0]) / (2 * h)
        v = A[:, j, None] * (tw[0, j, :3] + np.cross(tw[0, j, 3:], pos[0]))
        assert np.abs(fd - v).max() < 1e-7, (spec.joint_names[j], np.abs(fd - v).max())


@pytest.mark.parametrize("hand", SHIPPED_HANDS)
def test_pybullet_fk_and_masses_match(built, hand):
    import pybullet as p

    spec, art = built(hand)
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(art.urdf), useFixedBase=True, physicsClientId=cid)
        joint_index, link_index = {}, {}
        for i in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, i, physicsClientId=cid)
            joint_index[info[1].decode()] = i
            link_index[info[12].decode()] = i
        assert set(spec.joint_names) <= set(joint_index)
        # Every link has the mass the build computed (a link without <inertial> would get 1 kg).
        masses = {name: p.getDynamicsInfo(body, i, physicsClientId=cid)[0] for name, i in link_index.items()}
        # A fixed base reports mass 0; load the hand floating once to read the palm's.
        free = p.loadURDF(str(art.urdf), useFixedBase=False, physicsClientId=cid)
        masses[spec.palm_link] = p.getDynamicsInfo(free, -1, physicsClientId=cid)[0]
        for link, m in masses.items():
            expected = art.summary["mass_kg"].get(link, 1e-6)  # tips carry 1e-6 kg
            assert m == pytest.approx(expected, rel=1e-6), link
        worst_p = worst_r = 0.0
        for q in random_postures(spec, seed=1):
            for name, v in zip(spec.joint_names, q):
                p.resetJointState(body, joint_index[name], v, physicsClientId=cid)
            ref = spec.fk(q)
            for name in spec.frame_names:
                ls = p.getLinkState(body, link_index[name], computeForwardKinematics=True, physicsClientId=cid)
                R = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
                worst_p = max(worst_p, np.linalg.norm(np.array(ls[4]) - ref[name][:3, 3]))
                worst_r = max(worst_r, rotation_angle(R, ref[name][:3, :3]))
        assert worst_p < POS_TOL_M and worst_r < ROT_TOL_RAD, (worst_p, worst_r)
    finally:
        p.disconnect(cid)


@pytest.mark.parametrize("hand", SHIPPED_HANDS)
def test_mujoco_loads_urdf_and_matches(built, hand):
    import mujoco

    spec, art = built(hand)
    model = mujoco.MjModel.from_xml_path(str(art.urdf))
    data = mujoco.MjData(model)
    assert model.njnt == spec.n_joints
    assert model.nbody == 1 + 1 + len(spec.frame_names)  # world, palm, links and tips
    # One mesh per file the URDF names (a DH hand: the visual and collision mesh of the palm and every link).
    assert model.nmesh == len(set(re.findall(r'filename="([^"]+)"', art.urdf.read_text())))
    if spec.imported is None:
        assert model.nmesh == 2 * (1 + spec.n_joints)
    total = float(model.body_mass.sum())
    masses = art.summary["mass_kg"]
    frames_only = sum(1 for n in spec.link_names if n not in masses)  # a DH hand's tips: 1e-6 kg each
    assert total == pytest.approx(sum(v for k, v in masses.items() if k != "total") + 1e-6 * frames_only, rel=1e-9)
    qadr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in spec.joint_names]
    bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in spec.frame_names]
    worst_p = worst_r = 0.0
    for q in random_postures(spec, seed=2):
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        ref = spec.fk(q)
        for name, b in zip(spec.frame_names, bodies):
            worst_p = max(worst_p, np.linalg.norm(data.xpos[b] - ref[name][:3, 3]))
            worst_r = max(worst_r, rotation_angle(data.xmat[b].reshape(3, 3), ref[name][:3, :3]))
    assert worst_p < POS_TOL_M and worst_r < ROT_TOL_RAD, (worst_p, worst_r)


def test_pinocchio_jacobian_matches_finite_differences_of_dh(built):
    from handpipe.model.kinematics import PinocchioHand

    spec, art = built("human_hand")
    ph = PinocchioHand.from_urdf(art.urdf, spec.joint_names, spec.frame_names)
    h = 1e-6
    for q in random_postures(spec, n=5, seed=4):
        for frame in ("index_tip", "thumb_tip", "little_l3"):
            J = ph.jacobian(q, frame)
            numeric = np.zeros((3, spec.n_joints))
            for k in range(spec.n_joints):
                dq = np.zeros(spec.n_joints)
                dq[k] = h
                numeric[:, k] = (spec.fk(q + dq)[frame][:3, 3] - spec.fk(q - dq)[frame][:3, 3]) / (2 * h)
            np.testing.assert_allclose(J[:3], numeric, atol=1e-8)
            # Angular part: each joint's column is its axis (z of its link frame) for joints before the frame.
            finger = frame.split("_")[0]
            for k, name in enumerate(spec.joint_names):
                if name.startswith(finger + "_"):
                    link = spec.fk(q)[f"{name.replace('_j', '_l')}"]
                    idx = int(name.split("_j")[1])
                    target = int(frame.split("_l")[1]) if "_l" in frame else 99
                    expected = link[:3, 2] if idx <= target else np.zeros(3)
                    np.testing.assert_allclose(J[3:, k], expected, atol=1e-12)
                else:
                    np.testing.assert_allclose(J[:, k], 0.0, atol=1e-15)


def test_mass_matrix_is_symmetric_and_matches_rnea(built):
    from handpipe.model.kinematics import PinocchioHand

    spec, art = built("human_hand")
    ph = PinocchioHand.from_urdf(art.urdf, spec.joint_names, spec.frame_names)
    ph.set_gravity([0, 0, -9.81])
    rng = np.random.default_rng(12)
    for q in random_postures(spec, n=5, seed=13):
        M = ph.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0
        qdd = rng.normal(size=spec.n_joints)
        zero = np.zeros(spec.n_joints)
        # M qdd = RNEA(q, 0, qdd) - RNEA(q, 0, 0): the inertia part of inverse dynamics.
        np.testing.assert_allclose(M @ qdd, ph.rnea(q, zero, qdd) - ph.rnea(q, zero, zero), atol=1e-12)
