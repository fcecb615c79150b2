"""Exact geometry of MuJoCo's spatial-tendon wrapping around cylinders and spheres.

A tendon segment from p0 to p1 may wrap around a cylinder (infinite, axis = the
wrap frame's z, radius r) or a sphere (radius r), both centred at the origin of
the wrap frame; an optional side point chooses which way round it goes. This
module reimplements, in vectorised numpy, the algorithm of MuJoCo's ``mju_wrap``
and its helpers ``wrap_circle``, ``length_circle``, ``winding_angle`` and
``is_intersect`` (``src/engine/engine_util_misc.c``) as of MuJoCo 4.0, so that a
path length here equals ``mjData.ten_length`` for the same site positions,
branch for branch (``tests/test_wrapping.py`` checks it against the installed
MuJoCo to ~1e-16 m). MuJoCo 4.0.0 changed the side-point rule (the "homotopy"
rule below replaced a half-plane test that earlier versions used), so these
lengths are those of MuJoCo >= 4.0 only.

* Every 3D case is reduced to a circle of radius r in a plane: for the cylinder
  the plane perpendicular to its axis (the axial coordinate is put back
  afterwards, spread linearly along the unrolled path, which makes the wrapped
  part a helix); for the sphere the plane through the centre, p0 and p1 (a fixed
  fallback plane through p0 when p0, p1 and the centre are collinear).
* No wrap (the straight segment) when an endpoint lies inside the circle (even
  if the segment cuts through the body), when the endpoints nearly coincide in
  the plane (|d1 - d0|^2 < 1e-15: for the cylinder, p1 above p0), or when the
  straight segment clears the circle and either there is no side point or the
  segment already goes round the way the side point asks (see below).
* Otherwise there are two candidate paths, one per sense of rotation, each made
  of a tangent from p0, an arc, and a tangent into p1. With a side point the
  sense is that of the polyline p0 -> side -> p1: the tendon is the shortest
  path homotopic to that polyline in the plane without the disc. Without one,
  MuJoCo takes the candidate whose tangent points are closer together, never one
  whose two straight pieces cross each other.

MuJoCo also has a branch for a side point *inside* the wrap surface
(``wrap_inside``, taken when the side point's distance from the wrap frame's
origin is below r, for the cylinder too: a side point closer than r to the axis
but farther than r from the origin is an ordinary side point to MuJoCo, and
here); it is not implemented here, and :func:`wrap` raises :class:`ValueError`
for such a side point.

All coordinates are in the wrap frame, in metres; a (3,) point counts as one
posture (N = 1). There is no iteration and no Python loop over postures (more
than 2048 rows are taken 2048 at a time, see the implementation notes). One
call may also hold N *different* wraps of the same kind (all wraps of a hand at
one posture, say): the radius may be an (N,) array and the side points an
(N, 3) array whose rows of NaN mean "no side point for this row"; each row's
result is the one it would get in a call of its own, bit for bit.

Implementation notes. The tendon kinematics call :func:`wrap` with small N
inside optimisers and every simulation step, where numpy's fixed cost per call
dominates: an operation on tiny arrays costs about as much as creating one view
of an array, a broadcast or a strided 2-D operand costs about three operations,
an np.errstate context or np.where on broadcast operands several. So the one
implementation (there is no separate scalar version) is written as a fixed
sequence of ufunc calls that:

* work on (rows, N) C-contiguous buffers where every operand is a contiguous
  block of rows of the same shape: what follows the same formula is computed in
  one call (the endpoints together, the two candidate paths together, the three
  winding angles of the side-point rule together, the eight 2D cross products of
  the segment-crossing test together), the operands laid out by one gather;
* write, with a positional output, into buffers and views built once per (kind,
  points, N) (:class:`_Work`, kept per thread), so that the sequence itself
  creates no view and no temporary, and no output aliases an input (numpy's
  overlap check costs about an operation); the results are copied out at the
  end. More than 2048 rows go through it in blocks of 2048, which keeps the
  workspace in the CPU caches;
* never raise floating-point warnings for finite inputs, without np.errstate:
  every division and square root is guarded, and the guards (max(dd, MINVAL)
  for dividing by dd, say) change values only in rows that the same computation
  marks as not wrapping, whose results are then replaced by nan / 0;
* apply MuJoCo's scalar operations in MuJoCo's order (sums left to right,
  products as written; a - b as a + (-b) only where that is exact), so that no
  rounding depends on N, on a row's neighbours or on the batching.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

# The workspace's arrays: float64 buffers and views, bool flags, gather indices.
_F = npt.NDArray[np.float64]
_B = npt.NDArray[np.bool_]
_I = npt.NDArray[np.int_]

#: MuJoCo's mjMINVAL (double build): its threshold for "zero" lengths, squared
#: lengths and determinants in the wrapping code, used here in the same places.
MINVAL = 1e-15

KINDS = ("cylinder", "sphere")

#: The goodness MuJoCo gives a candidate whose two straight pieces cross.
_CROSSED = -10000.0

_INF = math.inf
# Constants as 0-d arrays (numpy converts a Python float operand on every call) or shaped
# (k, 1) (against a (k, N) operand: no broadcast at N = 1).
_C_MINVAL = np.array(MINVAL)
_C_0 = np.array(0.0)
_C_1 = np.array(1.0)
_C_M1 = np.array(-1.0)
_C_PI = np.array(math.pi)
_C_2PI = np.array(2.0 * math.pi)
_C_ONSET = np.array(1e-6)
_C_CROSSED = np.array(-_CROSSED)
_C_NAN = np.array(np.nan)
_C_INF = np.array(_INF)
_C_TINY = np.array(5e-324)  # the smallest positive double
# The cylinder's rotation axis for the counter-clockwise and clockwise senses (-normal).
_Z_CCW = np.array([0.0, 0.0, 1.0])[:, None]
_Z_CW = np.array([-0.0, -0.0, -1.0])[:, None]

# The ufuncs of the sequence in _solve, called with a positional output.
_mul, _add, _sub, _div = np.multiply, np.add, np.subtract, np.divide
_max, _min, _sqrt, _atan2, _abs = np.maximum, np.minimum, np.sqrt, np.arctan2, np.absolute
_ge, _gt, _lt = np.greater_equal, np.greater, np.less
_and, _or, _not = np.logical_and, np.logical_or, np.logical_not
_copy, _copysign, _sign = np.copyto, np.copysign, np.sign


# Row layouts. The points in the plane are first held as Df = [x0, x1, (xs,) y0, y1, (ys)]
# (d0, d1 the endpoints, s the side point), one row each; one gather Q = Df[_Q_ROWS[...]] lays out
# every combination the formulas need as contiguous blocks of rows:
#   Q[0:12]  x0 x0 x1 x1 y0 y0 y1 y1 x0 x0 x1 x1: Q[0:8] holds (component, endpoint, candidate),
#            one row per candidate path; Q[4:12] the other component of the same point.
#   Q[12:20] x1 y1 y1 x1 x0 y0 y0 x0: d1 and d0 in both orders (a dot product's two rows are
#            then a + b and b + a, equal, so nothing has to be broadcast).
#   Q[20:24] x0 x1 y0 y1.
#   Q[24:33] ys y0 y1 xs x0 x1 ys y0 y1 (with side points): against Df, Q[24:30] and Q[27:33]
#            give the pairs (d0, sd), (d1, d0), (sd, d1) of the winding angles.
#   then (the cylinder, whose source also holds z and the squared lengths in the plane after
#   the x and y rows) |d0|^2 |d0|^2 |d1|^2 |d1|^2 twice, per row of Q[0:8].
def _q_rows(sphere: bool, k: int) -> _I:
    x0, x1, y0, y1 = 0, 1, k, k + 1
    rows = [x0, x0, x1, x1, y0, y0, y1, y1, x0, x0, x1, x1, x1, y1, y1, x1, x0, y0, y0, x0, x0, x1, y0, y1]
    if k == 3:
        xs, ys = 2, 5
        rows += [ys, y0, y1, xs, x0, x1, ys, y0, y1]
    if not sphere:
        q0, q1 = 3 * k, 3 * k + 1
        rows += [q0, q0, q1, q1, q0, q0, q1, q1]
    return np.array(rows)


_Q_ROWS = {(sphere, k): _q_rows(sphere, k) for sphere in (False, True) for k in (2, 3)}
# r times these signs is the coefficient of the tangent-point formula in each row of Q[0:8]:
# candidate 0 has sgn = +1, candidate 1 sgn = -1; the tangent from d0 takes +sgn r in x, the
# one into d1 -sgn r, and y the opposite signs.
_SGN8 = np.array([1.0, -1.0, -1.0, 1.0, -1.0, 1.0, 1.0, -1.0])[:, None]
# The crossing test works on G = [ux, ux', vx, vx', uy, uy', vy, vy', wx, wy, wy, wx, ex, ex', ey,
# ey'] (' = candidate 1; u = s0 - d0, v = s1 - d1, w = d0 - d1, e = s0 - s1); one gather lays out the
# 2D cross products L x R = Lx Ry - Ly Rx for (L, R) = (u, w), (v, w), (u, e), (v, e) and four
# times (u, v) (the determinant, once for each numerator it signs), both candidates each.
_PAIRS = [("u", "w"), ("v", "w"), ("u", "e"), ("v", "e")] + [("u", "v")] * 4


def _g_rows() -> _I:
    x = {"u": 0, "v": 2, "w": 8, "e": 12}
    y = {"u": 4, "v": 6, "w": 9, "e": 14}

    def rows(table, which):
        return [table[p[which]] + (0 if p[which] == "w" else c) for p in _PAIRS for c in (0, 1)]

    return np.array(rows(x, 0) + rows(y, 0) + rows(x, 1) + rows(y, 1))  # Lx, Ly, Rx, Ry


_G_ROWS = _g_rows()
# Winding-angle numerators: of the pairs (d0, sd), (d1, d0), (sd, d1) the middle one negated
# gives exactly the numerator of (d0, d1); of (d0, t0), (d1, t1) the second negated exactly that
# of (t1, d1) (a - b = -(b - a) and products commute, exactly).
_WSIGN3 = np.array([1.0, -1.0, 1.0])[:, None]
_WSIGN2 = np.array([1.0, -1.0])[:, None]


@dataclass(frozen=True)
class WrapResult:
    """The wrap of N segments p0 -> p1 around one surface, in the wrap frame [m, rad].

    Attributes:
        active: (N,) bool: the segment wraps (else the tendon is the straight p0 -> p1).
        t0: (N, 3) tangent point where the path meets the surface (nan where not active).
        t1: (N, 3) tangent point where it leaves the surface (nan where not active).
        arc: (N,) length of the path on the surface from t0 to t1 (0 where not active);
            MuJoCo's wrap length (the helix length for the cylinder).
        turn: (N,) total turning angle of the wrapped part, the integral of its curvature
            (sphere: arc / r; cylinder: phi cos(alpha), alpha the helix angle); 0 where not
            active. The straight pieces are tangent to the surface at t0 and t1, so this is
            also the turning angle of the whole path (capstan friction).
        axis: (N, 3) unit axis about which the wrapped part turns from t0 to t1 in the
            right-hand sense (cylinder: +-z; sphere: the normal of the wrap plane); nan
            where not active.
        angle: (N,) angle the wrapped part sweeps about `axis`, phi (< 2 pi) [rad];
            0 where not active (sphere: equal to `turn`).
    """

    active: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    arc: np.ndarray
    turn: np.ndarray
    axis: np.ndarray
    angle: np.ndarray

    def length(self, p0, p1) -> np.ndarray:
        """(N,) total path length p0 -> (t0 -> arc -> t1) -> p1 [m], as mjData.ten_length.

        p0, p1 are the same (N, 3) or (3,) end points that were given to :func:`wrap`.
        Where not active this is the straight distance |p1 - p0|.
        """
        p0 = np.asarray(p0, dtype=float)
        p1 = np.asarray(p1, dtype=float)
        n = self.active.shape[0]
        _point_rows(p0, p1)
        for p in (p0, p1):
            if p.ndim == 2 and p.shape[0] not in (1, n):
                raise ValueError(f"{p.shape[0]} postures given, the wrap result has {n}")
        d = np.empty((3, 3, n))  # (piece, component, n)
        dv = d.transpose(0, 2, 1)
        # mj_tendon: dist(x0, wrap point 0) + wrap length + dist(wrap point 1, x1).
        _sub(p1, p0, dv[0])
        _sub(p0, self.t0, dv[1])
        _sub(self.t1, p1, dv[2])
        _mul(d, d, d)
        dist = d[:, 0] + d[:, 1]
        _add(dist, d[:, 2], dist)
        _sqrt(dist, dist)
        wrapped = dist[1] + self.arc
        _add(wrapped, dist[2], wrapped)
        _copy(wrapped, dist[0], where=~self.active)
        return wrapped


# ---------------------------------------------------------------------------------------------
# Argument checks: cheap (Python on shapes; one vectorised test per array).


def _is_sphere(kind) -> bool:
    if kind == "sphere":
        return True
    if kind == "cylinder":
        return False
    raise ValueError(f"wrap kind must be one of {KINDS}, got {kind!r}")


_RADII: dict = {}  # radius -> its _radius tuple (a hand's wraps use a few radii, call after call)


def _radius(radius) -> tuple:
    """(r, r^2, _SGN8 r) for a positive finite radius, as read-only 0-d and (8, 1) arrays; or
    (r, r^2, None) for a 1-D array of them."""
    if isinstance(radius, (float, int)):
        got = _RADII.get(radius)
        if got is not None:
            return got
        if 0.0 < radius < _INF:
            r = np.array(float(radius))
            got = (r, np.array(r * r), _SGN8 * r)
            for a in got:
                a.flags.writeable = False
            if len(_RADII) >= 256:
                _RADII.clear()
            _RADII[radius] = got
            return got
    else:
        r = np.asarray(radius, dtype=float)
        if r.ndim == 0:
            return _radius(float(r))
        if r.ndim == 1 and ((r > 0.0) & (r < _INF)).all():
            return r, r * r, None
    raise ValueError(
        f"wrap radius must be a positive finite number [m], or an (N,) array of them, got {radius!r}"
    )


def _nrows(shape) -> int:
    """N of an (N, 3) or (3,) shape, -1 for any other shape."""
    if len(shape) == 2:
        return shape[0] if shape[1] == 3 else -1
    return 1 if shape == (3,) else -1


def _point_rows(p0, p1) -> int:
    n0, n1 = _nrows(p0.shape), _nrows(p1.shape)
    if n0 < 0 or n1 < 0:
        raise ValueError(f"p0 and p1 must be (N, 3) or (3,), got {p0.shape} and {p1.shape}")
    if n0 != n1 and n0 != 1 and n1 != 1:
        raise ValueError(f"p0 and p1 hold different numbers of postures: {p0.shape} and {p1.shape}")
    return n0 if n1 == 1 else n1


def _rows(p0, p1, side, r) -> int:
    """N: the rows of p0, p1, side and radius broadcast against each other (1 or N each)."""
    n = _point_rows(p0, p1)
    if side is not None:
        m = _nrows(side.shape)
        if m < 0:
            raise ValueError(f"side must be (3,) or (N, 3) with N = {n}, got {side.shape}")
        if m != n:
            if n != 1 and m != 1:
                raise ValueError(f"side must be (3,) or (N, 3) with N = {n}, got {side.shape}")
            n = max(n, m) if min(n, m) == 1 else 0
    if r.ndim:
        m = r.shape[0]
        if m != n:
            if n != 1 and m != 1:
                raise ValueError(f"radius must be a number or an (N,) array with N = {n}, got shape {r.shape}")
            n = max(n, m) if min(n, m) == 1 else 0
    return n


def _side_rows(side, dist, r, kind, good):
    """The side points' rows: True if every row has one, else (N,) bool (rows of NaN have
    none), None if none has. `good` says dist >= r and finite. Raises for a side point inside
    the surface or a non-finite one."""
    inside = dist < r
    if inside.any():
        i = int(np.argmax(inside))
        ri = float(np.broadcast_to(r, dist.shape)[i])
        raise ValueError(
            f"side point inside the {kind}: its distance from the wrap centre is "
            f"{float(dist[i]):.6g} m < radius {ri:.6g} m; "
            "MuJoCo wraps such a tendon with wrap_inside (a side site inside the wrap geom), which "
            "handpipe does not implement: move the side site outside the surface"
        )
    s = np.broadcast_to(side.reshape(-1, 3), (dist.shape[0], 3))
    none = np.isnan(s).all(axis=1)
    if (~good & ~none).any():
        raise ValueError("side points must be finite, or a row of NaN for 'no side point in this row'")
    return ~none if (~none).any() else None


# ---------------------------------------------------------------------------------------------
# The workspace.


class _Work:
    """Every buffer and view the sequence in :func:`_solve` writes and reads, for one (sphere
    or cylinder, k = 2 or 3 points, N). Buffers are (rows, N) C-contiguous; a view's name says
    which rows (q08 = Q[0:8], f4a_02 = f4a[0:2]). No operation in the sequence writes into a
    buffer it reads (numpy's overlap handling costs about another operation); the many small
    scratch buffers are what that takes."""

    # Every attribute, as set in __init__ (some only in some workspaces: the sphere's or the
    # cylinder's, with a side point (k = 3) or without). _F: float64 buffers and views of them,
    # _B: bool, _I: row indices.

    # Scratch rows and flags; the sizes; the any / all patterns.
    c1: _F
    c2: _F
    c3: _F
    c4: _F
    near: _F
    la: _F
    tota: _F
    tot: _F
    rise: _F
    k1: _F
    k2: _F
    k3: _F
    k4: _F
    k5: _F
    k6: _F
    k7: _F
    k8: _F
    k9: _F
    cross: _F
    short: _F
    hb: _F
    hb2: _F
    arc2d: _F
    height: _F
    hb2_0: _F
    hb2_1: _F
    h1: _F
    h2: _F
    h3: _F
    h4: _F
    h5: _F
    h6: _F
    h7: _F
    e1: _F
    e2: _F
    e3: _F
    e4: _F
    p1: _F
    p2: _F
    p3: _F
    p4: _F
    p5: _F
    p6: _F
    p7: _F
    p8: _F
    p9: _F
    p10: _F
    p11: _F
    nn: _F
    sg1: _F
    snorm: _F
    good: _B
    g1: _B
    g2: _B
    bsm: _B
    okA: _B
    okB: _B
    ok: _B
    bA: _B
    keepA: _B
    keepB: _B
    keepC: _B
    clear: _B
    bB: _B
    bC: _B
    bD: _B
    bE: _B
    bF: _B
    bH: _B
    lw: _B
    lw2: _B
    ccw: _B
    bfb: _B
    n: int
    k: int
    all_false: bytes
    all_true: bytes

    # The points and their distances from the centre.
    In: _F
    inT: list[_F]
    In03: _F
    In36: _F
    In6: _F
    In0: _F
    sq: _F
    sqx: _F
    sqy: _F
    sqz: _F
    dA: _F
    In4: _F
    sq2: _F
    z0: _F
    z1: _F
    dB: _F
    dist: _F
    dist0: _F
    dist01: _F
    dist2: _F
    C6: _B
    C6_02: _B
    C6_24: _B
    C6_46: _B
    C6_03: _B
    C6_36: _B
    C3: _B
    C3_0: _B
    C3_1: _B
    C3_2: _B

    # The plane.
    axes: _F
    axis0: _F
    axis1: _F
    axis0_14: _F
    axis0_25: _F
    In0_16: _F
    In0_27: _F
    In1_16: _F
    In1_27: _F
    In0_7: _F
    cra: _F
    crb: _F
    cr: _F
    cr03: _F
    cc: _F
    cc0: _F
    cc1: _F
    cc2: _F
    normal: _F
    normal3: _F
    normal14: _F
    normal25: _F
    a1a: _F
    a1b: _F
    a1c: _F
    a1d: _F
    a1d0: _F
    a1d1: _F
    a1d2: _F
    In03b: _F
    axesb: _F
    X: _F
    X0: _F
    X1: _F
    X2: _F
    Xs: _F
    D: _F
    Dv: _F
    Df: _F
    A0b: _F
    A1b: _F
    f23a: _F
    f23b: _F
    xs: _F
    ys: _F
    sq2s: _F

    # The gathered layout Q and the clear test.
    qrows: _I
    src: _F
    Q: _F
    q012: _F
    q08: _F
    q412: _F
    qcl1: _F
    qcl0: _F
    qd0: _F
    qd1: _F
    P4: _F
    P4_02: _F
    P4_24: _F
    qw1: _F
    qw2: _F
    sqd: _F
    sqd08: _F
    sqd412: _F
    sq8: _F
    sq8_12: _F
    f4a: _F
    f4b: _F
    f4c: _F
    f4a_02: _F
    f4a_24: _F
    f4b_02: _F
    f4b_24: _F
    f4c_02: _F
    f4c_24: _F
    dd: _F
    f2a: _F
    f2b: _F
    f2c: _F
    a1: _F
    a2: _F
    a3: _F
    a4: _F
    n1: _F
    n2: _F
    g2a: _F
    g2b: _F
    g2c: _F
    g2d: _F
    num2a: _F
    num2: _F
    den2: _F
    ch: _F
    n3: _F
    n3_0: _F
    n3_1: _F
    ch0: _F
    ch1: _F

    # The side-point rule.
    m6a: _F
    m6b: _F
    m6a_03: _F
    m6a_36: _F
    m6b_03: _F
    m6b_36: _F
    num3a: _F
    num3: _F
    den3: _F
    w3: _F
    w3_0: _F
    w3_1: _F
    w3_2: _F
    wside: _F
    w2: _F
    w2_0: _F
    w2_1: _F

    # The candidates and the crossing test.
    r8a: _F
    r8b: _F
    root: _F
    qd: _F
    sr8: _F
    Sa: _F
    Sb: _F
    Sc: _F
    Sd: _F
    sg8: _F
    Ms: _F
    Ms_04: _F
    Ms_48: _F
    S: _F
    S02: _F
    S24: _F
    S46: _F
    S68: _F
    S08: _F
    S812: _F
    S_k0: _F
    S_k1: _F
    uv2: _F
    uv4: _F
    uv2_04: _F
    uv2_48: _F
    G: _F
    G08: _F
    G812: _F
    G1214: _F
    G1416: _F
    G1216: _F
    wd02: _F
    L: _F
    LX: _F
    LY: _F
    RX: _F
    RY: _F
    Ma: _F
    Mb: _F
    M: _F
    M08: _F
    M816: _F
    M810: _F
    b4a: _B
    b4b: _B
    b4c: _B
    b4c_02: _B
    b4c_24: _B
    cutA: _B
    b2d: _B
    cut: _B
    cut0: _B
    cut1: _B

    # The chosen tangent points.
    T: _F
    T0: _F
    T1: _F
    T2: _F
    T3: _F
    T02: _F
    T24: _F
    Tv: _F
    l0: _F
    l1: _F
    Txb: _F
    Tyb: _F

    # 3D and the results.
    pts: _F
    ptv: _F
    ptv01: _F
    ptv_xy: _F
    ptv_axis: _F
    ptz0: _F
    ptz1: _F
    vals: _F
    arc: _F
    turn: _F
    angle: _F

    def __init__(self, sphere: bool, k: int, n: int):
        e = np.empty

        def f(*s):
            return e(s + (n,))

        def b(*s):
            return e(s + (n,), dtype=bool)

        def rows(prefix: str, buf, *spans):
            for lo, hi in spans:
                setattr(self, f"{prefix}_{lo}{hi}", buf[lo:hi])

        for name in "c1 c2 c3 c4 near la tota tot rise k1 k2 k3 k4 k5 k6 k7 k8 k9 cross short".split():
            setattr(self, name, f())
        self.hb, self.hb2 = f(2), f(2)  # arc2d, height (cylinder) and their squares
        self.arc2d, self.height, self.hb2_0, self.hb2_1 = self.hb[0], self.hb[1], self.hb2[0], self.hb2[1]
        for name in "h1 h2 h3 h4 h5 h6 h7 e1 e2 e3 e4 p1 p2 p3 p4 p5 p6 p7 p8 p9 p10 p11 nn sg1 snorm".split():
            setattr(self, name, f())
        for name in "good g1 g2 bsm okA okB ok bA keepA keepB keepC clear bB bC bD bE bF bH lw lw2 ccw bfb".split():
            setattr(self, name, b())
        self.n, self.k = n, k
        # Any / all of an (n,) bool row: its bytes against these (cheaper than count_nonzero).
        self.all_false, self.all_true = bytes(n), bytes([1]) * n

        # The points and their distances from the centre.
        if sphere:
            self.In = In = f(k, 7)  # point, component x, y, z, x, y, z, x (cross products as slices)
            self.inT = [In[i, 0:3].T for i in range(k)]
            self.In03, self.In36, self.In6, self.In0 = In[:, 0:3], In[:, 3:6], In[:, 6], In[:, 0]
            self.sq = sq = f(k, 3)
            self.sqx, self.sqy, self.sqz = sq[:, 0], sq[:, 1], sq[:, 2]
            self.dA = f(k)
        else:
            self.In4 = In4 = f(4, k)  # x, y, z and the squared length in the plane, per point
            self.In = In = In4[0:3]  # component, point
            self.inT = [In[:, i].T for i in range(k)]
            self.sq = sq = f(3, k)
            self.sqx, self.sqy, self.sqz = sq[0], sq[1], sq[2]
            self.sq2 = In4[3]
            self.z0, self.z1 = In[2, 0], In[2, 1]
        self.dB = f(k)
        self.dist = dist = f(k)
        self.dist0, self.dist01 = dist[0], dist[0:2]
        if k == 3:
            self.dist2 = dist[2]
        # The five "no wrap" tests, stacked: |p0|, |p1| >= MINVAL; |d0|^2, |d1|^2 >= r^2; |dif|^2
        # >= MINVAL (twice), and their pairwise conjunctions.
        self.C6 = C6 = b(6)
        rows("C6", C6, (0, 2), (2, 4), (4, 6), (0, 3), (3, 6))
        self.C3 = C3 = b(3)
        self.C3_0, self.C3_1, self.C3_2 = C3[0], C3[1], C3[2]

        # The plane.
        if sphere:
            self.axes = axes = f(2, 7)  # axis0 (x, y, z, x, y, z, x), axis1 (x, y, z)
            self.axis0, self.axis1 = axes[0], axes[1, 0:3]
            self.axis0_14, self.axis0_25 = axes[0, 1:4], axes[0, 2:5]
            self.In0_16, self.In0_27, self.In1_16, self.In1_27 = In[0, 1:6], In[0, 2:7], In[1, 1:6], In[1, 2:7]
            self.In0_7 = In[0]
            self.cra, self.crb, self.cr = f(5), f(5), f(5)
            self.cr03 = self.cr[0:3]
            self.cc = cc = f(3)
            self.cc0, self.cc1, self.cc2 = cc[0], cc[1], cc[2]
            self.normal = normal = f(5)
            self.normal3, self.normal14, self.normal25 = normal[0:3], normal[1:4], normal[2:5]
            self.a1a, self.a1b, self.a1c, self.a1d = f(3), f(3), f(3), f(3)
            self.a1d0, self.a1d1, self.a1d2 = self.a1d[0], self.a1d[1], self.a1d[2]
            self.In03b, self.axesb = In[:, None, 0:3], axes[None, :, 0:3]
            self.X = X = f(k, 2, 3)
            self.X0, self.X1, self.X2 = X[:, :, 0], X[:, :, 1], X[:, :, 2]
            self.Xs = f(k, 2)
            self.D = D = f(2, k)
            self.Dv = D.transpose(1, 0, 2)
            self.Df = D.reshape(2 * k, n)
            self.A0b, self.A1b = axes[0, None, 0:3], axes[1, None, 0:3]
            self.f23a, self.f23b = f(2, 3), f(2, 3)
        else:
            self.Df = In[0:2].reshape(2 * k, n)
            self.src = In4.reshape(4 * k, n)
        if k == 3:  # the side point's rows
            self.xs, self.ys = self.Df[2], self.Df[5]
            if not sphere:
                self.sq2s = self.sq2[2]

        # The gathered layout Q and the clear test.
        self.qrows = _Q_ROWS[sphere, k]
        if sphere:
            self.src = self.Df
        self.Q = Q = f(len(self.qrows))
        self.q012, self.q08, self.q412 = Q[0:12], Q[0:8], Q[4:12]
        self.qcl1, self.qcl0, self.qd0, self.qd1 = Q[12:16], Q[16:20], Q[16:18], Q[12:14]
        self.P4 = P4 = Q[20:24]
        self.P4_02, self.P4_24 = P4[0:2], P4[2:4]
        if k == 3:
            self.qw1, self.qw2 = Q[24:30], Q[27:33]
        if sphere:
            self.sqd = sqd = f(12)
            self.sqd08, self.sqd412 = sqd[0:8], sqd[4:12]
            self.sq8 = sq8 = f(8)
        else:
            self.sq8 = sq8 = Q[len(self.qrows) - 8 :]
        self.sq8_12 = sq8[1:3]
        for name in ("f4a", "f4b", "f4c"):
            setattr(self, name, buf := f(4))
            rows(name, buf, (0, 2), (2, 4))
        self.dd = f(2)
        for name in "f2a f2b f2c a1 a2 a3 a4 n1 n2 g2a g2b g2c g2d num2a num2 den2 ch".split():
            setattr(self, name, f(2))
        self.n3 = n3 = f(2)
        self.n3_0, self.n3_1 = n3[0], n3[1]
        self.ch0, self.ch1 = self.ch[0], self.ch[1]
        # The side-point rule.
        if k == 3:
            self.m6a, self.m6b = m6a, m6b = f(6), f(6)
            self.m6a_03, self.m6a_36, self.m6b_03, self.m6b_36 = m6a[0:3], m6a[3:6], m6b[0:3], m6b[3:6]
            self.num3a, self.num3, self.den3 = f(3), f(3), f(3)
            self.w3 = w3 = f(3)
            self.w3_0, self.w3_1, self.w3_2 = w3[0], w3[1], w3[2]
            self.wside = f()
            self.w2 = w2 = f(2)
            self.w2_0, self.w2_1 = w2[0], w2[1]
        # The candidates and the crossing test.
        for name in "r8a r8b root qd sr8 Sa Sb Sc Sd sg8 Ms".split():
            setattr(self, name, f(8))
        self.Ms_04, self.Ms_48 = self.Ms[0:4], self.Ms[4:8]
        # S: the candidates' tangent points (rows of Q[0:8]), then (cylinder) the lengths of
        # their straight pieces in the plane, |u|, |u|', |v|, |v|'.
        self.S = S = f(12)
        self.S02, self.S24, self.S46, self.S68, self.S08, self.S812 = S[0:2], S[2:4], S[4:6], S[6:8], S[0:8], S[8:12]
        self.S_k0, self.S_k1 = S[0::2], S[1::2]
        self.uv2, self.uv4 = f(8), f(4)
        self.uv2_04, self.uv2_48 = self.uv2[0:4], self.uv2[4:8]
        self.G = G = f(16)
        self.G08, self.G812, self.G1214, self.G1416, self.G1216 = G[0:8], G[8:12], G[12:14], G[14:16], G[12:16]
        self.wd02 = G[8:10]
        self.L = L = f(len(_G_ROWS))
        self.LX, self.LY, self.RX, self.RY = L[0:16], L[16:32], L[32:48], L[48:64]
        self.Ma, self.Mb, self.M = f(16), f(16), f(16)
        self.M08, self.M816, self.M810 = self.M[0:8], self.M[8:16], self.M[8:10]
        self.b4a, self.b4b, self.b4c = b(4), b(4), b(4)
        self.b4c_02, self.b4c_24 = self.b4c[0:2], self.b4c[2:4]
        self.cutA, self.b2d, self.cut = b(2), b(2), b(2)
        self.cut0, self.cut1 = self.cut[0], self.cut[1]
        # The chosen tangent points t0x, t1x, t0y, t1y.
        self.T = T = f(6)
        self.T0, self.T1, self.T2, self.T3 = T[0], T[1], T[2], T[3]
        self.T02, self.T24 = T[0:2], T[2:4]
        self.Tv = T[0:4].reshape(2, 2, n).transpose(1, 0, 2)  # (endpoint, component, n)
        self.l0, self.l1 = T[4], T[5]
        self.Txb, self.Tyb = T[0:2, None], T[2:4, None]
        # 3D and the results: pts = t0, t1, axis, each (n, 3); vals = arc, turn, angle.
        self.pts = pts = e((3, n, 3))
        self.ptv = ptv = pts.transpose(0, 2, 1)  # (point, component, n)
        self.ptv01, self.ptv_xy, self.ptv_axis = ptv[0:2], ptv[0:2, 0:2], ptv[2]
        self.ptz0, self.ptz1 = ptv[0, 2], ptv[1, 2]
        self.vals = vals = f(3)
        self.arc, self.turn, self.angle = vals[0], vals[1], vals[2]


_LOCAL = threading.local()
_SMALL = 64  # workspaces are kept per thread: up to 32, at most _BIG of them for more than _SMALL rows
_BIG = 2
_BLOCK = 2048  # rows per block for larger N (a workspace of ~4 MB, kept like the others)


def _work(sphere: bool, k: int, n: int) -> _Work:
    cache = getattr(_LOCAL, "cache", None)
    if cache is None:
        cache = _LOCAL.cache = {}
    key = (sphere, k, n)
    w = cache.get(key)
    if w is None:
        w = _Work(sphere, k, n)
        same = [c for c in cache if (c[2] > _SMALL) == (n > _SMALL)]  # oldest first
        if len(same) >= (_BIG if n > _SMALL else 32 - _BIG):
            del cache[same[0]]
        cache[key] = w
    return w


_new = object.__new__


def _result(active, t0, t1, arc, turn, axis, angle) -> WrapResult:
    """WrapResult(...) without the frozen dataclass's __init__ (seven object.__setattr__ calls
    cost more than a wrap operation at N = 1): the same fields, set in the instance dict."""
    res = _new(WrapResult)
    d = res.__dict__
    d["active"], d["t0"], d["t1"], d["arc"], d["turn"], d["axis"], d["angle"] = active, t0, t1, arc, turn, axis, angle
    return res


def _idle(n: int) -> WrapResult:
    """No row wraps."""
    pts = np.full((3, n, 3), np.nan)
    val = np.zeros((3, n))
    return _result(np.zeros(n, dtype=bool), pts[0], pts[1], val[0], val[1], pts[2], val[2])


# ---------------------------------------------------------------------------------------------


def wrap(kind: str, p0, p1, radius, side=None) -> WrapResult:
    """Wrap the segments p0 -> p1 around a cylinder or sphere exactly as MuJoCo's mju_wrap.

    Args:
        kind: "cylinder" (infinite, axis = the wrap frame's z) or "sphere", centred at the
            wrap frame's origin.
        p0, p1: (N, 3) or (3,) end points of the segment in the wrap frame [m].
        radius: the surface's radius [m] (MuJoCo: the geom's size[0]), or an (N,) array of
            radii, one per row (several wraps of the same kind in one call).
        side: (3,) or (N, 3) side point in the wrap frame [m] (MuJoCo's sidesite), or None.
            In an (N, 3) array a row of NaN means "no side point" for that row, so one call
            can hold wraps with and without side points.

    p0, p1, radius and side broadcast against each other along N (each has 1 or N rows);
    every row's result is the one it would get in a call of its own, bit for bit.

    Raises:
        ValueError: bad kind, radius or shapes, a non-finite side point (other than a row
            of NaN), or a side point inside the surface (closer to the origin than the
            row's radius: MuJoCo's wrap_inside, not implemented).
    """
    sphere = _is_sphere(kind)
    rad = _radius(radius)
    r = rad[0]  # 0-d, or (1,) / (N,)
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    s = None if side is None else np.asarray(side, dtype=float)
    n = _rows(p0, p1, s, r)
    k = 2 if s is None else 3
    if n <= _BLOCK:
        w = _work(sphere, k, n)
        if not _solve(w, sphere, kind, p0, p1, s, rad):
            return _idle(n)
        pts, vals = w.pts.copy(), w.vals.copy()
        return _result(w.ok.copy(), pts[0], pts[1], vals[0], vals[1], pts[2], vals[2])
    # Many rows: blocks of _BLOCK rows through one workspace (it stays in the CPU caches; one
    # workspace of N rows would be hundreds of MB of first-touch memory).
    pts, vals, ok = np.empty((3, n, 3)), np.empty((3, n)), np.empty(n, dtype=bool)

    def pt(x, lo, hi):  # a (3,) / (1, 3) point broadcasts, an (N, 3) one is sliced
        return x if x is None or x.ndim == 1 or x.shape[0] == 1 else x[lo:hi]

    for lo in range(0, n, _BLOCK):
        hi = min(lo + _BLOCK, n)
        w = _work(sphere, k, hi - lo)
        rb = rad if r.ndim == 0 or r.shape[0] == 1 else (r[lo:hi], rad[1][lo:hi], None)
        if _solve(w, sphere, kind, pt(p0, lo, hi), pt(p1, lo, hi), pt(s, lo, hi), rb):
            pts[:, lo:hi], vals[:, lo:hi], ok[lo:hi] = w.pts, w.vals, w.ok
        else:
            pts[:, lo:hi], vals[:, lo:hi], ok[lo:hi] = np.nan, 0.0, False
    return _result(ok, pts[0], pts[1], vals[0], vals[1], pts[2], vals[2])


def _solve(w: _Work, sphere: bool, kind: str, p0, p1, s, rad) -> bool:
    """The wrap of w.n rows into w.ok, w.pts and w.vals (nan / 0 where not active); False
    (and nothing written) if no row wraps. rad: _radius's (r, r^2, _SGN8 r or None)."""
    n, k = w.n, w.k
    r, sqrad, sr8 = rad

    # --- The points and their distances from the centre. ------------------------------------
    _copy(w.inT[0], p0)
    _copy(w.inT[1], p1)
    if s is not None:
        _copy(w.inT[2], s)
    if sphere:
        _copy(w.In36, w.In03)
        _copy(w.In6, w.In0)
        _mul(w.In03, w.In03, w.sq)
        _add(w.sqx, w.sqy, w.dA)
        _add(w.dA, w.sqz, w.dB)
    else:
        _mul(w.In, w.In, w.sq)
        _add(w.sqx, w.sqy, w.sq2)  # squared lengths in the plane
        _add(w.sq2, w.sqz, w.dB)
    _sqrt(w.dB, w.dist)
    # mju_wrap first returns "no wrap" when an endpoint is (numerically) at the centre.
    _ge(w.dist01, _C_MINVAL, w.C6_02)
    # MuJoCo sends a side point with |s| < r (3D distance from the origin, for the cylinder
    # too) to wrap_inside; that branch is not implemented here.
    has = nothas = None
    if s is not None:
        _ge(w.dist2, r, w.g1)
        _lt(w.dist2, _C_INF, w.g2)
        _and(w.g1, w.g2, w.good)
        has = True if w.good.tobytes() == w.all_true else _side_rows(s, w.dist2, r, kind, w.good.copy())
        if has is not None and has is not True:
            nothas = ~has

    # --- The 2D frame of the plane the wrap is solved in. ------------------------------------
    if sphere:
        _sphere_plane(w)
    # (the cylinder: the plane perpendicular to its axis, the wrap frame's x, y)
    if has is not None:
        # The side point projected into the plane, normalised (mju_normalize: a point at the
        # centre becomes (1, 0)) and put on the circle.
        xs, ys, norm = w.xs, w.ys, w.snorm
        if sphere:
            _mul(xs, xs, w.c1)
            _mul(ys, ys, w.c2)
            _add(w.c1, w.c2, w.c3)
            _sqrt(w.c3, norm)
        else:
            _sqrt(w.sq2s, norm)
        _max(norm, _C_MINVAL, out=w.c1)
        _div(_C_1, w.c1, w.c2)
        _mul(xs, w.c2, w.c3)
        _mul(ys, w.c2, w.c4)
        _lt(norm, _C_MINVAL, w.bsm)
        if w.bsm.tobytes() != w.all_false:
            _copy(w.c3, _C_1, where=w.bsm)
            _copy(w.c4, _C_0, where=w.bsm)
        _mul(w.c3, r, xs)
        _mul(w.c4, r, ys)
    w.src.take(w.qrows, 0, w.Q, "clip")

    # --- wrap_circle: does the segment wrap? ---------------------------------------------------
    # An endpoint inside the circle: no wrap, the straight segment (even through the body).
    if sphere:  # (the cylinder gathered them: In4[3] = x^2 + y^2 per point)
        _mul(w.q012, w.q012, w.sqd)
        _add(w.sqd08, w.sqd412, w.sq8)  # |d0|^2, |d0|^2, |d1|^2, |d1|^2, twice (rows of Q[0:8])
    _ge(w.sq8_12, sqrad, w.C6_24)
    # Endpoints (nearly) on top of each other in the plane (|dif|^2 < MINVAL, dif = d1 - d0):
    # no wrap. Computed with wd = d0 - d1 = -dif, exactly (also the crossing test's w).
    wd = w.G812
    _sub(w.qcl0, w.qcl1, wd)  # wdx, wdy, wdy, wdx
    _mul(wd, wd, w.f4a)
    _add(w.f4a_02, w.f4a_24, w.dd)  # |dif|^2 twice
    _ge(w.dd, _C_MINVAL, w.C6_46)
    _and(w.C6_03, w.C6_36, w.C3)
    _and(w.C3_0, w.C3_1, w.bA)
    _and(w.bA, w.C3_2, w.okA)  # all five
    # The point of the segment nearest to the centre, d0 + a dif with a clamped to [0, 1],
    # tells whether the straight segment clears the circle (dd guarded: rows with dd < MINVAL
    # do not wrap whatever `a` is): a = -(dif . d0) / dd = (wd . d0) / dd, d0 + a dif =
    # d0 - a wd.
    _mul(wd, w.qcl0, w.f4b)
    _add(w.f4b_02, w.f4b_24, w.a1)  # wd . d0 twice
    _max(w.dd, _C_MINVAL, out=w.f2a)
    _div(w.a1, w.f2a, w.a2)
    _max(w.a2, _C_0, out=w.a3)
    _min(w.a3, _C_1, out=w.a4)
    _mul(w.a4, w.wd02, w.n1)
    _sub(w.qd0, w.n1, w.n2)
    _mul(w.n2, w.n2, w.n3)
    _add(w.n3_0, w.n3_1, w.near)
    _gt(w.near, sqrad, w.clear)

    if has is not None:
        # MuJoCo >= 4.0: the tendon is the shortest path homotopic (in the plane without the
        # disc) to the polyline d0 -> side -> d1. That polyline's winding angle about the
        # centre, wside, fixes the sense (ccw iff wside > 0). A segment that clears the disc is
        # that shortest path itself when its own winding angle is the same class, i.e. differs
        # from wside by less than pi (the two differ by a multiple of 2 pi): no wrap.
        # winding_angle(p, q) = atan2(p x q, p . q) for (d0, sd), (d0, d1), (sd, d1) at once.
        _mul(w.Df, w.qw1, w.m6a)
        _sub(w.m6a_03, w.m6a_36, w.num3a)
        _mul(w.num3a, _WSIGN3, w.num3)
        _mul(w.Df, w.qw2, w.m6b)
        _add(w.m6b_03, w.m6b_36, w.den3)
        _atan2(w.num3, w.den3, w.w3)
        _add(w.w3_0, w.w3_2, w.wside)
        _sub(w.wside, w.w3_1, w.e1)
        _abs(w.e1, w.e2)
        _lt(w.e2, _C_PI, w.keepA)
        keep = w.keepA
        if nothas is not None:
            _or(w.keepA, nothas, w.keepB)  # rows without a side point: a clear segment never wraps
            keep = w.keepB
        _and(keep, w.clear, w.keepC)
        _gt(w.okA, w.keepC, w.okB)  # okA and not keepC
    else:
        # No side point: a segment that clears the circle never wraps.
        _gt(w.okA, w.clear, w.okB)
    if w.okB.tobytes() == w.all_false:
        return False

    # --- wrap_circle: the two candidate paths. --------------------------------------------------
    # From an outside point d at distance L the tangent points are (r^2 d +- r sqrt(L^2 - r^2)
    # perp(d)) / L^2. Solution k = 0 (sgn +1) goes round clockwise, k = 1 (sgn -1)
    # counter-clockwise; each pairs the tangent from d0 with the tangent into d1 that continues
    # in the same sense. S: the rows of Q[0:8], (component, endpoint, candidate). The guard
    # (L^2 >= r^2) changes only rows with an endpoint inside the circle, which do not wrap.
    _max(w.sq8, sqrad, out=w.qd)
    _sub(w.qd, sqrad, w.r8a)
    _sqrt(w.r8a, w.root)
    if sr8 is None:
        sr8 = _mul(_SGN8, r, w.sr8)
    _mul(w.q08, sqrad, w.Sa)
    _mul(sr8, w.q412, w.Sb)
    _mul(w.Sb, w.root, w.Sc)
    _add(w.Sa, w.Sc, w.Sd)
    _div(w.Sd, w.qd, w.S08)

    # is_intersect: does a candidate's d0-s0 cross its d1-s1? With u = s0 - d0, v = s1 - d1 the
    # lines meet at d0 + a u = d1 + b v; MuJoCo (>= 4.0) tests 0 <= a < 1 and 0 <= b < 1
    # without dividing, on the numerators scaled by sign(det): a det = v x w, (a - 1) det =
    # v x e, b det = u x w, (b - 1) det = u x e, with w = d0 - d1, e = s0 - s1, det = u x v.
    _sub(w.S08, w.q08, w.G08)  # (G[8:12] = wd, above)
    _sub(w.S02, w.S24, w.G1214)
    _sub(w.S46, w.S68, w.G1416)
    w.G.take(_G_ROWS, 0, w.L, "clip")
    _mul(w.LX, w.RY, w.Ma)
    _mul(w.LY, w.RX, w.Mb)
    _sub(w.Ma, w.Mb, w.M)  # b det, a det (x2), (b - 1) det, (a - 1) det (x2), det (x8)
    _copysign(_C_1, w.M816, w.sg8)  # (|det| < MINVAL never crosses: its sign is moot)
    _mul(w.M08, w.sg8, w.Ms)
    _ge(w.Ms_04, _C_0, w.b4a)
    _lt(w.Ms_48, _C_0, w.b4b)
    _and(w.b4a, w.b4b, w.b4c)  # 0 <= b < 1 (x2), 0 <= a < 1 (x2)
    _and(w.b4c_02, w.b4c_24, w.cutA)
    _abs(w.M810, w.f2c)
    _ge(w.f2c, _C_MINVAL, w.b2d)
    _and(w.cutA, w.b2d, w.cut)

    if not sphere:
        # The straight pieces' lengths in the plane, L0 = |t0 - d0| = |u|, L1 = |v|, of both
        # candidates, chosen with the tangent points.
        _mul(w.G08, w.G08, w.uv2)
        _add(w.uv2_04, w.uv2_48, w.uv4)
        _sqrt(w.uv4, w.S812)

    ccw = w.ccw
    if has is not True:
        # No side point: the candidate whose tangent points are closer together (goodness
        # minus the squared chord |e|^2, a crossing candidate penalised); solution 0 only if
        # strictly better, a tie goes to solution 1 (counter-clockwise). Negated here.
        _mul(w.G1216, w.G1216, w.f4c)
        _add(w.f4c_02, w.f4c_24, w.ch)
        _copy(w.ch, _C_CROSSED, where=w.cut)
        _gt(w.ch1, w.ch0, w.bB)
        _not(w.bB, ccw)
        if has is not None:
            _gt(w.wside, _C_0, w.bC)
            _copy(ccw, w.bC, where=has)
    else:
        _gt(w.wside, _C_0, ccw)
    _copy(w.T, w.S_k0)
    _copy(w.T, w.S_k1, where=ccw)  # the chosen tangent points t0x, t1x, t0y, t1y (, L0, L1)
    # The chosen candidate's straight pieces cross: no wrap.
    _copy(w.bD, w.cut0)
    _copy(w.bD, w.cut1, where=ccw)
    ok = w.ok
    _gt(w.okB, w.bD, ok)

    # --- length_circle: the angle swept from t0 to t1. --------------------------------------
    angle = w.angle
    if has is not None:
        # The path winds like the polyline: its arc angle is wside minus the winding of the
        # two straight pieces (MuJoCo's formula, exact also for wraps close to 2 pi); the
        # windings of (d0, t0) and (t1, d1) at once, the second as (d1, t1) negated.
        _mul(w.P4_02, w.T24, w.g2a)
        _mul(w.P4_24, w.T02, w.g2b)
        _sub(w.g2a, w.g2b, w.num2a)
        _mul(w.num2a, _WSIGN2, w.num2)
        _mul(w.P4_02, w.T02, w.g2c)
        _mul(w.P4_24, w.T24, w.g2d)
        _add(w.g2c, w.g2d, w.den2)
        _atan2(w.num2, w.den2, w.w2)
        _sub(w.wside, w.w2_0, w.e3)
        _sub(w.e3, w.w2_1, w.e4)
        _abs(w.e4, angle)
    if has is not True:
        # The angle between the tangent points, atan2(|cross|, dot) in [0, pi], replaced by
        # 2 pi - angle when the chosen sense goes the long way round, unless the angle is below
        # 1e-6 rad (then the short way is kept: no full turn at wrap onset).
        short = angle if has is None else w.short
        _mul(w.T2, w.T1, w.h1)
        _mul(w.T0, w.T3, w.h2)
        _sub(w.h1, w.h2, w.cross)  # t0y t1x - t0x t1y > 0: t1 is less than pi clockwise from t0
        _mul(w.T0, w.T1, w.h3)
        _mul(w.T2, w.T3, w.h4)
        _add(w.h3, w.h4, w.h5)
        _abs(w.cross, w.h6)
        _atan2(w.h6, w.h5, short)
        _lt(w.cross, _C_0, w.lw)
        _gt(w.cross, _C_0, w.bE)
        _copy(w.lw, w.bE, where=ccw)
        _gt(short, _C_ONSET, w.bF)
        _and(w.lw, w.bF, w.lw2)
        _sub(_C_2PI, short, w.h7)
        _copy(short, w.h7, where=w.lw2)
        if has is not None:
            _copy(angle, short, where=nothas)

    # --- mju_wrap: back to 3D. ---------------------------------------------------------------
    if sphere:
        _mul(w.A0b, w.Txb, w.f23a)  # axis0 t.x + axis1 t.y
        _mul(w.A1b, w.Tyb, w.f23b)
        _add(w.f23a, w.f23b, w.ptv01)
        _mul(angle, r, w.arc)
        _copy(w.turn, angle)  # a great-circle arc: curvature 1/r, so the turning is arc / r
        _copy(w.sg1, _C_M1)
        _copy(w.sg1, _C_1, where=ccw)
        _mul(w.normal3, w.sg1, w.ptv_axis)
    else:
        # The axial coordinate is spread linearly over the unrolled path length L0 + arc + L1
        # (L0, L1 the straight pieces' lengths in the plane), which makes the whole path a
        # straight line on the unrolled cylinder: a helix on the surface, tangent to both
        # straight pieces.
        _copy(w.ptv_xy, w.Tv)
        _mul(angle, r, w.arc2d)  # (w.hb[0])
        _add(w.l0, w.arc2d, w.la)
        _add(w.la, w.l1, w.tota)
        _max(w.tota, _C_MINVAL, out=w.tot)  # (>= |d1 - d0| >= sqrt(MINVAL) in every wrapping row)
        _sub(w.z1, w.z0, w.rise)
        _mul(w.rise, w.l0, w.k1)
        _div(w.k1, w.tot, w.k2)
        _add(w.k2, w.z0, w.ptz0)
        _mul(w.rise, w.la, w.k3)
        _div(w.k3, w.tot, w.k4)
        _add(w.k4, w.z0, w.ptz1)
        # The helix length sqrt(arc^2 + height^2), height = t1z - t0z (w.hb = arc2d, height).
        _sub(w.ptz1, w.ptz0, w.height)
        _mul(w.hb, w.hb, w.hb2)
        _add(w.hb2_0, w.hb2_1, w.k8)
        _sqrt(w.k8, w.arc)
        # Helix of angle alpha (tan alpha = height / arc2d): curvature cos^2(alpha) / r over
        # the length arc = r phi / cos(alpha), so the turning is phi cos(alpha); 0 where arc is
        # 0 (sign(arc) is exactly 1 or 0, and the guarded divisor is arc wherever arc > 0).
        _mul(angle, w.arc2d, w.k9)
        _sign(w.arc, w.k7)
        _mul(w.k9, w.k7, w.k6)
        _max(w.arc, _C_TINY, out=w.k5)
        _div(w.k6, w.k5, w.turn)
        _copy(w.ptv_axis, _Z_CW)
        _copy(w.ptv_axis, _Z_CCW, where=ccw)

    if ok.tobytes() != w.all_true:
        _not(ok, w.bH)
        _copy(w.ptv, _C_NAN, where=w.bH)
        _copy(w.vals, _C_0, where=w.bH)
    return True


def _sphere_plane(w: _Work) -> None:
    """mju_wrap's plane for the sphere, into w.axes, w.normal and the points in it w.D: through
    the centre, p0 and p1, axis0 along p0, normal along p0 x p1, axis1 = normal x axis0 (so that
    axis0 x axis1 = normal: a counter-clockwise turn in the 2D frame is a right-handed turn
    about `normal`). mju_normalize3 divides by the norm; the guards change only rows with p0 at
    the centre, which do not wrap."""
    _max(w.dist0, _C_MINVAL, out=w.p1)
    _div(_C_1, w.p1, w.p2)
    _mul(w.In0_7, w.p2, w.axis0)
    _mul(w.In0_16, w.In1_27, w.cra)
    _mul(w.In0_27, w.In1_16, w.crb)
    _sub(w.cra, w.crb, w.cr)  # p0 x p1 (x, y, z, x, y)
    _mul(w.cr03, w.cr03, w.cc)
    _add(w.cc0, w.cc1, w.p3)
    _add(w.p3, w.cc2, w.p4)
    _sqrt(w.p4, w.nn)
    _max(w.nn, _C_MINVAL, out=w.p5)
    _div(_C_1, w.p5, w.p6)
    _mul(w.cr, w.p6, w.normal)
    # p0, p1 and the centre collinear (|p0 x p1| < MINVAL, on the unnormalised cross product):
    # MuJoCo's fallback plane.
    _lt(w.nn, _C_MINVAL, w.bfb)
    if w.bfb.tobytes() != w.all_false:
        _fallback_normal(w.axis0, w.normal, w.bfb.copy())
    _mul(w.normal14, w.axis0_25, w.a1a)
    _mul(w.normal25, w.axis0_14, w.a1b)
    _sub(w.a1a, w.a1b, w.a1c)  # normal x axis0
    _mul(w.a1c, w.a1c, w.a1d)
    _add(w.a1d0, w.a1d1, w.p7)
    _add(w.p7, w.a1d2, w.p8)
    _sqrt(w.p8, w.p9)
    _max(w.p9, _C_MINVAL, out=w.p10)
    _div(_C_1, w.p10, w.p11)
    _mul(w.a1c, w.p11, w.axis1)
    # The points in 2D, mju_dot3 with the axes (for the sphere d0y is zero up to rounding).
    _mul(w.In03b, w.axesb, w.X)
    _add(w.X0, w.X1, w.Xs)
    _add(w.Xs, w.X2, w.Dv)


def _fallback_normal(axis0, normal, rows) -> None:
    """MuJoCo's plane for p0, p1 and the centre collinear: the normal of axis0 and a vector of
    ones with a 0 in the place of axis0's largest component (the first of equal largest ones,
    strict >), written into `normal` (x, y, z, x, y) in those rows."""
    n = axis0.shape[-1]
    mag = np.abs(axis0[:3])
    big = np.zeros(n, dtype=int)
    big = np.where((mag[1] > mag[0]) & (mag[1] > mag[2]), 1, big)
    big = np.where((mag[2] > mag[0]) & (mag[2] > mag[1]), 2, big)
    ones = np.ones((3, n))
    ones[big, np.arange(n)] = 0.0
    ones = ones[[0, 1, 2, 0, 1, 2, 0]]
    fb = axis0[1:6] * ones[2:7] - axis0[2:7] * ones[1:6]  # axis0 x ones
    nn = fb[:3] * fb[:3]
    nn = np.sqrt(nn[0] + nn[1] + nn[2])
    fb *= 1.0 / np.maximum(nn, MINVAL)
    np.copyto(fb, np.array([1.0, 0.0, 0.0, 1.0, 0.0])[:, None], where=nn < MINVAL)
    np.copyto(normal, fb, where=rows)


def arc_points(kind: str, result: WrapResult, radius, n: int = 16) -> np.ndarray:
    """(N, n, 3) points along the wrapped part from t0 to t1 (for drawing) [m].

    Evenly spaced in angle (and, for the cylinder, in height: a helix), on the surface of
    the given radius (a number, or an (N,) array as given to :func:`wrap`); the first point
    is t0 and the last t1. Rows that do not wrap are nan.
    """
    sphere = _is_sphere(kind)
    r = _radius(radius)[0]
    if int(n) != n or n < 2:
        raise ValueError(f"arc_points needs n >= 2 points, got {n!r}")
    n = int(n)
    rows = result.active.shape[0]
    if r.ndim:
        if r.shape[0] not in (1, rows):
            raise ValueError(f"radius must be a number or an (N,) array with N = {rows}, got shape {r.shape}")
        r = r[:, None]
    u = np.linspace(0.0, 1.0, n)
    t0 = result.t0
    # Rows that do not wrap have nan t0, t1, axis and so nan points throughout (nan arithmetic
    # raises no floating-point warnings).
    if not sphere:
        # Turn t0's direction about z by the swept angle, in the sense of `axis` (+-z), and
        # raise it linearly from t0's height to t1's: the helix MuJoCo's path follows.
        phi = np.arctan2(t0[:, 1], t0[:, 0])[:, None] + (np.sign(result.axis[:, 2]) * result.angle)[:, None] * u
        pts = np.empty((rows, n, 3))
        np.multiply(r, np.cos(phi), out=pts[..., 0])
        np.multiply(r, np.sin(phi), out=pts[..., 1])
        np.add(t0[:, 2:3], (result.t1[:, 2:3] - t0[:, 2:3]) * u, out=pts[..., 2])
    else:
        # Rotate t0 about the wrap plane's normal `axis`: t0 is perpendicular to it, so the
        # rotation by theta is cos(theta) e0 + sin(theta) (axis x e0), e0 = t0 on the sphere.
        e0 = t0 / np.sqrt(t0[:, 0] * t0[:, 0] + t0[:, 1] * t0[:, 1] + t0[:, 2] * t0[:, 2])[:, None] * r
        a = result.axis
        e1 = np.stack(
            (
                a[:, 1] * e0[:, 2] - a[:, 2] * e0[:, 1],
                a[:, 2] * e0[:, 0] - a[:, 0] * e0[:, 2],
                a[:, 0] * e0[:, 1] - a[:, 1] * e0[:, 0],
            ),
            axis=-1,
        )
        theta = result.angle[:, None] * u
        pts = np.cos(theta)[..., None] * e0[:, None, :] + np.sin(theta)[..., None] * e1[:, None, :]
    pts[~result.active] = np.nan
    return pts
