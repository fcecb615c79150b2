"""Quasi-static tendon action: what a pull does, which tensions hold a posture,
how far each tendon must move, and whether a routing controls every joint.

Sign conventions: joint torques ``tau`` [N m] act in the direction of
increasing ``q``; tendons pull with ``f >= 0`` [N] and produce ``R(q)^T f``;
a joint spring produces ``-k (q - rest)``; gravity ``-g(q)`` with
``g = dV/dq`` (Pinocchio's generalized gravity). Coupled joints
(``q = C z + c0``) are rigid: only the independent coordinates ``z`` need balance.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Callable, Mapping, Optional, Sequence

import numpy as np
import numpy.typing as npt

from handpipe.errors import HandpipeError
from handpipe.model.tendon_friction import branch_sigma, dahl_update, sliding
from handpipe.model.tension_law import TensionLaw
from handpipe.model.tendons import TendonKinematics, tendon_pull_ins

if TYPE_CHECKING:
    from handpipe.model.resolve import HandSpec

#: Standard gravity [m/s^2], along the world's -z.
GRAVITY = 9.80665
#: A joint this close to a limit [rad] counts as on it.
LIMIT_TOL = 1e-7
#: Least stiffness [N m/rad] that still fixes a posture: a direction of the free joints softer than
#: this is a neutral equilibrium (nothing in the model returns it), reported as undetermined.
UNDETERMINED_STIFFNESS = 1e-6
#: Step [rad] of the central differences that give the energy's Hessian for that check.
HESSIAN_STEP_RAD = 1e-6
#: A tendon this close to taut [m] counts as taut.
TAUT_TOL = 1e-9
#: Friction: most fixed-point iterations of one equilibrium, and the relative change of the
#: friction torques [N m] at which it has converged.
FRICTION_ITERATIONS = 200
FRICTION_TOL = 1e-12
#: How many past iterates the Anderson-accelerated friction fixed point mixes.
ANDERSON_DEPTH = 3
#: Friction sweeps: most iterations between a step's equilibrium and its friction state, and
#: how many times a step that does not settle is halved.
HYSTERESIS_ITERATIONS = 20
HYSTERESIS_SPLITS = 3


class StaticsError(HandpipeError):
    """A statics problem could not be set up or solved."""


def _anderson(xs: list[np.ndarray], gs: list[np.ndarray]) -> np.ndarray:
    """The next iterate of x = g(x) from iterates ``xs`` and their images ``gs`` (Anderson
    acceleration, type II): ``g_k - dG gamma`` with ``gamma`` minimising ``|f_k - dF gamma|``,
    ``f = g - x``; plain ``g_k`` with one iterate."""
    if len(xs) < 2:
        return gs[-1]
    f = [g - x for x, g in zip(xs, gs)]
    dF = np.column_stack([b - a for a, b in zip(f[:-1], f[1:])])
    dG = np.column_stack([b - a for a, b in zip(gs[:-1], gs[1:])])
    gamma = np.linalg.lstsq(dF, f[-1], rcond=None)[0]
    return gs[-1] - dG @ gamma


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ForwardStatics:
    """Equilibrium posture for given actuator pull-ins.

    Attributes:
        q: posture (n,) [rad]; tensions: (m,) [N]; lengths: (m,) [m].
        pull_in: (m,) each tendon's own pull-in [m].
        energy: spring + tendon elastic (+ gravity) energy at q [J].
        at_limit: joints resting on a limit; tension_limited: tendons whose law hit its upper limit.
        residual: largest unbalanced torque on a free independent joint [N m].
        insertion_tensions: (m,) tension where each tendon is inserted [N] (= ``tensions``,
            the motor side, without friction).
        sigma: (m,) the friction state it was solved in (+1 pulling, -1 releasing, 0 none).
        iterations: friction: fixed-point iterations it took (0 without friction).
        undetermined: joints whose angle the model does not fix there (a neutral equilibrium:
            no spring, taut tendon, stop or weight returns them; any angle along that direction
            balances as well), empty when the posture is determined. Such a posture is one of many.
    """

    q: np.ndarray
    tensions: np.ndarray
    lengths: np.ndarray
    pull_in: np.ndarray
    energy: float
    converged: bool
    message: str
    at_limit: tuple[str, ...]
    tension_limited: tuple[str, ...]
    residual: float
    insertion_tensions: Optional[np.ndarray] = None
    sigma: Optional[np.ndarray] = None
    iterations: int = 0
    undetermined: tuple[str, ...] = ()

    @property
    def trustworthy(self) -> bool:
        """Converged and determined: a posture the model actually predicts."""
        return self.converged and not self.undetermined


@dataclass(frozen=True)
class Hysteresis:
    """A quasi-static sweep of one actuator's pull-in with friction carried along (Dahl's law).

    Attributes:
        actuator: the actuator swept.
        pull_in: (K,) its pull-in at each step [m].
        q: (K, n) postures [rad]; motor, insertion: (K, m) tensions [N]; sigma: (K, m) friction states.
        converged: (K,) whether each step's equilibrium converged.
    """

    actuator: str
    pull_in: np.ndarray
    q: np.ndarray
    motor: np.ndarray
    insertion: np.ndarray
    sigma: np.ndarray
    converged: np.ndarray


@dataclass(frozen=True)
class InverseStatics:
    """Smallest tensions (sum) that hold a posture, or why there are none.

    Attributes:
        feasible: whether tensions within limits exist.
        tensions: (m,) [N] when feasible.
        required: joint torques the tendons must supply (n,) [N m].
        residual: max |C^T (R^T f - required)| [N m] when feasible.
        pull_in: (m,) tendon pull-in [m] that makes these tensions at this posture
            (inextensible: just taut; elastic: taut plus the stretch).
        message: what failed, naming the joints, when infeasible.
        insertion_tensions: (m,) tension at each insertion [N] when feasible (the motor's
            ``tensions`` times the route's friction factor on this branch).
    """

    feasible: bool
    tensions: Optional[np.ndarray]
    required: np.ndarray
    residual: float
    pull_in: Optional[np.ndarray]
    message: str
    insertion_tensions: Optional[np.ndarray] = None


@dataclass(frozen=True)
class FingerStructure:
    """Structure-matrix analysis of one finger's tendons at one posture.

    Attributes:
        joints: the finger's independent joints (coupled followers left out).
        tendons: tendons acting on them.
        R: (tendons, joints) moment arms in independent coordinates [m].
        rank: rank of R.
        positive_null: a strictly positive tension vector with R^T f = 0, scaled to min 1, or None.
        controllable: rank == number of joints and a positive null vector exists
            (any joint torque can be made with positive tensions).
        flexed_by, extended_by: joint -> tendons that drive it in + / - direction.
        returned_by: joint -> what returns it where tendons cannot ("spring", "coupling", "nothing").
    """

    finger: str
    joints: tuple[str, ...]
    tendons: tuple[str, ...]
    R: np.ndarray
    rank: int
    positive_null: Optional[np.ndarray]
    controllable: bool
    flexed_by: dict[str, tuple[str, ...]] = field(default_factory=dict)
    extended_by: dict[str, tuple[str, ...]] = field(default_factory=dict)
    returned_by: dict[str, str] = field(default_factory=dict)


class Statics:
    """Quasi-static solvers over a hand's tendon kinematics.

    Args:
        kin: tendon kinematics (and, through it, the Pinocchio model for gravity).
        gravity: gravity in the world [m/s^2] (default: -9.81 z); rotated into the hand frame.
        world_T_hand: pose of the hand in the world (default: the hand config's frame).
    """

    def __init__(
        self,
        kin: TendonKinematics,
        gravity: Sequence[float] = (0.0, 0.0, -GRAVITY),
        world_T_hand: Optional[np.ndarray] = None,
    ):
        self.kin = kin
        self.hand: "HandSpec" = kin.hand
        ts = self.hand.tendon_set
        self.C, self.c0, self.independent = ts.coupling_matrix(self.hand.n_joints)
        self.k = np.asarray(ts.joint_stiffness)
        self.rest = np.asarray(ts.joint_rest)
        world_R_hand = (self.hand.world_T_hand if world_T_hand is None else np.asarray(world_T_hand))[:3, :3]
        kin.pin.set_gravity(world_R_hand.T @ np.asarray(gravity, dtype=float))

    # ----------------------------------------------------------------- helpers
    def full_q(self, z: np.ndarray) -> np.ndarray:
        """Independent joints z -> every joint q [rad]."""
        return self.C @ z + self.c0

    def spring_torque_required(self, q: np.ndarray) -> np.ndarray:
        """Torque [N m] needed to hold the joint springs at q: k (q - rest)."""
        return self.k * (q - self.rest)

    # ---------------------------------------------------------------- forward
    def forward(
        self,
        actuator_pull: Mapping[str, float] | Sequence[float],
        *,
        gravity: bool = False,
        q0: Optional[npt.ArrayLike] = None,
        slack: Sequence[str] = (),
        branch: Optional[str] = None,
        sigma: Optional[npt.ArrayLike] = None,
    ) -> ForwardStatics:
        """Posture that minimises spring + tendon elastic (+ gravity) energy within joint limits.

        Inextensible tendons are constraints ``l(q) <= rest_length - pull_in``;
        their tensions are the constraint forces, recovered by non-negative
        least squares on the joints that are not on a limit.

        With friction along the routes (:mod:`handpipe.model.tendon_friction`) the tendons' torques
        ``R_eff^T f`` are not a potential's gradient: the equilibrium is found by a fixed-point
        iteration, the friction's part ``(R_eff - R)^T f`` of the last iterate held as an
        external torque while the energy is minimised, until posture and tensions stop changing.

        Args:
            actuator_pull: pull-in per actuator [m] (by name, or in ``hand.actuator_names`` order).
            gravity: include the links' weight.
            q0: starting posture [rad]; default: the reference posture.
            slack: tendons whose actuators pay out freely (they carry no tension),
                as when one tendon is characterised on its own.
            branch: with friction, "pull" (every tendon sliding toward its motor) or "release";
                None: friction off (as without friction). Antagonists slide opposite ways (an
                extensor pays out while its flexor pulls): give their states in ``sigma``, or
                sweep with :meth:`hysteresis`, which finds each tendon's from its sliding.
            sigma: instead of ``branch``, each tendon's friction state in [-1, 1].
        """
        hand = self.hand
        u = tendon_pull_ins(hand, actuator_pull)
        unknown = set(slack) - set(hand.tendon_names)
        if unknown:
            raise StaticsError(f"unknown tendon(s) {', '.join(sorted(unknown))}; tendons: {', '.join(hand.tendon_names)}")
        if sigma is not None and branch is not None:
            raise StaticsError("give a friction 'branch' or each tendon's 'sigma', not both")
        sig = np.full(len(hand.tendons), branch_sigma(branch)) if sigma is None else np.asarray(sigma, dtype=float)
        start = np.asarray(q0 if q0 is not None else hand.tendon_set.reference, dtype=float)
        if not self.kin.has_friction or not sig.any():
            return self._equilibrium(u, slack, gravity, start, None, None)
        # x = the friction torques held fixed; g(x) = those of the equilibrium x gives. Anderson
        # acceleration (a least-squares mix of the last few iterates) instead of plain x <- g(x),
        # whose contraction is about the routes' loss fraction (slow for large mu theta).
        tau_ext = np.zeros(hand.n_joints)
        xs: list[np.ndarray] = []
        gs: list[np.ndarray] = []
        for it in range(1, FRICTION_ITERATIONS + 1):
            out = self._equilibrium(u, slack, gravity, start, sig, tau_ext)
            _, R, fr = self.kin.friction(out.q, sig)
            new_ext = (fr.R_eff - R).T @ out.tensions
            step = float(np.abs(new_ext - tau_ext).max())
            if it > 1 and step <= FRICTION_TOL * max(1.0, float(np.abs(new_ext).max())):
                break
            xs, gs = (xs + [tau_ext])[-ANDERSON_DEPTH - 1 :], (gs + [new_ext])[-ANDERSON_DEPTH - 1 :]
            tau_ext, start = _anderson(xs, gs), np.asarray(out.q)
        else:
            return replace(out, converged=False, message=f"friction fixed point not reached in {FRICTION_ITERATIONS} iterations (last change {step:.3g} N m)", iterations=FRICTION_ITERATIONS)
        return replace(out, iterations=it)

    def _equilibrium(
        self, u: np.ndarray, slack: Sequence[str], gravity: bool, start: np.ndarray,
        sigma: Optional[np.ndarray], tau_ext: Optional[np.ndarray],
    ) -> ForwardStatics:
        """One energy minimisation (with ``tau_ext`` [N m] as an external torque when given) and
        its tendon tensions, balanced with the moment arms of friction state ``sigma``."""
        from scipy.optimize import minimize, nnls

        hand, kin = self.hand, self.kin
        tendons = hand.tendons
        active = np.array([t.name not in set(slack) for t in tendons], dtype=bool)
        # The tension law with slack tendons (and inextensible ones: constraints here) at zero stiffness.
        law = TensionLaw(tendons)
        elastic = law.elastic_mask
        law.k = law.k * active
        limit_len = law.slack_length(u)  # inextensible: their longest length
        lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
        ind = self.independent
        followers = np.array([j for j in range(hand.n_joints) if j not in set(ind)], dtype=int)

        def energy(z: np.ndarray) -> tuple[float, np.ndarray]:
            q = self.full_q(z)
            L, R = kin.evaluate(q)
            assert R is not None
            f = law.k * law.stretch(L, u)
            e = 0.5 * float(self.k @ (q - self.rest) ** 2) + law.energy(L, u)
            grad_q = self.k * (q - self.rest) - R.T @ f  # dl/dq = -R
            if gravity:
                e += kin.pin.potential_energy(q)
                grad_q = grad_q + kin.pin.gravity_torques(q)
            if tau_ext is not None:
                e -= float(tau_ext @ q)
                grad_q = grad_q - tau_ext
            return e, self.C.T @ grad_q

        constraints = []
        inext = np.flatnonzero(~elastic & active)
        if len(inext):
            constraints.append(
                {
                    "type": "ineq",
                    "fun": lambda z: limit_len[inext] - kin.lengths(self.full_q(z))[inext],
                    "jac": lambda z: kin.moment_arms(self.full_q(z))[inext] @ self.C,
                }
            )
        if len(followers):
            Cf, cf = self.C[followers], self.c0[followers]
            constraints.append({"type": "ineq", "fun": lambda z: Cf @ z + cf - lo[followers], "jac": lambda z: Cf})
            constraints.append({"type": "ineq", "fun": lambda z: hi[followers] - Cf @ z - cf, "jac": lambda z: -Cf})
        z0 = np.clip(start[ind], lo[ind], hi[ind])
        # scipy-stubs type the objective as taking 1-D float64 arrays and the constraints as a private
        # TypedDict; SLSQP takes these plain dicts and functions of ndarrays as they are.
        res = minimize(  # type: ignore[call-overload]
            energy, z0, jac=True, method="SLSQP", bounds=list(zip(lo[ind], hi[ind])),
            constraints=constraints, options={"ftol": 1e-15, "maxiter": 1000},
        )
        z = np.clip(res.x, lo[ind], hi[ind])
        q = self.full_q(z)
        L, R = kin.evaluate(q)
        assert R is not None
        insertion = None
        if sigma is not None:
            _, _, fr = kin.friction(q, sigma)
            R_t = fr.R_eff  # the joints feel each piece's local tension
        else:
            R_t = R
        f = law.k * law.stretch(L, u)
        # Constraint forces of taut inextensible tendons balance what the springs, gravity
        # and elastic tendons leave unbalanced on the joints that are not on a limit.
        hold = self.k * (q - self.rest)
        if gravity:
            hold = hold + kin.pin.gravity_torques(q)
        free = (z > lo[ind] + LIMIT_TOL) & (z < hi[ind] - LIMIT_TOL)
        taut = [i for i in inext if L[i] >= limit_len[i] - 1e-7]
        if taut and free.any():
            A = (self.C.T @ R_t[taut].T)[free]
            f[taut], _ = nnls(A, (self.C.T @ (hold - R_t.T @ f))[free])
        residual_vec = (self.C.T @ (R_t.T @ f - hold))[free]
        residual = float(np.abs(residual_vec).max()) if free.any() else 0.0
        e = 0.5 * float(self.k @ (q - self.rest) ** 2) + law.energy(L, u)
        if gravity:
            e += kin.pin.potential_energy(q)
        if sigma is not None:
            insertion = _frozen(f * fr.insertion)
        names = hand.joint_names
        at_limit = tuple(names[j] for j in range(hand.n_joints) if q[j] <= lo[j] + LIMIT_TOL or q[j] >= hi[j] - LIMIT_TOL)
        undetermined = self._undetermined(
            energy, z, free, (self.C.T @ (R_t.T @ f - hold)), [int(i) for i in taut], R, lo[ind], hi[ind]
        )
        limited = tuple(t.name for t, fi in zip(tendons, f) if fi > t.tension_limits[1])
        return ForwardStatics(
            q=_frozen(q), tensions=_frozen(f), lengths=_frozen(L), pull_in=_frozen(u), energy=e,
            converged=bool(res.success), message=str(res.message), at_limit=at_limit,
            tension_limited=limited, residual=residual,
            insertion_tensions=insertion if insertion is not None else _frozen(f),
            sigma=_frozen(sigma if sigma is not None else np.zeros(len(tendons))),
            undetermined=undetermined,
        )

    def _undetermined(
        self, energy: "Callable[[np.ndarray], tuple[float, np.ndarray]]", z: np.ndarray, free: np.ndarray,
        unbalanced: np.ndarray, taut: list[int], R: np.ndarray, lo: np.ndarray, hi: np.ndarray,
    ) -> tuple[str, ...]:
        """Joints along which the energy at ``z`` is flat: the Hessian (central differences of its
        gradient) on the joints that can move (free ones, and those on a stop that nothing presses
        onto it), with the directions that would stretch a taut inextensible tendon taken out."""
        pressed = ~free & (((z <= lo + LIMIT_TOL) & (unbalanced < -1e-9)) | ((z >= hi - LIMIT_TOL) & (unbalanced > 1e-9)))
        movable = np.flatnonzero(~pressed)
        if not len(movable):
            return ()
        h = HESSIAN_STEP_RAD
        H = np.zeros((len(movable), len(movable)))
        g0 = energy(z)[1][movable]
        for a, k in enumerate(movable):
            dz = np.zeros_like(z)
            dz[k] = h
            if z[k] <= lo[k] + LIMIT_TOL:  # on a stop: differences into the range only
                H[:, a] = (energy(z + dz)[1][movable] - g0) / h
            elif z[k] >= hi[k] - LIMIT_TOL:
                H[:, a] = (g0 - energy(z - dz)[1][movable]) / h
            else:
                H[:, a] = (energy(z + dz)[1][movable] - energy(z - dz)[1][movable]) / (2 * h)
        H = 0.5 * (H + H.T)
        basis = np.eye(len(movable))
        if taut:
            A = (R[taut] @ self.C)[:, movable]
            _, s, vt = np.linalg.svd(A)
            rank = int(np.sum(s > 1e-9 * max(float(s.max()), 1e-30)))
            basis = vt[rank:].T
            if basis.shape[1] == 0:
                return ()
        w, v = np.linalg.eigh(basis.T @ H @ basis)
        soft = w < UNDETERMINED_STIFFNESS
        if not soft.any():
            return ()
        modes = basis @ v[:, soft]  # (movable, k): the flat directions
        weight = np.sqrt((modes**2).sum(axis=1))
        names = self.hand.joint_names
        return tuple(names[int(self.independent[i])] for i in movable[weight > 0.3 * weight.max()])

    def hysteresis(
        self,
        actuator: str,
        pull_ins: npt.ArrayLike,
        *,
        gravity: bool = False,
        slack: Sequence[str] = (),
        sigma0: float = 0.0,
    ) -> Hysteresis:
        """Sweep ``actuator`` through ``pull_ins`` [m] (others at 0), friction states carried from
        step to step by Dahl's law (:func:`handpipe.model.tendon_friction.dahl_update`): pulling in then
        paying out traces the pull branch, a dead band at the reversal, and the release branch.

        Each step's sliding depends on its own equilibrium (``dx = (du - dl)/2``): the state and
        the equilibrium are iterated to agree (to 1e-9 in sigma).
        """
        hand = self.hand
        if actuator not in hand.actuator_names:
            raise StaticsError(f"unknown actuator {actuator!r}; actuators: {', '.join(hand.actuator_names)}")
        presl = np.array([t.presliding for t in hand.tendons])
        state = (np.full(len(hand.tendons), float(sigma0)), np.asarray(hand.tendon_set.reference, dtype=float),
                 float(0.0), self.kin.lengths(hand.tendon_set.reference))
        rows: list[ForwardStatics] = []
        sigmas = []
        pulls = np.asarray(pull_ins, dtype=float).reshape(-1)
        for value in pulls:
            out, state = self._friction_step(actuator, state, float(value), presl, gravity, slack, 0)
            rows.append(out)
            sigmas.append(state[0])
        return Hysteresis(
            actuator=actuator, pull_in=_frozen(pulls),
            q=_frozen(np.array([r.q for r in rows])), motor=_frozen(np.array([r.tensions for r in rows])),
            insertion=_frozen(np.array([r.insertion_tensions for r in rows])), sigma=_frozen(np.array(sigmas)),
            converged=np.array([r.converged for r in rows], dtype=bool),
        )

    def _friction_step(
        self, actuator: str, state: tuple, value: float, presl: np.ndarray, gravity: bool, slack: Sequence[str], depth: int,
    ) -> tuple[ForwardStatics, tuple]:
        """One step of a friction sweep from ``state`` = (sigma, q, pull-in, lengths) to pull-in
        ``value`` [m]: the equilibrium and the friction state it slides into, iterated to agree;
        where they do not agree within HYSTERESIS_ITERATIONS (a step far longer than the
        presliding length, near a reversal) the step is halved, down to 1/8."""
        sig0, q0, u0, L0 = state
        hand = self.hand
        du = tendon_pull_ins(hand, {actuator: value}) - tendon_pull_ins(hand, {actuator: u0})
        trial = dahl_update(sig0, sliding(du, -du), presl)
        xs: list[np.ndarray] = []
        gs: list[np.ndarray] = []
        for _ in range(HYSTERESIS_ITERATIONS):
            out = self.forward({actuator: value}, gravity=gravity, q0=q0, slack=slack, sigma=trial)
            new = dahl_update(sig0, sliding(du, np.asarray(out.lengths) - L0), presl)
            if np.abs(new - trial).max() <= 1e-9:
                return out, (new, np.asarray(out.q), value, np.asarray(out.lengths))
            # Near a reversal the plain iteration sigma <- D(sigma) can swing between the two
            # branches (a stuck tendon: the consistent state is in between): mix as Anderson.
            xs, gs = (xs + [trial])[-ANDERSON_DEPTH - 1 :], (gs + [new])[-ANDERSON_DEPTH - 1 :]
            trial = np.clip(_anderson(xs, gs), -1.0, 1.0)
        if depth >= HYSTERESIS_SPLITS:
            msg = f"friction state and equilibrium do not agree at pull-in {value:.6g} m"
            return replace(out, converged=False, message=msg), (new, np.asarray(out.q), value, np.asarray(out.lengths))
        mid = 0.5 * (u0 + value)
        _, half = self._friction_step(actuator, state, mid, presl, gravity, slack, depth + 1)
        return self._friction_step(actuator, half, value, presl, gravity, slack, depth + 1)

    # ---------------------------------------------------------------- inverse
    def required_torques(
        self,
        q: npt.ArrayLike,
        *,
        gravity: bool = False,
        wrenches: Optional[Mapping[str, Sequence[float]]] = None,
    ) -> np.ndarray:
        """Joint torques [N m] the tendons must supply to hold ``q``.

        ``k (q - rest) + g(q) - sum J_frame^T w``: springs, gravity, and external
        wrenches ``w = [force N, torque N m]`` applied at named link or tip frames,
        expressed in the hand frame.
        """
        q = np.asarray(q, dtype=float)
        tau = self.spring_torque_required(q)
        if gravity:
            tau = tau + self.kin.pin.gravity_torques(q)
        for frame, given in (wrenches or {}).items():
            if frame not in self.hand.link_names:
                raise StaticsError(f"unknown frame {frame!r} for a wrench; frames: {', '.join(self.hand.link_names)}")
            w = np.asarray(given, dtype=float)
            if w.shape != (6,):
                raise StaticsError(f"a wrench is [fx, fy, fz, mx, my, mz], got shape {w.shape}")
            tau = tau - self.kin.pin.jacobian(q, frame).T @ w
        return tau

    def inverse(
        self,
        q: npt.ArrayLike,
        *,
        gravity: bool = False,
        wrenches: Optional[Mapping[str, Sequence[float]]] = None,
        branch: Optional[str] = None,
        sigma: Optional[npt.ArrayLike] = None,
    ) -> InverseStatics:
        """Tensions within limits with the smallest sum that hold posture ``q`` [rad], if any exist.

        A linear programme (HiGHS): minimise sum f subject to
        ``C^T R(q)^T f = C^T tau_required`` and ``f_min <= f <= f_max``. With friction,
        ``branch`` "pull" gives the motor tensions that hold ``q`` when it is approached from
        below (the tendons sliding toward their motors), "release" from above; the tensions
        and their limits are the motors'. ``sigma``: instead, each tendon's friction state
        (antagonists approach a posture sliding opposite ways).
        """
        from scipy.optimize import linprog

        hand = self.hand
        q = np.asarray(q, dtype=float)
        tau = self.required_torques(q, gravity=gravity, wrenches=wrenches)
        if sigma is not None and branch is not None:
            raise StaticsError("give a friction 'branch' or each tendon's 'sigma', not both")
        sig = np.full(len(hand.tendons), branch_sigma(branch)) if sigma is None else np.asarray(sigma, dtype=float)
        factor: Optional[np.ndarray] = None
        if self.kin.has_friction and sig.any():
            L, _, fr = self.kin.friction(q, sig)
            R, factor = fr.R_eff, fr.insertion
        else:
            L, R_q = self.kin.evaluate(q)
            assert R_q is not None
            R = R_q
        A = self.C.T @ R.T
        b = self.C.T @ tau
        m = len(hand.tendons)
        names = [hand.joint_names[j] for j in self.independent]
        if m == 0:
            bad = [n for n, v in zip(names, b) if abs(v) > 1e-12]
            if bad:
                return InverseStatics(False, None, _frozen(tau), np.inf, None, f"no tendons, but {', '.join(bad)} need torque")
            return InverseStatics(True, _frozen(np.zeros(0)), _frozen(tau), 0.0, _frozen(np.zeros(0)), "no torque needed")
        bounds = [t.tension_limits for t in hand.tendons]
        res = linprog(
            np.ones(m), A_eq=A, b_eq=b, bounds=bounds, method="highs",
            options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
        )
        if res.status != 0 or res.x is None:
            return InverseStatics(False, None, _frozen(tau), np.inf, None, self._why_infeasible(A, b, names, res.message))
        f = np.clip(res.x, [lo for lo, _ in bounds], [hi for _, hi in bounds])
        residual = float(np.abs(A @ f - b).max()) if len(b) else 0.0
        u = TensionLaw(hand.tendons).pull_in_for(f, L)
        ins = _frozen(f * factor) if factor is not None else _frozen(f)
        return InverseStatics(True, _frozen(f), _frozen(tau), residual, _frozen(u), "ok", ins)

    def _why_infeasible(self, A: np.ndarray, b: np.ndarray, names: list[str], solver: str) -> str:
        """Name the joints whose required torque no tendon can give (sign or size)."""
        reasons = []
        for j, name in enumerate(names):
            need = b[j]
            if abs(need) < 1e-12:
                continue
            if need > 0 and not (A[j] > 1e-12).any():
                reasons.append(f"{name} needs +{need:.3g} N m (flexion) but no tendon flexes it")
            if need < 0 and not (A[j] < -1e-12).any():
                reasons.append(f"{name} needs {need:.3g} N m (extension) but no tendon extends it")
        if not reasons:
            reasons.append("the tendons cannot produce this combination of joint torques within their tension limits")
        return "; ".join(reasons) + f" (solver: {solver})"

    # -------------------------------------------------------------- excursions
    def excursions(self, postures: Optional[Mapping[str, np.ndarray]] = None) -> dict[str, np.ndarray]:
        """Pull-in [m] each tendon needs to be just taut at each posture (default: the named ones).

        ``rest_length - l(q)``: positive means the actuator must pull in. A
        tendon held by an elastic law needs its stretch on top; see :meth:`inverse`.
        """
        postures = self.hand.postures if postures is None else postures
        if not postures:
            return {}
        rest = np.array([t.rest_length for t in self.hand.tendons])
        L, _ = self.kin.evaluate_batch(np.array([np.asarray(q, dtype=float) for q in postures.values()]), jacobian=False)
        return {name: _frozen(rest - l) for name, l in zip(postures, L)}

    def actuator_excursions(self, postures: Optional[Mapping[str, np.ndarray]] = None) -> dict[str, dict[str, float]]:
        """Per posture, each actuator's pull-in [m]: the largest of its tendons' (first to go taut), over gain."""
        out = {}
        for name, e in self.excursions(postures).items():
            per: dict[str, float] = {}
            for t, v in zip(self.hand.tendons, e):
                per[t.actuator] = max(per.get(t.actuator, -np.inf), float(v) / t.gain)
            out[name] = per
        return out

    # --------------------------------------------------------------- structure
    def structure(self, q: Optional[npt.ArrayLike] = None) -> list[FingerStructure]:
        """Structure-matrix analysis of every finger at ``q`` (default: the reference posture)."""
        from scipy.optimize import linprog

        hand = self.hand
        q = np.asarray(hand.tendon_set.reference if q is None else q, dtype=float)
        R = self.kin.moment_arms(q)
        Rz = R @ self.C  # moment arms on the independent coordinates
        ind_names = [hand.joint_names[j] for j in self.independent]
        coupled = {hand.joint_names[c.leader] for c in hand.tendon_set.couplings}
        out = []
        for f in hand.fingers:
            cols = [k for k, n in enumerate(ind_names) if n in f.joint_names]
            scale = max(np.abs(Rz[:, cols]).max(initial=0.0), 1e-30)
            rows = [i for i in range(len(hand.tendons)) if np.abs(Rz[i, cols]).max(initial=0.0) > 1e-9 * scale]
            Rf = Rz[np.ix_(rows, cols)] if rows and cols else np.zeros((len(rows), len(cols)))
            tol = 1e-9 * scale
            rank = int(np.linalg.matrix_rank(Rf, tol=tol)) if Rf.size else 0
            null = None
            if rows:
                res = linprog(
                    np.zeros(len(rows)), A_eq=Rf.T, b_eq=np.zeros(len(cols)), bounds=[(1.0, None)] * len(rows), method="highs"
                )
                if res.status == 0 and res.x is not None:
                    null = _frozen(res.x / res.x.min())
            names = [ind_names[k] for k in cols]
            tnames = [hand.tendons[i].name for i in rows]
            flexed = {n: tuple(t for t, r in zip(tnames, Rf[:, c]) if r > tol) for c, n in enumerate(names)}
            extended = {n: tuple(t for t, r in zip(tnames, Rf[:, c]) if r < -tol) for c, n in enumerate(names)}
            controllable = bool(cols) and rank == len(cols) and null is not None
            returned = {}
            for c, n in enumerate(names):
                if controllable or (flexed[n] and extended[n]):
                    continue
                j = hand.joint_names.index(n)
                if self.k[j] > 0:
                    returned[n] = "spring"
                elif n in coupled:
                    returned[n] = "coupling"
                else:
                    returned[n] = "nothing"
            out.append(
                FingerStructure(
                    finger=f.name, joints=tuple(names), tendons=tuple(tnames), R=_frozen(Rf), rank=rank,
                    positive_null=null, controllable=controllable, flexed_by=flexed, extended_by=extended,
                    returned_by=returned,
                )
            )
        return out
