"""Statics: closed-form forward solutions, inverse tensions, excursions, structure-matrix cases."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import HANDS_DIR
from handpipe.config.hand import HandConfig
from handpipe.model.resolve import load_hand, resolve_hand
from handpipe.model.statics import Statics
from handpipe.model.tendons import TendonKinematics


def planar_hand(tendons, springs=(0.3, 0.1), n=2, limits=(-90, 170), extra=None):
    # Default hand frame: fingers up (+z); extra={"frame": ...} turns the hand.
    """A planar n-joint finger (index2) in mm/deg with the given tendons and joint springs [N m/rad]."""
    cfg = {
        "name": "planar", "units": "mm", "angles": "deg",
        "fingers": [{"name": "f", "type": "index2", "lengths": [40, 30, 20][:n], "joint_limits": [list(limits)] * n}],
        "joints": {f"f_j{k + 1}": {"stiffness": s} for k, s in enumerate(springs)},
        "tendons": tendons,
        **(extra or {}),
    }
    return Statics(TendonKinematics(resolve_hand(HandConfig.model_validate(cfg))))


def pulleys(*radii_sides):
    return [{"joint": f"f_j{k + 1}", "radius": r, "side": side} for k, (r, side) in enumerate(radii_sides) if r]


def test_forward_inextensible_flexor_matches_closed_form():
    r = np.array([10.0, 7.0]) * 1e-3
    k = np.array([0.3, 0.1])
    st = planar_hand([{"name": "flexor", "pulleys": pulleys((10, "flexor"), (7, "flexor"))}], springs=k)
    for u in (0.002, 0.008, 0.012):
        res = st.forward({"flexor": u})
        # min 1/2 sum k q^2 subject to r . q = u (taut): q = u (r/k) / sum(r^2/k), f = u / sum(r^2/k).
        S = float((r**2 / k).sum())
        np.testing.assert_allclose(res.q, u * (r / k) / S, rtol=0, atol=1e-6)
        assert res.tensions[0] == pytest.approx(u / S, rel=1e-6)
        assert res.converged and res.residual < 1e-9


def test_forward_elastic_flexor_matches_closed_form():
    r = np.array([10.0, 7.0]) * 1e-3
    K = np.diag([0.3, 0.1])
    kt = 2000.0
    st = planar_hand([{"name": "flexor", "stiffness": kt, "pulleys": pulleys((10, "flexor"), (7, "flexor"))}])
    u = 0.01
    res = st.forward({"flexor": u})
    # K q = kt (u - r.q) r  =>  q = kt u (K + kt r r^T)^-1 r
    q = kt * u * np.linalg.solve(K + kt * np.outer(r, r), r)
    np.testing.assert_allclose(res.q, q, atol=1e-6)
    assert res.tensions[0] == pytest.approx(kt * (u - r @ q), rel=1e-6)


def test_forward_respects_joint_limits_and_reports_them():
    st = planar_hand([{"name": "flexor", "pulleys": pulleys((10, "flexor"), (7, "flexor"))}], limits=(0, 30))
    res = st.forward({"flexor": 0.02})  # more than the limits allow: the tendon cannot stay taut
    np.testing.assert_allclose(res.q, np.radians([30, 30]), atol=1e-9)
    assert set(res.at_limit) == {"f_j1", "f_j2"}


def test_forward_with_gravity_balances_the_weight():
    # Turn the hand so the finger points horizontally and flexes in a vertical plane.
    st = planar_hand([], springs=(0.05, 0.05), extra={"frame": {"rpy": [90, 0, 0]}})
    res = st.forward([], gravity=True)
    g = st.kin.pin.gravity_torques(res.q)
    # Springs hold the weight: k q + g(q) = 0, g from Pinocchio's generalized gravity.
    np.testing.assert_allclose(st.k * res.q + g, 0.0, atol=1e-7)
    assert np.abs(res.q).max() > 1e-3  # the finger does sag
    # Pinocchio's RNEA at rest gives the same torques.
    np.testing.assert_allclose(st.kin.pin.rnea(res.q, np.zeros(2), np.zeros(2)), g, atol=1e-12)


def test_forward_coupled_underactuated_finger():
    spec = load_hand(HANDS_DIR / "paper_hand.yaml")
    st = Statics(TendonKinematics(spec))
    res = st.forward({"f3_motor": 0.01})
    q = dict(zip(spec.joint_names, res.q))
    assert q["f3_j5"] == pytest.approx(0.8 * q["f3_j4"], abs=1e-12)
    assert all(q[f"f3_j{k}"] > 0.05 for k in (2, 3, 4))  # the finger curls
    assert res.tensions[spec.tendon_names.index("f3_flexor")] > 0
    assert res.residual < 1e-6


def test_inverse_statics_reproduces_required_torques():
    from scipy.optimize import linprog

    spec = load_hand(HANDS_DIR / "human_hand.yaml")
    st = Statics(TendonKinematics(spec))
    rng = np.random.default_rng(11)
    lim = spec.joint_limits
    lo = np.array([t.tension_limits[0] for t in spec.tendons])
    hi = np.array([t.tension_limits[1] for t in spec.tendons])
    feasible = 0
    for _ in range(20):
        q = rng.uniform(lim[:, 0] * 0.8, lim[:, 1] * 0.8)
        wrench = {"index_tip": np.r_[rng.normal(scale=2.0, size=3), 0, 0, 0]}
        res = st.inverse(q, gravity=True, wrenches=wrench)
        R = st.kin.moment_arms(q)
        if not res.feasible:
            # Then even unlimited tendons would need more than the upper limit somewhere.
            free = linprog(np.ones(len(R)), A_eq=R.T, b_eq=res.required, bounds=[(0, None)] * len(R), method="highs")
            assert free.status == 2 or (free.x > hi).any(), res.message
            continue
        feasible += 1
        assert (res.tensions >= lo).all() and (res.tensions <= hi).all()
        # Independent check of the torque balance: tendons + springs + gravity + the fingertip force.
        J = st.kin.pin.jacobian(q, "index_tip")
        balance = R.T @ res.tensions - st.k * (q - st.rest) - st.kin.pin.gravity_torques(q) + J.T @ wrench["index_tip"]
        np.testing.assert_allclose(balance, 0.0, atol=1e-6)
    assert feasible >= 15


def test_inverse_statics_reports_infeasible_push():
    # One flexor on a 2-joint finger: holding the finger extended against its springs needs a push.
    st = planar_hand([{"name": "flexor", "pulleys": pulleys((10, "flexor"), (7, "flexor"))}])
    res = st.inverse(np.radians([-20.0, -10.0]))
    assert not res.feasible and res.tensions is None
    assert "f_j1 needs" in res.message and "no tendon extends it" in res.message
    # n tendons on n joints, both flexors: a posture needing one joint flexed and the other extended.
    st2 = planar_hand(
        [{"name": "a", "pulleys": pulleys((10, "flexor"), (0, ""))}, {"name": "b", "pulleys": pulleys((5, "flexor"), (7, "flexor"))}]
    )
    res2 = st2.inverse(np.radians([30.0, -20.0]))
    assert not res2.feasible
    ok = st2.inverse(np.radians([30.0, 20.0]))
    assert ok.feasible and ok.residual < 1e-9


def test_excursions_of_pulley_tendons_are_R_times_q():
    spec = load_hand(HANDS_DIR / "human_hand.yaml")
    st = Statics(TendonKinematics(spec))
    ex = st.excursions()
    for name, q in spec.postures.items():
        for i, t in enumerate(spec.tendons):
            assert ex[name][i] == pytest.approx(float(t.moment_arms @ q), abs=1e-15)
    per_actuator = st.actuator_excursions()["fist"]
    assert per_actuator["index_fdp"] > 0.02  # a fist pulls the deep flexor in by more than 2 cm
    assert per_actuator["index_edc"] < 0  # and pays the extensor out


@pytest.mark.parametrize(
    "tendons, rank, positive, controllable",
    [
        # n tendons on n joints: full rank but no positive null vector.
        ([[10, 0], [5, 7]], 2, False, False),
        ([[10, 7], [-6, 0]], 2, False, False),
        # n + 1: a common flexor and one extensor per joint.
        ([[10, 7], [-6, 0], [0, -5]], 2, True, True),
        # 2n: antagonistic pairs.
        ([[10, 0], [-10, 0], [0, 7], [0, -7]], 2, True, True),
        # n + 1 tendons but all flexors: rank 2, nothing extends.
        ([[10, 7], [10, 0], [0, 7]], 2, False, False),
    ],
)
def test_structure_matrix_textbook_cases(tendons, rank, positive, controllable):
    cfg = []
    for i, row in enumerate(tendons):
        cfg.append({"name": f"t{i}", "pulleys": pulleys(*((abs(r), "flexor" if r > 0 else "extensor") for r in row))})
    st = planar_hand(cfg, springs=(0.0, 0.0))
    (s,) = st.structure()
    assert s.rank == rank
    assert (s.positive_null is not None) == positive
    assert s.controllable == controllable
    if s.positive_null is not None:
        np.testing.assert_allclose(s.R.T @ s.positive_null, 0.0, atol=1e-12)
        assert (s.positive_null >= 1 - 1e-9).all()
    if not controllable and not any(r < 0 for row in tendons for r in row):
        assert s.returned_by == {"f_j1": "nothing", "f_j2": "nothing"}


def test_shipped_structure_reports():
    human = Statics(TendonKinematics(load_hand(HANDS_DIR / "human_hand.yaml"))).structure()
    assert all(s.controllable and len(s.tendons) == len(s.joints) + 1 for s in human)
    paper = {s.finger: s for s in Statics(TendonKinematics(load_hand(HANDS_DIR / "paper_hand.yaml"))).structure()}
    assert paper["f1"].controllable and len(paper["f1"].tendons) == 2 * len(paper["f1"].joints)
    assert paper["f2"].controllable and len(paper["f2"].tendons) == len(paper["f2"].joints) + 1
    assert not paper["f3"].controllable and paper["f3"].returned_by["f3_j2"] == "spring"
    assert "f3_j5" not in paper["f3"].joints  # the coupled DIP is not an independent joint
    assert paper["thumb"].tendons == () and set(paper["thumb"].returned_by.values()) == {"nothing"}


def test_a_posture_nothing_fixes_is_reported_undetermined():
    """An elastic flexor on joint 1 only, and no spring on joint 2: the energy does not depend on
    q2, so any q2 balances (a neutral equilibrium); forward statics says so (and which joint)
    instead of returning one of them as the answer. A spring on joint 2 (0.1 N m/rad) fixes it;
    a joint pressed onto its stop is fixed by the stop; a taut inextensible tendon over both
    joints fixes what it crosses."""
    free = planar_hand([{"name": "flexor", "stiffness": 2000.0, "pulleys": pulleys((10, "flexor"))}], springs=(0.3, 0.0))
    res = free.forward({"flexor": 0.01})
    assert res.converged and res.undetermined == ("f_j2",) and not res.trustworthy
    # The flexor's own joint is fixed: q1 = kt u r / (k1 + kt r^2), whatever q2 came out as.
    assert res.q[0] == pytest.approx(2000.0 * 0.01 * 0.01 / (0.3 + 2000.0 * 1e-4), rel=1e-6)

    sprung = planar_hand([{"name": "flexor", "stiffness": 2000.0, "pulleys": pulleys((10, "flexor"))}], springs=(0.3, 0.1))
    assert sprung.forward({"flexor": 0.01}).undetermined == ()

    # No springs at all, an elastic flexor over both joints pulled beyond what the limits allow
    # (r . q_max = 8.9 mm < 20 mm): both joints end on their stops, pressed there by the tendon's
    # 22 N: determined.
    stopped = planar_hand(
        [{"name": "flexor", "stiffness": 2000.0, "pulleys": pulleys((10, "flexor"), (7, "flexor"))}],
        springs=(0.0, 0.0), limits=(0, 30),
    )
    res = stopped.forward({"flexor": 0.02})
    assert set(res.at_limit) == {"f_j1", "f_j2"} and res.tensions[0] > 20 and res.undetermined == ()
    # Slack (no pull-in), nothing holds either joint anywhere in its range.
    assert set(stopped.forward({"flexor": 0.0}).undetermined) == {"f_j1", "f_j2"}


def test_tendons_report_flags_undetermined_sweep_steps(tmp_path, capsys):
    """`handpipe tendons` on a hand whose second joint nothing holds: sweeps.csv names the joint on
    every step, the CLI warns; a spring on it clears both."""
    import csv

    import yaml

    from handpipe.cli import main

    doc = {
        "name": "loose", "units": "mm", "angles": "deg",
        "fingers": [{"name": "f", "type": "index2", "lengths": [40, 30]}],
        "joints": {"f_j1": {"stiffness": 0.3}},
        "actuators": {"m": {"max_pull": 10}},
        "tendons": [{"name": "flexor", "actuator": "m", "stiffness": 2000.0, "pulleys": pulleys((10, "flexor"))}],
    }
    for spring, warned in ((0.0, True), (0.1, False)):
        doc["joints"]["f_j2"] = {"stiffness": spring}
        (tmp_path / "h.yaml").write_text(yaml.safe_dump(doc))
        out = tmp_path / f"t{spring}"
        assert main(["tendons", str(tmp_path / "h.yaml"), "-o", str(out)]) == 0
        text = capsys.readouterr().out
        rows = list(csv.DictReader(open(out / "sweeps.csv")))
        assert len(rows) == 21 and all(r["converged"] == "yes" for r in rows)
        if warned:
            assert all(r["undetermined"] == "f_j2" for r in rows[1:])
            assert "WARNING   sweep of m: " in text and "undetermined" in text
        else:
            assert all(r["undetermined"] == "" for r in rows) and "WARNING" not in text
