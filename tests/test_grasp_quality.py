"""Ferrari-Canny epsilon against independent references.

References used here never call qhull:

* ``_bruteforce_epsilon``: exact facet enumeration. Every 6-subset of the
  primitive wrenches spans a hyperplane; it is a facet hyperplane iff all
  wrenches lie on one side. epsilon = the smallest origin distance of those.
  Exact but O(C(N, 6)), so used for N <= 18 wrenches.
* ``_support_reference``: the support function ``h(d) = max_w d.w``. For any
  unit d, ``h(d) >= epsilon`` when the ball of radius epsilon is inside the
  hull, with equality at the nearest facet's normal, so a Monte-Carlo minimum
  over random directions is an upper bound that converges from above. It is
  made tight by a descent on LPs (scipy HiGHS): from direction d0,
  ``min t s.t. W d <= t, d0.d = 1`` finds the supporting hyperplane where the
  ray along d0 leaves the hull; its unit normal gives a no larger h, and the
  fixed points are facet normals whose ray meets their own facet. Every
  iterate is a rigorous upper bound; agreement to 1e-9 with the module shows
  the bound is attained.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from handpipe.simulate.grasp_quality import GraspQuality, ferrari_canny, friction_cone_edges

ORIGIN = np.zeros(3)
AXES6 = np.vstack([np.eye(3), -np.eye(3)])  # contacts at +-x, +-y, +-z of the unit sphere


# ---------------------------------------------------------------- references


def _ref_wrenches(points, normals, mu, center, scale, edges, tangents):
    """Primitive wrenches written out contact by contact, edge by edge."""
    rows = []
    for p, n, t in zip(points, normals, tangents):
        n = n / np.linalg.norm(n)
        u = t - np.dot(t, n) * n
        u = u / np.linalg.norm(u)
        v = np.cross(n, u)
        for j in range(edges):
            a = 2 * np.pi * j / edges
            f = n + mu * (np.cos(a) * u + np.sin(a) * v)
            rows.append(np.concatenate([f, np.cross(p - center, f) / scale]))
    return np.array(rows)


def _bruteforce_epsilon(w, tol=1e-9):
    """Exact inscribed-ball radius about the origin by facet enumeration (0 if not inside)."""
    idx = np.array(list(itertools.combinations(range(len(w)), 6)))
    x = np.concatenate([w[idx], np.ones(idx.shape + (1,))], axis=2)  # (M, 6, 7): [w, 1]
    keep = np.arange(7)
    # Null vector of each 6x7 block by cofactors: (a, beta) with a.w + beta = 0 on the 6 points.
    v = np.stack([(-1) ** k * np.linalg.det(x[:, :, keep != k]) for k in range(7)], axis=1)
    na = np.linalg.norm(v[:, :6], axis=1)
    ok = na > 1e-9  # affinely independent 6-subsets only
    a, beta = v[ok, :6] / na[ok, None], v[ok, 6] / na[ok]
    side = w @ a.T + beta
    below, above = np.all(side <= tol, axis=0), np.all(side >= -tol, axis=0)
    facet = below | above
    beta_in = np.where(below, beta, -beta)[facet]  # value at the origin, points on the <= 0 side
    assert facet.any()
    return float(-beta_in.max()) if beta_in.max() < -tol else 0.0


def _h(w, d):
    return (d @ w.T).max(axis=-1)


def _support_reference(w, rng, n_dirs=50_000, n_starts=12):
    """(mc_min, refined, all_h_min): Monte-Carlo and LP-refined minima of the support function."""
    d = rng.normal(size=(n_dirs, 6))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = _h(w, d)
    best = np.inf
    a_ub = np.c_[w, -np.ones(len(w))]
    for d0 in d[np.argsort(h)[:n_starts]]:
        for _ in range(20):
            res = linprog(
                np.r_[np.zeros(6), 1.0],
                A_ub=a_ub,
                b_ub=np.zeros(len(w)),
                A_eq=np.r_[d0, 0.0][None],
                b_eq=[1.0],
                bounds=[(None, None)] * 7,
                method="highs",
            )
            assert res.status == 0
            d1 = res.x[:6] / np.linalg.norm(res.x[:6])
            best = min(best, float(_h(w, d1)))
            if np.linalg.norm(d1 - d0) < 1e-12:
                break
            d0 = d1
    return float(h.min()), best


def _ellipsoid_grasp(rng, k, abc=(0.04, 0.03, 0.02)):
    """k random contacts on an ellipsoid [m] with inward normals, and random tangents."""
    abc = np.asarray(abc)
    s = rng.normal(size=(k, 3))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    p = s * abc
    n = -p / abc**2
    return p, n / np.linalg.norm(n, axis=1, keepdims=True), rng.normal(size=(k, 3))


# ---------------------------------------------------------------- cone


@pytest.mark.parametrize("edges", [3, 4, 8, 13])
def test_friction_cone_edges_lie_on_the_cone(edges):
    n = np.array([0.3, -1.2, 0.5])
    mu = 0.7
    e = friction_cone_edges(n, mu, edges)
    nh = n / np.linalg.norm(n)
    assert e.shape == (edges, 3)
    np.testing.assert_allclose(e @ nh, 1.0, atol=1e-12)  # unit normal force
    tang = e - np.outer(e @ nh, nh)
    np.testing.assert_allclose(np.linalg.norm(tang, axis=1), mu, atol=1e-12)  # on the cone, half-angle atan(mu)
    np.testing.assert_allclose(e.mean(axis=0), nh, atol=1e-12)  # regular polygon centred on the normal
    ang = np.arccos(np.clip(np.sum(tang * np.roll(tang, -1, axis=0), axis=1) / mu**2, -1, 1))
    np.testing.assert_allclose(ang, 2 * np.pi / edges, atol=1e-9)  # equally spaced


def test_friction_cone_edges_frictionless_and_tangent():
    n = np.array([0.0, 0.0, 2.0])
    np.testing.assert_allclose(friction_cone_edges(n, 0.0), [[0, 0, 1]])
    np.testing.assert_allclose(friction_cone_edges(n, -1.0), [[0, 0, 1]])
    e = friction_cone_edges(n, 0.5, 4, tangent=[1.0, 1.0, 7.0])  # first edge along the tangent's in-plane part
    s = 0.5 / np.sqrt(2)
    np.testing.assert_allclose(e, [[s, s, 1], [-s, s, 1], [-s, -s, 1], [s, -s, 1]], atol=1e-12)


# ---------------------------------------------------------------- known grasps


@pytest.mark.parametrize("mu", [0.3, 1.0, 5.0])
def test_two_antipodal_contacts_cannot_resist_torque_about_their_axis(mu):
    p = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    q = ferrari_canny(p, -p, mu, ORIGIN)
    assert q == GraspQuality(0.0, 0.0, False, 2, 1.0)
    # Independent: no primitive wrench has a torque about x, so the GWS is flat (rank 5).
    w = _ref_wrenches(p, -p, mu, ORIGIN, 1.0, 8, np.array([[0, 1.0, 0]] * 2))
    np.testing.assert_allclose(w[:, 3], 0.0, atol=1e-15)


def test_three_equatorial_contacts_are_force_closure_with_friction():
    """Contacts at 120 deg on the equator, normals through the centre.

    In-plane forces: the three inward normals positively span the plane.
    Vertical force and torques about x, y: vertical friction (e_z at each
    contact gives torque -e_theta_i, and the e_theta_i span the plane). Torque
    about z: tangential friction along e_theta. The grasp matrix has rank 6 and
    equal normal forces are an internal force strictly inside every cone, so
    the grasp is force closure for any mu > 0 (and not without friction).
    """
    th = 2 * np.pi * np.arange(3) / 3
    p = np.c_[np.cos(th), np.sin(th), np.zeros(3)]
    tan = np.c_[-np.sin(th), np.cos(th), np.zeros(3)]  # e_theta
    assert not ferrari_canny(p, -p, 0.0, ORIGIN).force_closure
    for mu, edges in [(0.5, 4), (0.5, 5), (1.0, 6)]:
        q = ferrari_canny(p, -p, mu, ORIGIN, edges=edges, tangents=tan)
        ref = _bruteforce_epsilon(_ref_wrenches(p, -p, mu, ORIGIN, 1.0, edges, tan))
        assert q.force_closure and q.epsilon > 0.1
        assert q.epsilon == pytest.approx(ref, abs=1e-9)
    # Default cone phase and 8 edges: positive, and checked by the support-function reference.
    q = ferrari_canny(p, -p, 0.5, ORIGIN)
    w = _ref_wrenches(p, -p, 0.5, ORIGIN, 1.0, 8, tan)  # the default phase here is also e_theta-aligned
    mc, refined = _support_reference(w, np.random.default_rng(3))
    assert q.force_closure
    assert q.epsilon <= mc + 1e-12
    assert q.epsilon == pytest.approx(refined, abs=1e-9)


def test_tetrahedral_four_contact_grasp_matches_facet_enumeration():
    p = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3.0)
    tan = np.cross(p, [0.3, 0.5, 0.8])
    q = ferrari_canny(p, -p, 0.5, ORIGIN, edges=4, tangents=tan)
    ref = _bruteforce_epsilon(_ref_wrenches(p, -p, 0.5, ORIGIN, 1.0, 4, tan))
    assert q.force_closure and q.n_contacts == 4
    assert q.epsilon == pytest.approx(ref, abs=1e-9)


@pytest.mark.parametrize("mu", [0.3, 0.5, 1.0])
def test_six_axis_contacts_analytic_epsilon(mu):
    """Contacts at +-x, +-y, +-z of the unit sphere (= the face centres of a cube).

    Upper bound: for the pure-torque direction d = [0; (1,1,1)/sqrt3], contact
    +x gives torques e_x x (mu t) = mu (t_y e_z - t_z e_y) whose projection is
    mu (t_y - t_z)/sqrt3 <= mu sqrt(2/3), by symmetry the same for all contacts,
    so epsilon <= h(d) <= mu sqrt(2/3) even for the exact cone. The 8-edge
    axis-aligned polygon has the edge t = (e_y - e_z)/sqrt2 and attains the
    bound; the 4-edge one only has t_y - t_z = 1: h(d) = mu/sqrt3. That these
    directions are the minimisers is checked by the references.
    """
    q8 = ferrari_canny(AXES6, -AXES6, mu, ORIGIN)  # default tangents are axis aligned here
    q4 = ferrari_canny(AXES6, -AXES6, mu, ORIGIN, edges=4)
    assert q8.force_closure and q4.force_closure
    assert q8.epsilon == pytest.approx(mu * np.sqrt(2 / 3), abs=1e-9)
    assert q4.epsilon == pytest.approx(mu / np.sqrt(3), abs=1e-9)
    tan = np.roll(AXES6, 1, axis=1)  # +x -> y, +y -> z, +z -> x: axis-aligned, as the default
    for edges, q in [(8, q8), (4, q4)]:
        w = _ref_wrenches(AXES6, -AXES6, mu, ORIGIN, 1.0, edges, tan)
        d = np.r_[0, 0, 0, 1, 1, 1] / np.sqrt(3)
        assert q.epsilon == pytest.approx(_h(w, d), abs=1e-12)
        mc, refined = _support_reference(w, np.random.default_rng(int(10 * mu)))
        assert q.epsilon <= mc + 1e-12
        assert q.epsilon == pytest.approx(refined, abs=1e-9)


def test_cube_face_centres_frictionless_then_with_friction():
    half = 0.05  # [m]
    p, n = half * AXES6, -AXES6
    q0 = ferrari_canny(p, n, 0.0, ORIGIN)  # every normal passes through the centre: no torque at all
    assert q0 == GraspQuality(0.0, 0.0, False, 6, pytest.approx(half))
    q = ferrari_canny(p, n, 0.5, ORIGIN)
    assert q.torque_scale == pytest.approx(half)
    assert q.epsilon == pytest.approx(0.5 * np.sqrt(2 / 3), abs=1e-9)  # torques / half: the unit sphere case


def test_generic_grasp_against_support_function_reference():
    rng = np.random.default_rng(7)
    p, n, tan = _ellipsoid_grasp(rng, 5)
    c = np.array([0.001, -0.002, 0.0015])
    q = ferrari_canny(p, n, 0.4, c, tangents=tan)
    w = _ref_wrenches(p, n, 0.4, c, q.torque_scale, 8, tan)
    mc, refined = _support_reference(w, rng)
    assert q.torque_scale == pytest.approx(np.linalg.norm(p - c, axis=1).max())
    assert q.force_closure
    assert q.epsilon <= mc + 1e-12
    assert q.epsilon == pytest.approx(refined, abs=1e-9)


def _box_grasp(rng, k=12, half=(0.03, 0.02, 0.015)):
    """k random contacts on the faces of a box, inward normals (two per face)."""
    half = np.asarray(half)
    pts, nrm = [], []
    for i in range(k):
        axis, sign = (i // 2) % 3, (1.0 if i % 2 == 0 else -1.0)
        pt = rng.uniform(-0.8, 0.8, 3) * half
        pt[axis] = sign * half[axis]
        nn = np.zeros(3)
        nn[axis] = -sign
        pts.append(pt)
        nrm.append(nn)
    return np.array(pts), np.array(nrm)


def test_frictionless_box_grasp_matches_facet_enumeration():
    p, n = _box_grasp(np.random.default_rng(2))
    c = np.array([0.002, 0.0, -0.001])
    q = ferrari_canny(p, n, 0.0, c)
    scale = np.linalg.norm(p - c, axis=1).max()
    w = np.c_[n, np.cross(p - c, n) / scale]
    assert q.force_closure and q.epsilon > 1e-3
    assert q.epsilon == pytest.approx(_bruteforce_epsilon(w), abs=1e-9)


def test_contacts_all_on_one_side_are_not_force_closure():
    p = np.array([[0.02, 0.01, 0], [-0.02, 0.01, 0], [0.02, -0.01, 0], [-0.02, -0.01, 0]])
    # Every contact pushes upwards (normals tilted by 38 deg, cones of half-angle atan(0.3)
    # ~ 17 deg): every primitive force has f_z > 0, so f_z = 0 separates the GWS from the
    # origin and nothing resists an upward load. (Equal normals would make f_z = 1 for all
    # wrenches: a flat GWS, handled as degenerate.)
    n = np.c_[-0.7 * np.sign(p[:, :2]) * [1, 0.5], np.ones(4)]
    q = ferrari_canny(p, n, 0.3, np.array([0, 0, 0.01]))
    assert not q.force_closure and q.epsilon == 0.0 and q.volume > 0.0


# ---------------------------------------------------------------- invariances and monotonicity


def test_rigid_motion_and_scale_invariance():
    rng = np.random.default_rng(11)
    p, n, tan = _ellipsoid_grasp(rng, 5)
    c = np.array([0.001, 0.002, -0.001])
    base = ferrari_canny(p, n, 0.5, c, tangents=tan)
    assert base.force_closure
    rot = Rotation.from_rotvec([0.4, -1.1, 0.7]).as_matrix()
    shift = np.array([0.3, -0.2, 1.5])
    moved = ferrari_canny(p @ rot.T + shift, n @ rot.T, 0.5, rot @ c + shift, tangents=tan @ rot.T)
    assert moved.epsilon == pytest.approx(base.epsilon, abs=1e-9)
    assert moved.volume == pytest.approx(base.volume, rel=1e-9)
    # Translation alone keeps the default cone phases: exact without tangents too.
    d0 = ferrari_canny(p, n, 0.5, c)
    assert ferrari_canny(p + shift, n, 0.5, c + shift).epsilon == pytest.approx(d0.epsilon, abs=1e-9)
    # Scaling the object with the default torque scale (max contact distance) changes nothing.
    assert ferrari_canny(7.0 * p, n, 0.5, 7.0 * c).epsilon == pytest.approx(d0.epsilon, abs=1e-9)
    # Frictionless: no phase at all, so any rotation is exact with defaults.
    pb, nb = _box_grasp(np.random.default_rng(2))
    f0 = ferrari_canny(pb, nb, 0.0, ORIGIN)
    f1 = ferrari_canny(pb @ rot.T + shift, nb @ rot.T, 0.0, shift)
    assert f0.force_closure and f1.epsilon == pytest.approx(f0.epsilon, abs=1e-9)


def test_rotation_with_default_cone_phase_stays_within_linearisation_bounds():
    """A rotated grasp gets default polygons at other phases about each normal.

    Any m-gon inscribed in the circle of radius mu contains the circle of
    radius mu cos(pi/m), hence any m-gon of that radius, and is inside any
    m-gon of radius mu / cos(pi/m): epsilon is sandwiched between the
    unrotated grasp's values at those frictions.
    """
    rng = np.random.default_rng(5)
    p, n, _ = _ellipsoid_grasp(rng, 4)
    mu, k = 0.5, np.cos(np.pi / 8)
    lo = ferrari_canny(p, n, mu * k, ORIGIN).epsilon
    hi = ferrari_canny(p, n, mu / k, ORIGIN).epsilon
    assert 0.0 < lo < hi
    for rot in Rotation.random(5, random_state=1).as_matrix():
        e = ferrari_canny(p @ rot.T, n @ rot.T, mu, ORIGIN).epsilon
        assert lo - 1e-12 <= e <= hi + 1e-12


def test_more_friction_more_edges_more_contacts_never_decrease_epsilon():
    rng = np.random.default_rng(4)
    p, n, _ = _ellipsoid_grasp(rng, 8)
    eps_mu = [ferrari_canny(p[:4], n[:4], mu, ORIGIN).epsilon for mu in np.linspace(0.0, 2.0, 9)]
    assert np.all(np.diff(eps_mu) >= -1e-12) and eps_mu[-1] > eps_mu[1] > 0.0
    # 4 edges are a subset of 8, which are a subset of 16 (same phase): nested polygons.
    eps_edges = [ferrari_canny(p[:4], n[:4], 0.4, ORIGIN, edges=m).epsilon for m in (4, 8, 16)]
    assert np.all(np.diff(eps_edges) >= -1e-12) and eps_edges[0] > 0.0
    # Adding contacts only adds primitive wrenches -- with a fixed torque scale (the
    # default one is the max contact distance and changes as contacts are added).
    eps_k = [ferrari_canny(p[:k], n[:k], 0.3, ORIGIN, torque_scale=0.04).epsilon for k in range(1, 9)]
    assert np.all(np.diff(eps_k) >= -1e-12) and eps_k[0] == 0.0 and eps_k[-1] > 0.0


def test_torque_scale_scales_the_torque_axes_of_the_volume():
    rng = np.random.default_rng(11)
    p, n, _ = _ellipsoid_grasp(rng, 5)
    a = ferrari_canny(p, n, 0.5, ORIGIN, torque_scale=0.02)
    b = ferrari_canny(p, n, 0.5, ORIGIN, torque_scale=0.04)  # torques halve: det diag(1,1,1,.5,.5,.5)
    assert b.volume == pytest.approx(a.volume / 8, rel=1e-9)
    assert b.torque_scale == 0.04


# ---------------------------------------------------------------- degenerate and invalid input


@pytest.mark.parametrize(
    "points, normals, mu",
    [
        (np.zeros((0, 3)), np.zeros((0, 3)), 0.5),  # no contact
        (np.array([[1.0, 0, 0]]), np.array([[-1.0, 0, 0]]), 0.5),  # one contact
        (np.array([[0, 0, 0.0], [0, 0, 1], [0, 0, 2]]), np.array([[0, 1, 0.0], [1, 0, 0], [0, -1, 1]]), 1.0),  # colinear
        (np.array([[0.1, 0.2, 0.3]] * 4), np.array([[1, 0, 0.0], [0, 1, 0], [-1, 0, 0], [0, 0, 1]]), 1.0),  # coincident
        (np.zeros((3, 3)), np.eye(3), 1.0),  # all at the centre: torque scale 0
        (np.r_[AXES6, AXES6 * 0.5], -np.r_[AXES6, AXES6], 0.0),  # frictionless, normals through the centre
    ],
)
def test_degenerate_grasps_return_zero(points, normals, mu):
    q = ferrari_canny(points, normals, mu, ORIGIN)
    assert (q.epsilon, q.volume, q.force_closure, q.n_contacts) == (0.0, 0.0, False, len(points))


def test_invalid_input_raises_value_error():
    p, n = AXES6, -AXES6
    bad = [
        dict(points=p[:, :2], normals=n[:, :2]),
        dict(points=p[0], normals=n[0]),
        dict(normals=n[:5]),
        dict(center=np.zeros(2)),
        dict(normals=np.r_[n[:5], [[0.0, 0, 0]]]),
        dict(points=np.r_[p[:5], [[np.nan, 0, 0]]]),
        dict(mu=float("nan")),
        dict(torque_scale=0.0),
        dict(torque_scale=-1.0),
        dict(edges=2),
        dict(edges=True),
        dict(tangents=n),  # parallel to the normals
        dict(tangents=n[:3]),
    ]
    for kw in bad:
        args = dict(points=p, normals=n, mu=0.5, center=ORIGIN) | kw
        with pytest.raises(ValueError):
            ferrari_canny(**args)
    with pytest.raises(ValueError):
        friction_cone_edges(np.zeros(3), 0.5)
    with pytest.raises(ValueError):
        friction_cone_edges(np.ones(2), 0.5)
