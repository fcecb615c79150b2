"""handpipe.model.wrapping against MuJoCo itself: tendon lengths, tangent points and wrap activity.

Small MJCF models: a wrap geom (a rotated, offset cylinder; separately a sphere) on a fixed
body with side sites, and the two tendon end sites on bodies with three slide joints each, so
that random qpos put p0 and p1 anywhere in a box around the surface. Each tendon is
site - geom (with or without a side site) - site; mjData.ten_length, ten_wrapnum and wrap_xpos
are compared with handpipe.model.wrapping on the same points, transformed into the geom's frame from
site_xpos, geom_xpos and geom_xmat.
"""

from __future__ import annotations

import time
import warnings
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import pytest

from handpipe.model.wrapping import MINVAL, WrapResult, arc_points, wrap

R = 0.02  # wrap radius [m]
TOL = 1e-9  # required agreement with MuJoCo [m]
NCONF = 400  # random configurations per model (each tendon sees all of them)
BODY_POS = (0.01, -0.02, 0.03)
BODY_EULER = (20, -35, 50)  # degrees: the wrap frame is neither offset- nor axis-aligned
# Side sites in the wrap (geom = body) frame: on either side (+y, -y), and one off to the
# side: for the cylinder closer to the axis than R but farther than R from the centre (MuJoCo
# treats it as an outside side point, projected onto the plane), for the sphere along z.
SIDES = {
    "cylinder": {"sa": (0.0, 2.5 * R, 0.004), "sb": (0.0, -2.5 * R, -0.003), "sh": (0.3 * R, 0.0, 3 * R)},
    "sphere": {"sa": (0.0, 2.5 * R, 0.004), "sb": (0.0, -2.5 * R, -0.003), "sh": (0.0, 0.0, 3 * R)},
}
TENDONS = {"ta": "sa", "tb": "sb", "th": "sh", "tn": None}


def _xml(kind: str, radius: float = R) -> str:
    size = f"{radius} 0.05" if kind == "cylinder" else f"{radius}"
    sites = "\n".join(f'<site name="{n}" pos="{x} {y} {z}"/>' for n, (x, y, z) in SIDES[kind].items())
    slide = "".join(f'<joint type="slide" axis="{a}"/>' for a in ("1 0 0", "0 1 0", "0 0 1"))
    mover = '<geom size="0.001" contype="0" conaffinity="0"/>'  # mass for the sliding bodies
    tendons = "\n".join(
        f'<spatial name="{t}"><site site="s0"/><geom geom="wrap"'
        + (f' sidesite="{s}"' if s else "")
        + '/><site site="s1"/></spatial>'
        for t, s in TENDONS.items()
    )
    return f"""
<mujoco>
  <worldbody>
    <body name="wrapbody" pos="{' '.join(map(str, BODY_POS))}" euler="{' '.join(map(str, BODY_EULER))}">
      <geom name="wrap" type="{kind}" size="{size}" contype="0" conaffinity="0"/>
      {sites}
    </body>
    <body name="b0">{slide}{mover}<site name="s0"/></body>
    <body name="b1">{slide}{mover}<site name="s1"/></body>
  </worldbody>
  <tendon>
    {tendons}
  </tendon>
</mujoco>"""


class Sample:
    """MuJoCo's results for a batch of qpos, with everything in the wrap geom's frame."""

    def __init__(self, kind: str, qpos: np.ndarray, radius: float = R):
        self.radius = radius
        m = mujoco.MjModel.from_xml_string(_xml(kind, radius))
        d = mujoco.MjData(m)
        g = m.geom("wrap").id
        s0, s1 = m.site("s0").id, m.site("s1").id
        sides = {t: (m.site(s).id if s else None) for t, s in TENDONS.items()}
        n = len(qpos)
        self.p0, self.p1 = np.zeros((n, 3)), np.zeros((n, 3))
        self.side = {t: np.zeros((n, 3)) for t, s in sides.items() if s is not None}
        self.length = {t: np.zeros(n) for t in TENDONS}
        self.active = {t: np.zeros(n, dtype=bool) for t in TENDONS}
        self.t0 = {t: np.full((n, 3), np.nan) for t in TENDONS}
        self.t1 = {t: np.full((n, 3), np.nan) for t in TENDONS}
        for k, q in enumerate(qpos):
            d.qpos[:] = q
            mujoco.mj_fwdPosition(m, d)
            pos, mat = d.geom_xpos[g].copy(), d.geom_xmat[g].reshape(3, 3).copy()

            def local(x):
                return mat.T @ (x - pos)

            self.p0[k], self.p1[k] = local(d.site_xpos[s0]), local(d.site_xpos[s1])
            wrap_xpos, wrap_obj = d.wrap_xpos.reshape(-1, 3), d.wrap_obj.reshape(-1)
            for t in TENDONS:
                i = m.tendon(t).id
                if sides[t] is not None:
                    self.side[t][k] = local(d.site_xpos[sides[t]])
                self.length[t][k] = d.ten_length[i]
                adr, num = d.ten_wrapadr[i], d.ten_wrapnum[i]
                # site, (tangent point, tangent point,) site
                assert num in (2, 4)
                if num == 4:
                    assert wrap_obj[adr + 1] == wrap_obj[adr + 2] == g
                    self.active[t][k] = True
                    self.t0[t][k] = local(wrap_xpos[adr + 1])
                    self.t1[t][k] = local(wrap_xpos[adr + 2])

    def wrap(self, kind: str, tendon: str) -> WrapResult:
        return wrap(kind, self.p0, self.p1, self.radius, self.side.get(tendon))


def _random_qpos(seed: int, n: int, halfwidth: float = 3 * R) -> np.ndarray:
    rng = np.random.default_rng(seed)
    c = np.array(BODY_POS)
    return np.hstack([c + rng.uniform(-halfwidth, halfwidth, (n, 3)), c + rng.uniform(-halfwidth, halfwidth, (n, 3))])


@pytest.fixture(scope="module")
def samples():
    return {kind: Sample(kind, _random_qpos(seed, NCONF)) for seed, kind in enumerate(("cylinder", "sphere"))}


def _compare(sample, tendon, res):
    """Max length and tangent-point errors against MuJoCo; asserts that activity agrees."""
    act = sample.active[tendon]
    np.testing.assert_array_equal(res.active, act)
    err = np.abs(res.length(sample.p0, sample.p1) - sample.length[tendon]).max()
    t_err = 0.0
    if act.any():
        t_err = max(np.abs(res.t0[act] - sample.t0[tendon][act]).max(), np.abs(res.t1[act] - sample.t1[tendon][act]).max())
    assert np.isnan(res.t0[~act]).all() and (res.arc[~act] == 0).all() and (res.turn[~act] == 0).all()
    return err, t_err


# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
@pytest.mark.parametrize("tendon", list(TENDONS))
def test_random_configurations_match_mujoco(samples, kind, tendon):
    s = samples[kind]
    res = s.wrap(kind, tendon)
    len_err, t_err = _compare(s, tendon, res)
    print(f"{kind} {tendon}: max |length - ten_length| = {len_err:.2e} m, tangent points {t_err:.2e} m")
    assert len_err <= TOL and t_err <= TOL

    # The sample covers what it should: wraps and straight segments, endpoints inside.
    act = res.active
    assert act.sum() >= 60 and (~act).sum() >= 60
    inside = _inside(kind, s.p0) | _inside(kind, s.p1)
    assert inside.sum() >= 10 and not act[inside].any()  # MuJoCo: an endpoint inside -> straight

    # Whether the straight segment touches the surface (in the wrap plane).
    touch = _touches(kind, s.p0, s.p1)
    if TENDONS[tendon] is None:
        np.testing.assert_array_equal(act, touch & ~inside)
    else:
        assert (act & ~touch).sum() >= 5  # a side point forces a wrap of a segment clear of it
        assert (~act & ~touch).sum() >= 5  # ... but not of every such segment
    if kind == "cylinder":
        # Both ways round occur (the rotation axis is +z or -z).
        assert (res.axis[act, 2] > 0).sum() >= 10 and (res.axis[act, 2] < 0).sum() >= 10
        # Endpoints at different heights: the wrapped part is a helix, longer than its plan.
        rise = np.abs(res.t1[act, 2] - res.t0[act, 2])
        assert (rise > R / 2).sum() >= 10
        assert np.all(res.arc[act] >= R * res.angle[act] - 1e-15)
        assert (res.arc[act] > R * res.angle[act] * 1.05).sum() >= 10


def _inside(kind, p):
    return (np.hypot(p[:, 0], p[:, 1]) if kind == "cylinder" else np.linalg.norm(p, axis=1)) < R


def _touches(kind, p0, p1):
    """The straight segment p0-p1 (its projection, for the cylinder) meets the disc/ball of radius R."""
    if kind == "cylinder":
        p0, p1 = p0[:, :2], p1[:, :2]
    d = p1 - p0
    a = np.clip(-np.einsum("ij,ij->i", d, p0) / np.einsum("ij,ij->i", d, d), 0, 1)
    return np.linalg.norm(p0 + a[:, None] * d, axis=1) <= R


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
def test_side_point_chooses_the_way_round(samples, kind):
    """Where the straight segment cuts through the surface both side tendons wrap; a side
    point on the other side makes it go the other way round (opposite rotation axes)."""
    s = samples[kind]
    ra, rb = s.wrap(kind, "ta"), s.wrap(kind, "tb")
    both = ra.active & rb.active & _touches(kind, s.p0, s.p1)
    assert both.sum() >= 20
    dots = np.einsum("ij,ij->i", ra.axis[both], rb.axis[both])
    opposite = dots < -0.999
    assert opposite.sum() >= 0.5 * both.sum()
    # ... the two ways round have different lengths, and each is MuJoCo's.
    la, lb = ra.length(s.p0, s.p1), rb.length(s.p0, s.p1)
    assert np.all(np.abs(la - lb)[both][opposite] > 1e-6)
    assert np.abs(la - s.length["ta"]).max() <= TOL and np.abs(lb - s.length["tb"]).max() <= TOL


def test_sphere_collinear_with_centre_uses_mujocos_fallback_plane():
    """p0, p1 and the centre collinear (|p0 x p1| < MINVAL): MuJoCo's fallback wrap plane."""
    rng = np.random.default_rng(7)
    n = 60
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    m = mujoco.MjModel.from_xml_string(_xml("sphere"))
    d = mujoco.MjData(m)
    mujoco.mj_fwdPosition(m, d)
    mat = d.geom_xmat[m.geom("wrap").id].reshape(3, 3)
    c = d.geom_xpos[m.geom("wrap").id]
    a = rng.uniform(1.2 * R, 3 * R, n)
    b = rng.uniform(1.2 * R, 3 * R, n)
    # Opposite sides of the centre (the segment passes through it) and the same side.
    half = n // 2
    b[half:] = -(a[half:] + rng.uniform(0.2 * R, R, n - half))
    w = u @ mat.T  # local directions -> world
    qpos = np.hstack([c + w * a[:, None], c - w * b[:, None]])
    s = Sample("sphere", qpos)
    cross = np.linalg.norm(np.cross(s.p0, s.p1), axis=1)
    assert np.all(cross < MINVAL)  # the fallback branch is the one taken
    for tendon in TENDONS:
        res = s.wrap("sphere", tendon)
        np.testing.assert_array_equal(res.active, s.active[tendon])
        err = np.abs(res.length(s.p0, s.p1) - s.length[tendon]).max()
        assert err <= TOL, (tendon, err)
        act = res.active
        if TENDONS[tendon] is not None and act.any():
            # With a side point the way round is decided, so the tangent points are MuJoCo's.
            # (Without one, the two ways round through the centre tie: same length, either way.)
            assert np.abs(res.t0[act] - s.t0[tendon][act]).max() <= TOL
            assert np.abs(res.t1[act] - s.t1[tendon][act]).max() <= TOL
        # The plane is the fallback plane: its normal is perpendicular to p0.
        if act.any():
            assert np.abs(np.einsum("ij,ij->i", res.axis[act], s.p0[act])).max() < 1e-12
    # Through the centre: every tendon wraps, over half a turn less the two tangent angles.
    for tendon in TENDONS:
        res = s.wrap("sphere", tendon)
        assert res.active[:half].all()
        expect = R * (np.pi - np.arccos(R / np.linalg.norm(s.p0, axis=1)) - np.arccos(R / np.linalg.norm(s.p1, axis=1)))
        np.testing.assert_allclose(res.arc[:half], expect[:half], rtol=1e-12)


def _local_sample(kind, p0_local, p1_local):
    """A Sample whose end sites are at the given points of the wrap frame."""
    m = mujoco.MjModel.from_xml_string(_xml(kind))
    d = mujoco.MjData(m)
    mujoco.mj_fwdPosition(m, d)
    g = m.geom("wrap").id
    mat, c = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
    return Sample(kind, np.hstack([p0_local @ mat.T + c, p1_local @ mat.T + c]))


def test_side_point_rule_is_mujoco4s_homotopy_with_its_snap():
    """MuJoCo >= 4.0: the tendon winds like the polyline p0 -> side -> p1. With the side site
    at +y, p1 at (2r, 0) and p0 just below the centre, p0 crossing the ray opposite the side
    site (-y) switches that polyline's winding: on one side the tendon goes clockwise over the
    top (the side site's side), a 150 degree arc, on the other it is the straight segment,
    which clears the cylinder (a half-plane rule, MuJoCo < 4, would wrap both). The length
    jumps there, in MuJoCo and here alike."""
    x = np.array([-1e-4, 1e-4]) * R
    p0 = np.c_[x, [-2 * R] * 2, [0.01, 0.01]]
    p1 = np.array([[2 * R, 0.0, -0.01]] * 2)
    s = _local_sample("cylinder", p0, p1)
    res = s.wrap("cylinder", "ta")
    np.testing.assert_array_equal(s.active["ta"], [True, False])
    np.testing.assert_array_equal(res.active, [True, False])
    assert np.abs(res.length(s.p0, s.p1) - s.length["ta"]).max() <= TOL
    assert s.length["ta"][0] - s.length["ta"][1] > 2 * R  # the snap
    # Clockwise (axis -z), 270 degrees from p0 to p1 less the two 60 degree tangent angles.
    assert res.axis[0, 2] < 0
    np.testing.assert_allclose(res.angle[0], 1.5 * np.pi - 2 * np.arccos(0.5), atol=1e-3)


def test_cylinder_vertical_segment_does_not_wrap():
    """p0 and p1 above each other (|d1 - d0|^2 < MINVAL in the plane): MuJoCo never wraps."""
    m = mujoco.MjModel.from_xml_string(_xml("cylinder"))
    d = mujoco.MjData(m)
    mujoco.mj_fwdPosition(m, d)
    g = m.geom("wrap").id
    mat, c = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
    rng = np.random.default_rng(3)
    xy = rng.uniform(-3 * R, 3 * R, (40, 2))
    xy = xy[np.hypot(*xy.T) > 1.1 * R]
    z0, z1 = rng.uniform(-3 * R, 3 * R, (2, len(xy)))
    l0 = np.c_[xy, z0] @ mat.T + c
    l1 = np.c_[xy, z1] @ mat.T + c
    s = Sample("cylinder", np.hstack([l0, l1]))
    for tendon in TENDONS:
        res = s.wrap("cylinder", tendon)
        assert not res.active.any() and not s.active[tendon].any()
        assert np.abs(res.length(s.p0, s.p1) - s.length[tendon]).max() <= TOL


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
def test_turn_is_the_curvature_integral(samples, kind):
    """turn against the sum of the turning angles of a finely sampled path.

    The polyline p0, arc_points (n = 2001 samples, 2000 chords), p1 turns by the sum of the
    angles between consecutive chords. For a circular arc (sphere, flat cylinder wrap) that sum
    is exactly the arc's angle, since the straight pieces are tangent at t0 and t1 (half a chord
    angle at each end); for a helix it converges as O(1/n^2), here to < 1e-6 rad. The sampled
    points also lie on the surface, start at t0, end at t1, and their length converges to arc
    (from below, within arc * step^2 / 24: ~5e-8 m here).
    """
    s = samples[kind]
    n = 2001
    worst_turn = worst_len = 0.0
    for tendon in ("ta", "tb", "th", "tn"):
        res = s.wrap(kind, tendon)
        act = res.active
        pts = arc_points(kind, res, R, n)
        assert pts.shape == (len(act), n, 3) and np.isnan(pts[~act]).all()
        pts = pts[act]
        np.testing.assert_allclose(pts[:, 0], res.t0[act], atol=1e-15)
        np.testing.assert_allclose(pts[:, -1], res.t1[act], atol=1e-15)
        radial = np.hypot(pts[..., 0], pts[..., 1]) if kind == "cylinder" else np.linalg.norm(pts, axis=-1)
        np.testing.assert_allclose(radial, R, rtol=1e-14)

        path = np.concatenate([s.p0[act][:, None], pts, s.p1[act][:, None]], axis=1)
        chords = np.diff(path, axis=1)
        u, v = chords[:, :-1], chords[:, 1:]
        turning = np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.einsum("ijk,ijk->ij", u, v)).sum(axis=1)
        worst_turn = max(worst_turn, np.abs(turning - res.turn[act]).max())
        # The curvature integral of a smooth path: no corner anywhere (tangency at t0 and t1).
        corner = np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.einsum("ijk,ijk->ij", u, v)).max()
        assert corner < 0.01

        # Inscribed chords are shorter than the arc by at most arc * step^2 / 24 (step = the
        # angle between samples), for the helix too.
        arc_len = np.linalg.norm(np.diff(pts, axis=1), axis=-1).sum(axis=1)
        short = res.arc[act] - arc_len
        bound = res.arc[act] * (res.angle[act] / (n - 1)) ** 2 / 24
        assert np.all(short >= -1e-15) and np.all(short <= 1.001 * bound + 1e-15)
        worst_len = max(worst_len, np.abs(short).max())
        if kind == "sphere":
            np.testing.assert_allclose(res.turn, res.arc / R, rtol=1e-15, atol=0)
            np.testing.assert_array_equal(res.turn, res.angle)
        else:
            # phi cos(alpha), alpha the helix angle: cos(alpha) = (R phi) / arc.
            with np.errstate(invalid="ignore", divide="ignore"):
                expect = np.where(act, res.angle * (R * res.angle) / res.arc, 0.0)
            np.testing.assert_allclose(res.turn, expect, rtol=1e-14, atol=0)
    print(f"{kind}: max |chord turning - turn| = {worst_turn:.2e} rad, |chord length - arc| = {worst_len:.2e} m")
    assert worst_turn < 1e-6


@pytest.mark.parametrize(
    "kind, side",
    [
        ("cylinder", (0.5 * R, 0.0, 0.5 * R)),
        ("cylinder", (0.0, 0.0, 0.0)),
        ("sphere", (0.0, 0.9 * R, 0.0)),
        ("sphere", (0.3 * R, -0.3 * R, 0.4 * R)),
    ],
)
def test_side_point_inside_raises(kind, side):
    p0, p1 = np.array([3 * R, 0.0, 0.0]), np.array([-3 * R, 0.1 * R, 0.0])
    with pytest.raises(ValueError, match="inside"):
        wrap(kind, p0, p1, R, np.array(side))


def test_cylinder_side_point_near_axis_but_outside_the_radius_is_an_outside_side_point(samples):
    """MuJoCo calls a side point inside when its distance from the wrap centre is < r, for the
    cylinder too: "sh" is 0.3 r from the axis but 3 r up, and MuJoCo (tendon "th", compared in
    the random test) wraps with it like any side point, projected onto the plane."""
    side = np.array(SIDES["cylinder"]["sh"])
    assert np.hypot(side[0], side[1]) < R < np.linalg.norm(side)
    s = samples["cylinder"]
    res = s.wrap("cylinder", "th")
    assert res.active.sum() >= 60
    assert np.abs(res.length(s.p0, s.p1) - s.length["th"]).max() <= TOL


def test_shapes_vectorisation_and_speed():
    rng = np.random.default_rng(11)
    p0 = rng.uniform(-3 * R, 3 * R, (50, 3))
    p1 = rng.uniform(-3 * R, 3 * R, (50, 3))
    side = np.array([0.0, 2 * R, 0.0])
    for kind in ("cylinder", "sphere"):
        batch = wrap(kind, p0, p1, R, side)
        assert batch.active.shape == (50,) and batch.t0.shape == (50, 3)
        lengths = batch.length(p0, p1)
        for k in range(50):  # each row on its own: the same result, no cross-talk
            one = wrap(kind, p0[k], p1[k], R, side)
            assert one.active.shape == (1,)
            assert one.active[0] == batch.active[k]
            np.testing.assert_array_equal(one.length(p0[k], p1[k])[0], lengths[k])
        # A fixed end point broadcasts against N of the other.
        b = wrap(kind, p0[0], p1, R, side)
        np.testing.assert_array_equal(b.length(p0[0], p1), wrap(kind, np.repeat(p0[:1], 50, 0), p1, R, side).length(p0[:1].repeat(50, 0), p1))

    big0 = rng.uniform(-3 * R, 3 * R, (100_000, 3))
    big1 = rng.uniform(-3 * R, 3 * R, (100_000, 3))
    start = time.perf_counter()
    wrap("cylinder", big0, big1, R, side).length(big0, big1)
    wrap("sphere", big0, big1, R).length(big0, big1)
    elapsed = time.perf_counter() - start
    print(f"2 x 100000 wraps: {elapsed:.3f} s")
    assert elapsed < 5.0  # vectorised: ~0.1 s; a Python loop over postures would take far longer


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: wrap("capsule", np.ones(3), -np.ones(3), R), "kind"),
        (lambda: wrap("sphere", np.ones(3), -np.ones(3), 0.0), "radius"),
        (lambda: wrap("sphere", np.ones(3), -np.ones(3), -R), "radius"),
        (lambda: wrap("sphere", np.ones((4, 2)), -np.ones((4, 2)), R), r"\(N, 3\)"),
        (lambda: wrap("sphere", np.ones((4, 3)), -np.ones((5, 3)), R), "postures"),
        (lambda: wrap("sphere", np.ones((4, 3)), -np.ones((4, 3)), R, np.ones((5, 3))), "side"),
        (lambda: arc_points("sphere", wrap("sphere", np.ones(3), -np.ones(3), R), R, 1), "n >= 2"),
        # The batched forms: radius (N,) and side rows.
        (lambda: wrap("sphere", np.ones((4, 3)), -np.ones((4, 3)), np.full(5, R)), "radius"),
        (lambda: wrap("sphere", np.ones((4, 3)), -np.ones((4, 3)), np.full((4, 1), R)), "radius"),
        (lambda: wrap("sphere", np.ones((4, 3)), -np.ones((4, 3)), np.array([R, R, 0.0, R])), "radius"),
        (lambda: wrap("sphere", np.ones((4, 3)), -np.ones((4, 3)), np.array([R, R, np.nan, R])), "radius"),
        (lambda: wrap("cylinder", np.ones((2, 3)), -np.ones((2, 3)), R, [[0, 3 * R, 0], [np.nan, 0, 0]]), "finite"),
        (lambda: wrap("cylinder", np.ones((2, 3)), -np.ones((2, 3)), R, [[0, 3 * R, 0], [np.inf, 0, 0]]), "finite"),
        (lambda: wrap("cylinder", np.ones((2, 3)), -np.ones((2, 3)), [R, 0.5], [[0, 3 * R, 0], [0, 0.4, 0]]), "inside"),
        (lambda: arc_points("sphere", wrap("sphere", np.ones((2, 3)), -np.ones((2, 3)), R), np.full(3, R)), "radius"),
    ],
)
def test_bad_arguments(call, message):
    with pytest.raises(ValueError, match=message):
        call()


# ------------------------------------------------------------------------------------------------
# Several different wraps in one call: radius (N,), side (N, 3) with rows of NaN for "no side".

FIELDS = ("active", "t0", "t1", "arc", "turn", "axis", "angle")


def _assert_same(batch: WrapResult, rows: list[WrapResult]):
    """The batched result equals the row-by-row ones bit for bit (nan where nan)."""
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(batch, f), np.concatenate([getattr(r, f) for r in rows]), err_msg=f)


def _mixed_batch(kind: str, n: int, seed: int):
    """Random endpoints around the surfaces, three radii, and side points on a third of the
    rows (outside each row's surface), NaN rows elsewhere."""
    rng = np.random.default_rng(seed)
    radius = rng.choice([0.6 * R, R, 1.7 * R], n)
    p0 = rng.uniform(-3, 3, (n, 3)) * radius[:, None]
    p1 = rng.uniform(-3, 3, (n, 3)) * radius[:, None]
    side = rng.normal(size=(n, 3))
    side *= (rng.uniform(1.05, 3.0, n) * radius / np.linalg.norm(side, axis=1))[:, None]
    side[rng.uniform(size=n) < 2 / 3] = np.nan
    return p0, p1, radius, side


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
def test_batched_wraps_equal_row_by_row(kind):
    """One call over rows with different radii, with and without side points, gives every row
    exactly (bit for bit) what a call of its own gives; so does arc_points with the radii."""
    p0, p1, radius, side = _mixed_batch(kind, 300, seed=5)
    has = ~np.isnan(side[:, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no floating-point warnings, nan rows included
        batch = wrap(kind, p0, p1, radius, side)
    rows = [wrap(kind, p0[i], p1[i], radius[i], side[i] if has[i] else None) for i in range(len(p0))]
    _assert_same(batch, rows)
    # The mix covers what it should: both kinds of rows, wrapping and not.
    assert batch.active[has].sum() >= 30 and batch.active[~has].sum() >= 30
    assert (~batch.active[has]).sum() >= 10 and (~batch.active[~has]).sum() >= 10
    np.testing.assert_array_equal(batch.length(p0, p1), np.concatenate([r.length(p0[i], p1[i]) for i, r in enumerate(rows)]))
    pts = arc_points(kind, batch, radius, 9)
    np.testing.assert_array_equal(pts, np.concatenate([arc_points(kind, r, radius[i], 9) for i, r in enumerate(rows)]))
    # Rows of NaN are "no side point": all of them NaN is the same as side=None.
    nan_side = np.full_like(side, np.nan)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(wrap(kind, p0, p1, radius, nan_side), f), getattr(wrap(kind, p0, p1, radius), f))


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
def test_batched_wraps_match_mujoco(kind, samples):
    """A batch assembled from two MuJoCo models (radius R and 0.65 R) and all their tendons, the
    side-point ones and the one without, in one wrap() call: MuJoCo's lengths, activity and
    tangent points row for row, and the per-tendon calls' results bit for bit."""
    other = Sample(kind, _random_qpos(11 + len(kind), NCONF // 2, halfwidth=3 * 0.65 * R), radius=0.65 * R)
    parts = [(samples[kind], t) for t in TENDONS] + [(other, t) for t in TENDONS]
    n_rows = [len(s.p0) for s, _ in parts]
    p0 = np.concatenate([s.p0 for s, _ in parts])
    p1 = np.concatenate([s.p1 for s, _ in parts])
    radius = np.concatenate([np.full(m, s.radius) for m, (s, _) in zip(n_rows, parts)])
    side = np.concatenate([s.side[t] if t in s.side else np.full((m, 3), np.nan) for m, (s, t) in zip(n_rows, parts)])
    perm = np.random.default_rng(2).permutation(len(p0))  # interleave the wraps
    batch = wrap(kind, p0[perm], p1[perm], radius[perm], side[perm])
    inv = np.argsort(perm)
    active = np.concatenate([s.active[t] for s, t in parts])
    np.testing.assert_array_equal(batch.active[inv], active)
    ten_length = np.concatenate([s.length[t] for s, t in parts])
    err = np.abs(batch.length(p0[perm], p1[perm])[inv] - ten_length).max()
    t0 = np.concatenate([s.t0[t] for s, t in parts])
    t1 = np.concatenate([s.t1[t] for s, t in parts])
    t_err = max(np.abs(batch.t0[inv][active] - t0[active]).max(), np.abs(batch.t1[inv][active] - t1[active]).max())
    print(f"{kind}: {len(p0)} rows, {active.sum()} wrapping: max |length - ten_length| = {err:.2e} m, tangent points {t_err:.2e} m")
    assert err <= TOL and t_err <= TOL
    assert active.sum() >= 200 and (~active).sum() >= 200
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(batch, f)[inv], np.concatenate([getattr(s.wrap(kind, t), f) for s, t in parts]))


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
def test_many_rows_go_through_blocks_unchanged(kind):
    """More rows than one block of the implementation: the same results as in small calls."""
    p0, p1, radius, side = _mixed_batch(kind, 5000, seed=9)
    batch = wrap(kind, p0, p1, radius, side)
    parts = [wrap(kind, p0[a : a + 700], p1[a : a + 700], radius[a : a + 700], side[a : a + 700]) for a in range(0, 5000, 700)]
    _assert_same(batch, parts)
    # A shared point, radius and side point broadcast against the rows, in blocks too.
    s0 = np.array([0.0, 2.5 * R, 0.004])
    shared = wrap(kind, p0[0], p1, R, s0)
    assert shared.active.shape == (5000,) and 500 <= shared.active.sum() <= 4500
    _assert_same(shared, [wrap(kind, np.repeat(p0[:1], 5000, 0), p1, np.full(5000, R), np.repeat(s0[None], 5000, 0))])


def test_broadcasting_over_radius_and_side():
    """N may come from the radius or the side points alone: one segment on several surfaces."""
    p0, p1 = np.array([3 * R, -0.5 * R, 0.0]), np.array([-3 * R, 0.4 * R, 0.01])
    radii = np.array([0.5, 0.8, 1.0, 1.3]) * R
    res = wrap("cylinder", p0, p1, radii)
    assert res.active.shape == (4,)
    for i, r in enumerate(radii):
        one = wrap("cylinder", p0, p1, r)
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(res, f)[i], getattr(one, f)[0])
    sides = np.array([[0.0, 3 * R, 0.0], [0.0, -3 * R, 0.0], [np.nan] * 3])
    res = wrap("sphere", p0, p1, R, sides)
    assert res.active.shape == (3,) and res.active.all()
    assert res.axis[0] @ res.axis[1] < -0.99  # the two side points: the two ways round
    np.testing.assert_array_equal(res.arc[2], wrap("sphere", p0, p1, R).arc[0])


def test_concurrent_threads_get_their_own_results():
    """The implementation's buffers are per thread: concurrent calls do not interfere."""
    p0, p1, radius, side = _mixed_batch("cylinder", 40, seed=3)
    expect = [wrap("cylinder", p0[i], p1[i], radius[i], side[i] if not np.isnan(side[i, 0]) else None).length(p0[i], p1[i])[0] for i in range(40)]

    def work(i):
        out = []
        for _ in range(30):
            k = (i * 7 + len(out)) % 40
            s = side[k] if not np.isnan(side[k, 0]) else None
            out.append((k, wrap("cylinder", p0[k], p1[k], radius[k], s).length(p0[k], p1[k])[0]))
        return out

    with ThreadPoolExecutor(4) as pool:
        for out in pool.map(work, range(8)):
            for k, length in out:
                assert length == expect[k]
