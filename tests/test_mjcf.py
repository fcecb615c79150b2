"""hand.mjcf.xml: MuJoCo's own model of every shipped hand agrees with handpipe.

Kinematics (bodies, tendon lengths, moment arms) must agree to 1e-9 m at random
postures within the joint limits; springs, damping, tendon parameters and
couplings must be the hand's; the file must load from the build folder alone
and be byte-identical across builds.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml

from conftest import HANDS_DIR, SHIPPED_HANDS, TENDON_HANDS
from handpipe.compile.build import MJCF_NAME, build
from handpipe.compile.mjcf import coupling_name, length_offset, mjcf_text, site_name, wrap_name
from handpipe.model.kinematics import PinocchioHand
from handpipe.model.resolve import load_hand
from handpipe.model.tendons import TendonKinematics

import mujoco  # noqa: E402

N_POSTURES = 100
TOL = 1e-9  # m (positions, lengths, moment arms), and for rotation matrix entries


def _load(art):
    return mujoco.MjModel.from_xml_path(str(art.out_dir / MJCF_NAME))


def _postures(hand, n=N_POSTURES, seed=0):
    lim = hand.joint_limits
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], size=(n, hand.n_joints))


class Mj:
    """The exported model of a hand with handpipe's joint order mapped onto qpos and dofs."""

    def __init__(self, hand, model):
        self.hand, self.m, self.d = hand, model, mujoco.MjData(model)
        ids = [model.joint(j).id for j in hand.joint_names]
        self.jid = np.array(ids)
        self.qadr = model.jnt_qposadr[ids]
        self.dadr = model.jnt_dofadr[ids]
        self.tid = np.array([model.tendon(t.name).id for t in hand.tendons], dtype=int)

    def set(self, q):
        self.d.qpos[:] = 0.0
        self.d.qvel[:] = 0.0
        self.d.qpos[self.qadr] = q
        mujoco.mj_forward(self.m, self.d)

    def ten_J(self):
        m = self.m
        J = np.zeros((m.ntendon, m.nv))
        if m.ntendon:
            mujoco.mju_sparse2dense(J, self.d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        return J[self.tid][:, self.dadr]


@pytest.fixture(scope="module")
def exported(built):
    cache = {}

    def get(name):
        if name not in cache:
            hand, art = built(name)
            cache[name] = (hand, art, Mj(hand, _load(art)))
        return cache[name]

    return get


def _variant(tmp_path, name, edit):
    """A shipped hand with its YAML edited by ``edit(doc)``, built into ``tmp_path``."""
    doc = yaml.safe_load((HANDS_DIR / f"{name}.yaml").read_text())
    edit(doc)
    path = tmp_path / f"{name}_variant.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    hand = load_hand(path)
    art = build(hand, tmp_path / "build")
    return hand, art, Mj(hand, _load(art))


def _variant_gripper(doc):
    doc["tendons"][0].pop("stiffness")  # inextensible spatial tendon: a length limit
    doc["tendons"][1]["pretension"] = 5.0  # slack length below the rest length
    doc["tendons"][2]["damping"] = 3.0


def _variant_paper(doc):
    doc["couplings"][0]["offset"] = 7.5  # degrees
    doc["couplings"][0]["ratio"] = 0.6


# --- the file ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED_HANDS)
def test_mjcf_loads_from_the_build_folder_alone(tmp_path, built, name):
    hand, art = built(name)
    text = (art.out_dir / MJCF_NAME).read_text()
    assert str(art.out_dir) not in text and "meshdir=\"meshes\"" in text
    assert art.summary["files_sha256"][MJCF_NAME]  # listed in build.json
    moved = tmp_path / "elsewhere"
    shutil.copytree(art.out_dir, moved)
    m = mujoco.MjModel.from_xml_path(str(moved / MJCF_NAME))
    assert m.nbody == 1 + len(hand.link_names)  # world + every link and tip (no static fusing)
    assert {m.body(i).name for i in range(1, m.nbody)} == set(hand.link_names)
    assert {m.joint(i).name for i in range(m.njnt)} == set(hand.joint_names)
    assert [m.tendon(i).name for i in range(m.ntendon)] == list(hand.tendon_names)
    assert m.nmesh == art.summary["counts"]["meshes"]
    # a site per via point, and one per wrap surface's side point
    n_sites = sum(len(t.path) + sum(w.side is not None for w in t.wraps) for t in hand.tendons if t.kind == "path")
    assert m.nsite == n_sites


@pytest.mark.parametrize("name", SHIPPED_HANDS)
def test_building_twice_gives_identical_mjcf_bytes(tmp_path, built, name):
    hand, art = built(name)
    again = build(load_hand(HANDS_DIR / f"{name}.yaml"), tmp_path / "again")
    assert (again.out_dir / MJCF_NAME).read_bytes() == (art.out_dir / MJCF_NAME).read_bytes()
    # From the files on disk (URDF path + mesh folder) the text is the same as from memory.
    assert mjcf_text(hand, art.urdf, art.mesh_dir) == (art.out_dir / MJCF_NAME).read_text()


# --- kinematics ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED_HANDS)
def test_bodies_match_handpipe_fk(exported, name):
    hand, art, mj = exported(name)
    worst = 0.0
    for q in _postures(hand):
        mj.set(q)
        frames = hand.fk(q)
        frames[hand.palm_link] = np.eye(4)
        for link in hand.link_names:
            b = mj.m.body(link).id
            T = frames[link]
            worst = max(worst, np.abs(mj.d.xpos[b] - T[:3, 3]).max(), np.abs(mj.d.xmat[b].reshape(3, 3) - T[:3, :3]).max())
    assert worst < TOL


@pytest.mark.parametrize("name", TENDON_HANDS)
def test_tendon_lengths_and_moment_arms_match_handpipe(exported, name):
    hand, art, mj = exported(name)
    kin = TendonKinematics(hand, PinocchioHand.from_urdf_text(art.urdf.read_text(), hand.joint_names, hand.link_names))
    offset = np.array([length_offset(t) for t in hand.tendons])
    spatial = np.array([t.kind == "path" for t in hand.tendons])
    assert np.all(offset[spatial] == 0.0)
    Q = _postures(hand)
    # All postures in one call (vectorised numpy) as well as one by one (through Pinocchio).
    L_all, R_all = kin.evaluate_batch(Q)
    for k, q in enumerate(Q):
        mj.set(q)
        lengths, R = kin.evaluate(q)
        for l_k, R_k in ((lengths, R), (L_all[k], R_all[k])):
            # spatial tendons: the same length; fixed tendons: MuJoCo has no constant term, l - free_length.
            np.testing.assert_allclose(mj.d.ten_length[mj.tid], l_k + offset, rtol=0, atol=TOL)
            # MuJoCo's ten_J = dl/dq, handpipe's R = -dl/dq.
            np.testing.assert_allclose(-mj.ten_J(), R_k, rtol=0, atol=TOL)


@pytest.mark.parametrize("name", TENDON_HANDS)
def test_tendon_routing(exported, name):
    hand, art, mj = exported(name)
    m = mj.m
    for t, tid in zip(hand.tendons, mj.tid):
        adr, num = m.tendon_adr[tid], m.tendon_num[tid]
        types, objs, prm = m.wrap_type[adr : adr + num], m.wrap_objid[adr : adr + num], m.wrap_prm[adr : adr + num]
        if t.kind == "path":
            # sites in path order, a wrap geom after the site it follows (its side site in wrap_prm)
            after = {w.after: (i, w) for i, w in enumerate(t.wraps)}
            expect = []
            for k in range(len(t.path)):
                expect.append((mujoco.mjtWrap.mjWRAP_SITE, site_name(t.name, k)))
                if k in after:
                    kind = mujoco.mjtWrap.mjWRAP_CYLINDER if after[k][1].kind == "cylinder" else mujoco.mjtWrap.mjWRAP_SPHERE
                    expect.append((kind, wrap_name(t.name, after[k][0])))
            names = [m.site(i).name if ty == mujoco.mjtWrap.mjWRAP_SITE else m.geom(i).name for ty, i in zip(types, objs)]
            assert list(zip(types, names)) == expect
            for i, w in enumerate(t.wraps):
                g = m.geom(wrap_name(t.name, i))
                assert m.body(g.bodyid[0]).name == w.link and g.size[0] == w.radius
                assert g.contype[0] == 0 and g.conaffinity[0] == 0
            for k, (link, xyz) in enumerate(t.path):
                s = m.site(site_name(t.name, k))
                assert m.body(s.bodyid[0]).name == link
                np.testing.assert_array_equal(s.pos, xyz)
        else:
            crossed = [j for j, r in zip(hand.joint_names, t.moment_arms) if r != 0]
            assert np.all(types == mujoco.mjtWrap.mjWRAP_JOINT)
            assert [m.joint(i).name for i in objs] == crossed
            np.testing.assert_array_equal(prm, [-r for r in t.moment_arms if r != 0])


# --- passive elements ----------------------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED_HANDS)
def test_joint_springs_damping_and_limits(exported, name):
    hand, art, mj = exported(name)
    m, ts = mj.m, hand.tendon_set
    np.testing.assert_array_equal(m.jnt_stiffness[mj.jid], ts.joint_stiffness)
    np.testing.assert_array_equal(m.qpos_spring[mj.qadr], ts.joint_rest)
    # Damping as handpipe's, except a coupled follower's, which sits on its leader times ratio^2.
    expected = np.array(ts.joint_damping, dtype=float)
    for c in ts.couplings:
        expected[c.leader] += c.ratio**2 * expected[c.follower]
        expected[c.follower] = 0.0
    np.testing.assert_allclose(m.dof_damping[mj.dadr], expected, rtol=1e-15)
    assert not m.jnt_stiffnesspoly.any() and not m.dof_dampingpoly.any()
    np.testing.assert_array_equal(m.jnt_range[mj.jid], hand.joint_limits)
    assert m.jnt_limited[mj.jid].all()
    assert not m.qpos0.any()  # ref = 0: couplings and springs are in handpipe's angles


def _check_tendon_parameters(hand, mj):
    m = mj.m
    for t, tid in zip(hand.tendons, mj.tid):
        shift = length_offset(t)
        lo, hi = m.tendon_lengthspring[tid]
        assert hi == pytest.approx(t.slack_length + shift, abs=1e-15)
        assert lo <= hi
        assert m.tendon_damping[tid] == t.damping
        if t.stiffness is None:
            assert m.tendon_stiffness[tid] == 0.0 and m.tendon_limited[tid]
            assert m.tendon_range[tid][1] == pytest.approx(t.rest_length + shift, abs=1e-15)
        else:
            assert m.tendon_stiffness[tid] == t.stiffness and not m.tendon_limited[tid]
        assert m.tendon_actfrclimited[tid]
        np.testing.assert_array_equal(m.tendon_actfrcrange[tid], [-t.tension_limits[1], 0.0])  # the lowest tension is no clamp


def _check_passive_forces(hand, mj, postures=None):
    """At rest (qvel = 0): joint springs plus handpipe's pull-only tendon law, tau = R^T f.

    Returns how many (posture, tendon) pairs carried tension.
    """
    kin = TendonKinematics(hand)
    ts = hand.tendon_set
    worst = 0.0
    stretched = 0
    for q in _postures(hand, seed=1) if postures is None else postures:
        mj.set(q)
        lengths, R = kin.evaluate(q)
        f = np.array([
            # pull-only; a push-pull spring element (pushes) also pushes below its rest length
            (t.stiffness * (l - t.rest_length) if t.pushes else max(0.0, t.pretension + t.stiffness * (l - t.rest_length)))
            if t.stiffness is not None else 0.0
            for t, l in zip(hand.tendons, lengths)
        ])
        stretched += int((f > 0).sum())
        tau = -ts.joint_stiffness * (q - ts.joint_rest) + R.T @ f
        scale = max(np.abs(tau).max(), 1e-12)
        worst = max(worst, np.abs(mj.d.qfrc_passive[mj.dadr] - tau).max() / scale)
    assert worst < 1e-9
    return stretched


def _check_inextensible_limits(hand, mj, postures=None):
    """An inextensible tendon longer than its rest length violates a tendon limit by exactly that much.

    Returns how many (posture, tendon) pairs violated it.
    """
    kin = TendonKinematics(hand)
    d = mj.d
    violated = 0
    for q in _postures(hand, seed=3) if postures is None else postures:
        mj.set(q)
        lengths = kin.lengths(q)
        rows = np.flatnonzero(d.efc_type == mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)
        for t, tid, l in zip(hand.tendons, mj.tid, lengths):
            mine = rows[d.efc_id[rows] == tid]
            if t.stiffness is not None or l < t.rest_length - 1e-12:
                assert len(mine) == 0
            elif l > t.rest_length + 1e-12:
                (row,) = mine
                assert d.efc_pos[row] == pytest.approx(t.rest_length - l, abs=TOL)
                violated += 1
    return violated


@pytest.mark.parametrize("name", SHIPPED_HANDS)
def test_tendon_springs_pull_only_and_limits(exported, name):
    hand, art, mj = exported(name)
    _check_tendon_parameters(hand, mj)
    # gripper3's flexors only slacken within its limits; the joint-driven imported hands have no tendons
    assert _check_passive_forces(hand, mj) > 0 or name == "gripper3" or not hand.tendons
    violated = _check_inextensible_limits(hand, mj)
    assert violated > 0 if name == "paper_hand" else violated == 0  # f2's four tendons are inextensible


def test_tendon_variants(tmp_path):
    """Inextensible spatial tendon (length limit), pretension (slack < rest), tendon damping."""
    hand, art, mj = _variant(tmp_path, "gripper3", _variant_gripper)
    assert hand.tendons[0].stiffness is None and hand.tendons[1].slack_length < hand.tendons[1].rest_length
    _check_tendon_parameters(hand, mj)
    # Near the open reference posture the pretensioned flexor is still taut (slack 2.5 mm below rest).
    lim = hand.joint_limits
    near_open = lim[:, 0] + 0.02 * (lim[:, 1] - lim[:, 0]) * np.random.default_rng(4).uniform(size=(N_POSTURES, hand.n_joints))
    assert _check_passive_forces(hand, mj, near_open) > 0
    # Over the whole range the elastic flexors are taut in some postures and slack in others:
    # the force comparison covered both regimes of the pull-only law.
    taut = _check_passive_forces(hand, mj)
    assert 0 < taut < 2 * N_POSTURES, taut
    # Within the joint limits the inextensible flexor is never longer than at the open reference
    # (flexing shortens it); past the lower limits (hyperextended) it is, and MuJoCo's length
    # limit is violated by exactly the excess in every such posture.
    assert _check_inextensible_limits(hand, mj) == 0
    beyond = lim[:, 0] - np.random.default_rng(5).uniform(0.05, 0.3, size=(N_POSTURES, hand.n_joints))
    assert _check_inextensible_limits(hand, mj, beyond) == N_POSTURES


# --- couplings -----------------------------------------------------------------------------


def _check_coupling_equalities(hand, mj):
    m, d = mj.m, mj.d
    couplings = hand.tendon_set.couplings
    assert m.neq == len(couplings)
    for c in couplings:
        follower, leader = hand.joint_names[c.follower], hand.joint_names[c.leader]
        eq = m.equality(coupling_name(follower))
        assert eq.type[0] == mujoco.mjtEq.mjEQ_JOINT
        assert m.joint(eq.obj1id[0]).name == follower and m.joint(eq.obj2id[0]).name == leader
        np.testing.assert_array_equal(eq.data[:5], [c.offset, c.ratio, 0, 0, 0])
    # The constraint's residual is handpipe's coupling error q_f - (ratio q_l + offset) at any posture.
    for q in _postures(hand, seed=2):
        mj.set(q)
        rows = np.flatnonzero(d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
        for c in couplings:
            eq_id = m.equality(coupling_name(hand.joint_names[c.follower])).id
            (row,) = rows[d.efc_id[rows] == eq_id]
            assert d.efc_pos[row] == pytest.approx(q[c.follower] - (c.ratio * q[c.leader] + c.offset), abs=1e-12)


def _coupling_settles(hand, mj, steps=500):
    """Start 0.6 rad off the coupling and let the equality alone pull the joints onto it.

    Gravity, springs and contacts are switched off so that the equality is the only
    force. MuJoCo's equality is soft (default solref: time constant 0.02 s, critically
    damped) and is solved before Euler integrates the joint damping implicitly: for the
    light follower of the paper hand (inertia ~6e-7 kg m^2 against h * damping = 4e-6)
    only about M / (M + h D) ~ 1/8 of each correction survives, so the error decays over
    a few hundred ms instead of 20 ms (measured: ~1e-3 rad after 300 steps). After 500
    steps (1 s) the error must stay below 5e-3 rad, < 1 % of the 0.6 rad start; a coupling
    with joints swapped or the ratio inverted would leave ~0.1 rad at the posture reached.
    """
    m = mj.m
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_GRAVITY | mujoco.mjtDisableBit.mjDSBL_SPRING
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    d = mujoco.MjData(m)
    for c in hand.tendon_set.couplings:
        mujoco.mj_resetData(m, d)
        q = hand.tendon_set.reference.copy()
        lo, hi = hand.joint_limits[c.leader]
        q[c.leader] = lo + 0.65 * (hi - lo)
        q[c.follower] = c.ratio * q[c.leader] + c.offset - 0.6
        d.qpos[mj.qadr] = q
        err = []
        for _ in range(steps):
            mujoco.mj_step(m, d)
            qf, ql = d.qpos[mj.qadr[c.follower]], d.qpos[mj.qadr[c.leader]]
            err.append(qf - (c.ratio * ql + c.offset))
        assert abs(err[0]) > 0.3
        assert np.abs(err[-100:]).max() < 5e-3
        assert abs(ql - (c.ratio * qf + c.offset)) > 0.05  # not the swapped relation
        assert abs(qf - (ql / c.ratio - c.offset / c.ratio)) > 0.05  # not the inverted ratio


def test_couplings_are_joint_equalities(exported):
    coupled = [n for n in SHIPPED_HANDS if exported(n)[0].tendon_set.couplings]
    # the Aero hand's PIP = DIP and thumb MCP = IP, the Shadow hand's J0 = 1.14 J1 (its fixed coupling tendons)
    assert coupled == ["aero_hand", "paper_hand", "shadow_hand"]
    for name in SHIPPED_HANDS:
        hand, art, mj = exported(name)
        _check_coupling_equalities(hand, mj)
    hand, art, mj = exported("paper_hand")
    _coupling_settles(hand, Mj(hand, _load(art)))


def test_coupling_with_offset(tmp_path):
    hand, art, mj = _variant(tmp_path, "paper_hand", _variant_paper)
    (c,) = hand.tendon_set.couplings
    assert c.offset == pytest.approx(np.deg2rad(7.5)) and c.ratio == 0.6
    _check_coupling_equalities(hand, mj)
    _coupling_settles(hand, mj)


def test_exported_hand_has_no_self_contact_at_rest(tmp_path):
    import mujoco

    from handpipe.compile.build import build
    from handpipe.model.resolve import load_hand

    for name in ("paper_hand", "human_hand", "thumb_index"):
        spec = load_hand(HANDS_DIR / f"{name}.yaml")
        art = build(spec, tmp_path / name)
        model = mujoco.MjModel.from_xml_path(str(art.out_dir / "hand.mjcf.xml"))
        data = mujoco.MjData(model)
        for j, v in zip(spec.joint_names, spec.tendon_set.reference):
            data.qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]] = v
        mujoco.mj_forward(model, data)
        assert data.ncon == 0, (name, data.ncon)


def test_a_lowest_tension_above_zero_builds_and_leaves_mujocos_force_range_holding_zero(tmp_path):
    """tension_limits [5, 60] N (a tendon kept taut by statics): MuJoCo refuses a force range without 0
    ('invalid actuatorfrcrange'), so the export clamps to (-60, 0) and the hand builds (fuzz finding, issue 11)."""
    text = (HANDS_DIR / "gripper3.yaml").read_text()
    assert text.count("tension_limits: [0, 60]") == 3
    (tmp_path / "g.yaml").write_text(text.replace("tension_limits: [0, 60]", "tension_limits: [5, 60]"))
    hand = load_hand(tmp_path / "g.yaml")
    assert all(t.tension_limits == (5.0, 60.0) for t in hand.tendons)
    m = mujoco.MjModel.from_xml_path(str(build(hand, tmp_path / "out").out_dir / MJCF_NAME))
    tid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, t.name) for t in hand.tendons]
    np.testing.assert_array_equal(m.tendon_actfrcrange[tid], [[-60.0, 0.0]] * 3)



def test_exported_coupling_holds_under_gravity_and_springs(exported):
    """The build's MJCF alone in MuJoCo, at its own time step, with its own springs and damping,
    under gravity in three directions: the coupling holds within 0.5 deg. As MuJoCo's defaults
    left it (its solref 0.02 s, the follower's damping on the follower) it drifted 7.7 deg with
    gravity along -y; stiff alone, 19.6 deg."""
    import mujoco

    from handpipe.compile.mjcf import STIFF_SOLIMP, stiff_solref

    hand, art, _ = exported("paper_hand")
    m = mujoco.MjModel.from_xml_path(str(art.urdf.parent / "hand.mjcf.xml"))
    np.testing.assert_allclose(m.eq_solref, [stiff_solref(m.opt.timestep)])
    np.testing.assert_allclose(m.eq_solimp, [STIFF_SOLIMP])
    mj = Mj(hand, m)
    (c,) = hand.tendon_set.couplings
    d = mujoco.MjData(m)
    worst, bent = 0.0, 0.0
    for g in ([0, 0, -9.81], [0, -9.81, 0], [9.81, 0, 0]):
        m.opt.gravity[:] = g
        mujoco.mj_resetData(m, d)
        for _ in range(2000):  # 4 s at the file's 2 ms
            mujoco.mj_step(m, d)
            ql, qf = d.qpos[mj.qadr[c.leader]], d.qpos[mj.qadr[c.follower]]
            worst = max(worst, abs(qf - (c.ratio * ql + c.offset)))
        bent = max(bent, abs(d.qpos[mj.qadr[c.leader]]))
    assert bent > np.deg2rad(5)  # gravity really bent the coupled finger against its springs
    assert worst < np.deg2rad(0.5), np.rad2deg(worst)
