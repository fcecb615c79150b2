"""One experiment's world in MuJoCo: the hand from the build's ``hand.mjcf.xml``, a table, objects.

A :class:`handpipe.simulate.world.World` (see there for the conventions); the simulation loop
is engine-independent. Everything is built through :class:`mujoco.MjSpec` (no XML editing):
the build's MJCF is loaded, the scene is added, the spec compiled.

What MuJoCo is asked to do, and what handpipe does itself:

* **Passive forces are handpipe's.** The loop applies joint springs, damping and every tendon
  force as generalized forces (``qfrc_applied``). In the spec every hand joint's stiffness,
  damping, armature and friction loss is 0, every tendon's stiffness and damping is 0 and its
  length limit off, and there are no actuators. The tendons stay (MuJoCo computes their
  lengths; nothing acts through them). Joint limits stay: MuJoCo's limit constraints, made
  stiff like the couplings (``solref_limit = (2 h, 1)``, ``solimp_limit = STIFF_SOLIMP``). MuJoCo's
  default (0.02 s, 1) is a 20 ms spring: in the power grasp the can pushed opposed_j1 14 deg
  past its stop during the closure (16 deg at 2.76 s), and the fingers never closed on the can
  as in PyBullet (lift 3.8 mm). Stiff: 0.014 deg at worst (PyBullet 0.43 deg).
* **Couplings** are the MJCF's joint equalities ``<follower>_coupling`` (``q_f = offset + ratio
  q_l``), made stiff: ``solref = (2 h, 1)`` (h the engine step, the smallest time constant
  MuJoCo accepts) and ``solimp = (0.999, 0.9999, 0.001)`` (:func:`stiff_solref`,
  :data:`STIFF_SOLIMP`). Measured on the paper hand's f3_j5 = 0.8 f3_j4 under constant leader
  torques, gravity and the joint springs (tests/test_mujoco_world.py): 0.005 deg at most for
  0.02 N m, 0.047 deg with 0.3 N m pressing the leader on its limit (solimp (0.99, 0.999):
  0.03 and 0.25 deg).
* **Options**: ``timestep = dt / substeps``, ``gravity``, the Euler integrator (semi-implicit:
  ``qvel += h qacc``, then ``qpos += h qvel``), ``iterations = solver_iterations``. One
  :meth:`MujocoWorld.step` is ``substeps`` calls of ``mj_step`` with the applied torques held.
* **The hand's root** (the palm body) sits at ``world_T_hand``. A driven base (``exp.base``) makes
  the palm a free body (joint ``PALM_FREE_JOINT``) welded, stiff like the couplings, to a mocap
  body ``PALM_TARGET_BODY``: :meth:`MujocoWorld.move_base` sets the target's ``mocap_pos`` (the
  palm link frame origin; orientation kept), :meth:`MujocoWorld.palm_pose` is the palm's own pose
  (PyBullet: a floating base held by a fixed constraint). The palm itself was a mocap body
  first: a mocap body moves by jumps with zero velocity, so friction, a velocity constraint,
  held the can still while the fingers slid up it (with stiff limits: lift 0.0 mm). The weld
  lags a moving target by about 2 dmax (2 h) v: 0.16 mm at the power grasp's 40 mm/s.
* **Contacts are compliant**, like PyBullet's ``contactStiffness``/``contactDamping`` (k, c), in
  MuJoCo's direct form ``solref = (-k', -c')``. That form is an *acceleration* law (``a_ref =
  -b v - k r``, with ``k = k' / dmax^2``, ``b = c' / dmax``): ``solref = (-k, -c)`` as such
  would be a force law m times softer on a body of mass m. So it is divided by the geom's body
  mass: ``k' = k / m``, ``c' = min(c / m, 2 sqrt(k'))`` (the object's mass, the hand
  link's mass, 1 kg for the table, which never wins a contact; see the priorities below), so a
  body of that mass on a rigid base sees about k [N/m] and c [N s/m]. ``k'`` is capped at
  ``1 / (4 h)^2`` (CONTACT_K_MAX_STEPS): MuJoCo evaluates the spring at the step's start, and
  stiffer contacts chatter (a 0.15 kg box with the uncapped 6.7e5 / s^2, or with the literal
  ``(-1e5, -60)``, kept bouncing 5 um off the table forever; at 1 / (3 h)^2 it settled). At
  h = 1 ms the cap is 6.25e4 / s^2: every object under 1.6 kg and every phalanx is capped, so
  contacts are softer than PyBullet's under fast loads (power grasp: 0.54 mm deepest overlap,
  PyBullet 0.27 mm). The damping is capped at critical for the capped stiffness (h c' <= 0.5):
  MuJoCo applies it explicitly, from the step's start velocity, and c / m of the pinch's 10 g
  ball (6000 / s, h c' = 6) reversed and amplified the approach velocity every step: the held
  ball's contacts with the pads chattered (3.5 N, 35 ball weights, then none), the fingers
  bounced, and at release a 102-weight kick threw the ball away. PyBullet's (k, c) on that ball
  is a 3 krad/s contact, too fast for a 1 ms step anyway: both engines' pads then act as near-
  rigid against the drive's 100 rad/s PD, whose stiffness sets the squeeze force. ``solimp`` is MuJoCo's default (0.9,
  0.95, 0.001): the solver carries a share d of a steady load through the reference
  acceleration, so a resting body sinks only ``(1 - d) a / (d k')`` (the 0.15 kg box: 1.1 um;
  PyBullet: m g / k = 15 um).
* **Friction**: PyBullet multiplies the two bodies' frictions (hand links 1.0, so hand-object
  friction is the object's); MuJoCo takes the larger of the two unless their ``priority``
  differs, then the higher-priority geom's (its friction, solref and solimp). Objects have
  priority 2, hand geoms 1, the table 0, so an object's friction (and contact law) is used
  against the hand (as in PyBullet) and against the table (PyBullet: object x table friction;
  the same when the table's is 1.0), the hand's (1.0) against the table (PyBullet: the
  table's), and between objects the larger friction and the mean of their solrefs.
  An object's geom has condim 6 (OBJECT_CONDIM; its priority makes it the contact's): sliding,
  torsional 0.001 m and rolling 0.0001 m friction, PyBullet's spinningFriction and
  rollingFriction of objects. With sliding friction only, the pinched sphere rotated about the
  pads' axis and rolled with the PD-compliant fingers: 6.5 mm of slip over the hold (limit 3);
  with torsional friction 0.05 mm. The hand's and the table's geoms stay at condim 3.
  Cones are elliptic (PyBullet's friction is a cone) and ``impratio = 10`` (IMPRATIO): MuJoCo's
  friction is a soft constraint that creeps under a steady tangential load, and at impratio 1
  (pyramidal cones) the lifted can crept 8.1 mm down the fingers over the hold (elliptic:
  1.1 mm; impratio 10: 0.10 mm, PyBullet 0.01 mm).
* **Collision bits**: hand geoms ``contype = 1, conaffinity = 2``; object and table geoms
  ``contype = 2, conaffinity = 3``. MuJoCo collides two geoms when ``contype1 & conaffinity2``
  or ``contype2 & conaffinity1``: the hand's geoms never collide with each other (PyBullet does
  not collide the links of one multibody), but with objects and the table; objects with each
  other and the table. The visual geoms (contype = conaffinity = 0) stay out. The palm of a
  fixed hand and the table are both welded to the world: MuJoCo never collides them (a driven
  palm is a free body: it collides with the table, as in PyBullet).
* **Table**: a static box (20 mm thick, top at ``table.height``) on its own body. **Objects**: a
  body with a free joint and one geom of the shape (box half-extents ``size / 2``; cylinder
  radius and half-height; sphere; mesh: the STL scaled), the object's mass on the geom (inertia
  from its shape). A **held object** is welded to the world (a weld equality, stiff like the
  couplings) until :meth:`MujocoWorld.release` switches it off (``eq_active``).
* **Tips** are bodies in the MJCF: the URDF's fixed tip links (``fusestatic`` off), named as in
  the hand (``fingers[i].tip_name``).

Measured (h = 1 ms; ``handpipe simulate``; MuJoCo 4.0.1 / PyBullet):

================  ======  ====  =====================  =========  =========  =====  ======  =====
experiment        engine  lift  final contact links    limit      overlap    force  passed  wall
================  ======  ====  =====================  =========  =========  =====  ======  =====
power_grasp       mujoco  61.1  l_l2 o_l1 o_l2 r_l2    0.014 deg  0.54 mm    34.3   yes     5.4 s
power_grasp       bullet  58.5  l_l2 o_l1 o_l2 r_l2    0.43 deg   0.27 mm    41.4   yes     9.2 s
pinch             mujoco  39.7  index_l4 thumb_l4      0.023 deg  0.042 mm   2.2    yes     1.1 s
pinch             bullet  40.2  index_l4 thumb_l4      0.054 deg  0.015 mm   3.6    yes     2.5 s
================  ======  ====  =====================  =========  =========  =====  ======  =====

(lift in mm; force: the largest contact force on the object over its weight.)

After ``mj_step``, MuJoCo's body poses are those of the step's start; the poses read here
(:meth:`MujocoWorld.tips`, :meth:`MujocoWorld.palm_pose`, :meth:`MujocoWorld.object_poses`) are
those of the new state (positions recomputed when asked; object poses from ``qpos``).
Contacts are those detected at the last step's start, as MuJoCo solved them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handpipe.compile.mjcf import STIFF_SOLIMP, stiff_solref
from handpipe.errors import SimulationError
from handpipe.simulate.experiment import ExperimentSpec
from handpipe.simulate.world import Contact, ContactSummary

#: The driven palm's free joint and its mocap target (a body welded to the palm).
PALM_FREE_JOINT, PALM_TARGET_BODY = "handpipe_palm_free", "handpipe_palm_target"
#: Stiffest contact [1/s^2] as a time constant in engine steps: k <= 1 / (n h)^2.
CONTACT_K_MAX_STEPS = 4.0
#: Impedance of every contact (dmin, dmax, width, midpoint, power).
CONTACT_SOLIMP = [0.9, 0.95, 0.001, 0.5, 2.0]
#: Table thickness [m] (as PyBullet's).
TABLE_THICKNESS = 0.02
#: Collision bits (see the module docstring).
HAND_CONTYPE, HAND_CONAFFINITY = 1, 2
SCENE_CONTYPE, SCENE_CONAFFINITY = 2, 3
#: Contact-parameter priorities: an object's win over the hand's and the table's, the hand's over the table's.
OBJECT_PRIORITY, HAND_PRIORITY, TABLE_PRIORITY = 2, 1, 0
#: Torsional and rolling friction of every geom (unused at condim 3; MuJoCo's defaults).
_FRICTION_TAIL = (0.005, 0.0001)
#: Contact dimensionality of an object's geom (it wins against the hand's and the table's): sliding,
#: torsional and rolling friction, as PyBullet's objects have.
OBJECT_CONDIM = 6
#: Friction-to-normal impedance ratio of the contacts (MuJoCo's ``impratio``).
IMPRATIO = 10.0
#: An object's torsional and rolling friction [m] (PyBullet's spinningFriction and rollingFriction of objects).
OBJECT_FRICTION_TAIL = (0.001, 0.0001)

_OTHER, _HAND, _OBJECT, _TABLE = 0, 1, 2, 3


#: MuJoCo's warnings that it has reset an unstable simulation (checked after every step).
_UNSTABLE = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")


def _route_warnings(mujoco) -> None:
    """MuJoCo's warnings to Python's ``warnings`` instead of its default handler, which prints
    them and appends them to ``MUJOCO_LOG.TXT`` in the working directory (a user's folder).
    The instability warning is also checked after every step (:meth:`MujocoWorld.step`)."""
    import warnings

    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(lambda msg: warnings.warn(f"MuJoCo: {msg}", RuntimeWarning, stacklevel=2))


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q


def _xyzw(q: np.ndarray) -> tuple[float, float, float, float]:
    return (float(q[1]), float(q[2]), float(q[3]), float(q[0]))


class MujocoWorld:
    """MuJoCo model, data and index maps for one run (a :class:`handpipe.simulate.world.World`)."""

    def __init__(self, exp: ExperimentSpec, mjcf: Path):
        import mujoco

        self._mj = mujoco
        _route_warnings(mujoco)
        self._unstable = [int(getattr(mujoco.mjtWarning, n)) for n in _UNSTABLE]
        self.exp = exp
        hand = exp.hand
        h = exp.dt / exp.substeps
        self.floating = exp.base is not None
        try:
            spec = mujoco.MjSpec.from_file(str(mjcf))
        except ValueError as e:
            raise SimulationError(f"MuJoCo cannot load {mjcf}: {e}") from e
        bodies = {b.name: b for b in spec.bodies}
        joints = {j.name: j for j in spec.joints}
        missing = [n for n in (hand.palm_link, *hand.link_names) if n not in bodies]
        missing += [n for n in hand.joint_names if n not in joints]
        if missing:
            raise SimulationError(f"{mjcf} lacks {', '.join(sorted(set(missing)))} of hand {hand.name!r}")

        spec.option.timestep = h
        spec.option.gravity = [float(g) for g in exp.gravity]
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
        spec.option.iterations = int(exp.solver_iterations)
        # Friction: elliptic cones (PyBullet's friction is a cone too) and friction rows IMPRATIO times
        # harder than the normal rows (at 1, a held can crept 8 mm in 1.2 s and a pinched ball drifted).
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = IMPRATIO

        # handpipe applies every passive force itself.
        for j in spec.joints:
            j.stiffness = [0.0, 0.0, 0.0]
            j.damping = [0.0, 0.0, 0.0]
            j.armature = 0.0
            j.frictionloss = 0.0
        for t in spec.tendons:
            t.stiffness = [0.0, 0.0, 0.0]
            t.damping = [0.0, 0.0, 0.0]
            t.armature = 0.0
            t.frictionloss = 0.0
            t.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        for a in list(spec.actuators):
            spec.delete(a)

        # The export's stiff couplings (handpipe.compile.mjcf), and stiff limits, at this run's
        # engine step; the joints' damping is handpipe's here (MuJoCo's is 0 in this spec).
        stiff_ref = stiff_solref(h)
        for j in spec.joints:
            j.solref_limit = stiff_ref
            j.solimp_limit = list(STIFF_SOLIMP)
        for eq in spec.equalities:
            eq.solref = stiff_ref
            eq.solimp = list(STIFF_SOLIMP)

        # The hand's root at world_T_hand; a mocap body when the base is driven.
        palm = bodies[hand.palm_link]
        if palm.parent is not None and palm.parent.name != spec.worldbody.name:
            raise SimulationError(f"the palm {hand.palm_link!r} is not the root body of {mjcf}")
        T = np.asarray(exp.world_T_hand, dtype=float)
        palm.pos = T[:3, 3].tolist()
        palm.quat = _quat_wxyz(T[:3, :3]).tolist()
        if self.floating:
            # A floating palm held by a stiff weld to a mocap target (PyBullet: a floating base held by
            # a fixed constraint): the palm, and the fingers on it, have the base's real velocity.
            palm.add_freejoint(name=PALM_FREE_JOINT)
            spec.worldbody.add_body(name=PALM_TARGET_BODY, mocap=True, pos=palm.pos, quat=palm.quat)
            weld = spec.add_equality(
                name=PALM_TARGET_BODY, type=mujoco.mjtEq.mjEQ_WELD, name1=hand.palm_link, name2=PALM_TARGET_BODY,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
            )
            data = np.zeros(len(weld.data))
            data[10] = 1.0  # anchor at the target's origin (the palm frame's); relpose from the start
            weld.data = data
            weld.solref = stiff_ref
            weld.solimp = list(STIFF_SOLIMP)

        kc, dc = float(exp.contact_stiffness), float(exp.contact_damping)

        k_max = CONTACT_K_MAX_STEPS ** -2 / (h * h)

        def soft(mass: float) -> list[float]:
            # MuJoCo's direct form is per unit mass (an acceleration law): divide by the body's mass,
            # and keep the contact's period above CONTACT_K_MAX_STEPS engine steps.
            k = min(kc / mass, k_max)
            b = min(dc / mass, 2.0 * np.sqrt(k))  # at most critical damping: h b <= 0.5 at the cap
            return [-k, -b]

        hand_links = set(hand.link_names) | {hand.palm_link}
        for name in hand_links:
            body = bodies[name]
            mass = body.mass if body.mass > 0 else 1.0
            for g in body.geoms:
                if g.contype == 0 and g.conaffinity == 0:
                    continue  # visual
                g.contype, g.conaffinity = HAND_CONTYPE, HAND_CONAFFINITY
                g.solref = soft(mass)
                g.solimp = CONTACT_SOLIMP
                g.friction = [1.0, *_FRICTION_TAIL]
                g.priority = HAND_PRIORITY

        if exp.table is not None:
            tb = exp.table
            body = spec.worldbody.add_body(name="table", pos=[tb.xy[0], tb.xy[1], tb.height - TABLE_THICKNESS / 2])
            body.add_geom(
                name="table", type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[tb.size[0] / 2, tb.size[1] / 2, TABLE_THICKNESS / 2],
                contype=SCENE_CONTYPE, conaffinity=SCENE_CONAFFINITY, solref=soft(1.0), solimp=CONTACT_SOLIMP,
                friction=[float(tb.friction), *_FRICTION_TAIL], priority=TABLE_PRIORITY,
            )
        holds = []
        for o in exp.objects:
            if o.name in bodies or o.name == "table":
                raise SimulationError(f"object name {o.name!r} is taken by a body of the hand or the table")
            P = np.asarray(o.pose, dtype=float)
            body = spec.worldbody.add_body(name=o.name, pos=P[:3, 3].tolist(), quat=_quat_wxyz(P[:3, :3]).tolist())
            body.add_freejoint(name=f"{o.name}_free")
            g = body.add_geom(
                name=o.name, contype=SCENE_CONTYPE, conaffinity=SCENE_CONAFFINITY, solref=soft(float(o.mass)), solimp=CONTACT_SOLIMP,
                friction=[float(o.friction), *OBJECT_FRICTION_TAIL], priority=OBJECT_PRIORITY, mass=float(o.mass),
                condim=OBJECT_CONDIM,
            )
            if o.shape == "box":
                g.type = mujoco.mjtGeom.mjGEOM_BOX
                g.size = (np.asarray(o.size, dtype=float) / 2).tolist()
            elif o.shape == "sphere":
                g.type = mujoco.mjtGeom.mjGEOM_SPHERE
                g.size = [o.dimension("radius"), 0.0, 0.0]
            elif o.shape == "cylinder":
                g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
                g.size = [o.dimension("radius"), o.dimension("height") / 2, 0.0]
            else:
                mesh = spec.add_mesh(name=f"{o.name}_mesh", file=str(Path(o.mesh_file()).resolve()), scale=[float(o.scale)] * 3)
                g.type = mujoco.mjtGeom.mjGEOM_MESH
                g.meshname = mesh.name
            if o.held_until is not None:
                eq = spec.add_equality(
                    name=f"{o.name}_hold", type=mujoco.mjtEq.mjEQ_WELD, name1=o.name, objtype=mujoco.mjtObj.mjOBJ_BODY,
                )
                data = np.zeros(len(eq.data))
                # The weld point at the object's origin (in body2's frame: the world's): elsewhere
                # the soft rotation rows of a light object would let its translation sag.
                data[:3] = P[:3, 3]
                data[10] = 1.0  # torquescale; a zero relpose quaternion: welded where it starts
                eq.data = data
                eq.solref = stiff_ref
                eq.solimp = list(STIFF_SOLIMP)
                holds.append((float(o.held_until), eq.name))

        try:
            m = spec.compile()
        except ValueError as e:
            raise SimulationError(f"MuJoCo refuses the model of {mjcf}: {e}") from e
        self.spec, self.m = spec, m
        self.d = mujoco.MjData(m)
        d = self.d

        def jid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        def bid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)

        jids = np.array([jid(n) for n in hand.joint_names])
        self._qadr = m.jnt_qposadr[jids].copy()
        self._dadr = m.jnt_dofadr[jids].copy()
        self._palm = bid(hand.palm_link)
        self._mocap = int(m.body_mocapid[bid(PALM_TARGET_BODY)]) if self.floating else -1
        self._tips = np.array([bid(f.tip_name) for f in hand.fingers])
        self._palm_pos = T[:3, 3].copy()
        self._palm_quat = _quat_wxyz(T[:3, :3])
        self.object_names = [o.name for o in exp.objects]
        self._obj_qadr = np.array([m.jnt_qposadr[jid(f"{n}_free")] for n in self.object_names], dtype=int)
        self._holds = [(t, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, n)) for t, n in sorted(holds)]

        # Per geom: what it belongs to (hand / object / table), the object index and a body name.
        kind = np.zeros(m.ngeom, dtype=int)
        obj_of = np.full(m.ngeom, -1, dtype=int)
        hand_ids = {bid(n) for n in hand_links}
        obj_ids = {bid(n): i for i, n in enumerate(self.object_names)}
        table_id = bid("table") if exp.table is not None else -2
        names = []
        for gi in range(m.ngeom):
            b = int(m.geom_bodyid[gi])
            names.append(m.body(b).name)
            if b in hand_ids:
                kind[gi] = _HAND
            elif b in obj_ids:
                kind[gi], obj_of[gi] = _OBJECT, obj_ids[b]
            elif b == table_id:
                kind[gi] = _TABLE
        self._kind, self._obj_of, self._geom_body_name = kind, obj_of, names
        self._f6 = np.zeros(6)
        self._stale = True  # body poses in d lag the state after mj_step
        mujoco.mj_forward(m, d)
        self._stale = False

    # -- state -----------------------------------------------------------------------------

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.d.qpos[self._qadr].copy(), self.d.qvel[self._dadr].copy()

    def reset(self, q: np.ndarray) -> None:
        d = self.d
        d.qpos[self._qadr] = np.asarray(q, dtype=float)
        d.qvel[self._dadr] = 0.0
        self._mj.mj_forward(self.m, d)
        self._stale = False

    def release(self, t: float) -> None:
        while self._holds and self._holds[0][0] <= t:
            self.d.eq_active[self._holds.pop(0)[1]] = 0

    def move_base(self, xyz: np.ndarray) -> None:
        if self._mocap >= 0:
            self.d.mocap_pos[self._mocap] = np.asarray(xyz, dtype=float)

    def apply(self, tau: np.ndarray) -> None:
        self.d.qfrc_applied[self._dadr] = tau

    def step(self) -> None:
        mj, d = self._mj, self.d
        before = [int(d.warning[w].number) for w in self._unstable]
        mj.mj_step(self.m, d, self.exp.substeps)
        self._stale = True
        for w, name, n in zip(self._unstable, _UNSTABLE, before):
            if int(d.warning[w].number) != n:
                # MuJoCo resets the state and goes on after a non-finite position, velocity or
                # acceleration: a run that continued from there would look complete and be wrong.
                raise SimulationError(
                    f"MuJoCo became unstable at t = {d.time:.4f} s ({name}, DOF "
                    f"{int(d.warning[w].lastinfo)}): the run is not a result; try a smaller physics.dt or more "
                    "physics.substeps"
                )

    def _poses(self) -> None:
        if self._stale:
            self._mj.mj_kinematics(self.m, self.d)
            self._stale = False

    # -- contacts --------------------------------------------------------------------------

    def _contacts(self):
        """Geom pairs (ncon, 2), distances and normal forces of the current contacts."""
        m, d = self.m, self.d
        n = d.ncon
        con = d.contact
        geoms = np.asarray(con.geom[:n], dtype=int).reshape(n, 2)
        dist = np.asarray(con.dist[:n], dtype=float)
        force = np.empty(n)
        f6 = self._f6
        for i in range(n):
            self._mj.mj_contactForce(m, d, i, f6)
            force[i] = f6[0]
        return geoms, dist, force

    def contact_summary(self) -> ContactSummary:
        geoms, dist, force = self._contacts()
        kinds = self._kind[geoms]
        on_hand = kinds == _HAND
        n_hand = on_hand.sum(axis=1) if len(geoms) else np.zeros(0, dtype=int)
        hand_force = float(force[n_hand == 1].sum())
        obj_forces = np.zeros(len(self.object_names))
        if len(geoms):
            for col in (0, 1):
                o = self._obj_of[geoms[:, col]]
                sel = o >= 0
                np.add.at(obj_forces, o[sel], force[sel])
            # A contact of an object with itself cannot happen; one between two objects counts for both.
        depth, pair = 0.0, None
        if len(dist):
            i = int(np.argmin(dist))
            if dist[i] < 0:
                depth = float(-dist[i])
                pair = (self._name(geoms[i, 0]), self._name(geoms[i, 1]))
        return ContactSummary(
            hand_force=hand_force, object_forces=obj_forces, depth=depth, pair=pair,
            hand_touching=bool(on_hand.any()),
        )

    def _name(self, g: int) -> str:
        k = self._kind[g]
        if k == _TABLE:
            return "table"
        if k == _OBJECT:
            return self.object_names[self._obj_of[g]]
        return self._geom_body_name[g]

    def _hand_object(self) -> list[tuple[int, int, np.ndarray, np.ndarray, float]]:
        """Hand-object contacts: (hand geom, object index, point on the object, normal into it, force)."""
        geoms, dist, force = self._contacts()
        out: list[tuple[int, int, np.ndarray, np.ndarray, float]] = []
        if not len(geoms):
            return out
        kinds = self._kind[geoms]
        con = self.d.contact
        for i in np.nonzero(((kinds[:, 0] == _HAND) & (kinds[:, 1] == _OBJECT)) | ((kinds[:, 1] == _HAND) & (kinds[:, 0] == _OBJECT)))[0]:
            g1, g2 = geoms[i]
            normal = np.array(con.frame[i][:3], dtype=float)  # from geom1 to geom2
            if kinds[i, 0] == _HAND:
                hg, og = g1, g2
            else:
                hg, og, normal = g2, g1, -normal
            point = np.array(con.pos[i], dtype=float) + 0.5 * dist[i] * normal  # the object's surface
            out.append((hg, int(self._obj_of[og]), point, normal, float(force[i])))
        return out

    def link_contacts(self) -> dict[str, tuple[float, np.ndarray]]:
        acc: dict[str, list] = {}
        for hg, _, point, _, f in self._hand_object():
            if f <= 0:
                continue
            a = acc.setdefault(self._geom_body_name[hg], [0.0, np.zeros(3)])
            a[0] += f
            a[1] += f * point
        return {link: (fs, v / fs) for link, (fs, v) in acc.items()}

    def final_contacts(self) -> tuple[Contact, ...]:
        return tuple(
            Contact(self._geom_body_name[hg], self.object_names[o], point, normal, f)
            for hg, o, point, normal, f in self._hand_object()
            if f > 0
        )

    # -- poses -----------------------------------------------------------------------------

    def object_poses(self) -> dict[str, tuple[float, ...]]:
        qpos = self.d.qpos
        out: dict[str, tuple[float, ...]] = {}
        for name, a in zip(self.object_names, self._obj_qadr):
            out[name] = (float(qpos[a]), float(qpos[a + 1]), float(qpos[a + 2]), *_xyzw(qpos[a + 3 : a + 7]))
        return out

    def palm_pose(self) -> tuple[float, ...]:
        if self._mocap >= 0:
            self._poses()
            pos, quat = self.d.xpos[self._palm], self.d.xquat[self._palm]
        else:
            pos, quat = self._palm_pos, self._palm_quat
        return (float(pos[0]), float(pos[1]), float(pos[2]), *_xyzw(quat))

    def tips(self) -> np.ndarray:
        self._poses()
        return self.d.xpos[self._tips].copy()

    def close(self) -> None:
        self.d = None
        self.m = None
        self.spec = None


__all__ = ["MujocoWorld"]
