"""Tendon kinematics and the tension law.

For every tendon: its length ``l(q)`` [m], its rate ``dl/dt = -R(q) qd``
[m/s] and its moment arms ``R(q) = -dl/dq`` [m] (one per joint; positive
where pulling the tendon flexes the joint), so that the joint torques of
tendon tensions ``f`` [N] are ``tau = R(q)^T f``.

* Pulley routing: ``l = free_length - R q`` with constant ``R``.
* Via points: ``l = sum_k |p_{k+1}(q) - p_k(q)|``; ``dl/dq = sum_k u_k^T (J_{k+1} - J_k)``
  with ``u_k`` the unit vector along segment k and ``J`` the point Jacobians,
  from Pinocchio's frame Jacobians (``LOCAL_WORLD_ALIGNED``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

if TYPE_CHECKING:
    from handpipe.kinematics import PinocchioHand
    from handpipe.resolve import HandSpec
    from handpipe.resolve_tendons import TendonSpec


class TendonKinematics:
    """l(q), dl/dt and R(q) of every tendon of a hand.

    Args:
        hand: the resolved hand.
        pin: its Pinocchio model (all joints independent, see :class:`PinocchioHand`);
            built in memory when not given.
    """

    def __init__(self, hand: "HandSpec", pin: "Optional[PinocchioHand]" = None):
        if pin is None:
            from handpipe.build import kinematic_model

            pin = kinematic_model(hand)
        self.hand, self.pin = hand, pin
        self._path_tendons = [i for i, t in enumerate(hand.tendons) if t.kind == "path"]
        pulley = [t.moment_arms if t.kind == "pulley" else np.zeros(hand.n_joints) for t in hand.tendons]
        self._R_const = np.array(pulley, dtype=float).reshape(len(hand.tendons), hand.n_joints)
        self._l_free = np.array([t.free_length if t.kind == "pulley" else 0.0 for t in hand.tendons])
        # Every via point of every path tendon, flattened, with the frame it rides on.
        links = sorted({link for i in self._path_tendons for link, _ in hand.tendons[i].path})
        self._frame_ids = [pin.model.getFrameId(link) for link in links]  # type: ignore[attr-defined]
        slot = {link: k for k, link in enumerate(links)}
        pts = [(slot[link], xyz) for i in self._path_tendons for link, xyz in hand.tendons[i].path]
        self._pt_frame = np.array([f for f, _ in pts], dtype=int)
        self._pt_xyz = np.array([xyz for _, xyz in pts], dtype=float).reshape(-1, 3)
        counts = [len(hand.tendons[i].path) for i in self._path_tendons]
        starts = np.cumsum([0] + counts[:-1])
        # Segment k joins point k and k+1, except across two tendons' paths.
        self._seg = np.array([k for s, c in zip(starts, counts) for k in range(s, s + c - 1)], dtype=int)
        self._seg_start = np.cumsum([0] + [c - 1 for c in counts[:-1]]).astype(int)

    @property
    def names(self) -> tuple[str, ...]:
        return self.hand.tendon_names

    def evaluate(self, q: Sequence[float], jacobian: bool = True) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """Lengths (m,) [m] and, if asked, moment arms (m, n) [m] at one posture ``q`` [rad]."""
        import pinocchio as pin

        q = np.asarray(q, dtype=float)
        lengths = self._l_free - self._R_const @ q
        R = self._R_const.copy() if jacobian else None
        if not self._path_tendons:
            return lengths, R
        model, data = self.pin.model, self.pin.data
        qp = self.pin.to_pinocchio_q(q)
        pin.forwardKinematics(model, data, qp)
        pin.updateFramePlacements(model, data)
        oMf = data.oMf  # type: ignore[attr-defined]
        rot = np.array([oMf[f].rotation for f in self._frame_ids])[self._pt_frame]
        origin = np.array([oMf[f].translation for f in self._frame_ids])[self._pt_frame]
        arm = np.einsum("pij,pj->pi", rot, self._pt_xyz)  # point minus its frame origin, hand axes
        pts = origin + arm
        segs = pts[self._seg + 1] - pts[self._seg]
        seg_len = np.linalg.norm(segs, axis=1)
        lengths[self._path_tendons] = np.add.reduceat(seg_len, self._seg_start)
        if jacobian:
            pin.computeJointJacobians(model, data, qp)
            ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            cols = self.pin._q_index
            J = np.array([pin.getFrameJacobian(model, data, f, ref)[:, cols] for f in self._frame_ids])[self._pt_frame]
            # v_p = v_o + w x (p - o): per joint column, Jv + Jw x arm.
            w = J[:, 3:, :]
            ax, ay, az = arm[:, 0, None], arm[:, 1, None], arm[:, 2, None]
            Jp = J[:, :3, :] + np.stack(
                [w[:, 1] * az - w[:, 2] * ay, w[:, 2] * ax - w[:, 0] * az, w[:, 0] * ay - w[:, 1] * ax], axis=1
            )
            unit = segs / np.where(seg_len > 0, seg_len, 1.0)[:, None]
            dl = np.einsum("si,sin->sn", unit, Jp[self._seg + 1] - Jp[self._seg])
            R[self._path_tendons] = -np.add.reduceat(dl, self._seg_start, axis=0)  # type: ignore[index]
        return lengths, R

    def lengths(self, q: Sequence[float]) -> np.ndarray:
        """Tendon lengths (m,) [m] at ``q`` [rad]."""
        return self.evaluate(q, jacobian=False)[0]

    def moment_arms(self, q: Sequence[float]) -> np.ndarray:
        """Moment arms R(q) = -dl/dq, (m, n) [m]."""
        return self.evaluate(q)[1]  # type: ignore[return-value]

    def velocities(self, q: Sequence[float], qd: Sequence[float]) -> np.ndarray:
        """dl/dt = -R(q) qd, (m,) [m/s] for joint velocities ``qd`` [rad/s]."""
        return -self.moment_arms(q) @ np.asarray(qd, dtype=float)

    def batch(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lengths (T, m) and moment arms (T, m, n) over many postures ``Q`` (T, n) [rad].

        Pulley tendons are evaluated for all postures at once; via-point tendons
        take one Pinocchio pass per posture.
        """
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        T, m, n = len(Q), len(self.hand.tendons), self.hand.n_joints
        L = self._l_free[None, :] - Q @ self._R_const.T
        R = np.broadcast_to(self._R_const, (T, m, n)).copy()
        if self._path_tendons:
            for k, q in enumerate(Q):
                lk, Rk = self.evaluate(q)
                L[k, self._path_tendons] = lk[self._path_tendons]
                R[k, self._path_tendons] = Rk[self._path_tendons]  # type: ignore[index]
        return L, R


def tension(t: "TendonSpec", length: float, velocity: float, pull_in: float) -> float:
    """Tension [N] of an elastic tendon by :mod:`handpipe.tension_law`: pull only, clipped to its upper limit.

    ``pull_in`` is the tendon's own pull-in [m] (actuator pull-in times gain).

    Raises:
        ValueError: the tendon is inextensible (its tension comes from a constraint).
    """
    if t.stiffness is None:
        raise ValueError(f"tendon {t.name!r} is inextensible: its tension is a constraint force, not a law")
    from handpipe.tension_law import TensionLaw

    return float(TensionLaw([t]).tension(np.array([length]), np.array([pull_in]), np.array([velocity]))[0])


def tendon_pull_ins(hand: "HandSpec", actuator_pull: dict[str, float] | Sequence[float]) -> np.ndarray:
    """Each tendon's pull-in [m] from its actuator's pull-in [m] (by name, or in actuator order) times its gain."""
    names = hand.actuator_names
    if not isinstance(actuator_pull, dict):
        values = np.asarray(actuator_pull, dtype=float)
        if values.shape != (len(names),):
            raise ValueError(f"expected {len(names)} actuator pull-ins ({', '.join(names)}), got shape {values.shape}")
        actuator_pull = dict(zip(names, values))
    unknown = set(actuator_pull) - set(names)
    if unknown:
        raise KeyError(f"unknown actuator(s) {', '.join(sorted(unknown))}; actuators: {', '.join(names)}")
    return np.array([t.gain * float(actuator_pull.get(t.actuator, 0.0)) for t in hand.tendons])
