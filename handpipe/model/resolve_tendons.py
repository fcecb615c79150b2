"""Tendons, actuators, joint springs and couplings: config -> SI specs.

Called by :func:`handpipe.model.resolve.resolve_hand` once the fingers and
postures are resolved, so that every joint, link and posture name can be
checked and listed when it is wrong.
"""

from __future__ import annotations

import functools

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Mapping, Optional, Protocol, Sequence

import numpy as np

from handpipe.config.hand import HandConfig

if TYPE_CHECKING:
    from handpipe.model.conventions import LinkAxes
    from handpipe.model.resolve import FingerSpec

Loc = tuple[str | int, ...]
AddIssue = Callable[[Loc, str], None]

#: Length of a pulley tendon at q = 0 when the config gives none [m]; only differences matter.
DEFAULT_FREE_LENGTH_M = 0.1
#: Dahl's presliding displacement when a tendon gives none [m].
DEFAULT_PRESLIDING_M = 2e-4


@dataclass(frozen=True)
class TendonSpec:
    """A resolved tendon, SI.

    Attributes:
        kind: "pulley" (constant moment arms) or "path" (via points).
        moment_arms: pulley tendons: signed constant moment arm per hand joint
            (n,) [m], positive where pulling flexes; None for path tendons.
        free_length: pulley tendons: length at q = 0 [m].
        path: path tendons: (link, xyz in the link frame [m]) from origin to insertion.
        stiffness: axial stiffness [N/m]; None = inextensible.
        rest_length: unstretched length at zero pull-in [m].
        pretension: tension at the rest length [N].
        tension_limits: (min, max) [N].
        point_friction: path tendons: friction coefficient at each via point of ``path``.
        wraps: path tendons: the wrap surfaces between via points.
        pulley_order, pulley_friction, pulley_wrap: pulley tendons: the joints of its pulleys
            from the motor to the insertion, their friction coefficients and wrap angles at q = 0 [rad].
        sheath: the Bowden sheath between the motor and the route, or None.
        presliding: Dahl's presliding displacement of its friction [m].
        material_stiffness: the tendon's own stiffness [N/m] (``stiffness`` adds the sheath's compliance in series).
        pushes: a push-pull spring element: it pushes when shorter than its rest length.
    """

    name: str
    actuator: str
    gain: float
    kind: str
    moment_arms: Optional[np.ndarray]
    free_length: float
    path: tuple[tuple[str, np.ndarray], ...]
    stiffness: Optional[float]
    damping: float
    rest_length: float
    pretension: float
    tension_limits: tuple[float, float]
    point_friction: tuple[float, ...] = ()
    wraps: tuple["WrapSpec", ...] = ()
    pulley_order: tuple[int, ...] = ()
    pulley_friction: tuple[float, ...] = ()
    pulley_wrap: tuple[float, ...] = ()
    sheath: Optional["SheathSpec"] = None
    presliding: float = DEFAULT_PRESLIDING_M
    material_stiffness: Optional[float] = None
    pushes: bool = False

    @property
    def has_friction(self) -> bool:
        """Whether any contact of its route (pulley, eyelet, wrap, sheath) has friction."""
        return (
            any(mu > 0 for mu in self.point_friction)
            or any(w.friction > 0 for w in self.wraps)
            or any(mu > 0 for mu in self.pulley_friction)
            or (self.sheath is not None and self.sheath.friction > 0)
        )

    @property
    def slack_length(self) -> float:
        """Length [m] below which an elastic tendon carries no tension at zero pull-in."""
        if self.stiffness is None:
            return self.rest_length
        return self.rest_length - self.pretension / self.stiffness


@dataclass(frozen=True)
class WrapSpec:
    """A wrap surface of a path tendon, SI.

    Attributes:
        after: it sits between ``path[after]`` and ``path[after + 1]``.
        link: the link it is fixed to.
        kind: "cylinder" (infinite, along the wrap frame's z) or "sphere".
        radius: [m].
        pose: (4, 4) the wrap frame in the link frame (origin at the centre) [m].
        side: (3,) side point in the wrap frame [m], or None.
        friction: friction coefficient of the tendon on it.
    """

    after: int
    link: str
    kind: str
    radius: float
    pose: np.ndarray
    side: Optional[np.ndarray]
    friction: float


@dataclass(frozen=True)
class SheathSpec:
    """A Bowden sheath between a tendon's motor and its route: total bend [rad], friction
    coefficient, axial compliance [m/N]."""

    bend: float
    friction: float
    compliance: float



def wrap_pose(xyz: np.ndarray, axis: Optional[np.ndarray]) -> np.ndarray:
    """The frame of a wrap surface in its link frame: origin ``xyz`` [m], z along ``axis``
    (default: the link's z), x along the link axis least aligned with it (a fixed choice, so
    that the MJCF export places the same frame)."""
    z = np.array([0.0, 0.0, 1.0]) if axis is None else np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = helper - (helper @ z) * z
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = xyz
    return T


def turning_angle(points: np.ndarray) -> float:
    """Sum of the turning angles [rad] between consecutive pieces of a polyline (P, 3)."""
    d = np.diff(np.asarray(points, dtype=float), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):  # coincident points: nan, reported by the caller
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
    return float(np.sum(np.arccos(np.clip(np.einsum("ij,ij->i", d[:-1], d[1:]), -1.0, 1.0))))


@dataclass(frozen=True)
class ActuatorSpec:
    """A motor pulling one or more tendons, SI (pull-in [m], speed [m/s], force [N], time [s])."""

    name: str
    tendons: tuple[str, ...]
    min_pull: float
    max_pull: float
    max_speed: float
    max_force: float
    time_constant: float
    passive: bool = False


@dataclass(frozen=True)
class CouplingSpec:
    """q[follower] = ratio * q[leader] + offset (indices into the hand joint vector; offset [rad])."""

    follower: int
    leader: int
    ratio: float
    offset: float


@dataclass(frozen=True)
class TendonSet:
    """Everything tendon-related a hand has, resolved."""

    tendons: tuple[TendonSpec, ...]
    actuators: dict[str, ActuatorSpec]
    joint_stiffness: np.ndarray  # (n,) [N m/rad]
    joint_rest: np.ndarray  # (n,) [rad]
    joint_damping: np.ndarray  # (n,) [N m s/rad]
    couplings: tuple[CouplingSpec, ...]
    reference: np.ndarray  # (n,) reference posture [rad]

    def coupling_matrix(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(C, c0, independent): q = C z + c0 maps independent joints z onto all n joints."""
        followers = {c.follower: c for c in self.couplings}
        independent = np.array([j for j in range(n) if j not in followers], dtype=int)
        C = np.zeros((n, len(independent)))
        c0 = np.zeros(n)
        col = {j: k for k, j in enumerate(independent)}
        for j in independent:
            C[j, col[j]] = 1.0
        for c in self.couplings:
            C[c.follower, col[c.leader]] = c.ratio
            c0[c.follower] = c.offset
        return C, c0, independent


def series_stiffness(k: Optional[float], sheath: Optional[SheathSpec]) -> Optional[float]:
    """A tendon's stiffness [N/m] in series with its sheath's compliance [m/N]: ``1 / (1/k + c)``;
    an inextensible tendon in a compliant sheath has the sheath's ``1 / c``."""
    c = sheath.compliance if sheath is not None else 0.0
    if c <= 0:
        return k
    return 1.0 / c if k is None else 1.0 / (1.0 / k + c)


class FingerLike(Protocol):
    """What the tendon resolution needs of a finger: a DH finger or an imported chain."""

    @property
    def name(self) -> str: ...
    @property
    def joint_names(self) -> tuple[str, ...]: ...
    @property
    def link_names(self) -> tuple[str, ...]: ...
    @property
    def tip_name(self) -> str: ...
    @property
    def joint_limits(self) -> np.ndarray: ...
    @property
    def n_joints(self) -> int: ...


def link_frames(fingers: "Sequence[FingerSpec]", q: np.ndarray, palm: str) -> dict[str, np.ndarray]:
    """Every link frame (palm, finger links, tips) in the hand frame for hand joints ``q`` [rad]."""
    out = {palm: np.eye(4)}
    k = 0
    for f in fingers:
        out.update(f.frames(q[k : k + f.n_joints]))
        k += f.n_joints
    return out


def path_length(
    path: tuple[tuple[str, np.ndarray], ...], frames: dict[str, np.ndarray], wraps: tuple[WrapSpec, ...] = ()
) -> float:
    """Length [m] of a via-point path (wrapping round its wrap surfaces) for given link frames."""
    from handpipe.model.wrapping import wrap

    pts = [frames[link][:3, :3] @ xyz + frames[link][:3, 3] for link, xyz in path]
    around = {w.after: w for w in wraps}
    total = 0.0
    for k, (a, b) in enumerate(zip(pts[:-1], pts[1:])):
        w = around.get(k)
        if w is None:
            total += float(np.linalg.norm(b - a))
            continue
        T = frames[w.link] @ w.pose
        local = [(p - T[:3, 3]) @ T[:3, :3] for p in (a, b)]
        total += float(wrap(w.kind, local[0][None], local[1][None], w.radius, w.side).length(local[0][None], local[1][None])[0])
    return total


def resolve_tendons(
    cfg: HandConfig,
    fingers: Sequence[FingerLike],
    postures: dict[str, np.ndarray],
    ls: float,
    ang: float,
    palm: str,
    add: AddIssue,
    links: Optional[Sequence[str]] = None,
    frames: Optional[Callable[[np.ndarray], dict[str, np.ndarray]]] = None,
    axes: "Optional[Callable[[], Mapping[str, LinkAxes]]]" = None,
) -> TendonSet:
    """Resolve the tendon-related sections of ``cfg``; problems go to ``add(loc, message)``.

    ``links``: every link a path may name (default: the palm and the fingers' links and tips);
    ``frames``: every link frame for a hand joint vector (a DH hand: :func:`link_frames` of its
    fingers; an imported one: its tree's forward kinematics); ``axes``: the finger links'
    anatomical directions (:mod:`handpipe.model.conventions`), for via points given by them.
    """
    joints = [j for f in fingers for j in f.joint_names]
    index = {j: k for k, j in enumerate(joints)}
    links = list(links) if links is not None else [palm] + [n for f in fingers for n in (*f.link_names, f.tip_name)]
    if frames is None:
        raise ValueError("resolve_tendons needs the hand's link frames (frames=...)")
    frames_at = frames
    if axes is not None:
        # Made once, on the first via point given by anatomical directions (each call is a
        # hand's forward kinematics: once per such point was half of a fit's evaluation).
        axes = functools.cache(axes)
    n = len(joints)
    limits = np.concatenate([f.joint_limits for f in fingers]) if fingers else np.zeros((0, 2))

    def joint_list() -> str:
        return ", ".join(joints)

    # Reference posture.
    reference = np.clip(np.zeros(n), limits[:, 0], limits[:, 1])
    if cfg.reference_posture is not None:
        if cfg.reference_posture in postures:
            reference = postures[cfg.reference_posture]
        else:
            add(("reference_posture",), f"unknown posture {cfg.reference_posture!r}; postures: {', '.join(postures) or '(none)'}")

    # Passive joints.
    stiffness = np.full(n, cfg.joint_defaults.stiffness)
    rest = np.full(n, cfg.joint_defaults.rest * ang)
    damping = np.full(n, cfg.joint_defaults.damping)
    for name, props in cfg.joints.items():
        if name not in index:
            add(("joints", name), f"unknown joint {name!r}; joints: {joint_list()}")
            continue
        k = index[name]
        # Only what the entry gives replaces joint_defaults (an entry with a stiffness alone keeps
        # the default damping: it used to get 0, silently).
        given = props.model_fields_set
        if "stiffness" in given:
            stiffness[k] = props.stiffness
        if "rest" in given:
            rest[k] = props.rest * ang
        if "damping" in given:
            damping[k] = props.damping

    # Couplings.
    couplings = []
    followers: dict[str, int] = {}
    for i, c in enumerate(cfg.couplings):
        loc: Loc = ("couplings", i)
        bad = False
        for field in ("joint", "follows"):
            if getattr(c, field) not in index:
                add(loc + (field,), f"unknown joint {getattr(c, field)!r}; joints: {joint_list()}")
                bad = True
        if bad:
            continue
        if c.joint == c.follows:
            add(loc + ("follows",), f"joint {c.joint!r} cannot follow itself")
            continue
        if c.joint in followers:
            add(loc + ("joint",), f"joint {c.joint!r} already follows another joint (couplings[{followers[c.joint]}])")
            continue
        followers[c.joint] = i
        couplings.append(CouplingSpec(index[c.joint], index[c.follows], c.ratio, c.offset * ang))
    leaders = {cs.leader for cs in couplings}
    for i, c in enumerate(cfg.couplings):
        if c.joint in index and index[c.joint] in leaders:
            add(("couplings", i, "joint"), f"joint {c.joint!r} follows a joint and is followed itself; chain couplings to one leader")

    # Tendons.
    tendons = []
    used_actuators: dict[str, list[str]] = {}
    seen: dict[str, int] = {}
    for i, t in enumerate(cfg.tendons):
        loc = ("tendons", i)
        if t.name in seen:
            add(loc + ("name",), f"duplicate tendon name {t.name!r} (also tendons[{seen[t.name]}])")
            continue
        seen[t.name] = i
        actuator = t.actuator or t.name
        if t.actuator is not None and t.actuator not in cfg.actuators:
            add(loc + ("actuator",), f"unknown actuator {t.actuator!r}; actuators: {', '.join(cfg.actuators) or '(none declared)'}")
            continue
        used_actuators.setdefault(actuator, []).append(t.name)
        ok = True
        R = None
        path: tuple[tuple[str, np.ndarray], ...] = ()
        point_friction: list[float] = []
        wraps: list[WrapSpec] = []
        order: list[int] = []
        pulley_mu: list[float] = []
        pulley_wrap: list[float] = []
        if t.pulleys is not None:
            R = np.zeros(n)
            for p_i, p in enumerate(t.pulleys):
                if p.joint not in index:
                    add(loc + ("pulleys", p_i, "joint"), f"unknown joint {p.joint!r}; joints: {joint_list()}")
                    ok = False
                    continue
                if R[index[p.joint]] != 0.0:
                    add(loc + ("pulleys", p_i, "joint"), f"joint {p.joint!r} is listed twice in this tendon")
                    ok = False
                R[index[p.joint]] = (p.radius if p.side == "flexor" else -p.radius) * ls
                order.append(index[p.joint])
                pulley_mu.append(p.friction or 0.0)
                pulley_wrap.append((p.wrap_angle or 0.0) * ang)
            R.setflags(write=False)
        else:
            pts: list[tuple[str, np.ndarray]] = []
            for p_i, v in enumerate(t.path or ()):
                if v.link not in links:
                    add(loc + ("path", p_i, "link"), f"unknown link {v.link!r}; links: {', '.join(links)}")
                    ok = False
                    continue
                if v.xyz is not None:
                    xyz = np.asarray(v.xyz, dtype=np.float64) * ls
                else:  # palmar / distal / across in the link's anatomical directions
                    anatomy = axes() if axes is not None else {}
                    if v.link not in anatomy:
                        add(loc + ("path", p_i), f"link {v.link!r} has no anatomical directions (only finger links have); give 'xyz'")
                        ok = False
                        continue
                    xyz = anatomy[v.link].point((v.distal or 0.0) * ls, (v.palmar or 0.0) * ls, (v.across or 0.0) * ls)
                xyz.setflags(write=False)
                if v.wrap is not None:
                    assert v.radius is not None  # ViaPoint's validator: a wrap has a radius
                    pose = wrap_pose(xyz, np.asarray(v.axis, dtype=np.float64) if v.axis is not None else None)
                    side = None
                    if v.side is not None:
                        side = (np.asarray(v.side, dtype=np.float64) * ls - xyz) @ pose[:3, :3]
                        side.setflags(write=False)
                    pose.setflags(write=False)
                    wraps.append(WrapSpec(len(pts) - 1, v.link, v.wrap, float(v.radius) * ls, pose, side, v.friction or 0.0))
                    continue
                pts.append((v.link, xyz))
                point_friction.append(v.friction or 0.0)
            path = tuple(pts)
        sheath = None
        if t.sheath is not None:
            sh = t.sheath
            bend = sh.bend * ang if sh.bend is not None else turning_angle(np.asarray(sh.path, dtype=float))
            if not np.isfinite(bend):
                add(loc + ("sheath",), f"the sheath's bend {bend} is not finite; two consecutive points of its path coincide?")
                ok = False
            sheath = SheathSpec(bend=float(bend), friction=sh.friction, compliance=sh.compliance * ls)
        taut_q = reference
        if t.taut_at is not None:
            if t.taut_at not in postures:
                add(loc + ("taut_at",), f"unknown posture {t.taut_at!r}; postures: {', '.join(postures) or '(none)'}")
                ok = False
            else:
                taut_q = postures[t.taut_at]
        if not ok:
            continue
        free_length = (t.free_length * ls) if t.free_length is not None else DEFAULT_FREE_LENGTH_M
        if t.rest_length is not None:
            rest_length = t.rest_length * ls
        elif R is not None:
            rest_length = free_length - float(R @ taut_q)
        else:
            rest_length = path_length(path, frames_at(taut_q), tuple(wraps))
        if not rest_length > 0:
            add(loc, f"rest length {rest_length:.6g} m is not positive; raise free_length or give rest_length")
            continue
        tendons.append(
            TendonSpec(
                name=t.name,
                actuator=actuator,
                gain=t.gain,
                kind="pulley" if R is not None else "path",
                moment_arms=R,
                free_length=free_length if R is not None else math.nan,
                path=path,
                stiffness=series_stiffness(t.stiffness, sheath),
                damping=t.damping,
                rest_length=rest_length,
                pretension=t.pretension,
                tension_limits=(float(t.tension_limits[0]), float(t.tension_limits[1])),
                point_friction=tuple(point_friction),
                wraps=tuple(wraps),
                pulley_order=tuple(order),
                pulley_friction=tuple(pulley_mu),
                pulley_wrap=tuple(pulley_wrap),
                sheath=sheath,
                presliding=t.presliding * ls if t.presliding is not None else DEFAULT_PRESLIDING_M,
                material_stiffness=t.stiffness,
                pushes=t.pushes,
            )
        )
    actuators = {}
    for name in cfg.actuators:
        if name not in used_actuators:
            add(("actuators", name), f"actuator {name!r} drives no tendon; name it in a tendon's 'actuator'")
    for name, names in used_actuators.items():
        a = cfg.actuators.get(name)
        actuators[name] = ActuatorSpec(
            name=name,
            tendons=tuple(names),
            min_pull=(a.min_pull * ls) if a else 0.0,
            max_pull=(a.max_pull * ls) if a and a.max_pull is not None else math.inf,
            max_speed=(a.max_speed * ls) if a and a.max_speed is not None else math.inf,
            max_force=a.max_force if a and a.max_force is not None else math.inf,
            time_constant=a.time_constant if a else 0.0,
            passive=a.passive if a else False,
        )
    for arr in (stiffness, rest, damping):
        arr.setflags(write=False)
    return TendonSet(
        tendons=tuple(tendons),
        actuators=actuators,
        joint_stiffness=stiffness,
        joint_rest=rest,
        joint_damping=damping,
        couplings=tuple(couplings),
        reference=reference,
    )
