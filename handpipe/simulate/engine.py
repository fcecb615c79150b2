"""One experiment in PyBullet (DIRECT): the hand, its tendons, a table, objects.

Each step: read q, qd; compute the drive's joint torques (joint PD with
inverse-dynamics feedforward, or tendon tensions through R(q)^T f, the
tensions by :mod:`handpipe.tension_law` at the end of the implicit step:
:func:`_tendon_step`), add the passive joint springs and damping, apply them
with TORQUE_CONTROL (default motors disabled first), step. Mimic couplings
are JOINT_GEAR constraints with position feedback; contacts are compliant.
A driven base is a floating base held by a JOINT_FIXED constraint whose
target moves. Every step feeds the physics health
(:mod:`handpipe.simulate.health`). Nothing here writes files: the result is
a Trajectory, the final contacts and the health;
:mod:`handpipe.simulate.stage` writes them.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from scipy.linalg.lapack import dposv

from handpipe.errors import SimulationError
from handpipe.simulate.experiment import ExperimentSpec
from handpipe.simulate.health import HealthRecorder, PhysicsHealth
from handpipe.tendons import TendonKinematics
from handpipe.tension_law import TensionLaw
from handpipe.trajectory import Trajectory, build_trajectory

#: Largest force [N] the base-holding and gear constraints may use.
CONSTRAINT_FORCE_N = 1e4
#: Position feedback of the coupling (gear) constraints, a factor on the solver's ERP.
GEAR_ERP = 1.0


@dataclass(frozen=True)
class Contact:
    """A contact between a hand link and an object at the end of the run (world frame)."""

    link: str
    obj: str
    point: np.ndarray  # on the object [m]
    normal: np.ndarray  # into the object (the direction the finger pushes)
    force: float  # normal force [N]


@dataclass(frozen=True)
class SimResult:
    """What a run produced: the trajectory, the final contacts and timings."""

    trajectory: Trajectory
    final_contacts: tuple[Contact, ...]
    steps: int
    wall_s: float
    object_friction: dict[str, float]
    health: Optional[PhysicsHealth]  # None only when simulate(health=False)


class _World:
    """PyBullet client, bodies and index maps for one run."""

    def __init__(self, exp: ExperimentSpec, urdf: Path):
        p = import_pybullet()

        self.p = p
        self.cid = p.connect(p.DIRECT)
        c = self.cid
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=exp.dt, numSubSteps=exp.substeps, numSolverIterations=exp.solver_iterations,
            deterministicOverlappingPairs=1, physicsClientId=c,
        )
        p.setGravity(*exp.gravity, physicsClientId=c)
        hand = exp.hand
        pos, orn = _pos_orn(exp.world_T_hand)
        flags = p.URDF_USE_INERTIA_FROM_FILE
        self.floating = exp.base is not None
        try:
            self.body = p.loadURDF(str(urdf), pos, orn, useFixedBase=not self.floating, flags=flags, physicsClientId=c)
        except p.error as e:
            raise SimulationError(f"PyBullet cannot load {urdf}: {e}") from e
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {hand.palm_link: -1}
        for i in range(p.getNumJoints(self.body, physicsClientId=c)):
            info = p.getJointInfo(self.body, i, physicsClientId=c)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.link_name = {i: n for n, i in self.link_index.items()}
        self.joints = [self.joint_index[j] for j in hand.joint_names]
        # handpipe models every passive effect itself: no Bullet damping anywhere.
        for link in self.link_index.values():
            p.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=c)
        p.setJointMotorControlArray(
            self.body, self.joints, p.VELOCITY_CONTROL, forces=[0.0] * len(self.joints), physicsClientId=c
        )
        for cpl in hand.tendon_set.couplings:
            leader = self.joint_index[hand.joint_names[cpl.leader]]
            follower = self.joint_index[hand.joint_names[cpl.follower]]
            gear = p.createConstraint(
                self.body, leader, self.body, follower, p.JOINT_GEAR, [0, 0, 1], [0, 0, 0], [0, 0, 0], physicsClientId=c
            )
            # JOINT_GEAR keeps dq_l + r dq_f = 0; q_f = ratio q_l + offset needs r = -1/ratio and
            # q_l + r q_f = -offset/ratio. Bullet's gear is a velocity constraint with no position
            # feedback unless given an erp: without it the error of every step that did not
            # converge stays (0.73 deg on a coupled ring finger holding a box, 14.8 deg when its
            # knuckle sat on its limit). erp = 1 removes the solver's ERP share of it each step.
            p.changeConstraint(
                gear, gearRatio=-1.0 / cpl.ratio, maxForce=CONSTRAINT_FORCE_N, erp=GEAR_ERP,
                relativePositionTarget=-cpl.offset / cpl.ratio, physicsClientId=c,
            )
        self.base_constraint = None
        inertial_pos, inertial_orn = p.getDynamicsInfo(self.body, -1, physicsClientId=c)[3:5]
        # Bullet's base pose is its inertial frame; the palm link frame sits at this offset from it.
        self.palm_in_inertial = p.invertTransform(inertial_pos, inertial_orn)
        if self.floating:
            # The constraint's parent frame is the base's inertial frame; put it on the palm link frame.
            self.base_constraint = p.createConstraint(
                self.body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], self.palm_in_inertial[0], pos,
                parentFrameOrientation=self.palm_in_inertial[1], childFrameOrientation=orn, physicsClientId=c,
            )
            p.changeConstraint(self.base_constraint, pos, orn, maxForce=CONSTRAINT_FORCE_N, physicsClientId=c)
            self.base_orn = orn
        self.table = None
        if exp.table is not None:
            tb = exp.table
            half = [tb.size[0] / 2, tb.size[1] / 2, 0.01]
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
            self.table = p.createMultiBody(0.0, shape, -1, [tb.xy[0], tb.xy[1], tb.height - 0.01], physicsClientId=c)
            p.changeDynamics(self.table, -1, lateralFriction=tb.friction, physicsClientId=c)
        self.objects: dict[str, int] = {}
        self.holds: list[tuple[float, int]] = []  # (release time [s], constraint id)
        for o in exp.objects:
            self.objects[o.name] = self._object(o)
            if o.held_until is not None:
                pos, orn = _pos_orn(o.pose)
                hold = p.createConstraint(
                    self.objects[o.name], -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos,
                    childFrameOrientation=orn, physicsClientId=c,
                )
                self.holds.append((o.held_until, hold))
        for link in self.link_index.values():
            p.changeDynamics(self.body, link, lateralFriction=1.0, physicsClientId=c)
        # Compliant contacts on every body. Rigid contacts let a finger pinned on its joint limit
        # and pressed on an object standing on the table jam: the solver's warm-started impulses
        # in that closed loop grew 40 % every 10 ms to 1450 N on a 0.12 kg can (power grasp,
        # t = 0.41 s). A stiffness makes the force a function of the overlap again.
        kc, dc = exp.contact_stiffness, exp.contact_damping
        for link in self.link_index.values():
            p.changeDynamics(self.body, link, contactStiffness=kc, contactDamping=dc, physicsClientId=c)
        for b in list(self.objects.values()) + ([self.table] if self.table is not None else []):
            p.changeDynamics(b, -1, contactStiffness=kc, contactDamping=dc, physicsClientId=c)

    def _object(self, o) -> int:  # type: ignore[no-untyped-def]
        p, c = self.p, self.cid
        if o.shape == "box":
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=(o.size / 2).tolist(), physicsClientId=c)
        elif o.shape == "sphere":
            shape = p.createCollisionShape(p.GEOM_SPHERE, radius=o.radius, physicsClientId=c)
        elif o.shape == "cylinder":
            shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=o.radius, height=o.height, physicsClientId=c)
        else:
            shape = p.createCollisionShape(p.GEOM_MESH, fileName=str(o.stl), meshScale=[o.scale] * 3, physicsClientId=c)
        pos, orn = _pos_orn(o.pose)
        body = p.createMultiBody(o.mass, shape, -1, pos, orn, physicsClientId=c)
        p.changeDynamics(body, -1, lateralFriction=o.friction, spinningFriction=0.001, rollingFriction=0.0001, physicsClientId=c)
        return body

    def palm_pose(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """World position and quaternion (x, y, z, w) of the palm link frame."""
        pos, orn = self.p.getBasePositionAndOrientation(self.body, physicsClientId=self.cid)
        return self.p.multiplyTransforms(pos, orn, *self.palm_in_inertial)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        states = self.p.getJointStates(self.body, self.joints, physicsClientId=self.cid)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def body_name(self, body: int, link: int) -> str:
        """A readable name for a body (and link) in contact: a hand link, an object, the table."""
        if body == self.body:
            return self.link_name.get(link, f"link {link}")
        for name, b in self.objects.items():
            if b == body:
                return name
        return "table" if body == self.table else f"body {body}"

    def recorder(self, exp: ExperimentSpec, law: TensionLaw) -> HealthRecorder:
        """A health recorder for this world's hand, objects, couplings and tendons (``law``: as simulated)."""
        hand = exp.hand
        names = hand.joint_names
        couplings = [
            (names[c.follower], c.leader, c.follower, c.ratio, c.offset) for c in hand.tendon_set.couplings
        ]
        return HealthRecorder(
            steps=exp.n_steps, dt=exp.dt, joint_names=names, limits=hand.joint_limits, couplings=couplings,
            tendon_names=hand.tendon_names, object_ids=list(self.objects.values()), object_names=list(self.objects),
            object_masses=[o.mass for o in exp.objects], hand_body=self.body, body_name=self.body_name,
            energy=not self.floating, inextensible_k=np.where(law.elastic_mask, np.nan, law.k),
        )

    def close(self) -> None:
        self.p.disconnect(self.cid)


def import_pybullet():  # type: ignore[no-untyped-def]
    """Import pybullet without its build banner on stdout (it prints from C on first import)."""
    import sys

    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    import os

    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2))
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            import ctypes

            import pybullet

            ctypes.CDLL(None).fflush(None)  # the banner may sit in C's stdio buffers until flushed
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
    return pybullet


def _pos_orn(T: np.ndarray) -> tuple[list[float], list[float]]:
    from scipy.spatial.transform import Rotation

    return T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist()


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
    world = _World(exp, urdf)
    try:
        return _run(exp, world, progress, health)
    finally:
        world.close()


def _run(exp: ExperimentSpec, world: _World, progress, measure: bool = True) -> SimResult:  # type: ignore[no-untyped-def]
    p, c = world.p, world.cid
    hand = exp.hand
    n = hand.n_joints
    ts = hand.tendon_set
    k_spring, q_rest, c_damp = np.asarray(ts.joint_stiffness), np.asarray(ts.joint_rest), np.asarray(ts.joint_damping)
    tendon_mode = exp.mode == "tendon"
    kin = TendonKinematics(hand) if hand.tendons else None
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

    pin = kin.pin if kin is not None else None
    if pin is None:
        from handpipe.build import kinematic_model

        pin = kinematic_model(hand)
    pin.set_gravity(exp.world_T_hand[:3, :3].T @ exp.gravity)
    w, zeta = exp.bandwidth, exp.damping_ratio

    q0 = exp.targets(0.0)[0] if not tendon_mode else np.array(ts.reference)
    for j, v in zip(world.joints, q0):
        p.resetJointState(world.body, j, float(v), 0.0, physicsClientId=c)

    steps = exp.n_steps
    dt = exp.dt
    every = exp.record_every
    rec: dict[str, list] = {k: [] for k in ("time", "q", "qd", "q_ref", "tau", "tension", "length", "u", "u_ref")}
    rec_obj: dict[str, list] = {o: [] for o in world.objects}
    contact_links = [l for f in hand.fingers for l in (*f.link_names, f.tip_name)] + [hand.palm_link]
    rec_contact: dict[str, list] = {l: [] for l in contact_links}
    rec_tip: dict[str, list] = {f.name: [] for f in hand.fingers}
    rec_base: list = []
    tip_index = [world.link_index[f.tip_name] for f in hand.fingers]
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
    zero_n = np.zeros(n)
    health = world.recorder(exp, law)
    hand_id = world.body
    prev: Optional[tuple[np.ndarray, np.ndarray, float, bool]] = None  # q, tau, energy, free of the last step
    for k in range(steps + 1):
        t = times[k]
        q, qd = world.state()
        if measure:
            contacts = p.getContactPoints(physicsClientId=c)
            health.observe(k, q, qd, contacts)
        for release, hold in [h for h in world.holds if h[0] <= t]:
            p.removeConstraint(hold, physicsClientId=c)
            world.holds.remove((release, hold))
        if base_x is not None:
            p.changeConstraint(world.base_constraint, base_x[k].tolist(), world.base_orn, maxForce=CONSTRAINT_FORCE_N, physicsClientId=c)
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
            L, R = kin.evaluate(q)  # type: ignore[union-attr]
            f_forced = np.zeros(m)
            if forced.any():
                # Force-controlled tendons pull with their commanded tension, whatever their length.
                f_forced[forced] = np.clip(tension_x[k], 0.0, law.f_max[forced])  # type: ignore[index]
            qd_next, f = _tendon_step(
                M + dt * C + dt * dt * K, M @ qd + dt * (tau_e - h), dt, R, law, kc,
                law.unclipped(L, gain * u[act_of]), -R @ qd, forced, f_forced, act_of, actuators.force,
            )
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
            qd_next = _solve_spd(M + dt * C + dt * dt * K, M @ qd + dt * (tau_e - h))
        tau = h + M @ (qd_next - qd) / dt
        if measure:
            health.tensions(k, f)
        if measure and health.energy:
            # Free motion: no contact on the hand (its base is fixed: the recorder keeps energy only then).
            free = not any(cp[1] == hand_id or cp[2] == hand_id for cp in contacts)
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
            rec["u"].append(u.copy())
            rec["u_ref"].append(np.asarray(u_cmd, dtype=float).copy())
            for name, body in world.objects.items():
                pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=c)
                rec_obj[name].append((*pos, *orn))
            sums = _contacts_by_link(world)
            for link in contact_links:
                rec_contact[link].append(sums.get(link, (0.0, np.full(3, np.nan))))
            pos, orn = world.palm_pose()
            rec_base.append((*pos, *orn))
            tips = p.getLinkStates(world.body, tip_index, computeForwardKinematics=True, physicsClientId=c)
            for fi, st in zip(hand.fingers, tips):
                rec_tip[fi.name].append(st[4])
        if k == steps:
            break
        p.setJointMotorControlArray(world.body, world.joints, p.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=c)
        p.stepSimulation(physicsClientId=c)
        if progress is not None and k % 1000 == 0:
            progress(k, steps)
    if progress is not None:
        progress(steps, steps)
    if prev is not None:
        health.mechanics(steps, prev[2], 0.0, prev[3])
    wall = _time.perf_counter() - t0
    final = _final_contacts(world)
    traj = _trajectory(exp, rec, rec_obj, rec_contact, rec_tip, rec_base)
    friction = {o.name: o.friction for o in exp.objects}
    return SimResult(
        trajectory=traj, final_contacts=final, steps=steps, wall_s=wall, object_friction=friction,
        health=health.health() if measure else None,
    )


def _tendon_step(
    A0: np.ndarray, b0: np.ndarray, dt: float, R: np.ndarray, law: TensionLaw, kc: np.ndarray,
    f_el: np.ndarray, ldot: np.ndarray, forced: np.ndarray, f_forced: np.ndarray, act_of: np.ndarray,
    act_force: np.ndarray,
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
    """
    m = len(f_el)
    f_max = law.f_max
    guess = f_el + law.c * ldot
    held = np.where(forced, f_forced, np.where(guess <= 0.0, 0.0, np.where(guess >= f_max, f_max, np.nan)))
    motor_held = np.zeros(m, dtype=bool)
    movable = ~forced
    for _ in range(m + 3):
        lin = np.isnan(held)
        A = A0 + (R.T * (dt * kc * lin)) @ R
        qd_next = _solve_spd(A, b0 + dt * (R.T @ np.where(lin, f_el, held)))
        pred = f_el - kc * (R @ qd_next)  # dl/dt' = -R qd'
        f = np.where(lin, pred, held)
        inside = (pred >= 0.0) & (pred <= f_max)
        if np.array_equal(inside & movable, lin & movable) and (
            np.bincount(act_of, weights=f, minlength=len(act_force)) <= act_force * (1 + 1e-12)
        ).all():
            return qd_next, f  # the common case: the set agrees with its prediction, no motor overloaded
        # Linear tendons the prediction takes out of (0, f_max) are held at the bound crossed;
        # held ones it would move into (0, f_max) become linear (not forced or motor-limited ones).
        new = np.where(lin, np.where(pred < 0.0, 0.0, np.where(pred > f_max, f_max, np.nan)), held)
        new[~lin & movable & ~motor_held & (pred > 0.0) & (pred < f_max)] = np.nan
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


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A x = b for a symmetric positive definite A (LAPACK dposv: a Cholesky, no checks)."""
    _, x, info = dposv(A, b)
    if info != 0:
        raise SimulationError(f"the implicit step's matrix is not positive definite (LAPACK info {info})")
    return x


def _contacts_by_link(world: _World) -> dict[str, tuple[float, np.ndarray]]:
    """Total normal force [N] and force-weighted mean contact point [m] per hand link, over all objects."""
    p, c = world.p, world.cid
    acc: dict[int, list] = {}
    for body in world.objects.values():
        for cp in p.getContactPoints(world.body, body, physicsClientId=c):
            link, pos_b, force = cp[3], np.array(cp[6]), cp[9]
            if force <= 0:
                continue
            a = acc.setdefault(link, [0.0, np.zeros(3)])
            a[0] += force
            a[1] += force * pos_b
    return {world.link_name[l]: (fsum, v / fsum) for l, (fsum, v) in acc.items()}


def _final_contacts(world: _World) -> tuple[Contact, ...]:
    p, c = world.p, world.cid
    out = []
    for name, body in world.objects.items():
        for cp in p.getContactPoints(world.body, body, physicsClientId=c):
            if cp[9] <= 0:
                continue
            # contactNormalOnB points from B (the object) toward A (the finger): the push is its opposite.
            out.append(Contact(world.link_name[cp[3]], name, np.array(cp[6]), -np.array(cp[7]), float(cp[9])))
    return tuple(out)


def _trajectory(exp, rec, rec_obj, rec_contact, rec_tip, rec_base) -> Trajectory:  # type: ignore[no-untyped-def]
    hand = exp.hand
    groups: dict[str, dict[str, np.ndarray]] = {}

    def stack(key: str, names) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
        arr = np.array(rec[key], dtype=float).reshape(len(rec["time"]), -1)
        return {nm: arr[:, i] for i, nm in enumerate(names)}

    groups["q"] = stack("q", hand.joint_names)
    groups["qd"] = stack("qd", hand.joint_names)
    groups["q_ref"] = stack("q_ref", hand.joint_names)
    groups["tau"] = stack("tau", hand.joint_names)
    if hand.tendons:
        groups["tension"] = stack("tension", hand.tendon_names)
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
        "dt": repr(exp.dt),
        "seed": str(exp.seed),
        "handpipe_version": __version__,
    }
    return build_trajectory(np.array(rec["time"], dtype=float), groups, meta)
