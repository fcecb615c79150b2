"""Tendons, actuators, joint springs and couplings: config -> SI specs.

Called by :func:`handpipe.resolve.resolve_hand` once the fingers and
postures are resolved, so that every joint, link and posture name can be
checked and listed when it is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Optional

import numpy as np

from handpipe.config.hand import HandConfig

if TYPE_CHECKING:
    from handpipe.resolve import FingerSpec

Loc = tuple[str | int, ...]
AddIssue = Callable[[Loc, str], None]

#: Length of a pulley tendon at q = 0 when the config gives none [m]; only differences matter.
DEFAULT_FREE_LENGTH_M = 0.1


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

    @property
    def slack_length(self) -> float:
        """Length [m] below which an elastic tendon carries no tension at zero pull-in."""
        if self.stiffness is None:
            return self.rest_length
        return self.rest_length - self.pretension / self.stiffness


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


def link_frames(fingers: "list[FingerSpec]", q: np.ndarray, palm: str) -> dict[str, np.ndarray]:
    """Every link frame (palm, finger links, tips) in the hand frame for hand joints ``q`` [rad]."""
    out = {palm: np.eye(4)}
    k = 0
    for f in fingers:
        out.update(f.frames(q[k : k + f.n_joints]))
        k += f.n_joints
    return out


def path_length(path: tuple[tuple[str, np.ndarray], ...], frames: dict[str, np.ndarray]) -> float:
    """Sum of the segment lengths of a via-point path [m] for given link frames."""
    pts = [frames[link][:3, :3] @ xyz + frames[link][:3, 3] for link, xyz in path]
    return float(sum(np.linalg.norm(b - a) for a, b in zip(pts[:-1], pts[1:])))


def resolve_tendons(
    cfg: HandConfig,
    fingers: "list[FingerSpec]",
    postures: dict[str, np.ndarray],
    ls: float,
    ang: float,
    palm: str,
    add: AddIssue,
) -> TendonSet:
    """Resolve the tendon-related sections of ``cfg``; problems go to ``add(loc, message)``."""
    joints = [j for f in fingers for j in f.joint_names]
    index = {j: k for k, j in enumerate(joints)}
    links = [palm] + [n for f in fingers for n in (*f.link_names, f.tip_name)]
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
        stiffness[k], rest[k], damping[k] = props.stiffness, props.rest * ang, props.damping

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
            R.setflags(write=False)
        else:
            pts = []
            for p_i, p in enumerate(t.path or ()):
                if p.link not in links:
                    add(loc + ("path", p_i, "link"), f"unknown link {p.link!r}; links: {', '.join(links)}")
                    ok = False
                    continue
                xyz = np.asarray(p.xyz, dtype=float) * ls
                xyz.setflags(write=False)
                pts.append((p.link, xyz))
            path = tuple(pts)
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
            rest_length = path_length(path, link_frames(fingers, taut_q, palm))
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
                stiffness=t.stiffness,
                damping=t.damping,
                rest_length=rest_length,
                pretension=t.pretension,
                tension_limits=(float(t.tension_limits[0]), float(t.tension_limits[1])),
            )
        )
    actuators = {}
    for name, a in cfg.actuators.items():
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
