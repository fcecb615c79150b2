"""The PyBullet world of a run (DIRECT, no display): the hand from its URDF, a table, objects.

Mimic couplings are JOINT_GEAR constraints with position feedback; a driven base is a
floating base held by a JOINT_FIXED constraint whose target moves; held objects are
JOINT_FIXED to the world until their release; contacts are compliant on every body.
Implements :class:`handpipe.simulate.world.World`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handpipe.errors import SimulationError
from handpipe.simulate.experiment import ExperimentSpec
from handpipe.simulate.world import Contact, ContactSummary

#: Largest force [N] the base-holding and gear constraints may use.
CONSTRAINT_FORCE_N = 1e4
#: Position feedback of the coupling (gear) constraints, a factor on the solver's ERP.
GEAR_ERP = 1.0


class PybulletWorld:
    """PyBullet client, bodies and index maps for one run (a :class:`~handpipe.simulate.world.World`)."""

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
        self._obj_col = {b: i for i, b in enumerate(self.objects.values())}
        self._tip_index = [self.link_index[f.tip_name] for f in hand.fingers]
        # Compliant contacts on every body. Rigid contacts let a finger pinned on its joint limit
        # and pressed on an object standing on the table jam: the solver's warm-started impulses
        # in that closed loop grew 40 % every 10 ms to 1450 N on a 0.12 kg can (power grasp,
        # t = 0.41 s). A stiffness makes the force a function of the overlap again.
        kc, dc = exp.contact_stiffness, exp.contact_damping
        for link in self.link_index.values():
            p.changeDynamics(self.body, link, contactStiffness=kc, contactDamping=dc, physicsClientId=c)
        for b in list(self.objects.values()) + ([self.table] if self.table is not None else []):
            p.changeDynamics(b, -1, contactStiffness=kc, contactDamping=dc, physicsClientId=c)

    def _object(self, o) -> int:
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

    # ------------------------------------------------------------------ World
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        states = self.p.getJointStates(self.body, self.joints, physicsClientId=self.cid)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def reset(self, q: np.ndarray) -> None:
        for j, v in zip(self.joints, q):
            self.p.resetJointState(self.body, j, float(v), 0.0, physicsClientId=self.cid)

    def release(self, t: float) -> None:
        for release, hold in [h for h in self.holds if h[0] <= t]:
            self.p.removeConstraint(hold, physicsClientId=self.cid)
            self.holds.remove((release, hold))

    def move_base(self, xyz: np.ndarray) -> None:
        self.p.changeConstraint(
            self.base_constraint, list(map(float, xyz)), self.base_orn, maxForce=CONSTRAINT_FORCE_N, physicsClientId=self.cid
        )

    def apply(self, tau: np.ndarray) -> None:
        self.p.setJointMotorControlArray(
            self.body, self.joints, self.p.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=self.cid
        )

    def step(self) -> None:
        self.p.stepSimulation(physicsClientId=self.cid)  # numSubSteps substeps

    def contact_summary(self) -> ContactSummary:
        forces = np.zeros(len(self._obj_col))
        hand_f, deepest, pair, touching = 0.0, 0.0, None, False
        obj, hand = self._obj_col, self.body
        for cp in self.p.getContactPoints(physicsClientId=self.cid):
            a, b, dist, fn = cp[1], cp[2], cp[8], cp[9]
            touching = touching or a == hand or b == hand
            if dist < deepest:
                deepest, pair = dist, (a, cp[3], b, cp[4])
            if fn <= 0.0:
                continue
            if (a == hand) != (b == hand):
                hand_f += fn
            ia, ib = obj.get(a), obj.get(b)
            if ia is not None:
                forces[ia] += fn
            if ib is not None and ib != ia:
                forces[ib] += fn
        names = (self.body_name(pair[0], pair[1]), self.body_name(pair[2], pair[3])) if pair is not None else None
        return ContactSummary(hand_f, forces, -deepest, names, touching)

    def link_contacts(self) -> dict[str, tuple[float, np.ndarray]]:
        p, c = self.p, self.cid
        acc: dict[int, list] = {}
        for body in self.objects.values():
            for cp in p.getContactPoints(self.body, body, physicsClientId=c):
                link, pos_b, force = cp[3], np.array(cp[6]), cp[9]
                if force <= 0:
                    continue
                a = acc.setdefault(link, [0.0, np.zeros(3)])
                a[0] += force
                a[1] += force * pos_b
        return {self.link_name[l]: (fsum, v / fsum) for l, (fsum, v) in acc.items()}

    def final_contacts(self) -> tuple[Contact, ...]:
        p, c = self.p, self.cid
        out = []
        for name, body in self.objects.items():
            for cp in p.getContactPoints(self.body, body, physicsClientId=c):
                if cp[9] <= 0:
                    continue
                # contactNormalOnB points from B (the object) toward A (the finger): the push is its opposite.
                out.append(Contact(self.link_name[cp[3]], name, np.array(cp[6]), -np.array(cp[7]), float(cp[9])))
        return tuple(out)

    def object_poses(self) -> dict[str, tuple[float, ...]]:
        out = {}
        for name, body in self.objects.items():
            pos, orn = self.p.getBasePositionAndOrientation(body, physicsClientId=self.cid)
            out[name] = (*pos, *orn)
        return out

    def palm_pose(self) -> tuple[float, ...]:
        pos, orn = self.p.getBasePositionAndOrientation(self.body, physicsClientId=self.cid)
        pos, orn = self.p.multiplyTransforms(pos, orn, *self.palm_in_inertial)
        return (*pos, *orn)

    def tips(self) -> np.ndarray:
        states = self.p.getLinkStates(self.body, self._tip_index, computeForwardKinematics=True, physicsClientId=self.cid)
        return np.array([st[4] for st in states])

    def close(self) -> None:
        self.p.disconnect(self.cid)

    # ---------------------------------------------------------------- helpers
    def body_name(self, body: int, link: int) -> str:
        """A readable name for a body (and link) in contact: a hand link, an object, the table."""
        if body == self.body:
            return self.link_name.get(link, f"link {link}")
        for name, b in self.objects.items():
            if b == body:
                return name
        return "table" if body == self.table else f"body {body}"


def import_pybullet():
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


