"""Tendon kinematics: moment arms against finite differences, pulley linearity, via-point sums."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import HANDS_DIR, SHIPPED_HANDS, TENDON_HANDS
from handpipe.model.resolve import load_hand
from handpipe.model.resolve_tendons import link_frames, path_length
from handpipe.model.tendons import TendonKinematics, tension


@pytest.fixture(scope="module")
def kinematics():
    cache = {}

    def get(name):
        if name not in cache:
            spec = load_hand(HANDS_DIR / f"{name}.yaml")
            cache[name] = TendonKinematics(spec)
        return cache[name]

    return get


def postures(spec, n, seed):
    rng = np.random.default_rng(seed)
    lim = spec.joint_limits
    return rng.uniform(lim[:, 0], lim[:, 1], size=(n, len(lim)))


@pytest.mark.parametrize("hand", TENDON_HANDS)
def test_moment_arms_match_central_differences(kinematics, hand):
    kin = kinematics(hand)
    spec = kin.hand
    assert spec.tendons, f"{hand} ships no tendons"
    h = 1e-6
    for q in postures(spec, 10, seed=5):
        R = kin.moment_arms(q)
        numeric = np.zeros_like(R)
        for j in range(spec.n_joints):
            dq = np.zeros(spec.n_joints)
            dq[j] = h
            numeric[:, j] = -(kin.lengths(q + dq) - kin.lengths(q - dq)) / (2 * h)
        scale = np.abs(R).max(axis=1, keepdims=True)
        # 1e-6 relative to each tendon's largest moment arm.
        np.testing.assert_allclose(R / scale, numeric / scale, atol=1e-6, rtol=0)


def test_pulley_lengths_are_exactly_linear_in_the_declared_radii(kinematics):
    kin = kinematics("human_hand")
    spec = kin.hand
    fdp = spec.tendons[spec.tendon_names.index("index_fdp")]
    radii = {"index_j1": 0.011, "index_j3": 0.008, "index_j4": 0.0065}
    for q in postures(spec, 20, seed=6):
        R = kin.moment_arms(q)[spec.tendon_names.index("index_fdp")]
        expected = np.array([radii.get(j, 0.0) for j in spec.joint_names])
        np.testing.assert_allclose(R, expected, rtol=0, atol=1e-15)
        assert kin.lengths(q)[spec.tendon_names.index("index_fdp")] == pytest.approx(fdp.free_length - expected @ q, abs=1e-15)
    edc = kin.moment_arms(np.zeros(spec.n_joints))[spec.tendon_names.index("index_edc")]
    assert edc[spec.joint_names.index("index_j1")] == pytest.approx(-0.009)  # extensor: negative


def test_via_point_lengths_are_sums_of_segment_distances(kinematics):
    kin = kinematics("gripper3")
    spec = kin.hand
    for q in postures(spec, 20, seed=7):
        frames = link_frames(list(spec.fingers), q, spec.palm_link)  # handpipe's own DH FK
        expected = [path_length(t.path, frames) for t in spec.tendons]
        np.testing.assert_allclose(kin.lengths(q), expected, rtol=0, atol=1e-12)
    t = spec.tendons[0]
    # Straight-line check at q = 0: the points written in the config, in the hand frame.
    f = link_frames(list(spec.fingers), np.zeros(spec.n_joints), spec.palm_link)
    pts = [f[link][:3, :3] @ xyz + f[link][:3, 3] for link, xyz in t.path]
    assert kin.lengths(np.zeros(spec.n_joints))[0] == pytest.approx(sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    assert t.rest_length == pytest.approx(kin.lengths(np.zeros(spec.n_joints))[0])  # taut at the reference posture


@pytest.mark.parametrize("hand", ["gripper3", "human_hand", "friction_finger", "aero_hand"])
def test_batch_equals_single_postures(kinematics, hand):
    """Many postures in one call (numpy over the postures) equal one call each (a batch of one,
    through Pinocchio's FK): lengths, moment arms and the drawn routes with their wrap arcs."""
    kin = kinematics(hand)
    Q = postures(kin.hand, 2 * kin.pin.SMALL_BATCH, seed=8)
    L, R = kin.batch(Q)
    routes = kin.route_points_batch(Q, arc_samples=6)
    for k, q in enumerate(Q):
        l1, R1 = kin.evaluate(q)
        np.testing.assert_allclose(L[k], l1, rtol=0, atol=1e-15)
        np.testing.assert_allclose(R[k], R1, rtol=0, atol=1e-15)
        for i, (one, many) in enumerate(zip(kin.route_points(q, arc_samples=6), routes)):
            assert (one is None) == (many is None) == (kin.hand.tendons[i].kind == "pulley")
            if one is not None:
                assert many is not None and one.shape == many[k].shape
                np.testing.assert_allclose(many[k], one, rtol=0, atol=1e-15)
                # the polyline through the arc samples is the route: never longer, and within the
                # chords' shortfall (6 samples over half a turn: 1.6 % of the arc)
                drawn = np.linalg.norm(np.diff(one, axis=0), axis=1).sum()
                assert 0.98 * l1[i] <= drawn <= l1[i] + 1e-15


def test_length_rate_is_minus_R_qd(kinematics):
    kin = kinematics("gripper3")
    spec = kin.hand
    q, qd = postures(spec, 1, seed=9)[0], np.random.default_rng(10).normal(size=spec.n_joints)
    dt = 1e-7
    numeric = (kin.lengths(q + qd * dt) - kin.lengths(q - qd * dt)) / (2 * dt)
    np.testing.assert_allclose(kin.velocities(q, qd), numeric, atol=1e-8)


def test_tension_law_pulls_only_and_clips():
    spec = load_hand(HANDS_DIR / "gripper3.yaml")
    t = spec.tendons[0]
    assert tension(t, t.rest_length - 1e-3, 0.0, 0.0) == 0.0  # slack
    assert tension(t, t.rest_length, 0.0, 1e-3) == pytest.approx(t.stiffness * 1e-3)  # 1 mm pull-in
    assert tension(t, t.rest_length, 0.0, 0.1) == t.tension_limits[1] == 60.0  # clipped to its limit
    assert tension(t, t.rest_length, -0.01, 1e-3) == pytest.approx(t.stiffness * 1e-3 - 0.01 * t.damping)
    inext = load_hand(HANDS_DIR / "paper_hand.yaml")
    f2 = inext.tendons[inext.tendon_names.index("f2_flexor")]
    with pytest.raises(ValueError, match="inextensible"):
        tension(f2, 0.1, 0.0, 0.0)
