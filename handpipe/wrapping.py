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
posture (N = 1). There is no iteration and no Python loop over postures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: MuJoCo's mjMINVAL (double build): its threshold for "zero" lengths, squared
#: lengths and determinants in the wrapping code, used here in the same places.
MINVAL = 1e-15

KINDS = ("cylinder", "sphere")

#: The goodness MuJoCo gives a candidate whose two straight pieces cross.
_CROSSED = -10000.0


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
        p0, p1 = _points(p0, p1)
        if p0.shape[0] != self.active.shape[0]:
            raise ValueError(f"{p0.shape[0]} postures given, the wrap result has {self.active.shape[0]}")
        straight = _norm3(p1 - p0)
        # mj_tendon: dist(x0, wrap point 0) + wrap length + dist(wrap point 1, x1).
        wrapped = _norm3(p0 - self.t0) + self.arc + _norm3(self.t1 - p1)
        return np.where(self.active, wrapped, straight)


# ---------------------------------------------------------------------------------------------
# Small helpers, written component by component in the order MuJoCo's mju_* functions use,
# so that rounding (and with it the rare decision right at a threshold) is as close as possible.


def _dot3(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _norm3(a):
    return np.sqrt(_dot3(a, a))


def _cross(a, b):
    # mju_cross
    return np.stack(
        (
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ),
        axis=-1,
    )


def _normalize3(v):
    """mju_normalize3: v / |v| and |v|; a vector shorter than MINVAL becomes (1, 0, 0)."""
    norm = _norm3(v)
    small = norm < MINVAL
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = v * (1.0 / np.where(small, 1.0, norm))[..., None]
    unit = np.where(small[..., None], np.array([1.0, 0.0, 0.0]), unit)
    return unit, norm


def _normalize2(x, y):
    """mju_normalize(., 2): (x, y) / |(x, y)|; shorter than MINVAL becomes (1, 0)."""
    norm = np.sqrt(x * x + y * y)
    small = norm < MINVAL
    inv = 1.0 / np.where(small, 1.0, norm)
    return np.where(small, 1.0, x * inv), np.where(small, 0.0, y * inv)


def _segments_cross(p1x, p1y, p2x, p2y, p3x, p3y, p4x, p4y):
    """is_intersect: the 2D segments p1-p2 and p3-p4 cross (parallel ones never).

    With u = p2 - p1, v = p4 - p3 the lines meet at p1 + a u = p3 + b v; MuJoCo (>= 4.0)
    tests 0 <= a < 1 and 0 <= b < 1 without dividing, on the numerators scaled by sign(det):
    a det = v x (p1 - p3), (a - 1) det = v x (p2 - p4), b det = u x (p1 - p3),
    (b - 1) det = u x (p2 - p4).
    """
    ux, uy = p2x - p1x, p2y - p1y
    vx, vy = p4x - p3x, p4y - p3y
    det = vy * ux - vx * uy
    s = np.where(det > 0, 1.0, -1.0)
    wx, wy = p1x - p3x, p1y - p3y
    ex, ey = p2x - p4x, p2y - p4y
    a0 = (vx * wy - vy * wx) * s
    a1 = (vx * ey - vy * ex) * s
    b0 = (ux * wy - uy * wx) * s
    b1 = (ux * ey - uy * ex) * s
    return (np.abs(det) >= MINVAL) & (a0 >= 0) & (a1 < 0) & (b0 >= 0) & (b1 < 0)


def _winding(px, py, qx, qy):
    """winding_angle: the signed angle from p to q about the origin, in (-pi, pi]."""
    return np.arctan2(px * qy - py * qx, px * qx + py * qy)


def _points(p0, p1):
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    if p0.shape[-1:] != (3,) or p1.shape[-1:] != (3,) or p0.ndim > 2 or p1.ndim > 2:
        raise ValueError(f"p0 and p1 must be (N, 3) or (3,), got {p0.shape} and {p1.shape}")
    p0, p1 = np.atleast_2d(p0), np.atleast_2d(p1)
    n = max(p0.shape[0], p1.shape[0])
    try:
        return np.broadcast_to(p0, (n, 3)), np.broadcast_to(p1, (n, 3))
    except ValueError:
        raise ValueError(f"p0 and p1 hold different numbers of postures: {p0.shape} and {p1.shape}") from None


def _check(kind, radius):
    if kind not in KINDS:
        raise ValueError(f"wrap kind must be one of {KINDS}, got {kind!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"wrap radius must be a positive finite number [m], got {radius!r}")


# ---------------------------------------------------------------------------------------------


def wrap(kind: str, p0, p1, radius: float, side=None) -> WrapResult:
    """Wrap the segments p0 -> p1 around a cylinder or sphere exactly as MuJoCo's mju_wrap.

    Args:
        kind: "cylinder" (infinite, axis = the wrap frame's z) or "sphere", centred at the
            wrap frame's origin.
        p0, p1: (N, 3) or (3,) end points of the segment in the wrap frame [m].
        radius: the surface's radius [m] (MuJoCo: the geom's size[0]).
        side: (3,) (or (N, 3)) side point in the wrap frame [m] (MuJoCo's sidesite), or None.

    Raises:
        ValueError: bad kind, radius or shapes, or a side point inside the surface (closer to
            the origin than `radius`: MuJoCo's wrap_inside, not implemented).
    """
    _check(kind, radius)
    p0, p1 = _points(p0, p1)
    n = p0.shape[0]
    r = float(radius)
    sqrad = r * r
    sphere = kind == "sphere"

    # mju_wrap first returns "no wrap" when an endpoint is (numerically) at the centre.
    ok = (_norm3(p0) >= MINVAL) & (_norm3(p1) >= MINVAL)

    with np.errstate(all="ignore"):
        # --- mju_wrap: the 2D frame (axis0, axis1) of the plane the wrap is solved in. ---------
        if sphere:
            # The plane through the centre, p0 and p1: axis0 along p0, normal along p0 x p1.
            axis0, _ = _normalize3(p0)
            normal, nrm = _normalize3(_cross(p0, p1))
            # p0, p1 and the centre collinear (|p0 x p1| < MINVAL, on the unnormalised cross
            # product): MuJoCo takes the normal of axis0 and a vector of ones with a 0 in the
            # place of axis0's largest component (the first of equal largest ones, strict >).
            fallback = nrm < MINVAL
            mag = np.abs(axis0)
            big = np.zeros(n, dtype=int)
            big = np.where((mag[:, 1] > mag[:, 0]) & (mag[:, 1] > mag[:, 2]), 1, big)
            big = np.where((mag[:, 2] > mag[:, 0]) & (mag[:, 2] > mag[:, 1]), 2, big)
            ones = np.ones((n, 3))
            ones[np.arange(n), big] = 0.0
            normal_fb, _ = _normalize3(_cross(axis0, ones))
            normal = np.where(fallback[:, None], normal_fb, normal)
            # axis1 = normal x axis0, so that axis0 x axis1 = normal: a counter-clockwise turn
            # in the 2D frame is a right-handed turn about `normal`.
            axis1, _ = _normalize3(_cross(normal, axis0))
        else:
            # The plane perpendicular to the cylinder axis: the wrap frame's x, y.
            axis0 = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (n, 3))
            axis1 = np.broadcast_to(np.array([0.0, 1.0, 0.0]), (n, 3))
            normal = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (n, 3))

        # The endpoints in 2D (for the sphere d0y is zero up to rounding).
        d0x, d0y = _dot3(p0, axis0), _dot3(p0, axis1)
        d1x, d1y = _dot3(p1, axis0), _dot3(p1, axis1)

        # --- mju_wrap: the side point, projected into the plane and put on the circle. -------
        if side is not None:
            s = np.asarray(side, dtype=float)
            if s.shape[-1:] != (3,) or s.ndim > 2 or (s.ndim == 2 and s.shape[0] not in (1, n)):
                raise ValueError(f"side must be (3,) or (N, 3) with N = {n}, got {s.shape}")
            s = np.broadcast_to(np.atleast_2d(s), (n, 3))
            # MuJoCo sends a side point with |s| < r (3D distance from the origin, for the
            # cylinder too) to wrap_inside; that branch is not implemented here.
            dist = _norm3(s)
            inside = dist < r
            if np.any(inside):
                raise ValueError(
                    f"side point inside the {kind}: its distance from the wrap centre is "
                    f"{float(dist[inside].min()):.6g} m < radius {r:.6g} m; MuJoCo wraps such a "
                    "tendon with wrap_inside (a side site inside the wrap geom), which handpipe "
                    "does not implement: move the side site outside the surface"
                )
            sdx, sdy = _normalize2(_dot3(s, axis0), _dot3(s, axis1))
            sdx, sdy = sdx * r, sdy * r

        # --- wrap_circle ---------------------------------------------------------------------
        sqlen0 = d0x * d0x + d0y * d0y
        sqlen1 = d1x * d1x + d1y * d1y
        # An endpoint inside the circle: no wrap, the straight segment (even through the body).
        ok &= (sqlen0 >= sqrad) & (sqlen1 >= sqrad)
        # Endpoints (nearly) on top of each other in the plane (|dif|^2 < MINVAL): no wrap.
        difx, dify = d1x - d0x, d1y - d0y
        dd = difx * difx + dify * dify
        ok &= dd >= MINVAL
        # The point of the segment nearest to the centre, d0 + a dif with a clamped to [0, 1],
        # tells whether the straight segment clears the circle.
        a = np.clip(-(difx * d0x + dify * d0y) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        nx, ny = a * difx + d0x, a * dify + d0y
        clear = nx * nx + ny * ny > sqrad
        if side is not None:
            # MuJoCo >= 4.0: the tendon is the shortest path homotopic (in the plane without the
            # disc) to the polyline d0 -> side -> d1. That polyline's winding angle about the
            # centre, wside, fixes the sense (ccw iff wside > 0). A segment that clears the disc
            # is that shortest path itself when its own winding angle is the same class, i.e.
            # differs from wside by less than pi (the two differ by a multiple of 2 pi): no wrap.
            wside = _winding(d0x, d0y, sdx, sdy) + _winding(sdx, sdy, d1x, d1y)
            ok &= ~(clear & (np.abs(wside - _winding(d0x, d0y, d1x, d1y)) < np.pi))
            ccw = wside > 0
        else:
            # No side point: a segment that clears the circle never wraps.
            ok &= ~clear

        # The two tangent solutions: from an outside point d at distance L, the tangent points
        # are (r^2 d +- r sqrt(L^2 - r^2) perp(d)) / L^2. Solution k = 0 (sgn +1) goes round
        # clockwise, k = 1 (sgn -1) counter-clockwise; each pairs the tangent from d0 with the
        # tangent into d1 that continues in the same sense.
        root0 = np.sqrt(np.where(ok, sqlen0 - sqrad, 0.0))
        root1 = np.sqrt(np.where(ok, sqlen1 - sqrad, 0.0))
        q0 = np.where(ok, sqlen0, 1.0)
        q1 = np.where(ok, sqlen1, 1.0)
        sols, goods, crossed = [], [], []
        for sgn in (1.0, -1.0):
            s0x = (d0x * sqrad + sgn * r * d0y * root0) / q0
            s0y = (d0y * sqrad - sgn * r * d0x * root0) / q0
            s1x = (d1x * sqrad - sgn * r * d1y * root1) / q1
            s1y = (d1y * sqrad + sgn * r * d1x * root1) / q1
            # A candidate whose two straight pieces d0-s0 and d1-s1 cross each other.
            cut = _segments_cross(d0x, d0y, s0x, s0y, d1x, d1y, s1x, s1y)
            # Goodness (used without a side point): tangent points closer together (minus the
            # squared chord), a crossing candidate penalised.
            good = -((s0x - s1x) * (s0x - s1x) + (s0y - s1y) * (s0y - s1y))
            sols.append((s0x, s0y, s1x, s1y))
            goods.append(np.where(cut, _CROSSED, good))
            crossed.append(cut)
        if side is None:
            # Solution 0 only if strictly better (a tie goes to solution 1, counter-clockwise).
            ccw = ~(goods[0] > goods[1])
        t0x, t0y, t1x, t1y = (np.where(ccw, b, a) for a, b in zip(*sols))
        # The chosen candidate's straight pieces cross: no wrap.
        ok &= ~np.where(ccw, crossed[1], crossed[0])

        if side is not None:
            # The path winds like the polyline: its arc angle is wside minus the winding of the
            # two straight pieces (MuJoCo's formula, exact also for wraps close to 2 pi).
            angle = np.abs(wside - _winding(d0x, d0y, t0x, t0y) - _winding(t1x, t1y, d1x, d1y))
        else:
            # length_circle: the angle between the tangent points, atan2(|cross|, dot) in
            # [0, pi], replaced by 2 pi - angle when the chosen sense goes the long way round,
            # unless the angle is below 1e-6 rad (then the short way is kept: no full turn at
            # wrap onset).
            cross = t0y * t1x - t0x * t1y  # > 0: t1 is less than pi clockwise from t0
            angle = np.arctan2(np.abs(cross), t0x * t1x + t0y * t1y)
            long_way = (angle > 1e-6) & (((cross > 0) & ccw) | ((cross < 0) & ~ccw))
            angle = np.where(long_way, 2 * np.pi - angle, angle)
        arc2d = r * angle

        # --- mju_wrap: back to 3D. -----------------------------------------------------------
        t0 = axis0 * t0x[:, None] + axis1 * t0y[:, None]
        t1 = axis0 * t1x[:, None] + axis1 * t1y[:, None]
        if sphere:
            arc = arc2d
            turn = angle  # a great-circle arc: curvature 1/r, so the turning is arc / r
        else:
            # The axial coordinate is spread linearly over the unrolled path length
            # L0 + arc + L1 (L0, L1 the straight pieces' lengths in the plane), which makes
            # the whole path a straight line on the unrolled cylinder: a helix on the surface,
            # tangent to both straight pieces.
            l0 = np.sqrt((p0[:, 0] - t0[:, 0]) ** 2 + (p0[:, 1] - t0[:, 1]) ** 2)
            l1 = np.sqrt((p1[:, 0] - t1[:, 0]) ** 2 + (p1[:, 1] - t1[:, 1]) ** 2)
            total = np.where(ok, l0 + arc2d + l1, 1.0)
            rise = p1[:, 2] - p0[:, 2]
            t0[:, 2] = p0[:, 2] + rise * l0 / total
            t1[:, 2] = p0[:, 2] + rise * (l0 + arc2d) / total
            height = np.abs(t1[:, 2] - t0[:, 2])
            arc = np.sqrt(arc2d * arc2d + height * height)  # the helix length
            # Helix of angle alpha (tan alpha = height / arc2d): curvature cos^2(alpha) / r over
            # the length arc = r phi / cos(alpha), so the turning is phi cos(alpha).
            turn = np.where(arc > 0, angle * arc2d / np.where(arc > 0, arc, 1.0), 0.0)

        axis = np.where(ccw[:, None], normal, -normal)

    nan3 = np.full((n, 3), np.nan)
    return WrapResult(
        active=ok,
        t0=np.where(ok[:, None], t0, nan3),
        t1=np.where(ok[:, None], t1, nan3),
        arc=np.where(ok, arc, 0.0),
        turn=np.where(ok, turn, 0.0),
        axis=np.where(ok[:, None], axis, nan3),
        angle=np.where(ok, angle, 0.0),
    )


def arc_points(kind: str, result: WrapResult, radius: float, n: int = 16) -> np.ndarray:
    """(N, n, 3) points along the wrapped part from t0 to t1 (for drawing) [m].

    Evenly spaced in angle (and, for the cylinder, in height: a helix), on the surface of
    the given radius; the first point is t0 and the last t1. Rows that do not wrap are nan.
    """
    _check(kind, radius)
    if int(n) != n or n < 2:
        raise ValueError(f"arc_points needs n >= 2 points, got {n!r}")
    n = int(n)
    u = np.linspace(0.0, 1.0, n)
    active = result.active
    with np.errstate(invalid="ignore"):  # rows that do not wrap are nan throughout
        if kind == "cylinder":
            # Turn t0's direction about z by the swept angle, in the sense of `axis` (+-z), and
            # raise it linearly from t0's height to t1's: the helix MuJoCo's path follows.
            phi0 = np.arctan2(result.t0[:, 1], result.t0[:, 0])
            phi = phi0[:, None] + (np.sign(result.axis[:, 2]) * result.angle)[:, None] * u
            z = result.t0[:, 2:3] + (result.t1[:, 2:3] - result.t0[:, 2:3]) * u
            pts = np.stack((radius * np.cos(phi), radius * np.sin(phi), z), axis=-1)
        else:
            # Rotate t0 about the wrap plane's normal `axis`: t0 is perpendicular to it, so the
            # rotation by theta is cos(theta) e0 + sin(theta) (axis x e0), e0 = t0 on the sphere.
            e0 = result.t0 / _norm3(result.t0)[:, None] * radius
            e1 = _cross(result.axis, e0)
            theta = result.angle[:, None] * u
            pts = np.cos(theta)[..., None] * e0[:, None, :] + np.sin(theta)[..., None] * e1[:, None, :]
    return np.where(active[:, None, None], pts, np.nan)
