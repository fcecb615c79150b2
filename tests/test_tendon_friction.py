"""Tendon friction along the route: the capstan law at a wrap, a pulley and a Bowden sheath, in
statics and dynamics, against closed forms and geometry computed here; frictionless hands are
unchanged bit for bit."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.optimize import brentq

from conftest import HANDS_DIR
from handpipe.config.hand import HandConfig
from handpipe.model.resolve import load_hand, resolve_hand
from handpipe.model.statics import Statics
from handpipe.model.tendons import TendonKinematics


def one_joint_hand(tendons, stiffness=0.3, extra=None):
    """A one-joint finger (index2, 40 mm) in mm/deg, joint spring [N m/rad], the given tendons."""
    cfg = {
        "name": "one", "units": "mm", "angles": "deg",
        "fingers": [{"name": "f", "type": "index2", "lengths": [40], "joint_limits": [[-90, 170]]}],
        "joints": {"f_j1": {"stiffness": stiffness}},
        "tendons": tendons,
        **(extra or {}),
    }
    return resolve_hand(HandConfig.model_validate(cfg))


# ------------------------------------------------------------------ capstan on a wrap
def _palm_from_l1(kin, xyz_l1_mm):
    """A point given in f_l1's frame at q = 0, in the palm frame [mm]."""
    T = kin.pin.fk(np.zeros(1))["f_l1"]
    return (T[:3, :3] @ (np.asarray(xyz_l1_mm) * 1e-3) + T[:3, 3]) * 1e3


def _planar_wrap_angle(A, B, C, r, side):
    """Swept angle [rad] of the shortest path A -> circle (C, r) -> B going round the side of
    ``side``, all 2D: tangent points at acos(r/|P-C|) from each end, the arc between them."""
    a, b, sa = (math.atan2(*(P - C)[::-1]) for P in (A, B, side))
    alpha_a, alpha_b = math.acos(r / np.linalg.norm(A - C)), math.acos(r / np.linalg.norm(B - C))
    for s in (1.0, -1.0):
        phi = (s * (b - a) - alpha_a - alpha_b) % (2 * math.pi)
        t0 = a + s * alpha_a
        if (s * (sa - t0)) % (2 * math.pi) < phi:
            return phi, t0, s
    raise AssertionError("no direction passes the side point")


@pytest.mark.parametrize("mu", [0.1, 0.35])
def test_capstan_over_a_fixed_cylinder_pull_and_release(mu):
    # A tendon from the palm round a cylinder fixed on the palm (axis = the joint axis) to an
    # insertion on the finger: T_motor / T_insertion = exp(mu theta) when pulling, the inverse
    # when releasing, theta the wrap angle from the circle's tangents at the equilibrium, and
    # the insertion tension balances the joint spring through the last straight piece.
    probe = TendonKinematics(one_joint_hand([{"name": "t", "pulleys": [{"joint": "f_j1", "radius": 5}]}]))
    A, C, S = (_palm_from_l1(probe, p) for p in ([-20, 14, 0], [-8, 5, 0], [-8, -10, 0]))
    axis = probe.pin.fk(np.zeros(1))["f_l1"][:3, 2]
    hand = one_joint_hand([{
        "name": "t",
        "path": [
            {"link": "palm", "xyz": A.tolist()},
            {"link": "palm", "xyz": C.tolist(), "wrap": "cylinder", "radius": 4, "axis": axis.tolist(),
             "side": S.tolist(), "friction": mu},
            {"link": "f_l1", "xyz": [20, 8, 0]},
        ],
    }])
    kin = TendonKinematics(hand)
    st = Statics(kin)
    for branch, sign in (("pull", 1.0), ("release", -1.0)):
        res = st.forward({"t": 0.004}, branch=branch)
        assert res.converged and res.iterations > 1
        q = float(res.q[0])
        assert q > 0.1  # the pull flexed the finger
        # Geometry at the equilibrium, in f_l1's plane at q = 0 (the joint turns about its z).
        T0 = kin.pin.fk(np.zeros(1))["f_l1"]
        T = kin.pin.fk(res.q)["f_l1"]
        to2d = lambda p_palm: ((p_palm - T0[:3, 3]) @ T0[:3, :3])[:2]  # noqa: E731
        B_palm = T[:3, :3] @ np.array([0.020, 0.008, 0.0]) + T[:3, 3]
        theta, t1_ang, s = _planar_wrap_angle(to2d(A * 1e-3), to2d(B_palm), to2d(C * 1e-3), 0.004, to2d(S * 1e-3))
        assert [c[2] for c in kin.contacts(res.q)[0]] == pytest.approx([theta], abs=1e-12)
        motor, ins = float(res.tensions[0]), float(res.insertion_tensions[0])
        assert motor > 0.5
        assert motor / ins == pytest.approx(math.exp(sign * mu * theta), rel=1e-9)
        # The last piece leaves the circle at t1 toward B: its force on B times the lever.
        t1 = to2d(C * 1e-3) + 0.004 * np.array([math.cos(t1_ang + s * theta), math.sin(t1_ang + s * theta)])
        B2 = to2d(B_palm)
        d = (t1 - B2) / np.linalg.norm(t1 - B2)
        lever = B2 - to2d(T0[:3, 3])  # the joint sits at f_l1's origin
        torque = ins * (lever[0] * d[1] - lever[1] * d[0])
        assert torque == pytest.approx(0.3 * q, rel=1e-6)


# ------------------------------------------------------------------ pulley: closed form
def _pulley_finger(mu, wrap0_deg=30.0):
    return one_joint_hand([{
        "name": "t", "stiffness": 2000,
        "pulleys": [{"joint": "f_j1", "radius": 10, "friction": mu, "wrap_angle": wrap0_deg}],
    }])


def _closed_form_q(u, mu, sigma, r=0.01, kt=2000.0, kj=0.3, wrap0=math.radians(30)):
    """k_j q = r k_t (u - r q) exp(-sigma mu (wrap0 + q)), solved for q."""
    return brentq(lambda q: kj * q - r * kt * (u - r * q) * math.exp(-sigma * mu * (wrap0 + q)), 0.0, u / r, xtol=1e-15)


def test_pulley_friction_branches_match_the_closed_form_and_widen_with_mu():
    widths = []
    for mu in (0.1, 0.3):
        st = Statics(TendonKinematics(_pulley_finger(mu)))
        q_pull = float(st.forward({"t": 0.01}, branch="pull").q[0])
        q_rel = float(st.forward({"t": 0.01}, branch="release").q[0])
        assert q_pull == pytest.approx(_closed_form_q(0.01, mu, 1.0), abs=1e-6)
        assert q_rel == pytest.approx(_closed_form_q(0.01, mu, -1.0), abs=1e-6)
        widths.append(q_rel - q_pull)
        # The swept loop: pulling in to 12 mm and paying out again follows the pull branch, then,
        # past the dead band (a few presliding lengths), the release branch.
        us = np.r_[np.linspace(0, 0.012, 13), np.linspace(0.012, 0, 13)[1:]]
        loop = st.hysteresis("t", us)
        assert loop.converged.all()
        for k in (6, 12):  # 6 and 12 mm on the way in
            assert loop.q[k, 0] == pytest.approx(_closed_form_q(us[k], mu, 1.0), abs=1e-6)
        for k in (18, 22):  # 6 and 2 mm on the way out
            assert loop.sigma[k, 0] == pytest.approx(-1.0, abs=1e-6)  # Dahl: -1 + 2 exp(-x / delta)
            assert loop.q[k, 0] == pytest.approx(_closed_form_q(us[k], mu, -1.0), abs=1e-6)
    print("widths", widths)
    assert widths[1] > 2.5 * widths[0] > 0  # capstan: the loop opens ~ with mu


# ------------------------------------------------------------------ frictionless: unchanged
def test_zero_friction_is_bitwise_the_frictionless_hand():
    src = yaml.safe_load((HANDS_DIR / "gripper3.yaml").read_text())
    zero = yaml.safe_load((HANDS_DIR / "gripper3.yaml").read_text())
    for t in zero["tendons"]:
        for p in t["path"][1:-1]:
            p["friction"] = 0.0
    a, b = (resolve_hand(HandConfig.model_validate(c)) for c in (src, zero))
    ka, kb = TendonKinematics(a), TendonKinematics(b)
    assert not kb.has_friction
    rng = np.random.default_rng(3)
    for q in rng.uniform(a.joint_limits[:, 0], a.joint_limits[:, 1], size=(5, a.n_joints)):
        La, Ra = ka.evaluate(q)
        Lb, Rb = kb.evaluate(q)
        assert La.tobytes() == Lb.tobytes() and Ra.tobytes() == Rb.tobytes()
    fa = Statics(ka).forward({"close": 0.012})
    fb = Statics(kb).forward({"close": 0.012}, branch="pull")
    assert fa.q.tobytes() == fb.q.tobytes() and fa.tensions.tobytes() == fb.tensions.tobytes()


# ------------------------------------------------------------------ Bowden sheath
SHEATH = {"bend": 180, "friction": 0.1}


def test_sheath_transmits_exp_minus_mu_bend_in_statics():
    hand = one_joint_hand([{"name": "t", "pulleys": [{"joint": "f_j1", "radius": 10}], "sheath": SHEATH}])
    st = Statics(TendonKinematics(hand))
    res = st.forward({"t": 0.005}, branch="pull")
    assert float(res.insertion_tensions[0] / res.tensions[0]) == pytest.approx(math.exp(-0.1 * math.pi), rel=1e-12)
    assert 0.01 * float(res.insertion_tensions[0]) == pytest.approx(0.3 * float(res.q[0]), rel=1e-7)
    inv_up = st.inverse(res.q, branch="pull")
    inv_down = st.inverse(res.q, branch="release")
    hold = 0.3 * float(res.q[0]) / 0.01
    assert float(inv_up.tensions[0]) == pytest.approx(hold * math.exp(0.1 * math.pi), rel=1e-9)
    assert float(inv_down.tensions[0]) == pytest.approx(hold * math.exp(-0.1 * math.pi), rel=1e-9)
    assert float(inv_down.insertion_tensions[0]) == pytest.approx(hold, rel=1e-9)
    mid = st.inverse(res.q, sigma=[0.5])  # partway round: between the branches, by the same law
    assert float(mid.tensions[0]) == pytest.approx(hold * math.exp(0.05 * math.pi), rel=1e-9)


def test_sheath_compliance_is_in_series_with_the_tendon():
    # An inextensible tendon in a sheath of compliance 0.5 mm/N pulls like a 2000 N/m spring:
    # k_j q = r (u - r q) / c exp(-mu pi) on the pull branch; an elastic one of 2000 N/m in
    # the same sheath like 1000 N/m.
    for tendon_k, k_eff in ((None, 2000.0), (2000.0, 1000.0)):
        t = {"name": "t", "pulleys": [{"joint": "f_j1", "radius": 10}], "sheath": dict(SHEATH, compliance=0.5)}
        if tendon_k is not None:
            t["stiffness"] = tendon_k
        hand = one_joint_hand([t])
        assert hand.tendons[0].stiffness == pytest.approx(k_eff, rel=1e-12)
        q = float(Statics(TendonKinematics(hand)).forward({"t": 0.008}, branch="pull").q[0])
        loss = math.exp(-0.1 * math.pi)
        expected = brentq(lambda x: 0.3 * x - 0.01 * k_eff * (0.008 - 0.01 * x) * loss, 0.0, 0.8, xtol=1e-15)
        assert q == pytest.approx(expected, abs=1e-6)


def test_sheath_transmits_exp_minus_mu_bend_in_dynamics(tmp_path):
    hand = {
        "name": "sheathed", "units": "mm", "angles": "deg",
        "fingers": [{"name": "f", "type": "index2", "lengths": [40], "joint_limits": [[-90, 170]]}],
        "joints": {"f_j1": {"stiffness": 0.3, "damping": 0.01}},
        "tendons": [{"name": "t", "stiffness": 5000, "pulleys": [{"joint": "f_j1", "radius": 10}], "sheath": SHEATH}],
    }
    (tmp_path / "hand.yaml").write_text(yaml.safe_dump(hand))
    exp = {
        "name": "sheath_hold", "hand": "hand.yaml", "units": "mm", "angles": "deg",
        "physics": {"dt": 0.001, "duration": 1.5, "gravity": [0, 0, 0]},
        "drive": {"mode": "tendon", "interpolation": "linear",
                  "keyframes": [{"t": 0.0, "pull": {"t": 0}}, {"t": 0.5, "pull": {"t": 8}}]},
        "outputs": {"rate": 100},
    }
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(exp))
    from handpipe.simulate.experiment import load_experiment
    from handpipe.simulate.engine import simulate
    from handpipe.compile.build import build

    spec = load_experiment(tmp_path / "exp.yaml")
    art = build(spec.hand, tmp_path / "build")
    tr = simulate(spec, art.urdf).trajectory
    end = tr.at(1.5)
    q, motor, ins = end["q/f_j1"], end["tension_motor/t"], end["tension_insertion/t"]
    assert motor > 1.0 and end["friction_state/t"] > 0.99
    # The joint spring (no gravity, at rest) measures what reaches the finger: 0.3 q = r T_ins.
    assert 0.3 * q / 0.01 == pytest.approx(math.exp(-0.1 * math.pi) * motor, rel=0.01)
    assert ins == pytest.approx(math.exp(-0.1 * math.pi) * motor, rel=0.01)


# ------------------------------------------------------------------ config errors
@pytest.mark.parametrize(
    "item, needle",
    [
        ({"link": "f_l1", "xyz": [20, 8, 0], "friction": -0.1}, "greater than or equal to 0"),
        ({"link": "f_l1", "xyz": [20, 0, 0], "wrap": "cylinder", "radius": 0}, "greater than 0"),
        ({"link": "f_l1", "xyz": [20, 0, 0], "wrap": "cylinder", "radius": 5, "side": [20, 2, 0]}, "inside its radius"),
        ({"link": "f_l1", "xyz": [20, 0, 0], "wrap": "sphere", "radius": 5, "axis": [0, 0, 1]}, "a sphere has no axis"),
        ({"link": "f_l1", "xyz": [20, 0, 0], "radius": 5}, "belong to a wrap surface"),
    ],
)
def test_bad_route_items_are_errors_at_their_line(tmp_path, item, needle):
    from handpipe.errors import ConfigError

    hand = {
        "name": "bad", "units": "mm", "angles": "deg",
        "fingers": [{"name": "f", "type": "index2", "lengths": [40]}],
        "tendons": [{"name": "t", "path": [{"link": "palm", "xyz": [0, 5, -5]}, item, {"link": "f_l1", "xyz": [35, 5, 0]}]}],
    }
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump(hand, sort_keys=False, default_flow_style=None))
    with pytest.raises(ConfigError) as e:
        load_hand(path)
    text = str(e.value)
    assert needle in text and f"{path}:" in text and "tendons[0].path" in text, text


def test_sheath_bend_must_be_finite_and_given_once(tmp_path):
    from handpipe.errors import ConfigError

    base = {
        "name": "bad", "units": "mm", "angles": "deg",
        "fingers": [{"name": "f", "type": "index2", "lengths": [40]}],
    }
    for sheath, needle in (
        ({"friction": 0.1, "path": [[0, 0, 0], [0, 0, 0], [1, 0, 0]]}, "not finite"),
        ({"friction": 0.1}, "'bend' (an angle) or its 'path'"),
        ({"friction": 0.1, "bend": "inf"}, "sheath"),
    ):
        hand = dict(base, tendons=[{"name": "t", "pulleys": [{"joint": "f_j1", "radius": 5}], "sheath": sheath}])
        path = tmp_path / "hand.yaml"
        path.write_text(yaml.safe_dump(hand, sort_keys=False))
        with pytest.raises(ConfigError) as e:
            load_hand(path)
        assert needle in str(e.value) and f"{path}:" in str(e.value), str(e.value)


# ------------------------------------------------------------------ the shipped loop
def _friction_finger_run(tmp_path, scale):
    """The shipped friction_hysteresis experiment with every friction coefficient x scale:
    (experiment spec, simulation result)."""
    from handpipe.compile.build import build
    from handpipe.simulate.engine import simulate
    from handpipe.simulate.experiment import load_experiment

    hand = yaml.safe_load((HANDS_DIR / "friction_finger.yaml").read_text())
    for t in hand["tendons"]:
        for p in t["path"]:
            if "friction" in p:
                p["friction"] *= scale
        if "sheath" in t:
            t["sheath"]["friction"] *= scale
    d = tmp_path / f"x{scale}"
    d.mkdir()
    (d / "hand.yaml").write_text(yaml.safe_dump(hand))
    exp = yaml.safe_load((HANDS_DIR.parent / "experiments" / "friction_hysteresis.yaml").read_text())
    exp["hand"] = "hand.yaml"
    (d / "exp.yaml").write_text(yaml.safe_dump(exp))
    spec = load_experiment(d / "exp.yaml")
    return spec, simulate(spec, build(spec.hand, d / "build").urdf)


def _energy_balance_closes(spec, result) -> None:  # type: ignore[no-untyped-def]
    from handpipe.model.tension_law import TensionLaw

    hand, tr = spec.hand, result.trajectory
    t, q, qd = tr.time, tr.matrix("q"), tr.matrix("qd")
    gain = np.array([x.gain for x in hand.tendons])
    u = tr.matrix("u")[:, [hand.actuator_names.index(x.actuator) for x in hand.tendons]] * gain
    f, L = tr.matrix("tension_motor"), tr.matrix("length")
    work = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(u, axis=0)))
    damping = float(np.trapezoid((qd**2) @ np.asarray(hand.tendon_set.joint_damping), t))
    law = TensionLaw.for_dynamics(hand, spec.inextensible_stiffness)
    pin = hand.kinematics()
    pin.set_gravity(spec.world_T_hand[:3, :3].T @ spec.gravity)
    k, rest = np.asarray(hand.tendon_set.joint_stiffness), np.asarray(hand.tendon_set.joint_rest)

    def stored(i: int) -> float:
        return (0.5 * float(k @ (q[i] - rest) ** 2) + law.energy(L[i], u[i]) + pin.potential_energy(q[i])
                + 0.5 * float(qd[i] @ pin.mass_matrix(q[i]) @ qd[i]))

    friction = sum(result.friction_dissipated.values())
    assert friction > 0.3 * work
    assert work == pytest.approx(damping + friction + stored(-1) - stored(0), rel=2e-3)  # measured 1.4e-4


def test_shipped_hysteresis_loop_matches_the_statics_and_widens_with_mu(tmp_path):
    # Dynamics (slow pull in to 20 mm and out) against the quasi-static sweep with Dahl's
    # friction states (flexor and extensor slide opposite ways): the distal joint's loop width
    # at 10 mm of pull-in, at the shipped mu and at half of it.
    widths = {}
    for scale in (0.5, 1.0):
        spec, result = _friction_finger_run(tmp_path, scale)
        tr = result.trajectory
        u, q, t = tr.matrix("u")[:, 0], tr.matrix("q")[:, 1], tr.time
        up, down = t < 2.0, (t > 2.5) & (t < 4.5)
        dyn = np.interp(0.01, u[down][::-1], q[down][::-1]) - np.interp(0.01, u[up], q[up])
        st = Statics(TendonKinematics(spec.hand), gravity=tuple(spec.gravity), world_T_hand=spec.world_T_hand)
        us = np.r_[np.linspace(0, 0.014, 15), [0.013, 0.012, 0.011, 0.010]]
        loop = st.hysteresis("close", us, gravity=True)
        assert loop.converged.all()
        assert loop.sigma[10].tolist() == pytest.approx([1.0, -1.0], abs=1e-6)  # flexor pulled, extensor paid out
        assert loop.sigma[-1].tolist() == pytest.approx([-1.0, 1.0], abs=0.05)  # past the dead band
        stat = float(loop.q[-1, 1] - loop.q[10, 1])
        print(f"mu x{scale}: loop width at 10 mm, dynamics {dyn:.4f} rad, statics {stat:.4f} rad")
        # The joints' viscous damping widens the dynamic loop a little at 10 mm/s (no statics sees it)
        assert dyn == pytest.approx(stat, rel=0.25)
        # the motor pulls harder than the insertion sees on the way in, less on the way out
        ins, mot = tr.matrix("tension_insertion")[:, 0], tr.matrix("tension_motor")[:, 0]
        k_in, k_out = np.argmin(np.abs(np.where(up, u, 1) - 0.01)), np.argmin(np.abs(np.where(down, u, 1) - 0.01))
        assert ins[k_in] < mot[k_in] and ins[k_out] > mot[k_out]
        widths[scale] = (dyn, stat)
        # Energy: what the motors put in (the tendons' own pull-in times their motor tension)
        # is what joint damping and tendon friction took, plus what is stored at the end
        # (springs, tendon stretch, gravity, motion; the run ends where it began).
        _energy_balance_closes(spec, result)
        # The dead band: over the first 0.5 mm the motor pays out after the reversal (Dahl's state
        # turning round), the motor tension falls but the insertion's does not, so the finger
        # does not extend yet.
        rev = np.flatnonzero(t >= 2.5)[0]
        band = (t >= 2.5) & (u >= u[rev] - 0.0005)
        assert mot[band].min() < 0.9 * mot[rev]
        assert ins[band].min() >= ins[rev] - 1e-9
        assert tr.matrix("q")[band].sum(axis=1).min() >= tr.matrix("q")[rev].sum() - 1e-3
    # What friction adds between the two mu, where the viscous part cancels: as the statics predicts.
    grow_dyn, grow_stat = widths[1.0][0] - widths[0.5][0], widths[1.0][1] - widths[0.5][1]
    print(f"growth from mu x0.5 to x1: dynamics {grow_dyn:.4f} rad, statics {grow_stat:.4f} rad")
    assert grow_stat > 0.5 * widths[0.5][1] > 0
    assert grow_dyn == pytest.approx(grow_stat, rel=0.05)  # measured 0.0574 vs 0.0572 rad


# ------------------------------------------------------------------ MJCF: the same wraps
def test_exported_wraps_reproduce_lengths_and_moment_arms_in_mujoco(tmp_path):
    # Cylinders going round either side and spheres going round either pole, on a two-joint
    # finger: handpipe's l(q) = MuJoCo's ten_length of the exported MJCF, and R = -d ten_length/dq
    # by central differences, at 100 random postures.
    import mujoco

    from handpipe.compile.build import build

    def wrap_tendon(name, surface, before, after):
        return {"name": name, "path": [{"link": "f_l1", "xyz": before}, surface, {"link": "f_l2", "xyz": after}]}

    cyl = {"link": "f_l1", "xyz": [40, 0, 0], "wrap": "cylinder", "radius": 7}
    sph = {"link": "f_l1", "xyz": [30, 0, 0], "wrap": "sphere", "radius": 6}
    tendons = [
        wrap_tendon("cyl_back", dict(cyl, side=[40, -20, 0]), [20, -8, 0], [12, -8, 0]),
        wrap_tendon("cyl_palm", dict(cyl, side=[40, 20, 0]), [20, 5, 0], [12, 5, 0]),
        wrap_tendon("sph_up", dict(sph, side=[30, 0, 20]), [5, 2, 0], [20, 2, 0]),
        wrap_tendon("sph_down", dict(sph, side=[30, 0, -20]), [5, 2, 1], [20, -2, 0]),
    ]
    cfg = {
        "name": "wraps", "units": "mm", "angles": "deg",
        "fingers": [{"name": "f", "type": "index2", "lengths": [40, 30], "joint_limits": [[-60, 120], [-60, 120]]}],
        "tendons": tendons,
    }
    hand = resolve_hand(HandConfig.model_validate(cfg))
    kin = TendonKinematics(hand)
    art = build(hand, tmp_path / "build")
    m = mujoco.MjModel.from_xml_path(str(art.out_dir / "hand.mjcf.xml"))
    d = mujoco.MjData(m)
    adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in hand.joint_names]
    tid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, t) for t in hand.tendon_names]

    def ten_length(q):
        d.qpos[:] = 0.0
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        return d.ten_length[tid].copy(), d.ten_wrapnum[tid].copy()

    rng = np.random.default_rng(11)
    active = np.zeros(len(tid), dtype=int)
    worst_l = worst_r = 0.0
    eps = 1e-6
    for q in rng.uniform(hand.joint_limits[:, 0], hand.joint_limits[:, 1], size=(100, hand.n_joints)):
        L_mj, wrapnum = ten_length(q)
        active += wrapnum > 3  # site, geom, site: 3 points straight, 4 with two tangent points
        L, R = kin.evaluate(q)
        worst_l = max(worst_l, float(np.abs(L - L_mj).max()))
        fd = np.column_stack([
            (ten_length(q + eps * e)[0] - ten_length(q - eps * e)[0]) / (2 * eps) for e in np.eye(hand.n_joints)
        ])
        worst_r = max(worst_r, float(np.abs(R + fd).max()))
    assert worst_l <= 1e-9, worst_l
    assert worst_r <= 1e-8, worst_r  # central differences of a smooth length: ~1e-10 here
    assert (active >= 20).all(), active  # every wrap is exercised, not just straight segments
    # The build's tendon table lists each wrap with its surface and side point, in SI.
    import json

    doc = json.loads((art.out_dir / "tendons.json").read_text())
    wraps = {t["name"]: t["routing"]["wraps"] for t in doc["tendons"]}
    assert wraps["sph_down"] == [{
        "after_point": 0, "link": "f_l1", "kind": "sphere", "radius_m": pytest.approx(0.006), "centre_m": pytest.approx([0.03, 0, 0]),
        "axis": pytest.approx([0, 0, 1]), "side_m": pytest.approx([0.03, 0, -0.02]), "friction": 0.0,
    }]
