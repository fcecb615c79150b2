"""HandSpec + its URDF -> MJCF text with MuJoCo's native tendons, via ``mujoco.MjSpec``.

The URDF (which carries a ``<mujoco><compiler .../></mujoco>`` block) is
loaded into an :class:`mujoco.MjSpec`; the spec then gets what a URDF cannot
say, and ``MjSpec.to_xml`` writes it out:

* joints: springs (``stiffness`` [N m/rad], ``springref`` = the rest angle
  [rad]) and ``damping`` [N m s/rad] from the hand's tendon set (a coupled
  follower's damping on its leader, :func:`exported_damping`); limits come
  from the URDF and are marked ``limited="true"``, stiff like the couplings.
* couplings: one joint equality ``<follower>_coupling`` per coupling,
  ``joint1`` = follower, ``joint2`` = leader, ``polycoef = offset ratio 0 0 0``
  (``q_follower = offset + ratio q_leader``; every joint has ``ref = 0``),
  stiff (:func:`stiff_solref` of the file's time step, :data:`STIFF_SOLIMP`).
  MuJoCo's URDF importer turns ``<mimic>`` into unnamed equalities of its
  own; those are replaced.
* via-point ("path") tendons: a site ``<tendon>_p<k>`` (k = 1, 2, ...) per via
  point on its link's body, and a spatial tendon through them. MuJoCo's
  spatial length is the polyline length, as in handpipe.
* pulley tendons: a fixed tendon with ``wrap_joint(joint, -R_j)`` for every
  joint it crosses. MuJoCo's fixed-tendon length is ``sum_j coef_j q_j``, with
  no constant term, so **its length is handpipe's l(q) minus the tendon's
  free_length**: ``ten_length = l(q) - free_length``. Every length-valued
  attribute of a fixed tendon (``springlength``, ``range``) is shifted by
  ``-free_length`` the same way. Moment arms are unaffected:
  MuJoCo's ``ten_J = dl/dq = -R``.
* elastic tendons: ``stiffness`` k and a spring dead band
  ``springlength = (floor, slack_length)``: no force while the tendon is
  shorter than its slack length (``rest_length - pretension / k``, the rest
  length when there is no pretension), ``k (l - slack_length)`` beyond it,
  which is handpipe's pull-only law ``max(0, pretension + k (l - rest_length))``
  at zero pull-in. ``floor`` is a length no posture reaches (0, or less for a
  pulley tendon that could reach a negative length within the joint limits).
* inextensible tendons: no spring (the same dead band, stiffness 0); a length
  limit ``range = (floor, rest_length)``, the longest length an inextensible
  tendon allows at zero pull-in (as in :mod:`handpipe.model.statics`).
* tension limits (min, max) [N]: ``actfrcrange = (-max, 0)``, which clamps
  the force of actuators that a later stage puts on the tendon (a MuJoCo
  tendon force is positive when it lengthens the tendon, a tension pulls).
  The lowest tension is not a clamp: MuJoCo requires a force range that holds
  0 (an idle actuator), and handpipe's dynamics do not enforce it either
  (:func:`handpipe.model.tendons.tension`); it bounds the tensions that statics
  may choose.
* tendon damping [N s/m] goes into ``damping``.
* wrap surfaces: a geom ``<tendon>_w<k>`` (cylinder or sphere, the wrap's
  radius, at its pose on its link's body; no contacts, no mass, group 3) after
  the site it follows, and its side point as a site ``<tendon>_w<k>_side``:
  MuJoCo's wrapping is handpipe's (:mod:`handpipe.model.wrapping`), so lengths and
  moment arms agree.
* tendon friction (capstan along the route, Dahl's stick band) has no MuJoCo
  equivalent: MuJoCo's tendon ``frictionloss`` is a dry friction force [N]
  independent of the tension. The export writes the closest constant: the
  friction force at the tendon's nominal tension (its upper tension limit, or
  its motor's force limit if lower) over the route at the reference posture,
  ``T_nom (1 - exp(-Theta_ref))``. What is lost: the loss growing with the
  tension, the posture dependence of the wrap angles, the direction of the
  loss along the route (insertion vs motor tension). handpipe's own MuJoCo
  engine does not use it (it applies handpipe's law and zeroes frictionloss).

What MuJoCo does differently from :func:`handpipe.model.tendons.tension`: its
tendon damping acts in both directions and outside the dead band too, and the
passive spring force is not clipped at the upper tension limit.

MuJoCo's XML writer prints 6 significant digits by default (``quat="0.707107"``,
an error near 1e-7 m over a finger); the writing here switches it to exact,
shortest round-trip numbers through the writer's precision switch, and checks
that the text compiles back to the same model before returning it.
"""

from __future__ import annotations

import ctypes
import glob
import os
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator, Mapping, Union

import numpy as np

from handpipe.errors import BuildError

if TYPE_CHECKING:
    import mujoco

    from handpipe.model.resolve import HandSpec
    from handpipe.model.resolve_tendons import TendonSpec

#: How MuJoCo's XML writer is told to print exact numbers (0 = the shortest text that reads back the same).
EXACT_PRECISION = 0

#: Largest difference [m, rad, ...] between the model compiled from the spec and from its written text.
ROUND_TRIP_TOL = 1e-12

#: Couplings (and the MuJoCo engine's limits and welds) are stiff constraints: a time constant
#: of this many time steps (MuJoCo's smallest is 2) and this impedance (dmin, dmax, width,
#: midpoint, power).
STIFF_SOLREF_STEPS = 2.0
STIFF_SOLIMP = (0.999, 0.9999, 0.001, 0.5, 2.0)


def stiff_solref(timestep: float) -> list[float]:
    """solref [s, 1] of a stiff constraint at ``timestep`` [s]."""
    return [STIFF_SOLREF_STEPS * timestep, 1.0]


def exported_damping(hand: "HandSpec") -> np.ndarray:
    """Joint damping [N m s/rad] as exported: a coupled follower's on its leader, times ratio^2.

    While ``q_f = ratio q_l + offset`` holds, the follower's damping dissipates
    ``c_f ratio^2 dq_l^2``: the same on the leader. MuJoCo integrates joint damping implicitly
    after its constraint solve, so on the follower itself it undid most of each coupling
    correction (paper hand f3_j5: inertia 6e-7 kg m^2 against h c = 4e-6): the coupling drifted
    7.7 deg under gravity with MuJoCo's default constraint softness and 19.6 deg with a stiff one;
    moved, and stiff, 0.15 deg.
    """
    c = np.array(hand.tendon_set.joint_damping, dtype=float)
    for cpl in hand.tendon_set.couplings:
        c[cpl.leader] += cpl.ratio**2 * c[cpl.follower]
        c[cpl.follower] = 0.0
    return c

MeshSource = Union[str, Path, Mapping[str, bytes]]


def site_name(tendon: str, k: int) -> str:
    """Name of the site of via point ``k`` (0-based index into ``TendonSpec.path``) of ``tendon``."""
    return f"{tendon}_p{k + 1}"


def coupling_name(follower: str) -> str:
    """Name of the joint equality that makes ``follower`` follow its leader."""
    return f"{follower}_coupling"


def length_offset(t: "TendonSpec") -> float:
    """MuJoCo's tendon length minus handpipe's [m]: ``-free_length`` for a pulley tendon, 0 for a path tendon."""
    return -t.free_length if t.kind == "pulley" else 0.0


def _floor(hand: "HandSpec", t: "TendonSpec") -> float:
    """A handpipe length [m] at or below any the tendon reaches within the joint limits."""
    if t.kind != "pulley":
        return 0.0
    R = np.asarray(t.moment_arms, dtype=float)
    lim = hand.joint_limits
    shortest = t.free_length - float(np.maximum(R * lim[:, 0], R * lim[:, 1]).sum())
    return min(0.0, shortest - 1e-3 * max(abs(shortest), t.free_length, 1e-3))


def _load_urdf(urdf: Union[str, Path]) -> str:
    if isinstance(urdf, Path) or not str(urdf).lstrip().startswith("<"):
        return Path(urdf).read_text()
    return str(urdf)


def _assets(mesh_dir: MeshSource) -> dict[str, bytes]:
    """Mesh bytes by file name: MuJoCo looks assets up by their base name (``strippath``)."""
    if isinstance(mesh_dir, Mapping):
        items = {Path(rel).name: bytes(data) for rel, data in mesh_dir.items()}
    else:
        folder = Path(mesh_dir)
        if not folder.is_dir():
            raise BuildError(f"mesh folder {folder} does not exist")
        items = {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}
    return dict(sorted(items.items()))


def _precision_switch() -> tuple[Callable[[], int], Callable[[int], None]] | None:
    """MuJoCo's (get, set) of the XML writer's number precision (thread-local int), if the library exports them."""
    import mujoco

    for path in sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*"))):
        try:
            lib = ctypes.CDLL(path)
            get, put = lib._mjPRIVATE__get_xml_precision, lib._mjPRIVATE__set_xml_precision
        except (OSError, AttributeError):
            continue
        get.restype, get.argtypes = ctypes.c_int, []
        put.restype, put.argtypes = None, [ctypes.c_int]
        if 0 <= get() <= 32:  # an int precision (older MuJoCo took a printf format string)
            return get, put
    return None


@contextmanager
def exact_xml_numbers() -> Iterator[bool]:
    """Within the block, ``MjSpec.to_xml`` on this thread prints numbers exactly; yields whether it could."""
    switch = _precision_switch()
    if switch is None:
        yield False
        return
    get, put = switch
    before = get()
    put(EXACT_PRECISION)
    try:
        yield True
    finally:
        put(before)


def mjcf_spec(
    hand: "HandSpec", urdf_path_or_text: Union[str, Path], mesh_dir: MeshSource,
    friction_exponents: Mapping[str, float] | None = None,
) -> "mujoco.MjSpec":
    """The hand's URDF as an MjSpec with sites, tendons, joint springs and couplings added.

    Args:
        hand: the resolved hand the URDF was made from.
        urdf_path_or_text: the URDF file, or its text.
        mesh_dir: the folder of the URDF's meshes, or their bytes by (relative) file name.
        friction_exponents: per tendon with friction, its route's capstan exponent
            ``sum mu theta`` at the reference posture (for ``frictionloss``, see the module doc).

    Raises:
        BuildError: MuJoCo refuses the URDF or the edited model, or the URDF does
            not have the hand's bodies and joints.
    """
    import mujoco

    try:
        spec = mujoco.MjSpec.from_string(_load_urdf(urdf_path_or_text), assets=_assets(mesh_dir))
    except ValueError as e:
        raise BuildError(f"MuJoCo cannot load the URDF of hand {hand.name!r}: {e}") from e
    bodies = {b.name: b for b in spec.bodies}
    missing = [n for n in hand.link_names if n not in bodies]
    joints = {j.name: j for j in spec.joints}
    missing += [n for n in hand.joint_names if n not in joints]
    if missing:
        raise BuildError(f"the URDF of hand {hand.name!r} lacks {', '.join(missing)}")
    ts = hand.tendon_set

    damping = exported_damping(hand)
    for i, name in enumerate(hand.joint_names):
        j = joints[name]
        if j.ref != 0.0:
            raise BuildError(f"joint {name!r} has ref {j.ref} in MuJoCo; couplings and springs assume 0")
        j.stiffness = [float(ts.joint_stiffness[i]), 0.0, 0.0]
        j.springref = float(ts.joint_rest[i])
        j.damping = [float(damping[i]), 0.0, 0.0]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.solref_limit = stiff_solref(spec.option.timestep)  # a stop, not a 20 ms spring
        j.solimp_limit = list(STIFF_SOLIMP)

    # The palm is welded to the world, so MuJoCo's parent-child filter does not spare the first
    # phalanges, which overlap it at rest: exclude palm contacts up to the first link with length.
    if hand.imported is not None:
        # An imported hand: its own excludes, and the palm against each finger's first link.
        pairs = [(a, b) for a, b in hand.imported.model.excludes if a in bodies and b in bodies]
        pairs += [(hand.palm_link, f.link_names[0]) for f in hand.fingers if (hand.palm_link, f.link_names[0]) not in pairs]
        for a, b in pairs:
            spec.add_exclude(bodyname1=a, bodyname2=b)
    for f in hand.dh_fingers:
        for k, link in enumerate(f.link_names):
            spec.add_exclude(bodyname1=hand.palm_link, bodyname2=link)
            if f.phalanx_types[k] != "base":
                break
    for eq in list(spec.equalities):  # the importer's own <mimic> equalities, unnamed
        spec.delete(eq)
    for c in ts.couplings:
        follower, leader = hand.joint_names[c.follower], hand.joint_names[c.leader]
        eq = spec.add_equality(
            name=coupling_name(follower), type=mujoco.mjtEq.mjEQ_JOINT, name1=follower, name2=leader,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
        )
        data = np.array(eq.data, dtype=float)  # keep MuJoCo's defaults beyond the polynomial
        data[:5] = [c.offset, c.ratio, 0.0, 0.0, 0.0]  # polycoef: q1 = a0 + a1 q2 + ...
        eq.data = data
        eq.solref = stiff_solref(spec.option.timestep)
        eq.solimp = list(STIFF_SOLIMP)

    for t in hand.tendons:
        shift, floor = length_offset(t), _floor(hand, t)
        tendon = spec.add_tendon(name=t.name)
        if t.kind == "path":
            around = {w.after: (i, w) for i, w in enumerate(t.wraps)}
            for k, (link, xyz) in enumerate(t.path):
                bodies[link].add_site(name=site_name(t.name, k), pos=[float(x) for x in xyz])
                tendon.wrap_site(site_name(t.name, k))
                if k in around:
                    _add_wrap(spec, bodies, tendon, t.name, *around[k])
        else:
            for j, r in zip(hand.joint_names, np.asarray(t.moment_arms, dtype=float)):
                if r != 0.0:
                    tendon.wrap_joint(j, -float(r))
        slack = t.slack_length  # the rest length for an inextensible tendon
        # The dead band also for an inextensible tendon: a stiffness given later then pulls only.
        # A push-pull spring element: MuJoCo's own bilateral spring (no dead band).
        tendon.springlength = [slack + shift if t.pushes else min(floor, slack) + shift, slack + shift]
        if t.stiffness is not None:
            tendon.stiffness = [float(t.stiffness), 0.0, 0.0]
        else:
            tendon.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            tendon.range = [floor + shift, t.rest_length + shift]
        tendon.damping = [float(t.damping), 0.0, 0.0]
        hi = t.tension_limits[1]
        if np.isfinite(hi):
            tendon.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
            tendon.actfrcrange = [-float(hi), 0.0]
        if friction_exponents and t.name in friction_exponents:
            tendon.frictionloss = friction_force(hand, t, friction_exponents[t.name])
    try:
        spec.compile()
    except ValueError as e:
        raise BuildError(f"MuJoCo refuses the model of hand {hand.name!r}: {e}") from e
    return spec


def wrap_name(tendon: str, k: int) -> str:
    """Name of the geom of wrap surface ``k`` (0-based index into ``TendonSpec.wraps``) of ``tendon``."""
    return f"{tendon}_w{k + 1}"


def _add_wrap(spec, bodies, tendon, name: str, k: int, w) -> None:
    """A wrap geom (and its side site) on the wrap's link, and the tendon's wrap through it."""
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(w.pose[:3, :3]).reshape(-1))
    body = bodies[w.link]
    gname = wrap_name(name, k)
    size = [w.radius, w.radius, 0.0] if w.kind == "cylinder" else [w.radius, 0.0, 0.0]
    body.add_geom(
        name=gname, type=mujoco.mjtGeom.mjGEOM_CYLINDER if w.kind == "cylinder" else mujoco.mjtGeom.mjGEOM_SPHERE,
        size=size, pos=[float(x) for x in w.pose[:3, 3]], quat=quat.tolist(), contype=0, conaffinity=0,
        group=3, mass=0.0, rgba=[0.8, 0.6, 0.2, 0.4],
    )
    side = ""
    if w.side is not None:
        side = f"{gname}_side"
        body.add_site(name=side, pos=(w.pose[:3, :3] @ w.side + w.pose[:3, 3]).tolist())
    tendon.wrap_geom(gname, side)


def route_exponents(hand: "HandSpec", urdf_text: str) -> dict[str, float]:
    """Per tendon with friction, its route's capstan exponent ``sum mu theta`` at the reference posture."""
    from handpipe.model.kinematics import PinocchioHand
    from handpipe.model.tendons import TendonKinematics

    kin = TendonKinematics(hand, PinocchioHand.from_urdf_text(urdf_text, hand.joint_names, hand.link_names))
    _, _, fr = kin.friction(hand.tendon_set.reference, np.ones(len(hand.tendons)))
    return {t.name: float(e) for t, e in zip(hand.tendons, fr.exponent) if t.has_friction}


def friction_force(hand: "HandSpec", t: "TendonSpec", exponent: float) -> float:
    """MuJoCo ``frictionloss`` [N] closest to a tendon's capstan friction: the loss at its nominal
    tension (upper tension limit, or its motor's force limit if lower) over a route of capstan
    exponent ``exponent``: ``T_nom (1 - exp(-exponent))``."""
    nominal = t.tension_limits[1]
    act = hand.tendon_set.actuators.get(t.actuator)
    if act is not None and np.isfinite(act.max_force):
        nominal = min(nominal, act.max_force)
    from handpipe.model.tendon_friction import capstan

    return float(nominal * (1.0 - capstan(1.0, exponent)))


def _same_model(a: "mujoco.MjModel", b: "mujoco.MjModel") -> list[str]:
    """Fields in which two compiled models differ by more than ROUND_TRIP_TOL."""
    fields = (
        "body_pos", "body_quat", "body_mass", "body_inertia", "body_ipos", "body_iquat",
        "jnt_range", "jnt_stiffness", "qpos_spring", "dof_damping", "site_pos", "site_bodyid",
        "tendon_stiffness", "tendon_lengthspring", "tendon_damping", "tendon_range", "tendon_actfrcrange",
        "tendon_frictionloss", "geom_size",
        "wrap_type", "wrap_objid", "wrap_prm", "eq_data", "eq_obj1id", "eq_obj2id", "geom_pos", "geom_quat",
    )
    bad = []
    for f in fields:
        x, y = np.asarray(getattr(a, f), dtype=float), np.asarray(getattr(b, f), dtype=float)
        if x.shape != y.shape or (x.size and np.abs(x - y).max() > ROUND_TRIP_TOL):
            bad.append(f)
    return bad


def mjcf_text(
    hand: "HandSpec", urdf_path_or_text: Union[str, Path], mesh_dir: MeshSource,
    friction_exponents: Mapping[str, float] | None = None,
) -> str:
    """MJCF text of ``hand`` (see the module doc); mesh paths relative to a ``meshdir`` next to the file.

    The text is deterministic: the same URDF and hand give the same characters.

    Raises:
        BuildError: as :func:`mjcf_spec`, or the written text does not compile
            back to the same model (e.g. MuJoCo's XML writer could not be made exact).
    """
    import mujoco

    assets = _assets(mesh_dir)
    if friction_exponents is None and any(t.has_friction for t in hand.tendons):
        friction_exponents = route_exponents(hand, _load_urdf(urdf_path_or_text))
    spec = mjcf_spec(hand, urdf_path_or_text, assets, friction_exponents)
    spec.comment = (
        f" hand {hand.name}, written by handpipe from hand.urdf. Fixed (pulley) tendons: "
        "ten_length = l(q) - free_length (MuJoCo's fixed tendons have no constant term). "
    )
    if friction_exponents:
        spec.comment += (
            "Tendon friction: handpipe's capstan law along the route (the loss grows with the tension and the "
            "wrap angles at each posture, and reverses with the sliding direction) has no MuJoCo equivalent; "
            "frictionloss here is the friction force at the nominal tension over the route at the reference "
            "posture, T_nom (1 - exp(-sum mu theta)). "
        )
    with exact_xml_numbers():
        text = spec.to_xml()
    try:
        again = mujoco.MjModel.from_xml_string(text, assets)
    except ValueError as e:
        raise BuildError(f"the MJCF written for hand {hand.name!r} does not load: {e}") from e
    bad = _same_model(spec.compile(), again)
    if bad:
        raise BuildError(
            f"the MJCF written for hand {hand.name!r} does not reproduce the model ({', '.join(bad)} differ); "
            f"MuJoCo {mujoco.__version__}'s XML writer may lack the exact-number switch"
        )
    return text if text.endswith("\n") else text + "\n"
