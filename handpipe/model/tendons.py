"""Tendon kinematics and the tension law.

For every tendon: its length ``l(q)`` [m], its rate ``dl/dt = -R(q) qd``
[m/s] and its moment arms ``R(q) = -dl/dq`` [m] (one per joint; positive
where pulling the tendon flexes the joint), so that the joint torques of
tendon tensions ``f`` [N] are ``tau = R(q)^T f``.

* Pulley routing: ``l = free_length - R q`` with constant ``R``.
* Via points: ``l = sum_k |p_{k+1}(q) - p_k(q)|``; ``dl/dq = sum_k u_k^T (J_{k+1} - J_k)``
  with ``u_k`` the unit vector along segment k and ``J`` the point Jacobians. A point's
  Jacobian column for joint j is ``v_j + w_j x p`` (the joint's twist, zero where j does not
  move the point), so segment k's term is ``(u_k, p_k x u_k) . (v_j, w_j)`` times (1 if j
  moves the far end) - (1 if it moves the near end): the line of the segment against the
  joint's twist, one product for all segments, joints and postures at once
  (:meth:`TendonKinematics.evaluate_batch`; one posture is a batch of one).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping, Optional, Sequence

import numpy as np
import numpy.typing as npt

from handpipe.model.kinematics import cross
from handpipe.model.tendon_friction import capstan

if TYPE_CHECKING:
    from handpipe.model.kinematics import PinocchioHand
    from handpipe.model.resolve import HandSpec
    from handpipe.model.resolve_tendons import TendonSpec, WrapSpec


@dataclass(frozen=True)
class Friction:
    """Tendon friction at one posture, for tendons in friction states ``sigma`` (see
    :mod:`handpipe.model.tendon_friction`).

    Attributes:
        R_eff: (m, n) moment arms weighted by the local tension [m]: the joint torques of motor
            tensions ``f`` are ``R_eff^T f`` (``R_eff = R`` without friction).
        insertion: (m,) insertion tension over motor tension, ``exp(-sigma * exponent)``.
        exponent: (m,) the capstan exponent of the whole route, ``sum mu theta`` over every
            contact (sheath, pulleys, eyelets, wraps) at this posture.
    """

    R_eff: np.ndarray
    insertion: np.ndarray
    exponent: np.ndarray


class TendonKinematics:
    """l(q), dl/dt and R(q) of every tendon of a hand, and their friction along the route.

    Args:
        hand: the resolved hand.
        pin: its Pinocchio model (all joints independent, see :class:`PinocchioHand`);
            built in memory when not given.
    """

    def __init__(self, hand: "HandSpec", pin: "Optional[PinocchioHand]" = None):
        if pin is None:
            pin = hand.kinematics()
        self.hand, self.pin = hand, pin
        tendons = hand.tendons
        self._path_tendons = [i for i, t in enumerate(tendons) if t.kind == "path"]
        pulley = [t.moment_arms if t.kind == "pulley" else np.zeros(hand.n_joints) for t in tendons]
        self._R_const = np.array(pulley, dtype=float).reshape(len(tendons), hand.n_joints)
        self._l_free = np.array([t.free_length if t.kind == "pulley" else 0.0 for t in tendons])
        # Every via point of every path tendon, flattened, with the frame it rides on; then two
        # nodes per wrap surface (where the path meets and leaves it).
        paths = [tendons[i] for i in self._path_tendons]
        links = sorted({link for t in paths for link, _ in t.path} | {w.link for t in paths for w in t.wraps})
        self._frame_ids = [pin.model.getFrameId(link) for link in links]  # type: ignore[attr-defined]
        slot = {link: k for k, link in enumerate(links)}
        pts = [(slot[link], xyz) for t in paths for link, xyz in t.path]
        self._pt_frame = np.array([f for f, _ in pts], dtype=int)
        self._pt_xyz = np.array([xyz for _, xyz in pts], dtype=float).reshape(-1, 3)
        n_pts = len(pts)
        counts = [len(t.path) for t in paths]
        starts = [int(v) for v in np.cumsum([0] + counts[:-1])]
        # The route's pieces (straight runs between nodes), tendon by tendon: a via segment
        # k -> k+1, or, round a wrap, k -> meet and leave -> k+1. Node ids: via points first.
        self._wraps: list[tuple[int, int, WrapSpec]] = []  # (tendon row, first via node, wrap)
        piece_a: list[int] = []
        piece_b: list[int] = []
        piece_count: list[int] = []
        for row, (t, s0) in enumerate(zip(paths, starts)):
            around = {w.after: w for w in t.wraps}
            c = 0
            for k in range(len(t.path) - 1):
                w = around.get(k)
                if w is None:
                    piece_a.append(s0 + k)
                    piece_b.append(s0 + k + 1)
                    c += 1
                    continue
                meet = n_pts + 2 * len(self._wraps)
                self._wraps.append((row, s0 + k, w))
                piece_a += [s0 + k, meet + 1]
                piece_b += [meet, s0 + k + 1]
                c += 2
            piece_count.append(c)
        self._seg = np.array(piece_a, dtype=int)  # start node of each piece
        self._seg_end = np.array(piece_b, dtype=int)
        self._seg_start = np.cumsum([0] + piece_count[:-1]).astype(int)  # first piece of each path tendon
        self._has_wraps = bool(self._wraps)
        self._wrap_frame = np.array([slot[w.link] for _, _, w in self._wraps], dtype=int)
        # Each wrap's frame on its link, its first via node, radius and side point (NaN: none),
        # and the rows of each kind, for one wrap-geometry call per kind.
        specs = [w for _, _, w in self._wraps]
        self._wrap_rot = np.array([w.pose[:3, :3] for w in specs]).reshape(-1, 3, 3)
        self._wrap_pos = np.array([w.pose[:3, 3] for w in specs]).reshape(-1, 3)
        self._wrap_first = np.array([a for _, a, _ in self._wraps], dtype=int)
        self._wrap_radius = np.array([w.radius for w in specs], dtype=float)
        self._wrap_side = np.array(
            [w.side if w.side is not None else np.full(3, np.nan) for w in specs], dtype=float
        ).reshape(-1, 3)
        kinds = [w.kind for w in specs]
        self._wrap_kinds = [(k, np.array([i for i, x in enumerate(kinds) if x == k], dtype=int)) for k in sorted(set(kinds))]
        # Which handpipe joints move each node (rows: via points, then per wrap its two nodes on
        # the wrap's link and, for an idle wrap, on the via point before it), and the pieces' ends.
        supports = pin.supports(self._frame_ids)
        self._A_via = supports[self._pt_frame].reshape(n_pts, hand.n_joints)
        self._A_wrap = np.repeat(supports[self._wrap_frame], 2, axis=0).reshape(-1, hand.n_joints)
        self._A_idle = np.repeat(self._A_via[self._wrap_first], 2, axis=0).reshape(-1, hand.n_joints)
        A_all = np.concatenate([self._A_via, self._A_wrap])
        self._D_via = A_all[self._seg_end] - A_all[self._seg]  # (no wraps: the pieces are constant)
        self._wrap_to_path = np.zeros((len(self._wraps), len(paths)))  # a wrap's arc adds to its tendon
        for k, (row, _, _) in enumerate(self._wraps):
            self._wrap_to_path[k, row] = 1.0
        self._friction = any(t.has_friction for t in tendons)
        if self._friction:
            self._setup_friction(paths, starts, piece_count)

    @property
    def names(self) -> tuple[str, ...]:
        return self.hand.tendon_names

    @property
    def has_friction(self) -> bool:
        """Whether any tendon of the hand has friction along its route."""
        return self._friction

    def evaluate(self, q: npt.ArrayLike, jacobian: bool = True) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """Lengths (m,) [m] and, if asked, moment arms (m, n) [m] at one posture ``q`` [rad]."""
        L, R, _ = self._evaluate(q, jacobian)
        return L, R

    def evaluate_batch(self, Q: npt.ArrayLike, jacobian: bool = True) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """Lengths (N, m) [m] and, if asked, moment arms (N, m, n) [m] at postures ``Q`` (N, n) [rad],
        all at once (vectorised over the postures; equal to :meth:`evaluate` row by row)."""
        L, R, _ = self._evaluate_batch(np.atleast_2d(np.asarray(Q, dtype=float)), jacobian)
        return L, R

    def _evaluate(self, q: npt.ArrayLike, jacobian: bool) -> tuple[np.ndarray, Optional[np.ndarray], Optional[dict]]:
        """evaluate(), and the route's pieces (unit vectors, per-piece dl/dq, wrap turns) for friction."""
        L, R, route = self._evaluate_batch(np.asarray(q, dtype=float)[None, :], jacobian)
        return L[0], None if R is None else R[0], None if route is None else {k: v[0] for k, v in route.items()}

    def _evaluate_batch(self, Q: np.ndarray, jacobian: bool) -> tuple[np.ndarray, Optional[np.ndarray], Optional[dict]]:
        """Lengths (N, m), moment arms (N, m, n) and the route's pieces per posture of ``Q`` (N, n).

        A straight piece along the unit ``u`` through ``p`` changes length by ``(u, p x u) . xi_j``
        per unit rate of each joint j between its two ends (``xi_j`` the joint's twist [v; w]:
        :meth:`PinocchioHand.placements_batch`): the velocity of its far end minus its near end,
        projected on ``u``, for any point of the line."""
        N = len(Q)
        lengths = self._l_free[None, :] - Q @ self._R_const.T
        R = np.broadcast_to(self._R_const, (N,) + self._R_const.shape).copy() if jacobian else None
        if not self._path_tendons:
            return lengths, R, None
        rot_f, origin_f, twist = self.pin.placements_batch(Q, self._frame_ids)
        pts = self._via_points(rot_f, origin_f)
        route: dict = {}
        if self._has_wraps:
            pts, active, arcs, turns = self._wrap_nodes(pts, rot_f, origin_f)
            route.update(active=active, turns=turns)
        segs = pts[:, self._seg_end] - pts[:, self._seg]
        seg_len = np.sqrt(np.einsum("nsi,nsi->ns", segs, segs))
        path_len = np.add.reduceat(seg_len, self._seg_start, axis=1)
        if self._has_wraps:
            path_len += arcs @ self._wrap_to_path
        lengths[:, self._path_tendons] = path_len
        unit = segs / np.where(seg_len > 0, seg_len, 1.0)[:, :, None]
        route["unit"] = unit
        if jacobian:
            assert R is not None
            # Which joints move each node: a via point's link's chain; a node where the path meets
            # or leaves a wrap moves with the wrap's link (the tangency makes the length stationary
            # in where along the surface it sits: the envelope theorem, as MuJoCo's tendon
            # Jacobian), an idle wrap's nodes with the via point before them.
            if self._has_wraps:
                on = np.repeat(active, 2, axis=1)[:, :, None]
                A = np.concatenate([np.broadcast_to(self._A_via, (N,) + self._A_via.shape),
                                    np.where(on, self._A_wrap, self._A_idle)], axis=1)
                D = A[:, self._seg_end] - A[:, self._seg]
            else:
                D = self._D_via
            line = np.concatenate([unit, cross(pts[:, self._seg], unit)], axis=2)  # (u, p x u)
            dl = np.matmul(line, twist.transpose(0, 2, 1)) * D
            R[:, self._path_tendons] = -np.add.reduceat(dl, self._seg_start, axis=1)
            route["dl"] = dl
        return lengths, R, route

    def _via_points(self, rot_f: np.ndarray, origin_f: np.ndarray) -> np.ndarray:
        """(N, P, 3) every via point in the hand frame [m] from its link's rotations and origins."""
        return origin_f[:, self._pt_frame] + np.einsum("npij,pj->npi", rot_f[:, self._pt_frame], self._pt_xyz)

    def _solve_wraps(self, pts: np.ndarray, rot_f: np.ndarray, origin_f: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
        """Every wrap's frame in the hand frame per posture (rotations (N, W, 3, 3), centres
        (N, W, 3) [m]) and the wrap geometry of the segment it sits on, one call per kind for all
        postures: [(kind, rows, WrapResult of N * len(rows) rows, posture-major)]."""
        from handpipe.model.wrapping import wrap

        f = self._wrap_frame
        Rw = rot_f[:, f] @ self._wrap_rot
        c = origin_f[:, f] + np.einsum("nwij,wj->nwi", rot_f[:, f], self._wrap_pos)
        a = self._wrap_first
        p0 = np.einsum("nwi,nwij->nwj", pts[:, a] - c, Rw)
        p1 = np.einsum("nwi,nwij->nwj", pts[:, a + 1] - c, Rw)
        N = len(pts)
        solved = []
        for kind, rows in self._wrap_kinds:
            k = len(rows)
            radius = np.tile(self._wrap_radius[rows], N) if N > 1 else self._wrap_radius[rows]
            side = np.tile(self._wrap_side[rows], (N, 1)) if N > 1 else self._wrap_side[rows]
            solved.append((kind, rows, wrap(kind, p0[:, rows].reshape(N * k, 3), p1[:, rows].reshape(N * k, 3), radius, side)))
        return Rw, c, solved

    def _wrap_nodes(
        self, pts: np.ndarray, rot_f: np.ndarray, origin_f: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Via points plus every wrap's two nodes (N, P + 2 W, 3) [m] (an idle wrap's both on the
        via point before it), whether each wrap is active (N, W), its arc length (N, W) [m] and
        turning angle (N, W) [rad]. All wraps of a kind go through one call of the wrap geometry."""
        N, n_w = len(pts), len(self._wraps)
        Rw, c, solved = self._solve_wraps(pts, rot_f, origin_f)
        a = self._wrap_first
        active = np.zeros((N, n_w), dtype=bool)
        t0, t1 = np.empty((N, n_w, 3)), np.empty((N, n_w, 3))
        arcs, turns = np.zeros((N, n_w)), np.zeros((N, n_w))
        for _, rows, res in solved:
            k = len(rows)
            active[:, rows], t0[:, rows], t1[:, rows] = res.active.reshape(N, k), res.t0.reshape(N, k, 3), res.t1.reshape(N, k, 3)
            arcs[:, rows], turns[:, rows] = res.arc.reshape(N, k), res.turn.reshape(N, k)
        on = active[:, :, None]
        nodes = np.empty((N, 2 * n_w, 3))
        nodes[:, 0::2] = np.where(on, c + np.einsum("nwij,nwj->nwi", Rw, np.where(on, t0, 0.0)), pts[:, a])
        nodes[:, 1::2] = np.where(on, c + np.einsum("nwij,nwj->nwi", Rw, np.where(on, t1, 0.0)), pts[:, a])
        return np.concatenate([pts, nodes], axis=1), active, np.where(active, arcs, 0.0), np.where(active, turns, 0.0)

    def route_points(self, q: npt.ArrayLike, arc_samples: int = 12) -> list[Optional[np.ndarray]]:
        """Per tendon, its route as a polyline (P, 3) in the hand frame [m] at ``q`` [rad]: via
        points, and along each active wrap ``arc_samples`` points on the surface; None for a
        pulley tendon (no geometry)."""
        batch = self.route_points_batch(np.asarray(q, dtype=float)[None, :], arc_samples)
        return [None if r is None else r[0] for r in batch]

    def route_points_batch(self, Q: npt.ArrayLike, arc_samples: int = 12) -> list[Optional[list[np.ndarray]]]:
        """:meth:`route_points` at every posture of ``Q`` (N, n) [rad] in one pass: per tendon a
        list of N polylines (P_k, 3) [m] (P_k changes with the wraps active at posture k), None
        for a pulley tendon."""
        from handpipe.model.wrapping import arc_points

        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        N = len(Q)
        out: list[Optional[list[np.ndarray]]] = [None] * len(self.hand.tendons)
        if not self._path_tendons:
            return out
        rot_f, origin_f, _ = self.pin.placements_batch(Q, self._frame_ids)
        pts = self._via_points(rot_f, origin_f)
        arcs: list[dict[int, np.ndarray]] = [{} for _ in range(N)]  # per posture: first via node -> arc points
        if self._has_wraps:
            Rw, c, solved = self._solve_wraps(pts, rot_f, origin_f)
            for kind, rows, res in solved:
                k_w = len(rows)
                on_arc = arc_points(kind, res, np.tile(self._wrap_radius[rows], N), arc_samples).reshape(N, k_w, arc_samples, 3)
                active = res.active.reshape(N, k_w)
                for n_k, r_k in zip(*np.nonzero(active)):
                    w = rows[r_k]
                    arcs[n_k][int(self._wrap_first[w])] = c[n_k, w] + on_arc[n_k, r_k] @ Rw[n_k, w].T
        counts = [len(self.hand.tendons[i].path) for i in self._path_tendons]
        start = 0
        for i, n in zip(self._path_tendons, counts):
            routes = []
            for k in range(N):
                rows_out = []
                for v in range(start, start + n):
                    rows_out.append(pts[k, v][None])
                    if v in arcs[k]:
                        rows_out.append(arcs[k][v])
                routes.append(np.concatenate(rows_out))
            out[i] = routes
            start += n
        return out

    def lengths(self, q: npt.ArrayLike) -> np.ndarray:
        """Tendon lengths (m,) [m] at ``q`` [rad]."""
        return self.evaluate(q, jacobian=False)[0]

    def moment_arms(self, q: npt.ArrayLike) -> np.ndarray:
        """Moment arms R(q) = -dl/dq, (m, n) [m]."""
        R = self.evaluate(q)[1]
        assert R is not None  # (jacobian=True)
        return R

    def velocities(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
        """dl/dt = -R(q) qd, (m,) [m/s] for joint velocities ``qd`` [rad/s]."""
        return -self.moment_arms(q) @ np.asarray(qd, dtype=float)

    def batch(self, Q: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Lengths (T, m) [m] and moment arms (T, m, n) [m] over many postures ``Q`` (T, n) [rad]
        (:meth:`evaluate_batch`)."""
        L, R = self.evaluate_batch(Q)
        assert R is not None
        return L, R

    # ---------------------------------------------------------------- friction
    def _setup_friction(self, paths: list, starts: list[int], piece_count: list[int]) -> None:
        """Index the contacts of every route, in order from the motor: for each piece, the
        contacts before it; for each contact, what its turning angle is measured between."""
        tendons = self.hand.tendons
        self._sheath_exp = np.array([t.sheath.friction * t.sheath.bend if t.sheath is not None else 0.0 for t in tendons])
        # Pulley tendons: R_eff[i, j] = R[i, j] exp(-sigma cum_j), cum_j the contacts up to and
        # including joint j's pulley (its torque comes from the tension distal of it); the signs
        # of its moment arms, its row of _R_const.
        self._pulley = [
            (i, np.array(t.pulley_order, dtype=int), np.array(t.pulley_friction), np.array(t.pulley_wrap),
             np.sign(self._R_const[i, list(t.pulley_order)]))
            for i, t in enumerate(tendons) if t.kind == "pulley" and (any(t.pulley_friction) or t.sheath is not None)
        ]
        # Path tendons: contacts are interior via points (turn between the piece arriving and
        # the one leaving) and wraps (their turning angle), in route order; piece p carries the
        # tension after every contact before it.
        wrap_of = {a: k for k, (_, a, _) in enumerate(self._wraps)}
        self._contacts: list[tuple[int, int, str, int, float]] = []  # (tendon, piece after it, kind, index, mu)
        self._contact_names: list[str] = []
        for row, (t, s0, p0) in enumerate(zip(paths, starts, np.cumsum([0] + piece_count[:-1]))):
            i = self._path_tendons[row]
            piece = int(p0)
            for k in range(len(t.path) - 1):
                if k > 0:
                    self._contacts.append((i, piece, "point", s0 + k, t.point_friction[k]))
                    # named by its index in the config's path list (wraps count there too)
                    self._contact_names.append(f"path[{k + sum(w.after < k for w in t.wraps)}] eyelet on {t.path[k][0]}")
                if s0 + k in wrap_of:
                    w = wrap_of[s0 + k]
                    spec = self._wraps[w][2]
                    self._contacts.append((i, piece + 1, "wrap", w, spec.friction))
                    at = k + 1 + sum(w.after < k for w in t.wraps)
                    self._contact_names.append(f"path[{at}] {spec.kind} on {spec.link}")
                    piece += 2
                else:
                    piece += 1
        self._piece_tendon = np.repeat(self._path_tendons, piece_count).astype(int)
        # The piece leaving via point v (the first from it; for an idle wrap after v, the second).
        self._leave: dict[int, tuple[int, int]] = {}
        self._arrive: dict[int, int] = {}
        for p, (a, b) in enumerate(zip(self._seg, self._seg_end)):
            if a < len(self._pt_xyz) and a not in self._leave:
                self._leave[int(a)] = (p, wrap_of.get(int(a), -1))
            if b < len(self._pt_xyz):
                self._arrive[int(b)] = p

    def contacts(self, q: npt.ArrayLike) -> list[list[tuple[str, float, float]]]:
        """Per tendon, its contacts from the motor to the insertion: (what, mu, theta [rad])."""
        _, _, route = self._evaluate(q, jacobian=False)
        theta = self._contact_angles(route) if route is not None and self._friction else None
        out: list[list[tuple[str, float, float]]] = [[] for _ in self.hand.tendons]
        for i, t in enumerate(self.hand.tendons):
            if t.sheath is not None:
                out[i].append(("sheath", t.sheath.friction, t.sheath.bend))
        qv = np.asarray(q, dtype=float)
        for i, t in enumerate(self.hand.tendons):
            if t.kind == "pulley":
                for j, mu, w0 in zip(t.pulley_order, t.pulley_friction, t.pulley_wrap):
                    th = max(0.0, w0 + np.sign(self._R_const[i, j]) * qv[j])
                    out[i].append((f"pulley {self.hand.joint_names[j]}", mu, th))
        if theta is not None:
            for (i, _, _, _, mu), name, th in zip(self._contacts, self._contact_names, theta):
                out[i].append((name, mu, float(th)))
        return out

    def _contact_angles(self, route: dict) -> np.ndarray:
        """Turning angle [rad] at every path contact, in :attr:`_contacts` order."""
        unit = route["unit"]
        th = np.zeros(len(self._contacts))
        for c, (_, _, kind, idx, _) in enumerate(self._contacts):
            if kind == "wrap":
                th[c] = route["turns"][idx]
                continue
            p, w = self._leave[idx]
            if w >= 0 and not route["active"][w]:  # (route has "active" when there are wraps)
                p += 1  # the wrap after this point is idle: its first piece has no length
            cosang = float(unit[self._arrive[idx]] @ unit[p])
            th[c] = np.arccos(min(1.0, max(-1.0, cosang)))
        return th

    def friction(self, q: npt.ArrayLike, sigma: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, Friction]:
        """Lengths (m,) [m], moment arms R (m, n) [m] and the friction of every tendon in
        friction state ``sigma`` (m,) (+1 sliding toward the motor, -1 toward the insertion)."""
        sigma = np.asarray(sigma, dtype=float)
        L, R, route = self._evaluate(q, jacobian=True)
        assert R is not None
        if not self._friction:
            return L, R, Friction(R, np.ones(len(L)), np.zeros(len(L)))
        R_eff = R.copy()
        exponent = self._sheath_exp.copy()
        qv = np.asarray(q, dtype=float)
        for i, order, mus, w0, sign in self._pulley:
            cum = self._sheath_exp[i] + np.cumsum(mus * np.maximum(0.0, w0 + sign * qv[order]))
            R_eff[i, order] = R[i, order] * capstan(sigma[i], cum)
            exponent[i] = cum[-1] if len(cum) else exponent[i]
        if route is not None and self._contacts:
            theta = self._contact_angles(route)
            n_pieces = len(self._seg)
            step = np.zeros(n_pieces)
            for (i, piece, _, _, mu), th in zip(self._contacts, theta):
                step[piece] += mu * th
                exponent[i] += mu * th
            # The exponent before each piece: the sheath's plus every contact up to it, within its tendon.
            cum = np.cumsum(step)
            first = self._seg_start
            before = np.repeat(cum[first] - step[first], np.diff(np.append(first, n_pieces)))
            cum = cum - before + self._sheath_exp[self._piece_tendon]
            factor = capstan(sigma[self._piece_tendon], cum)
            R_eff[self._path_tendons] = -np.add.reduceat(factor[:, None] * route["dl"], self._seg_start, axis=0)
        elif route is not None:
            sh = self._sheath_exp[self._path_tendons]
            R_eff[self._path_tendons] = R[self._path_tendons] * capstan(sigma[self._path_tendons], sh)[:, None]
        return L, R, Friction(R_eff, capstan(sigma, exponent), exponent)


def tension(t: "TendonSpec", length: float, velocity: float, pull_in: float) -> float:
    """Tension [N] of an elastic tendon by :mod:`handpipe.model.tension_law`: pull only, clipped to its upper limit.

    ``pull_in`` is the tendon's own pull-in [m] (actuator pull-in times gain).

    Raises:
        ValueError: the tendon is inextensible (its tension comes from a constraint).
    """
    if t.stiffness is None:
        raise ValueError(f"tendon {t.name!r} is inextensible: its tension is a constraint force, not a law")
    from handpipe.model.tension_law import TensionLaw

    return float(TensionLaw([t]).tension(np.array([length]), np.array([pull_in]), np.array([velocity]))[0])


def tendon_pull_ins(hand: "HandSpec", actuator_pull: Mapping[str, float] | Sequence[float]) -> np.ndarray:
    """Each tendon's pull-in [m] from its actuator's pull-in [m] (by name, or in actuator order) times its gain."""
    names = hand.actuator_names
    if not isinstance(actuator_pull, Mapping):
        values = np.asarray(actuator_pull, dtype=float)
        if values.shape != (len(names),):
            raise ValueError(f"expected {len(names)} actuator pull-ins ({', '.join(names)}), got shape {values.shape}")
        actuator_pull = dict(zip(names, (float(v) for v in values)))
    unknown = set(actuator_pull) - set(names)
    if unknown:
        raise KeyError(f"unknown actuator(s) {', '.join(sorted(unknown))}; actuators: {', '.join(names)}")
    return np.array([t.gain * float(actuator_pull.get(t.actuator, 0.0)) for t in hand.tendons])
