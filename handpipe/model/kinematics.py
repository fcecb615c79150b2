"""Standard DH forward kinematics (numpy) and the Pinocchio model of a build.

Frames of a finger with n joints (all 4x4, in the hand frame):

* DH frame k, k = 0..n (the paper's ``T(k)``):
  ``T(k) = T(k-1) Rz(theta_k + q_k) Tz(d_k) Tx(a_k) Rx(alpha_k)``, eq. (1);
  ``T(0)`` is the finger base.
* link ``<finger>_l<k>`` = ``T(k-1) Rz(theta_k + q_k)``: origin on joint k's
  axis, z along it; this is the URDF link frame, it moves with joint k and
  carries phalanx k's mesh, which runs from its origin along +x.
* tip ``<finger>_tip`` = ``T(n)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
import numpy.typing as npt

from handpipe.errors import BuildError

if TYPE_CHECKING:
    from handpipe.model.templates import DHTable
    from handpipe.model.tree import KinematicTree

_AXES = {"x": 0, "y": 1, "z": 2}


def snap(x: np.ndarray, eps: float = 1e-15) -> np.ndarray:
    """Zero entries smaller than ``eps`` (and negative zeros) so outputs print stably."""
    x = np.array(x, dtype=float)
    x[np.abs(x) < eps] = 0.0
    return x + 0.0


def translation(axis: str | Sequence[float], distance: float = 0.0) -> np.ndarray:
    """Homogeneous translation: ``translation("x", -2)`` or ``translation([x, y, z])`` [length]."""
    out = np.eye(4)
    if isinstance(axis, str):
        out[_AXES[axis], 3] = distance
    else:
        out[:3, 3] = np.asarray(axis, dtype=float)
    return out


def rotation(axis: str, angle: float) -> np.ndarray:
    """Homogeneous rotation about the x, y or z axis by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    i = _AXES[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    out = np.eye(4)
    out[j, j], out[j, k], out[k, j], out[k, k] = c, -s, s, c
    return out


def rpy_to_matrix(rpy: Sequence[float]) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw: Rz(yaw) Ry(pitch) Rx(roll) [rad]."""
    r, p, y = rpy
    return (rotation("z", y) @ rotation("y", p) @ rotation("x", r))[:3, :3]


def matrix_to_rpy(rot: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw [rad] of a rotation matrix; exact at pitch = +-pi/2."""
    rot = np.asarray(rot, dtype=float)
    sp = -rot[2, 0]
    if abs(sp) >= 1.0 - 1e-12:
        # Gimbal lock: only roll - yaw (or roll + yaw) is defined; put it all in roll.
        pitch = np.copysign(np.pi / 2, sp)
        roll = np.arctan2(sp * rot[0, 1], rot[1, 1])
        return np.array([roll, pitch, 0.0])
    return np.array(
        [np.arctan2(rot[2, 1], rot[2, 2]), np.arcsin(np.clip(sp, -1.0, 1.0)), np.arctan2(rot[1, 0], rot[0, 0])]
    )


def pose_matrix(xyz: Sequence[float], rpy: Sequence[float]) -> np.ndarray:
    """4x4 transform from a translation [m] and URDF rpy [rad]."""
    out = np.eye(4)
    out[:3, :3] = rpy_to_matrix(rpy)
    out[:3, 3] = xyz
    return out


def dh_transform(a: float, alpha: float, d: float, theta: float) -> np.ndarray:
    """One standard DH step ``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` [m, rad]."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_chain(table: "DHTable", q: np.ndarray | Sequence[float], base: np.ndarray | None = None) -> list[np.ndarray]:
    """DH frames ``T(1)..T(n)`` for joint values ``q`` [rad], premultiplied by ``base``."""
    current = np.eye(4) if base is None else np.asarray(base, dtype=float)
    frames = []
    for k in range(table.n_joints):
        current = current @ dh_transform(table.a[k], table.alpha[k], table.d[k], table.theta[k] + q[k])
        frames.append(current)
    return frames


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def finger_link_frames(table: "DHTable", q: np.ndarray | Sequence[float], base: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """URDF link frames (one per joint) and the tip frame, in the base's frame of reference."""
    links = []
    current = np.asarray(base, dtype=float)
    fixed = table.fixed
    for k in range(table.n_joints):
        link = current @ _rot_z(table.theta[k] + q[k])
        links.append(link)
        current = link @ fixed[k]
    return links, current


def fixed_part(table: "DHTable", k: int) -> np.ndarray:
    """The constant part ``Tz(d) Tx(a) Rx(alpha)`` of DH row k."""
    return dh_transform(table.a[k], table.alpha[k], table.d[k], 0.0)


def joint_origin(table: "DHTable", k: int, base: np.ndarray) -> np.ndarray:
    """Pose of joint k's frame in its parent link (URDF ``<origin>``), joint at zero."""
    parent = np.asarray(base, dtype=float) if k == 0 else fixed_part(table, k - 1)
    return parent @ rotation("z", table.theta[k])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (length 3) of broadcasting arrays: np.cross without its
    per-call axis handling (~10 us, most of a one-posture tendon evaluation)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _frame_with_z(k: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``k`` (any first two completing it; the
    identity when ``k`` is z already, as for every DH joint: then nothing is turned and a link
    frame on its joint is read out by a copy, not a product)."""
    if np.array_equal(k, [0.0, 0.0, 1.0]):
        return np.eye(3)
    a = np.array([1.0, 0.0, 0.0]) if abs(k[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, k)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(k, x), k])


@dataclass
class PinocchioHand:
    """A Pinocchio model of a built URDF, with handpipe's joint order.

    Attributes:
        model, data: Pinocchio model and its scratch data.
        joint_names: handpipe's joint order (the order of ``q``).
        frame_names: the link and tip frames that :meth:`fk` returns.
    """

    model: object
    data: object
    joint_names: tuple[str, ...]
    frame_names: tuple[str, ...]
    _q_index: np.ndarray
    _frame_ids: tuple[int, ...]

    @classmethod
    def from_urdf(cls, urdf: Path, joint_names: Sequence[str], frame_names: Sequence[str]) -> "PinocchioHand":
        """Load ``urdf`` with Pinocchio (fixed base) and index its joints and frames by name.

        ``<mimic>`` joints are loaded as ordinary joints: handpipe keeps every joint in ``q``
        and applies couplings itself (Pinocchio's own mimic support refuses ``aba``).
        """
        import pinocchio as pin

        try:
            model = pin.buildModelFromUrdf(str(urdf))
        except Exception as e:  # pinocchio raises plain RuntimeError/ValueError
            raise BuildError(f"Pinocchio cannot load {urdf}: {e}") from e
        return cls._indexed(model, urdf, joint_names, frame_names)

    @classmethod
    def from_urdf_text(cls, text: str, joint_names: Sequence[str], frame_names: Sequence[str]) -> "PinocchioHand":
        """Like :meth:`from_urdf`, from URDF text in memory (meshes are not read)."""
        import pinocchio as pin

        try:
            model = pin.buildModelFromXML(text)
        except Exception as e:
            raise BuildError(f"Pinocchio cannot load the URDF: {e}") from e
        return cls._indexed(model, Path("<urdf text>"), joint_names, frame_names)

    @classmethod
    def from_tree(cls, tree: "KinematicTree", joint_names: Sequence[str], frame_names: Sequence[str]) -> "PinocchioHand":
        """From a :class:`~handpipe.model.tree.KinematicTree` (through its URDF text; meshes are not read)."""
        from handpipe.compile.urdf import urdf_text

        return cls.from_urdf_text(urdf_text(tree), joint_names, frame_names)

    @classmethod
    def _indexed(cls, model, urdf: Path, joint_names: Sequence[str], frame_names: Sequence[str]) -> "PinocchioHand":
        q_index = []
        for name in joint_names:
            if not model.existJointName(name):
                raise BuildError(f"{urdf}: joint {name!r} missing in the Pinocchio model")
            q_index.append(model.joints[model.getJointId(name)].idx_q)
        ids = []
        for name in frame_names:
            if not model.existFrame(name):
                raise BuildError(f"{urdf}: frame {name!r} missing in the Pinocchio model")
            ids.append(model.getFrameId(name))
        return cls(model, model.createData(), tuple(joint_names), tuple(frame_names), np.array(q_index), tuple(ids))

    def to_pinocchio_q(self, q: npt.ArrayLike) -> np.ndarray:
        """handpipe joint vector [rad] -> Pinocchio configuration vector."""
        if self._identity_order:
            return np.asarray(q, dtype=float)
        out = np.zeros(self.model.nq)  # type: ignore[attr-defined]
        out[self._q_index] = np.asarray(q, dtype=float)
        return out

    def fk(self, q: npt.ArrayLike) -> dict[str, np.ndarray]:
        """Every link and tip frame (4x4, in the hand frame) for joint values ``q`` [rad]."""
        import pinocchio as pin

        pin.framesForwardKinematics(self.model, self.data, self.to_pinocchio_q(q))
        placements = self.data.oMf  # type: ignore[attr-defined]
        # .homogeneous returns a fresh array, so no copy is needed.
        return {name: placements[fid].homogeneous for name, fid in zip(self.frame_names, self._frame_ids)}

    def fk_batch(self, Q: npt.ArrayLike) -> np.ndarray:
        """Every frame of :attr:`frame_names` for many postures at once: (N, F, 4, 4) in the hand
        frame for ``Q`` (N, n_joints) [rad, m], handpipe's joint order (a view of an array laid out
        frame by frame); equals :meth:`fk` row by row.

        Vectorised numpy over the postures through the Pinocchio model's own joint placements,
        axes and frame placements: one pass over the joints for all N postures, no Python per
        posture or frame (see :meth:`_joint_frames`)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        n = len(Q)
        G, p = self._joint_frames(Q)
        out = np.empty((len(self._frame_ids), n, 4, 4))  # frame-major while filling: each frame's block contiguous
        out[:, :, 3, :3] = 0.0
        out[:, :, 3, 3] = 1.0
        for k, (joint, RFt) in enumerate(self._frame_plan(self._frame_ids)):
            if RFt is None:  # the frame is its joint's (turned) frame
                out[k, :, :3, :3] = G[joint]
                out[k, :, :3, 3] = p[joint]
                continue
            out[k, :, :3, :] = (G[joint].reshape(-1, 3) @ RFt).reshape(n, 3, 4)
            out[k, :, :3, 3] += p[joint]
        return out.transpose(1, 0, 2, 3)

    def placements_batch(self, Q: npt.ArrayLike, frame_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For postures ``Q`` (N, n_joints) [rad, m]: the rotations (N, F, 3, 3) and origins
        (N, F, 3) [m] of the Pinocchio frames ``frame_ids`` in the hand frame, and every handpipe
        joint's twist (N, n_joints, 6) [v; w] (the velocity of the hand-frame origin's point
        and the angular velocity for a unit joint rate: ``o x z`` and ``z`` for a revolute joint
        about the unit axis ``z`` through ``o``, ``z`` and 0 for a prismatic one).

        The velocity of a point ``p`` on a frame is then ``sum_j A_fj (v_j + w_j x p) qd_j``
        (A: :meth:`supports`), and a straight tendon piece along the unit ``u`` through ``p``
        changes length by ``(u, p x u) . (v_j, w_j)`` per unit joint rate of every joint between
        its two ends. Below :attr:`SMALL_BATCH` postures Pinocchio's own FK is read out (fewer
        numpy calls), from there on the numpy pass of :meth:`_joint_frames`; the two agree to 1e-12
        (tests/test_backends.py)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        n, fids = len(Q), tuple(int(f) for f in frame_ids)
        if n < self.SMALL_BATCH:
            return self._placements_pinocchio(Q, fids)
        cols, jids, local = self._twist_plan()
        G, p = self._joint_frames(Q)
        plan = self._frame_plan(fids)
        rot = np.empty((n, len(fids), 3, 3))
        pos = np.empty((n, len(fids), 3))
        for k, (joint, RFt) in enumerate(plan):
            if RFt is None:  # the frame is its joint's (turned) frame
                rot[:, k], pos[:, k] = G[joint], p[joint]
                continue
            RT = (G[joint].reshape(-1, 3) @ RFt).reshape(n, 3, 4)
            rot[:, k] = RT[:, :, :3]
            pos[:, k] = RT[:, :, 3] + p[joint]
        # The turned frame's z is a revolute joint's axis; a prismatic joint's axis is `local` in it.
        axes = np.einsum("jnab,jb->nja", G[jids], local)
        return rot, pos, self._twists(axes, p[jids].transpose(1, 0, 2), cols)

    SMALL_BATCH = 8  # postures below which placements_batch reads Pinocchio (one posture: 20-50 us against 100-300 us)

    def _placements_pinocchio(self, Q: np.ndarray, fids: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`placements_batch` through Pinocchio, posture by posture: its joint Jacobians
        in the WORLD frame are the joints' twists [v; w] at the hand-frame origin."""
        import pinocchio as pin

        model, data = self.model, self.data
        rot, pos, tw = [], [], []
        for q in Q:
            pin.computeJointJacobians(model, data, self.to_pinocchio_q(q))  # (and the joints' placements)
            pin.updateFramePlacements(model, data)
            oMf = data.oMf  # type: ignore[attr-defined]
            # copied now: eigenpy hands out views of data that the next posture overwrites
            rot.append(np.array([oMf[f].rotation for f in fids]))
            pos.append(np.array([oMf[f].translation for f in fids]))
            # Pinocchio's columns are in velocity order; a revolute or prismatic joint has idx_v == idx_q.
            # (reshape: eigenpy returns a one-joint model's 6 x 1 matrix as a vector)
            tw.append(data.J.reshape(6, -1)[:, self._q_index].T)  # type: ignore[attr-defined]
        n, F = len(Q), len(fids)
        return np.array(rot).reshape(n, F, 3, 3), np.array(pos).reshape(n, F, 3), np.array(tw)

    def _twists(self, axes: np.ndarray, origins: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(N, n_joints, 6) joint twists [v; w] from each joint's axis and origin (N, J, 3) in
        the hand frame; ``cols`` (J,) marks revolute (1) and prismatic (0) joints."""
        tw = np.empty(axes.shape[:2] + (6,))
        rev = cols.astype(bool)
        tw[:, :, :3] = np.where(rev[None, :, None], cross(origins, axes), axes)
        tw[:, :, 3:] = axes * cols[None, :, None]
        return tw

    def supports(self, frame_ids: Sequence[int]) -> np.ndarray:
        """(F, n_joints) 1.0 where a handpipe joint moves the Pinocchio frame (is on its chain), else 0."""
        model = self.model
        jid_of = {int(model.joints[model.getJointId(n)].id): k for k, n in enumerate(self.joint_names)}  # type: ignore[attr-defined]
        out = np.zeros((len(frame_ids), len(self.joint_names)))
        for r, f in enumerate(frame_ids):
            for j in model.supports[int(model.frames[int(f)].parentJoint)]:  # type: ignore[attr-defined]
                if int(j) in jid_of:
                    out[r, jid_of[int(j)]] = 1.0
        return out

    def jacobian_batch(self, Q: npt.ArrayLike, frame: str) -> np.ndarray:
        """(N, 6, n_joints) Jacobians of ``frame`` at postures ``Q`` (N, n_joints): rows [v; w] at
        the frame's origin in hand-aligned axes (as :meth:`jacobian`, row by row) [m/rad, 1]."""
        if frame not in self.frame_names:
            raise KeyError(f"no frame {frame!r}; frames: {', '.join(self.frame_names)}")
        fid = self._frame_ids[self.frame_names.index(frame)]
        _, pos, tw = self.placements_batch(Q, [fid])
        A = self.supports([fid])[0]
        v = tw[:, :, :3] + cross(tw[:, :, 3:], pos[:, 0, None, :])  # the point's velocity per joint
        return np.concatenate([v, tw[:, :, 3:]], axis=2).transpose(0, 2, 1) * A

    def _joint_frames(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every Pinocchio joint's frame, turned so its axis is z (index 0: the root), for the
        postures ``Q`` (N, n_joints): rotations (J + 1, N, 3, 3) and origins (J + 1, N, 3) [m].

        A joint's rotation is then two columns' sines and cosines, and each constant product
        one matrix product over all N rows."""
        n = len(Q)
        joints = self._joint_plan()
        cos, sin = np.cos(Q), np.sin(Q)  # every joint's at once (one call each, not one per joint)
        G = np.empty((len(joints) + 1, n, 3, 3))
        p = np.empty((len(joints) + 1, n, 3))
        G[0], p[0] = np.eye(3), 0.0
        for i, (parent, Ct, revolute, axis, col) in enumerate(joints, start=1):
            if Ct.shape[1] == 1:  # the placement turns nothing: only its translation is a product
                B = G[parent]
                p[i] = p[parent] + (B.reshape(-1, 3) @ Ct).reshape(n, 3)
            else:  # [G_p C | G_p p_M]: the placement's rotation and translation in one product
                BT = (G[parent].reshape(-1, 3) @ Ct).reshape(n, 3, 4)
                p[i] = p[parent] + BT[:, :, 3]
                B = BT[:, :, :3]
            if not revolute:  # prismatic: a translation along the axis
                G[i] = B
                if col >= 0:
                    p[i] += (G[i].reshape(-1, 3) @ axis).reshape(n, 3) * Q[:, col, None]
                continue
            if col < 0:  # not one of handpipe's joints: held at 0
                G[i] = B
                continue
            c, s_ = cos[:, col, None], sin[:, col, None]  # B Rz(q): the first two columns turn
            G[i, :, :, 0] = c * B[:, :, 0] + s_ * B[:, :, 1]
            G[i, :, :, 1] = c * B[:, :, 1] - s_ * B[:, :, 0]
            G[i, :, :, 2] = B[:, :, 2]
        return G, p

    def _joint_plan(self) -> list:
        """The joint constants of :meth:`_joint_frames`, read from the model once: per Pinocchio
        joint its parent, its placement in the parent's turned frame as [rotation (already
        times its own turn) | translation] (3 x 4; 3 x 1, the translation, where the rotation
        is the identity), whether it is revolute, its axis (in its
        turned frame), handpipe's column of its q (-1: not one of handpipe's joints, held at 0).
        Also kept: each joint's turn (joint frame -> turned frame)."""
        plan = self.__dict__.get("_plan")
        if plan is None:
            model = self.model
            col_of = {int(iq): k for k, iq in enumerate(self._q_index)}
            turn = [np.eye(3)]  # A_i: joint frame -> turned frame (z along the axis)
            joints = []
            for i in range(1, model.njoints):  # type: ignore[attr-defined]
                jm = model.joints[i]  # type: ignore[attr-defined]
                jd = jm.createData()
                jm.calc(jd, np.zeros(jm.nq))
                S = np.asarray(jd.S).reshape(6, -1)[:, 0]  # motion subspace: [linear; angular]
                revolute = bool(np.linalg.norm(S[3:]) > 0.5)
                axis = (S[3:] if revolute else S[:3]) / np.linalg.norm(S[3:] if revolute else S[:3])
                A = _frame_with_z(axis) if revolute else np.eye(3)
                parent = int(model.parents[i])  # type: ignore[attr-defined]
                M = model.jointPlacements[i]  # type: ignore[attr-defined]
                back = turn[parent].T  # the parent's turned frame -> its joint frame
                Ct = np.column_stack([back @ np.array(M.rotation) @ A, back @ np.array(M.translation)])
                if np.array_equal(Ct[:, :3], np.eye(3)):
                    Ct = Ct[:, 3:]  # (3 x 1): the translation alone (6 of the human hand's 20 joints)
                joints.append((parent, Ct, revolute, A.T @ axis, col_of.get(int(jm.idx_q), -1)))
                turn.append(A)
            self.__dict__["_turn"] = turn
            self.__dict__["_plan"] = plan = joints
        return plan

    def _frame_plan(self, fids: tuple[int, ...]) -> list:
        """Per Pinocchio frame of ``fids``: its joint and its placement [rotation | translation]
        (3 x 4) in that joint's turned frame, None where that is the identity (cached per tuple
        of frames)."""
        cache = self.__dict__.setdefault("_frame_plans", {})
        plan = cache.get(fids)
        if plan is None:
            self._joint_plan()
            turn = self.__dict__["_turn"]
            plan = []
            for fid in fids:
                f = self.model.frames[fid]  # type: ignore[attr-defined]
                j = int(f.parentJoint)
                RFt = np.column_stack([turn[j].T @ np.array(f.placement.rotation), turn[j].T @ np.array(f.placement.translation)])
                # None: the frame is the turned joint frame itself (exactly: a copy, no product)
                plan.append((j, None if np.array_equal(RFt, np.eye(3, 4)) else RFt))
            cache[fids] = plan
        return plan

    def _twist_plan(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per handpipe joint: 1.0 if revolute else 0.0, its Pinocchio joint id, and its axis in
        its turned frame (z for a revolute joint)."""
        plan = self.__dict__.get("_twist")
        if plan is None:
            joints = self._joint_plan()
            model = self.model
            jids = np.array([int(model.getJointId(n)) for n in self.joint_names], dtype=np.int64)  # type: ignore[attr-defined]
            rev = np.array([1.0 if joints[j - 1][2] else 0.0 for j in jids])
            local = np.array([joints[j - 1][3] for j in jids]).reshape(-1, 3)
            self.__dict__["_twist"] = plan = (rev, jids, local)
        return plan

    def jacobian(self, q: npt.ArrayLike, frame: str) -> np.ndarray:
        """6 x n Jacobian of ``frame`` at ``q``: rows [v; w] in the hand-aligned frame at the frame's origin.

        Columns follow handpipe's joint order; units m/rad (linear) and 1 (angular).
        """
        import pinocchio as pin

        if frame not in self.frame_names:
            raise KeyError(f"no frame {frame!r}; frames: {', '.join(self.frame_names)}")
        fid = self._frame_ids[self.frame_names.index(frame)]
        qp = self.to_pinocchio_q(q)
        J = pin.computeFrameJacobian(self.model, self.data, qp, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        # Pinocchio's columns are in velocity order; a revolute joint has idx_v == idx_q.
        return J[:, self._q_index]

    def set_gravity(self, hand_g: npt.ArrayLike) -> None:
        """Gravity [m/s^2] expressed in the hand frame (the model's root)."""
        self.model.gravity.linear = np.asarray(hand_g, dtype=float)  # type: ignore[attr-defined]

    def gravity_torques(self, q: npt.ArrayLike) -> np.ndarray:
        """Generalized gravity g(q) = dV/dq [N m], handpipe joint order."""
        import pinocchio as pin

        return pin.computeGeneralizedGravity(self.model, self.data, self.to_pinocchio_q(q))[self._q_index]

    def potential_energy(self, q: npt.ArrayLike) -> float:
        """Gravitational potential energy [J] (zero at the hand frame origin)."""
        import pinocchio as pin

        return float(pin.computePotentialEnergy(self.model, self.data, self.to_pinocchio_q(q)))

    def rnea(self, q: npt.ArrayLike, qd: npt.ArrayLike, qdd: npt.ArrayLike) -> np.ndarray:
        """Inverse dynamics torques [N m] (Newton-Euler), handpipe joint order."""
        import pinocchio as pin

        if self._identity_order:
            return pin.rnea(self.model, self.data, np.asarray(q, float), np.asarray(qd, float), np.asarray(qdd, float)).copy()
        nv = self.model.nv  # type: ignore[attr-defined]
        v, a = np.zeros(nv), np.zeros(nv)
        v[self._q_index], a[self._q_index] = qd, qdd
        return pin.rnea(self.model, self.data, self.to_pinocchio_q(q), v, a)[self._q_index]

    def mass_matrix(self, q: npt.ArrayLike) -> np.ndarray:
        """Joint-space mass matrix M(q) [kg m^2] (CRBA), handpipe joint order."""
        import pinocchio as pin

        M = pin.crba(self.model, self.data, self.to_pinocchio_q(q))
        cache = self.__dict__.setdefault("_mass_cache", {})
        if "full" not in cache:
            # Pinocchio 4 returns the whole symmetric matrix, older releases only its upper triangle.
            cache["full"] = bool(np.abs(np.tril(M, -1)).max(initial=0.0) > 0)
            cache["ix"] = np.ix_(self._q_index, self._q_index)
        if not cache["full"]:
            M = np.triu(M) + np.triu(M, 1).T
        return M if self._identity_order else M[cache["ix"]]

    @property
    def _identity_order(self) -> bool:
        """Whether handpipe's joint order is Pinocchio's (then no reordering is needed)."""
        cached = self.__dict__.get("_identity_cache")
        if cached is None:
            cached = bool(np.array_equal(self._q_index, np.arange(self.model.nq)))  # type: ignore[attr-defined]
            self.__dict__["_identity_cache"] = cached
        return cached

