"""Ferrari-Canny epsilon grasp quality from point contacts with friction.

Each contact ``i`` at ``p_i`` [m] pushes along its inward normal ``n_i`` (into
the object). Its Coulomb cone of half-angle ``atan(mu)`` is linearised by an
inscribed polygon of ``edges`` force vectors with unit normal component,
``f_ij = n_i + mu (cos t_j u_i + sin t_j v_i)``, ``t_j = 2 pi j / edges``,
where ``(u_i, v_i)`` is an orthonormal tangent basis. Every edge contributes one
primitive wrench ``w_ij = [f_ij ; (p_i - c) x f_ij / L]`` about the centre of
mass ``c``, torques divided by the length ``L`` (``torque_scale``) so forces
and torques share a unit.

The grasp wrench space (GWS) is the convex hull of the union of all primitive
wrenches: the wrenches the grasp can resist when the *sum* of the normal
forces is at most 1 (the L1 GWS of Ferrari & Canny 1992, GraspIt!'s
"epsilon" quality). The grasp is in force closure when the origin is strictly
inside the hull; epsilon is then the radius of the largest origin-centred
ball inside it, i.e. the smallest distance from the origin to a facet
hyperplane. Otherwise epsilon is 0.

Invariances: epsilon is unchanged by translating the grasp (points and
centre together) and, with the default ``torque_scale``, by scaling it. Under
a rotation it is unchanged exactly when the tangent bases rotate along
(pass ``tangents``); the default basis depends on the normal alone, so a
rotated grasp may get polygons at another phase about the normal, which
changes epsilon within the linearisation error (bounded by the cones of
friction ``mu cos(pi/edges)`` and ``mu / cos(pi/edges)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.spatial import ConvexHull, QhullError

#: Relative size of the smallest singular value of the centred wrenches below
#: which the wrench set counts as flat (rank < 6).
RANK_TOL = 1e-10
#: Epsilon at or below this (relative to the largest wrench norm) counts as
#: the origin lying on the hull boundary: no force closure.
CLOSURE_TOL = 1e-10


@dataclass(frozen=True)
class GraspQuality:
    """Ferrari-Canny quality of one grasp.

    Attributes:
        epsilon: radius of the largest origin-centred ball inside the grasp
            wrench space (L1 GWS, torques divided by ``torque_scale``); 0 if
            the origin is not strictly inside (no force closure).
        volume: 6-D volume of the grasp wrench space hull; 0 for degenerate
            (rank < 6) wrench sets.
        force_closure: the origin is strictly inside the hull.
        n_contacts: number of contacts.
        torque_scale: the length [m] the torques were divided by.
    """

    epsilon: float
    volume: float
    force_closure: bool
    n_contacts: int
    torque_scale: float


def _finite(name: str, a: np.ndarray) -> None:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a!r}")


def _unit_rows(name: str, a: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(norms <= 1e-12):
        raise ValueError(f"{name} must be non-zero vectors, got {a!r}")
    return a / norms


def _check_edges(edges) -> int:
    if isinstance(edges, bool) or not isinstance(edges, (int, np.integer)):
        raise ValueError(f"edges must be an integer >= 3, got {edges!r}")
    if edges < 3:
        raise ValueError(f"edges must be an integer >= 3, got {edges!r}")
    return int(edges)


def _check_mu(mu) -> float:
    try:
        mu = float(mu)
    except (TypeError, ValueError):
        raise ValueError(f"mu must be a real number, got {mu!r}") from None
    if not np.isfinite(mu):
        raise ValueError(f"mu must be finite, got {mu!r}")
    return mu


def _tangent_bases(n: np.ndarray, tangents: Optional[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal (u, v) per unit normal row of ``n`` (k, 3).

    ``u`` is the part of ``tangents`` orthogonal to ``n`` when given, else the
    part of the world x axis (y axis when ``n`` is within ~25 deg of x)
    orthogonal to ``n``; ``v = n x u``.
    """
    if tangents is None:
        ref = np.zeros_like(n)
        near_x = np.abs(n[:, 0]) > 0.9
        ref[~near_x, 0] = 1.0
        ref[near_x, 1] = 1.0
    else:
        ref = tangents
    u = ref - np.sum(ref * n, axis=1, keepdims=True) * n
    un = np.linalg.norm(u, axis=1, keepdims=True)
    if np.any(un <= 1e-9):
        raise ValueError("tangents must not be parallel to their normals")
    u = u / un
    v = np.cross(n, u)
    return u, v


def _cone_edges(n: np.ndarray, mu: float, edges: int, tangents: Optional[np.ndarray]) -> np.ndarray:
    """(k, m, 3) cone edges for unit normals (k, 3); m = 1 when frictionless."""
    if mu <= 0.0:
        return n[:, None, :].copy()
    u, v = _tangent_bases(n, tangents)
    t = 2.0 * np.pi * np.arange(edges) / edges
    c, s = np.cos(t), np.sin(t)
    return n[:, None, :] + mu * (c[None, :, None] * u[:, None, :] + s[None, :, None] * v[:, None, :])


def friction_cone_edges(
    normal: np.ndarray, mu: float, edges: int = 8, *, tangent: Optional[np.ndarray] = None
) -> np.ndarray:
    """(edges, 3) unit-normal-force-scaled edge vectors of a linearised Coulomb cone around the inward normal.

    Edge ``j`` is ``n + mu (cos t_j u + sin t_j v)`` with ``t_j = 2 pi j / edges``,
    ``n`` the normalised ``normal`` and ``(u, v, n)`` a right-handed orthonormal
    frame: every edge has normal component exactly 1 and lies on the cone of
    half-angle ``atan(mu)`` (an inscribed polygon, so the linearised cone is
    conservative). ``mu <= 0`` is frictionless: the result is ``(1, 3)``, the
    normal alone. ``tangent`` (3,) fixes ``u`` (its part orthogonal to
    ``n``), i.e. the phase of the polygon about the normal; by default ``u``
    is derived from the world x (or y) axis.
    """
    n = np.asarray(normal, dtype=float)
    if n.shape != (3,):
        raise ValueError(f"normal must have shape (3,), got {n.shape}")
    _finite("normal", n)
    mu = _check_mu(mu)
    edges = _check_edges(edges)
    tan = None
    if tangent is not None:
        tan = np.asarray(tangent, dtype=float)
        if tan.shape != (3,):
            raise ValueError(f"tangent must have shape (3,), got {tan.shape}")
        _finite("tangent", tan)
        tan = tan[None, :]
    n = _unit_rows("normal", n[None, :])
    return _cone_edges(n, mu, edges, tan)[0]


def primitive_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    mu: float,
    center: np.ndarray,
    torque_scale: float,
    edges: int = 8,
    *,
    tangents: Optional[np.ndarray] = None,
) -> np.ndarray:
    """(k * m, 6) primitive wrenches ``[f ; (p - c) x f / torque_scale]`` of all cone edges.

    Inputs are assumed validated (see :func:`ferrari_canny`); normals unit.
    """
    f = _cone_edges(normals, mu, edges, tangents)  # (k, m, 3)
    r = (points - center)[:, None, :]
    tau = np.cross(np.broadcast_to(r, f.shape), f) / torque_scale
    return np.concatenate([f, tau], axis=2).reshape(-1, 6)


def _degenerate(k: int, torque_scale: float) -> GraspQuality:
    return GraspQuality(epsilon=0.0, volume=0.0, force_closure=False, n_contacts=k, torque_scale=torque_scale)


def ferrari_canny(
    points,
    normals,
    mu: float,
    center,
    torque_scale: Optional[float] = None,
    edges: int = 8,
    *,
    tangents=None,
) -> GraspQuality:
    """Ferrari-Canny epsilon (L1 grasp wrench space) of point contacts with friction.

    Args:
        points: (k, 3) contact points on the object [m].
        normals: (k, 3) contact normals pointing INTO the object (the direction
            the finger pushes); normalised here, must be non-zero.
        mu: Coulomb friction coefficient; ``mu <= 0`` is frictionless (one
            primitive wrench per contact, along the normal).
        center: (3,) the object's centre of mass [m], the torque reference.
        torque_scale: length [m] dividing the torques; default the largest
            distance of a contact from ``center`` (GraspIt! divides by a
            characteristic object length, its maximum radius).
        edges: number of edges of each linearised friction cone (>= 3).
        tangents: optional (k, 3) reference tangents fixing the phase of each
            cone polygon about its normal (see :func:`friction_cone_edges`);
            pass rotated tangents with a rotated grasp for exact rotation
            invariance.

    Returns:
        :class:`GraspQuality`. Degenerate grasps (fewer than 2 contacts, all
        contacts at the centre, wrench set of rank < 6, e.g. colinear contacts)
        give ``epsilon = 0``, ``volume = 0``, ``force_closure = False``.

    Raises:
        ValueError: on wrong shapes, non-finite values, zero normals, a
            non-positive ``torque_scale`` or ``edges < 3``.
    """
    p = np.asarray(points, dtype=float)
    n = np.asarray(normals, dtype=float)
    c = np.asarray(center, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (k, 3), got {p.shape}")
    if n.shape != p.shape:
        raise ValueError(f"normals must have the shape of points {p.shape}, got {n.shape}")
    if c.shape != (3,):
        raise ValueError(f"center must have shape (3,), got {c.shape}")
    for name, a in (("points", p), ("normals", n), ("center", c)):
        _finite(name, a)
    mu = _check_mu(mu)
    edges = _check_edges(edges)
    tan = None
    if tangents is not None:
        tan = np.asarray(tangents, dtype=float)
        if tan.shape != p.shape:
            raise ValueError(f"tangents must have the shape of points {p.shape}, got {tan.shape}")
        _finite("tangents", tan)
    k = p.shape[0]
    if k:
        n = _unit_rows("normals", n)

    if torque_scale is None:
        ts = float(np.max(np.linalg.norm(p - c, axis=1))) if k else 0.0
    else:
        try:
            ts = float(torque_scale)
        except (TypeError, ValueError):
            raise ValueError(f"torque_scale must be a positive length, got {torque_scale!r}") from None
        if not np.isfinite(ts) or ts <= 0.0:
            raise ValueError(f"torque_scale must be a positive length, got {torque_scale!r}")

    if k < 2 or ts <= 0.0:
        return _degenerate(k, ts)

    w = primitive_wrenches(p, n, mu, c, ts, edges, tangents=tan)
    if w.shape[0] < 7:
        return _degenerate(k, ts)
    # A full-dimensional hull needs affine rank 6 (this also catches colinear
    # contacts, frictionless contacts whose normals meet in a point, ...).
    sv = np.linalg.svd(w - w.mean(axis=0), compute_uv=False)
    if sv[-1] <= RANK_TOL * max(sv[0], 1e-300):
        return _degenerate(k, ts)
    try:
        hull = ConvexHull(w)
    except QhullError:
        try:
            hull = ConvexHull(w, qhull_options="QJ")
        except QhullError:
            return _degenerate(k, ts)

    # Facet equations are [a, b] with unit a, a.x + b <= 0 inside: at the origin
    # the value is b, and -b is the origin's distance to the facet hyperplane.
    offsets = hull.equations[:, -1]
    eps = float(-np.max(offsets))
    scale = float(np.max(np.linalg.norm(w, axis=1)))
    closure = eps > CLOSURE_TOL * scale
    return GraspQuality(
        epsilon=eps if closure else 0.0,
        volume=float(hull.volume),
        force_closure=bool(closure),
        n_contacts=k,
        torque_scale=ts,
    )
