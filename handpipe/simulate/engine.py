"""One experiment in a physics engine: the engine-independent simulation loop.

Each step: read q, qd from the engine's world; compute the drive's joint torques (joint PD
with inverse-dynamics feedforward, or tendon tensions through R(q)^T f, the tensions by
:mod:`handpipe.model.tension_law` at the end of the implicit step: :func:`_tendon_step`), add the
passive joint springs and damping, hand the torques to the world, step. The world
(:class:`handpipe.simulate.world.World`) is PyBullet's (:mod:`handpipe.simulate.pybullet_world`)
or MuJoCo's (:mod:`handpipe.simulate.mujoco_world`), by ``physics.engine``: it builds the
hand, table and objects, enforces couplings, joint limits and contacts, and steps. Every
step feeds the physics health (:mod:`handpipe.simulate.health`). Nothing here writes files:
the result is a Trajectory, the final contacts and the health; :mod:`handpipe.simulate.stage`
writes them.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from scipy.linalg.lapack import dposv

from handpipe.errors import SimulationError
from handpipe.simulate.experiment import ExperimentSpec
from handpipe.simulate.health import HealthRecorder, PhysicsHealth
from handpipe.simulate.pybullet_world import PybulletWorld, import_pybullet  # noqa: F401 (import_pybullet: re-exported)
from handpipe.simulate.world import Contact, World
from handpipe.model.kinematics import PinocchioHand
from handpipe.model.tendon_friction import dahl_update, dissipation, sliding
from handpipe.model.tendons import TendonKinematics
from handpipe.model.tension_law import TensionLaw
from handpipe.trajectory import Trajectory, build_trajectory


@dataclass(frozen=True)
class SimResult:
    """What a run produced: the trajectory, the final contacts, timings and the physics health."""

    trajectory: Trajectory
    final_contacts: tuple[Contact, ...]
    steps: int
    wall_s: float
    object_friction: dict[str, float]
    health: Optional[PhysicsHealth]  # None only when simulate(health=False)
    #: Hands with tendon friction: energy each tendon's friction dissipated [J], by tendon name.
    friction_dissipated: Optional[dict[str, float]] = None


def open_world(exp: ExperimentSpec, urdf: Path) -> World:
    """The world of ``exp`` in its engine (``exp.engine``), from the build whose URDF is ``urdf``
    (MuJoCo reads the MJCF next to it)."""
    if exp.engine == "mujoco":
        from handpipe.compile.build import MJCF_NAME
        from handpipe.simulate.mujoco_world import MujocoWorld

        return MujocoWorld(exp, Path(urdf).parent / MJCF_NAME)
    return PybulletWorld(exp, urdf)


def recorder(exp: ExperimentSpec, law: TensionLaw, floating: bool) -> HealthRecorder:
    """A health recorder for the hand, objects, couplings and tendons of ``exp`` (``law``: as simulated)."""
    hand = exp.hand
    names = hand.joint_names
    couplings = [(names[c.follower], c.leader, c.follower, c.ratio, c.offset) for c in hand.tendon_set.couplings]
    return HealthRecorder(
        steps=exp.n_steps, dt=exp.dt, joint_names=names, limits=hand.joint_limits, couplings=couplings,
        tendon_names=hand.tendon_names, object_names=[o.name for o in exp.objects],
        object_masses=[o.mass for o in exp.objects], energy=not floating,
        inextensible_k=np.where(law.elastic_mask, np.nan, law.k),
    )


class _Actuators:
    """First-order actuators with position, speed and force limits."""

    def __init__(self, exp: ExperimentSpec):
        acts = list(exp.hand.tendon_set.actuators.values())
        self.min = np.array([a.min_pull for a in acts])
        self.max = np.array([a.max_pull for a in acts])
        self.speed = np.array([a.max_speed for a in acts])
        self.force = np.array([a.max_force for a in acts])
        self.tau = np.array([a.time_constant for a in acts])
        self.u = np.zeros(len(acts))

        # Per-actuator response time: a zero time constant follows the command within one step.
        self._inv_tau = 1.0 / np.where(self.tau > 0, self.tau, np.inf)
        self._ideal = bool((self.tau == 0).all() and np.isinf(self.speed).all())

    def trajectory(self, commands: np.ndarray, dt: float) -> np.ndarray:
        """Pull-ins [m] at every step for commands (steps, actuators): the actuators run open loop."""
        if self._ideal:
            return np.clip(commands, self.min, self.max)
        return np.array([self.step(cmd, dt).copy() for cmd in commands]).reshape(commands.shape)

    def step(self, command: np.ndarray, dt: float) -> np.ndarray:
        """Advance the pull-ins [m] toward ``command`` by one step ``dt`` [s]."""
        target = np.clip(command, self.min, self.max)
        if self._ideal:
            self.u = target
            return self.u
        rate = np.where(self.tau > 0, (target - self.u) * self._inv_tau, (target - self.u) / dt)
        rate = np.clip(rate, -self.speed, self.speed)
        self.u = np.clip(self.u + rate * dt, self.min, self.max)
        return self.u


def simulate(
    exp: ExperimentSpec, urdf: Path, progress: Optional[Callable[[int, int], None]] = None, *, health: bool = True
) -> SimResult:
    """Run ``exp`` with the hand built at ``urdf``; returns the trajectory sampled at the output rate.

    ``health=False`` skips the physics health (``SimResult.health`` is then None): only for
    measuring what the health costs (benchmarks/bench_simulate.py); every run keeps it.
    """
    world = open_world(exp, urdf)
    try:
        return _run(exp, world, Path(urdf), progress, health)
    finally:
        world.close()


def _run(
    exp: ExperimentSpec, world: World, urdf: Path, progress: Optional[Callable[[int, int], None]], measure: bool = True
) -> SimResult:
    hand = exp.hand
    n = hand.n_joints
    ts = hand.tendon_set
    k_spring, q_rest, c_damp = np.asarray(ts.joint_stiffness), np.asarray(ts.joint_rest), np.asarray(ts.joint_damping)
    tendon_mode = exp.mode == "tendon"
    # The built URDF's model (the artifact the world loaded): nothing is meshed again here.
    kin = TendonKinematics(hand, PinocchioHand.from_urdf(urdf, hand.joint_names, hand.link_names)) if hand.tendons else None
    tendons = hand.tendons
    m = len(tendons)
    law = TensionLaw.for_dynamics(hand, exp.inextensible_stiffness)
    kc = law.k * exp.dt + law.c  # tension per unit length rate over one implicit step [N s/m]
    gain = np.array([t.gain for t in tendons])
    act_names = hand.actuator_names
    act_of = np.array([act_names.index(t.actuator) for t in tendons], dtype=int)
    actuators = _Actuators(exp)
    forced = np.zeros(m, dtype=bool)
    forced[list(exp.force_tendons)] = True

    pin = kin.pin if kin is not None else PinocchioHand.from_urdf(urdf, hand.joint_names, hand.link_names)
    pin.set_gravity(exp.world_T_hand[:3, :3].T @ exp.gravity)
    w, zeta = exp.bandwidth, exp.damping_ratio

    q0 = exp.targets(0.0)[0] if not tendon_mode else np.array(ts.reference)
    world.reset(np.asarray(q0, dtype=float))

    steps = exp.n_steps
    dt = exp.dt
    every = exp.record_every
    rec: dict[str, list] = {k: [] for k in ("time", "q", "qd", "q_ref", "tau", "tension", "length", "u", "u_ref")}
    rec_obj: dict[str, list] = {o.name: [] for o in exp.objects}
    contact_links = [l for f in hand.fingers for l in (*f.link_names, f.tip_name)] + [hand.palm_link]
    rec_contact: dict[str, list] = {l: [] for l in contact_links}
    rec_tip: dict[str, list] = {f.name: [] for f in hand.fingers}
    rec_base: list = []
    t0 = _time.perf_counter()
    # Commands depend on time only: evaluate them for every step at once.
    times = dt * np.arange(steps + 1)
    cmd_x, cmd_v, cmd_a = exp.targets.sample(times)
    base_x = exp.base.sample(times)[0] if exp.base is not None else None
    tension_x = exp.tensions.sample(times)[0] if exp.tensions is not None else None
    u_all = actuators.trajectory(cmd_x, dt) if tendon_mode else None
    f = np.zeros(m)
    L = np.zeros(m)
    u = np.zeros(len(act_names))
    u_cmd = np.zeros(len(act_names))
    K_joint, C_joint = np.diag(k_spring), np.diag(c_damp)
    stops = Stops(hand.joint_limits[:, 0], hand.joint_limits[:, 1], dt)
    zero_n = np.zeros(n)
    # Tendon friction (handpipe.model.tendon_friction): one Dahl state per tendon, carried over steps.
    friction = tendon_mode and kin is not None and kin.has_friction
    sigma = np.zeros(m)
    presliding = np.array([t.presliding for t in tendons])
    dissipated_j = np.zeros(m)
    f_ins = np.zeros(m)
    if friction:
        for key in ("tension_insertion", "friction_state"):
            rec[key] = []
    health = recorder(exp, law, world.floating)
    prev: Optional[tuple[np.ndarray, np.ndarray, float, bool]] = None  # q, tau, energy, free of the last step
    for k in range(steps + 1):
        t = times[k]
        q, qd = world.state()
        if measure:
            contacts = world.contact_summary()
            health.observe(k, q, qd, contacts)
        world.release(t)
        if base_x is not None:
            world.move_base(base_x[k])
        M = pin.mass_matrix(q)
        h = pin.rnea(q, qd, zero_n)  # Coriolis, centrifugal and gravity torques
        # Torques evaluated at (q, qd) explicitly, and the stiffness K and damping C that are
        # integrated implicitly (stiff tendons and strong damping on light phalanges would
        # otherwise need a far smaller step).
        tau_e = -k_spring * (q - q_rest)
        K, C = K_joint, C_joint
        q_ref = q0
        if tendon_mode:
            u_cmd, u = cmd_x[k], u_all[k]  # type: ignore[index]
            R_torque = None
            if friction:
                L, R, fr = kin.friction(q, sigma)  # type: ignore[union-attr]
                R_torque = fr.R_eff
            else:
                L, R = kin.evaluate(q)  # type: ignore[union-attr]
            f_forced = np.zeros(m)
            if forced.any():
                # Force-controlled tendons pull with their commanded tension, whatever their length.
                f_forced[forced] = np.clip(tension_x[k], 0.0, law.f_max[forced])  # type: ignore[index]
            qd_next, f = _tendon_step(
                M + dt * C + dt * dt * K, M @ qd + dt * (tau_e - h), dt, R, law, kc,
                law.unclipped(L, gain * u[act_of]), -R @ qd, forced, f_forced, act_of, actuators.force,
                R_torque, stops, q,
            )
            if friction:
                # Sliding over this step: the motor's pull-in change and the route's shortening at
                # the step's end velocities (a force-controlled tendon's motor follows the route).
                u_next = u_all[min(k + 1, steps)]  # type: ignore[index]
                d_len = -dt * (R @ qd_next)
                d_pull = np.where(forced, -d_len, gain * (u_next[act_of] - u[act_of]))
                dx = sliding(d_pull, d_len)
                f_ins = f * fr.insertion
                dissipated_j += dt * dissipation(f, R, fr.R_eff, qd_next)
                sigma_now = sigma
                sigma = dahl_update(sigma, dx, presliding)
        else:
            q_ref, qd_ref, qdd_ref = cmd_x[k], cmd_v[k], cmd_a[k]
            # Computed-torque PD: the bandwidth w is the same on every joint whatever its inertia.
            acc = w**2 * (q_ref - q) + 2 * zeta * w * (qd_ref - qd)
            if exp.feedforward:
                acc = acc + qdd_ref
                tau_e = tau_e + h + k_spring * (q_ref - q_rest) + c_damp * qd_ref
            tau_e = tau_e + M @ acc
            if kin is not None:
                L = kin.lengths(q)
            qd_next = stops.solve(_solve_spd, M + dt * C + dt * dt * K, M @ qd + dt * (tau_e - h), q)
        tau = h + M @ (qd_next - qd) / dt
        if measure:
            health.tensions(k, f)
        if measure and health.energy:
            # Free motion: no contact on the hand (its base is fixed: the recorder keeps energy only then).
            free = not contacts.hand_touching
            energy = 0.5 * float(qd @ M @ qd) + pin.potential_energy(q)
            if prev is not None:
                health.mechanics(k - 1, prev[2], float(prev[1] @ (q - prev[0])), prev[3])
            prev = (q, tau, energy, free)
        if k % every == 0:
            rec["time"].append(t)
            rec["q"].append(q)
            rec["qd"].append(qd)
            rec["q_ref"].append(np.asarray(q_ref, dtype=float))
            rec["tau"].append(tau)
            rec["tension"].append(f.copy())
            rec["length"].append(L.copy())
            if friction:
                rec["tension_insertion"].append(f_ins.copy())
                rec["friction_state"].append(sigma_now.copy())
            rec["u"].append(u.copy())
            rec["u_ref"].append(np.asarray(u_cmd, dtype=float).copy())
            for name, pose in world.object_poses().items():
                rec_obj[name].append(pose)
            sums = world.link_contacts()
            for link in contact_links:
                rec_contact[link].append(sums.get(link, (0.0, np.full(3, np.nan))))
            rec_base.append(world.palm_pose())
            for fi, tip in zip(hand.fingers, world.tips()):
                rec_tip[fi.name].append(tip)
        if k == steps:
            break
        world.apply(tau)
        world.step()
        if progress is not None and k % 1000 == 0:
            progress(k, steps)
    if progress is not None:
        progress(steps, steps)
    if prev is not None:
        health.mechanics(steps, prev[2], 0.0, prev[3])
    wall = _time.perf_counter() - t0
    final = world.final_contacts()
    traj = _trajectory(exp, rec, rec_obj, rec_contact, rec_tip, rec_base)
    object_friction = {o.name: o.friction for o in exp.objects}
    return SimResult(
        trajectory=traj, final_contacts=final, steps=steps, wall_s=wall, object_friction=object_friction,
        health=health.health() if measure else None,
        friction_dissipated=dict(zip(hand.tendon_names, dissipated_j.tolist())) if friction else None,
    )


def _tendon_step(
    A0: np.ndarray, b0: np.ndarray, dt: float, R: np.ndarray, law: TensionLaw, kc: np.ndarray,
    f_el: np.ndarray, ldot: np.ndarray, forced: np.ndarray, f_forced: np.ndarray, act_of: np.ndarray,
    act_force: np.ndarray, R_torque: Optional[np.ndarray] = None, stops: Optional[Stops] = None,
    q: Optional[np.ndarray] = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One implicit step with the tendons: the next joint velocities [rad/s] and the tensions [N]
    that act over the step.

    ``A0 = M + dt C + dt^2 K`` and ``b0 = M qd + dt (tau - h)`` are the step without tendons
    (joint springs K and damping C integrated implicitly), ``kc = k dt + c`` per tendon,
    ``f_el`` the law's tension at the step's start (no rate term), ``ldot`` the tendons' length
    rates there. A taut tendon below its limit is *linear*: ``dt kc`` enters the implicit
    matrix and it pulls with ``f_el + kc dl/dt'`` at the step's end velocities, the tension
    that acts. Any other is *held*: slack at 0, at its upper limit, at its commanded tension
    (force-controlled), or sharing its motor's force limit in proportion. The set starts from
    the tensions at the step's start and is updated until the tensions it predicts agree with
    it: one solve in a steady pull, a few when a tendon goes slack or taut (2 % of the steps of
    the human hand's 25-tendon benchmark took two).

    With tendon friction the joints feel each piece's local tension: ``R_torque`` (the
    tension-weighted moment arms ``R_eff``) maps the motor tensions onto joint torques while
    ``R`` still gives the length rates; the implicit matrix is then not symmetric (friction is
    not conservative) and is solved by LU.
    """
    RT = R.T if R_torque is None else R_torque.T
    solve = _solve_spd if R_torque is None else _solve_general
    m = len(f_el)
    f_max, f_min = law.f_max, law.f_min  # f_min: 0, or -f_max for a push-pull spring element
    guess = f_el + law.c * ldot
    held = np.where(forced, f_forced, np.where(guess <= f_min, f_min, np.where(guess >= f_max, f_max, np.nan)))
    motor_held = np.zeros(m, dtype=bool)
    movable = ~forced
    for _ in range(m + 3):
        lin = np.isnan(held)
        A = A0 + (RT * (dt * kc * lin)) @ R
        rhs = b0 + dt * (RT @ np.where(lin, f_el, held))
        qd_next = stops.solve(solve, A, rhs, q) if stops is not None and q is not None else solve(A, rhs)
        pred = f_el - kc * (R @ qd_next)  # dl/dt' = -R qd'
        f = np.where(lin, pred, held)
        inside = (pred >= f_min) & (pred <= f_max)
        if np.array_equal(inside & movable, lin & movable) and (
            np.bincount(act_of, weights=f, minlength=len(act_force)) <= act_force * (1 + 1e-12)
        ).all():
            return qd_next, f  # the common case: the set agrees with its prediction, no motor overloaded
        # Linear tendons the prediction takes out of (f_min, f_max) are held at the bound crossed;
        # held ones it would move into (f_min, f_max) become linear (not forced or motor-limited ones).
        new = np.where(lin, np.where(pred < f_min, f_min, np.where(pred > f_max, f_max, np.nan)), held)
        new[~lin & movable & ~motor_held & (pred > f_min) & (pred < f_max)] = np.nan
        # A motor that cannot hold the sum of its tendons' tensions lets them all give.
        acting = np.where(np.isnan(new), pred, new)
        totals = np.bincount(act_of, weights=acting, minlength=len(act_force))
        over = (totals > act_force * (1 + 1e-12))[act_of] & ~forced & ~motor_held
        if over.any():
            new[over] = acting[over] * (act_force / np.maximum(totals, 1e-300))[act_of][over]
            motor_held |= over
        if np.array_equal(new, held, equal_nan=True):  # the set and its held values agree with the prediction
            return qd_next, f
        held = new
    return qd_next, f


class Stops:
    """Joint limits inside handpipe's own implicit step.

    The engine computes the next joint velocities itself and hands the world the torques that
    produce them; if that step ignored the limits, a joint pressed onto its stop (a preloaded
    spring holding a finger open) would be predicted to accelerate into it, and the torques
    computed for that motion would, once the world's stop holds the joint, drive its neighbours
    through the coupled inertia: an Aero finger's MCP drifted open at 1.1 rad/s, held by nothing,
    while its PIP sat on its stop. Here a joint whose step would end past a limit is held to
    end exactly on it (velocity ``(limit - q) / dt``) and the others are solved with it held; it
    is let go again when the stop would have to pull it (the constraint impulse's sign).
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, dt: float):
        self.lo, self.hi, self.dt = np.asarray(lower, float), np.asarray(upper, float), float(dt)

    def solve(self, solve: "Callable[[np.ndarray, np.ndarray], np.ndarray]", A: np.ndarray, b: np.ndarray, q: np.ndarray) -> np.ndarray:
        """``x`` with ``A x = b + impulse`` on held joints only, every joint ending within its limits."""
        x = solve(A, b)
        n, dt = len(b), self.dt
        side = np.zeros(n)  # -1: held on its lower limit, +1: on its upper, 0: free
        target = np.zeros(n)
        for _ in range(n + 2):
            q_next = q + dt * x
            low, high = (q_next < self.lo) & (side == 0), (q_next > self.hi) & (side == 0)
            impulse = A @ x - b  # on a held joint: what its stop does (> 0 pushes toward +q)
            pulling = ((side < 0) & (impulse < 0.0)) | ((side > 0) & (impulse > 0.0))
            if not (low.any() or high.any() or pulling.any()):
                return x
            side = np.where(low, -1.0, np.where(high, 1.0, np.where(pulling, 0.0, side)))
            target = np.where(side < 0, (self.lo - q) / dt, np.where(side > 0, (self.hi - q) / dt, 0.0))
            held, free = side != 0, side == 0
            x = target.copy()
            if free.any():
                x[free] = solve(A[np.ix_(free, free)], b[free] - A[np.ix_(free, held)] @ target[held])
        return x


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A x = b for a symmetric positive definite A (LAPACK dposv: a Cholesky, no checks)."""
    _, x, info = dposv(A, b)
    if info != 0:
        raise SimulationError(f"the implicit step's matrix is not positive definite (LAPACK info {info})")
    return x


def _solve_general(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A x = b for a general square A (LAPACK gesv: an LU with partial pivoting)."""
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError as e:
        raise SimulationError(f"the implicit step's matrix with tendon friction is singular ({e})") from e


def _trajectory(
    exp: ExperimentSpec, rec: dict[str, list], rec_obj: dict[str, list], rec_contact: dict[str, list],
    rec_tip: dict[str, list], rec_base: list,
) -> Trajectory:
    hand = exp.hand
    # column group -> column -> samples, or (object, contact, base, tip) group -> name -> column -> samples
    groups: dict[str, Any] = {}

    def stack(key: str, names: Sequence[str]) -> dict[str, np.ndarray]:
        arr = np.array(rec[key], dtype=float).reshape(len(rec["time"]), -1)
        return {nm: arr[:, i] for i, nm in enumerate(names)}

    groups["q"] = stack("q", hand.joint_names)
    groups["qd"] = stack("qd", hand.joint_names)
    groups["q_ref"] = stack("q_ref", hand.joint_names)
    groups["tau"] = stack("tau", hand.joint_names)
    if hand.tendons:
        groups["tension"] = stack("tension", hand.tendon_names)
        if "tension_insertion" in rec:
            groups["tension_motor"] = groups["tension"]
            groups["tension_insertion"] = stack("tension_insertion", hand.tendon_names)
            groups["friction_state"] = stack("friction_state", hand.tendon_names)
        groups["length"] = stack("length", hand.tendon_names)
        groups["u"] = stack("u", hand.actuator_names)
        groups["u_ref"] = stack("u_ref", hand.actuator_names)
    groups["object"] = {}
    for name, rows in rec_obj.items():
        arr = np.array(rows, dtype=float)
        groups["object"][name] = {k: arr[:, i] for i, k in enumerate(("x", "y", "z", "qx", "qy", "qz", "qw"))}
    if exp.objects:
        groups["contact"] = {}
        for link, rows in rec_contact.items():
            forces = np.array([r[0] for r in rows], dtype=float)
            pts = np.array([r[1] for r in rows], dtype=float)
            groups["contact"][link] = {"force": forces, "x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    base = np.array(rec_base, dtype=float)
    groups["base"] = {hand.palm_link: {k: base[:, i] for i, k in enumerate(("x", "y", "z", "qx", "qy", "qz", "qw"))}}
    groups["tip"] = {}
    for finger, rows in rec_tip.items():
        arr = np.array(rows, dtype=float)
        groups["tip"][finger] = {"x": arr[:, 0], "y": arr[:, 1], "z": arr[:, 2]}
    from handpipe import __version__

    meta = {
        "experiment": exp.name,
        "hand": hand.name,
        "mode": exp.mode,
        "engine": exp.engine,
        "dt": repr(exp.dt),
        "seed": str(exp.seed),
        "handpipe_version": __version__,
    }
    return build_trajectory(np.array(rec["time"], dtype=float), groups, meta)
