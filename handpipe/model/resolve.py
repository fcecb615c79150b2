"""HandConfig (user units, defaults left out) -> HandSpec (SI, everything explicit).

This is where the checks that need more than one field live: finger types
and styles that must exist in the registries, counts that must match the
finger type, postures that must name real fingers and stay within limits.
Every problem is reported with its field path (and file:line when the
config came from a file); all problems are collected before raising.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Optional, Sequence

import numpy as np

from handpipe.config.bounds import bound_problems
from handpipe.config.paths import ConfigRoot, mesh_problem, reference_problem, root_for
from handpipe.config.hand import DHRow, FingerConfig, FingerType, HandConfig, PalmConfig, PhalanxStyle, Pose
from handpipe.config.tendon import Actuator, JointProps, ViaPoint
from handpipe.config.load import Marks
from handpipe.errors import ConfigError, Issue
from handpipe.model.resolve_tendons import TendonSet, TendonSpec, link_frames, resolve_tendons
from handpipe.model.geometry import palm_problem
from handpipe.model.kinematics import finger_link_frames, pose_matrix, rpy_to_matrix, snap
from handpipe.model.templates import (
    ANGLE_SCALE,
    BUILTIN_STYLES,
    LENGTH_SCALE,
    DHTable,
    FingerTemplate,
    StyleEntry,
    builtin_finger_types,
    check_finger_type,
    default_mount_rotation,
    shipped_styles,
    style_from_config,
    template_from_config,
)

if TYPE_CHECKING:
    from handpipe.model.conventions import LinkAxes
    from handpipe.model.import_hand import ChainSpec, ImportedHand
    from handpipe.model.kinematics import PinocchioHand
    from handpipe.model.tree import KinematicTree

Loc = tuple[str | int, ...]

#: Name of the root link, the palm, whose frame is the hand frame.
PALM_LINK = "palm"


@dataclass(frozen=True)
class FingerSpec:
    """A resolved finger, in SI.

    Attributes:
        mount: hand_T_mount, the pose the config's ``base`` gives (4x4, m).
        base: hand_T_dh0 = mount @ default rotation of the type: the DH frame 0.
        dh: DH table, theta including the joint offsets [m, rad].
        joint_limits: (n, 2) [rad].
        phalanx_types: base/proximal/middle/distal per joint's link.
    """

    name: str
    type: str
    lengths: tuple[float, ...]
    width: float
    height: float
    mount: np.ndarray
    base: np.ndarray
    dh: DHTable
    joint_offset: np.ndarray
    joint_limits: np.ndarray
    style: str
    phalanx_types: tuple[str, ...]

    @property
    def n_joints(self) -> int:
        return self.dh.n_joints

    @functools.cached_property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(f"{self.name}_j{k + 1}" for k in range(self.n_joints))

    @functools.cached_property
    def link_names(self) -> tuple[str, ...]:
        return tuple(f"{self.name}_l{k + 1}" for k in range(self.n_joints))

    @property
    def tip_name(self) -> str:
        return f"{self.name}_tip"

    @property
    def size(self) -> np.ndarray:
        """[length fully extended, width, height] [m] (the paper's ``Size``)."""
        length = float(np.sum(np.abs(self.dh.a)) + np.sum(np.abs(self.dh.d)))
        return np.array([length, self.width, self.height])

    def frames(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Link and tip frames in the hand frame for this finger's joints ``q`` [rad] (numpy DH)."""
        links, tip = finger_link_frames(self.dh, q, self.base)
        out = dict(zip(self.link_names, links))
        out[self.tip_name] = tip
        return out


@dataclass(frozen=True)
class PalmSpec:
    """Resolved palm options [m, rad]; see :class:`handpipe.config.hand.PalmConfig`."""

    margin: float
    length: float
    thickness: float
    rotation: np.ndarray
    #: The fingers whose lowest base ``length`` is measured from (config ``palm.length_from``).
    length_from: tuple[str, ...] = ()


@dataclass(frozen=True)
class HandSpec:
    """A resolved hand: everything the build and the stages need, in SI."""

    name: str
    density: float
    world_T_hand: np.ndarray
    palm: PalmSpec
    fingers: "tuple[FingerSpec | ChainSpec, ...]"
    postures: dict[str, np.ndarray]
    styles: dict[str, StyleEntry]
    tendon_set: TendonSet
    config: HandConfig
    source: Optional[Path] = None
    palm_link: str = field(default=PALM_LINK)
    imported: "Optional[ImportedHand]" = None

    @property
    def tendons(self) -> tuple[TendonSpec, ...]:
        return self.tendon_set.tendons

    @property
    def tendon_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tendon_set.tendons)

    @property
    def actuator_names(self) -> tuple[str, ...]:
        return tuple(self.tendon_set.actuators)

    @property
    def link_names(self) -> tuple[str, ...]:
        """Every link: the palm, finger links and tips."""
        return (self.palm_link, *self.frame_names)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """All joints, finger by finger: the order of every joint vector ``q``."""
        return tuple(j for f in self.fingers for j in f.joint_names)

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Every link frame and tip frame that ``fk`` returns (an imported hand: every link below the palm)."""
        if self.imported is not None:
            return self.imported.tree.link_names[1:]
        return tuple(n for f in self.fingers for n in (*f.link_names, f.tip_name))

    @property
    def n_joints(self) -> int:
        return sum(f.n_joints for f in self.fingers)

    @property
    def joint_limits(self) -> np.ndarray:
        """(n, 2) limits of every joint [rad], in :attr:`joint_names` order."""
        return np.concatenate([f.joint_limits for f in self.fingers], axis=0)

    @property
    def dh_fingers(self) -> tuple[FingerSpec, ...]:
        """The fingers made from DH templates (all of a DH hand's)."""
        return tuple(f for f in self.fingers if isinstance(f, FingerSpec))

    @functools.cached_property
    def tree(self) -> "KinematicTree":
        """The hand's kinematic tree, with link inertias (made once per hand: a DH hand's
        come from its generated meshes, :mod:`handpipe.model.dh_tree`)."""
        from handpipe.model.dh_tree import dh_tree

        if self.imported is not None:
            return with_tendon_set(self.imported.tree, self)
        return dh_tree(self)

    def link_axes(self) -> "dict[str, LinkAxes]":
        """Every finger link's anatomical directions in its frame (the fingers extended)."""
        def frames(q: np.ndarray) -> dict[str, np.ndarray]:
            return {self.palm_link: np.eye(4), **self.fk(q)}

        return anatomical_axes(self.fingers, frames)

    def kinematics(self) -> "PinocchioHand":
        """The hand's Pinocchio model (real inertias), made from :attr:`tree` in memory, once."""
        cached = self.__dict__.get("_pinocchio")
        if cached is None:
            from handpipe.model.kinematics import PinocchioHand

            cached = self.__dict__["_pinocchio"] = PinocchioHand.from_tree(self.tree, self.joint_names, self.link_names)
        return cached

    def finger(self, name: str) -> "FingerSpec | ChainSpec":
        """The finger called ``name``."""
        for f in self.fingers:
            if f.name == name:
                return f
        raise KeyError(f"no finger {name!r}; fingers: {', '.join(f.name for f in self.fingers)}")

    def split(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Split a hand joint vector into one vector per finger."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n_joints,):
            raise ValueError(f"expected {self.n_joints} joint values, got shape {q.shape}")
        out, k = {}, 0
        for f in self.fingers:
            out[f.name] = q[k : k + f.n_joints]
            k += f.n_joints
        return out

    def fk(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Every link and tip frame (4x4, hand frame) for the hand joint vector ``q`` [rad], by DH."""
        if self.imported is not None:
            frames = self.imported.fk(np.asarray(q, dtype=float))
            frames.pop(self.palm_link)
            return frames
        out = {}
        for f, qf in zip(self.dh_fingers, self.split(q).values()):
            out.update(f.frames(qf))
        return out


def anatomical_axes(
    fingers: "Sequence[FingerSpec | ChainSpec]", frames: "Callable[[np.ndarray], Mapping[str, np.ndarray]]"
) -> "dict[str, LinkAxes]":
    """Every finger link's distal, palmar and across directions (:mod:`handpipe.model.conventions`),
    with the fingers extended (every joint at 0, clipped into its limits)."""
    from handpipe.model.conventions import finger_link_axes

    lim = np.concatenate([f.joint_limits for f in fingers]) if fingers else np.zeros((0, 2))
    q = np.clip(np.zeros(len(lim)), lim[:, 0], lim[:, 1])

    def flexion(f: "FingerSpec | ChainSpec", k: int) -> bool:
        return f.dh.motion[k] == "flexion" if isinstance(f, FingerSpec) else True

    return finger_link_axes(fingers, frames, q, flexion)


def with_tendon_set(tree: "KinematicTree", hand: HandSpec) -> "KinematicTree":
    """``tree`` with the joint damping and couplings (as mimics) of ``hand``'s tendon set."""
    from dataclasses import replace

    ts = hand.tendon_set
    index = {j: k for k, j in enumerate(hand.joint_names)}
    mimic = {hand.joint_names[c.follower]: (hand.joint_names[c.leader], float(c.ratio), float(c.offset)) for c in ts.couplings}
    joints = tuple(
        replace(j, damping=float(ts.joint_damping[index[j.name]]), mimic=mimic.get(j.name)) if j.name in index else j
        for j in tree.joints
    )
    return replace(tree, joints=joints, name=hand.name)


class _Sink:
    """Collects issues, attaching positions from the YAML marks."""

    def __init__(self, marks: Marks):
        self.marks = marks
        self.issues: list[Issue] = []

    def add(self, loc: Loc, message: str) -> None:
        self.issues.append(self.marks.issue(loc, message))

    def raise_if_any(self) -> None:
        if self.issues:
            raise ConfigError(self.issues)


def load_hand(path: Path | str, *, root: Optional[ConfigRoot] = None) -> HandSpec:
    """Read, validate and resolve a hand config file.

    Args:
        root: the config root its style files must stay inside; default: the hand
            file's own (:func:`handpipe.config.paths.config_root`), as when it is
            named on the command line. A file loaded on behalf of another passes that one's.

    Raises:
        ConfigError: with one issue per problem, each with file:line and field path.
    """
    from handpipe.config.load import read_yaml, validate
    from handpipe.model.second_pass import second_pass_issues

    path = Path(path)
    data, marks = read_yaml(path)
    try:
        cfg = validate(HandConfig, data, marks)
    except ConfigError as first:
        # Every problem at once: what the resolution finds in the entries the schema accepted.
        more = second_pass_issues(data, marks, first, path, root)
        if not more:
            raise
        raise ConfigError(list(first.issues) + more) from None
    return resolve_hand(cfg, marks=marks, base_dir=path.parent, source=path, root=root)


def load_recorded_hand(path: Path | str) -> HandSpec:
    """Load a hand as a build recorded it (a build folder's resolved.yaml, style files by
    absolute path, checked when it was built): not confined again, special files still refused."""
    return load_hand(path, root=ConfigRoot.anywhere())


def resolve_hand(
    cfg: HandConfig, *, marks: Optional[Marks] = None, base_dir: Optional[Path] = None, source: Optional[Path] = None,
    root: Optional[ConfigRoot] = None,
) -> HandSpec:
    """Resolve a validated hand config into SI with every default filled in.

    ``root``: where its style files may be (default: the root of ``source``, or of ``base_dir``).
    """
    sink = _Sink(marks or Marks(source))
    ls, ang = LENGTH_SCALE[cfg.units], ANGLE_SCALE[cfg.angles]
    base_dir = base_dir or (source.parent if source is not None else Path.cwd())
    root = root or root_for(source, base_dir)
    # Ranges first: what follows multiplies, meshes and integrates these numbers.
    for loc, problem in bound_problems(cfg, ls, ang, cfg.units, cfg.angles):
        sink.add(loc, problem)
    sink.raise_if_any()

    if cfg.model is not None:
        return _resolve_imported(cfg, sink, base_dir, source, ls, ang)

    types = dict(builtin_finger_types())
    for name, ft in cfg.finger_types.items():
        if name in types:
            sink.add(("finger_types", name), f"finger type {name!r} is built in; choose another name")
            continue
        for sub, problem in check_finger_type(ft):
            sink.add(("finger_types", name, *sub), problem)
        types[name] = template_from_config(name, ft, cfg.units, cfg.angles)

    styles: dict[str, Optional[StyleEntry]] = {n: None for n in BUILTIN_STYLES}
    styles.update(shipped_styles())
    for name, st in cfg.styles.items():
        if name in styles:
            sink.add(("styles", name), f"style {name!r} already exists (built in or shipped); choose another name")
            continue
        styles[name] = style_from_config(name, st, base_dir, resolve=functools.partial(_style_file, name, base_dir, root, sink))

    fingers = []
    seen: dict[str, int] = {}
    for i, fc in enumerate(cfg.fingers):
        if fc.name in seen:
            sink.add(("fingers", i, "name"), f"duplicate finger name {fc.name!r} (also fingers[{seen[fc.name]}])")
        seen.setdefault(fc.name, i)
        finger = _resolve_finger(fc, ("fingers", i), ls, ang, types, styles, sink)
        if finger is not None:
            fingers.append(finger)
            _check_link_inertia(finger, fc, ("fingers", i), cfg.density, ls, cfg.units, sink)
    sink.raise_if_any()

    postures = {name: _resolve_posture(name, p, fingers, ang, sink) for name, p in cfg.postures.items()}
    sink.raise_if_any()
    tendons = resolve_tendons(cfg, fingers, postures, ls, ang, PALM_LINK, sink.add,
                              frames=lambda q: link_frames(fingers, q, PALM_LINK),
                              axes=lambda: anatomical_axes(fingers, lambda q: link_frames(fingers, q, PALM_LINK)))
    sink.raise_if_any()

    longest = max(float(f.size[0]) for f in fingers)
    palm = PalmSpec(
        margin=cfg.palm.margin * ls,
        length=cfg.palm.length * ls if cfg.palm.length is not None else longest,
        thickness=cfg.palm.thickness * ls if cfg.palm.thickness is not None else max(f.height for f in fingers),
        rotation=rpy_to_matrix(np.asarray(cfg.palm.rpy) * ang),
        length_from=_length_from(cfg, fingers, sink),
    )
    used = {f.style for f in fingers}
    spec = HandSpec(
        name=cfg.name,
        density=cfg.density,
        world_T_hand=pose_to_matrix(cfg.frame, ls, ang),
        palm=palm,
        fingers=tuple(fingers),
        postures=postures,
        styles={n: s for n, s in styles.items() if s is not None and n in used},
        tendon_set=tendons,
        config=cfg,
        source=source,
    )
    problem = palm_problem(spec)  # the build makes the palm from this same outline
    if problem:
        sink.add(("palm",), problem)
    sink.raise_if_any()
    return spec


def _length_from(cfg: HandConfig, fingers: Sequence[FingerSpec], sink: "_Sink") -> tuple[str, ...]:
    """The fingers the palm's length is measured from: ``palm.length_from``, or every finger that
    is not a thumb (every finger, when all are thumbs)."""
    names = [f.name for f in fingers]
    if cfg.palm.length_from is not None:
        for i, n in enumerate(cfg.palm.length_from):
            if n not in names:
                sink.add(("palm", "length_from", i), f"unknown finger {n!r}; fingers: {', '.join(names)}")
        return tuple(n for n in cfg.palm.length_from if n in names)
    others = tuple(f.name for f in fingers if not f.type.startswith("thumb"))
    return others or tuple(names)


def _resolve_imported(cfg: HandConfig, sink: _Sink, base_dir: Path, source: Optional[Path], ls: float, ang: float) -> HandSpec:
    """The HandSpec of an imported model (``cfg.model``), see :mod:`handpipe.model.import_hand`."""
    from handpipe.model.import_hand import imported_issue, import_hand

    got = import_hand(cfg, base_dir, sink.add, ls, ang)
    sink.raise_if_any()
    assert got is not None
    merged, ih = got

    def add(loc: Loc, message: str) -> None:
        at_xml = imported_issue(ih, loc, message)
        if at_xml is not None:
            sink.issues.append(at_xml)
        else:
            sink.add(loc, message)

    fingers = list(ih.fingers)
    postures = {name: _resolve_posture(name, p, fingers, ang, sink) for name, p in cfg.postures.items()}
    sink.raise_if_any()
    links = ih.tree.link_names
    # ``merged`` is in SI (see import_hand._merge): unit scales 1.
    tendons = resolve_tendons(merged, fingers, postures, 1.0, 1.0, ih.tree.root, add, links=links, frames=ih.fk,
                              axes=lambda: anatomical_axes(fingers, ih.fk))
    sink.raise_if_any()
    frames = ih.fk(tendons.reference)
    reach = max(0.0, -min(float(T[2, 3]) for T in frames.values()))
    model_src = cfg.model.model_copy(update={k: str((base_dir / v).resolve()) for k in ("urdf", "mjcf") if (v := getattr(cfg.model, k))})  # type: ignore[union-attr]
    return HandSpec(
        name=cfg.name,
        density=cfg.density,
        world_T_hand=pose_to_matrix(cfg.frame, ls, ang),
        # An imported hand has no generated palm: only its reach below the palm frame (for the floor of pictures).
        palm=PalmSpec(margin=0.0, length=reach, thickness=0.0, rotation=np.eye(3)),
        fingers=tuple(fingers),
        postures=postures,
        styles={},
        tendon_set=tendons,
        config=cfg.model_copy(update={"model": model_src}),
        source=source,
        palm_link=ih.tree.root,
        imported=ih,
    )


def _style_file(style: str, base_dir: Path, root: ConfigRoot, sink: _Sink, field: str, value: str) -> Optional[Path]:
    """A style's STL, checked where it may be and that it meshes; None (and an issue) if not."""
    loc = ("styles", style, field)
    problem, path = reference_problem(base_dir, value, kind="STL file", root=root)
    if not problem:
        why = mesh_problem(path)
        problem = f"{path} is not a usable STL mesh: {why}" if why else ""
    if problem:
        sink.add(loc, problem)
        return None
    return path


def pose_to_matrix(p: Pose, ls: float, ang: float, default_rot: Optional[np.ndarray] = None) -> np.ndarray:
    """A config Pose as a 4x4 in SI: lengths times ``ls`` [m/unit], angles times ``ang`` [rad/unit].

    Without ``rpy`` the rotation is ``default_rot`` (identity when not given).
    """
    default_rot = np.eye(3) if default_rot is None else default_rot
    if p.matrix is not None:
        out = np.asarray(p.matrix, dtype=float)
        out[:3, 3] *= ls
        return out
    xyz = np.asarray(p.xyz or (0.0, 0.0, 0.0)) * ls
    if p.rpy is None:
        out = np.eye(4)
        out[:3, :3] = default_rot
        out[:3, 3] = xyz
        return out
    return pose_matrix(xyz, np.asarray(p.rpy) * ang)


def _resolve_finger(
    fc: FingerConfig,
    loc: Loc,
    ls: float,
    ang: float,
    types: dict[str, FingerTemplate],
    styles: dict[str, Optional[StyleEntry]],
    sink: _Sink,
) -> Optional[FingerSpec]:
    ok = True
    if fc.type not in types:
        sink.add(loc + ("type",), f"unknown finger type {fc.type!r}; valid: {', '.join(types)}")
        return None
    tmpl = types[fc.type]
    n = len(fc.lengths)
    if not tmpl.min_phalanges <= n <= tmpl.max_phalanges:
        want = (
            f"exactly {tmpl.min_phalanges}"
            if tmpl.min_phalanges == tmpl.max_phalanges
            else f"{tmpl.min_phalanges} to {tmpl.max_phalanges}"
        )
        sink.add(loc + ("lengths",), f"finger type {fc.type!r} takes {want} phalanx lengths, got {n}")
        return None
    if fc.style not in styles:
        sink.add(loc + ("style",), f"unknown phalanx style {fc.style!r}; valid: {', '.join(sorted(styles))}")
        ok = False
    lengths = tuple(v * ls for v in fc.lengths)
    table = tmpl.expand(lengths)
    nj = table.n_joints
    offset = np.zeros(nj)
    if fc.joint_offset is not None:
        if len(fc.joint_offset) != nj:
            sink.add(loc + ("joint_offset",), f"expected {nj} values (one per joint of this {fc.type} finger), got {len(fc.joint_offset)}")
            ok = False
        else:
            offset = np.asarray(fc.joint_offset, dtype=float) * ang
    limits = table.limits.copy()
    if fc.joint_limits is not None:
        if len(fc.joint_limits) != nj:
            sink.add(loc + ("joint_limits",), f"expected {nj} [lower, upper] pairs (one per joint), got {len(fc.joint_limits)}")
            ok = False
        else:
            limits = np.asarray(fc.joint_limits, dtype=float) * ang
    if not ok:
        return None
    table = DHTable(
        a=table.a, alpha=table.alpha, d=table.d, theta=table.theta + offset,
        motion=table.motion, limits=limits, phalanx=table.phalanx,
    )
    total = sum(lengths)
    mount = pose_to_matrix(fc.base, ls, ang)
    base = mount.copy()
    base[:3, :3] = snap(mount[:3, :3] @ default_mount_rotation(table))
    limits.setflags(write=False)
    offset.setflags(write=False)
    return FingerSpec(
        name=fc.name,
        type=fc.type,
        lengths=lengths,
        width=fc.width * ls if fc.width is not None else total / 8.0,
        height=fc.height * ls if fc.height is not None else total / 6.0,
        mount=mount,
        base=base,
        dh=table,
        joint_offset=offset,
        joint_limits=limits,
        style=fc.style,
        phalanx_types=_phalanx_types(table),
    )


#: Smallest estimated link inertia [kg m^2]: MuJoCo refuses bodies below 1e-15 (mjMINVAL); a factor 10 of margin.
MIN_LINK_INERTIA = 1e-14


def _check_link_inertia(f: FingerSpec, fc: FingerConfig, loc: Loc, density: float, ls: float, unit: str, sink: _Sink) -> None:
    """Refuse phalanges too small or too light for the physics engines.

    Each size is within its bound, but a small size at a low density still gives
    a link whose inertia the engines refuse. The estimate is a cube of the
    finger's smallest size s: I ~ density s^5 / 12 (a lower bound of any style's).
    """
    sizes: list[tuple[float, Loc]] = [(v, loc + ("lengths", k)) for k, v in enumerate(f.lengths)]
    sizes += [(f.width, loc + (("width",) if fc.width is not None else ("lengths",))),
              (f.height, loc + (("height",) if fc.height is not None else ("lengths",)))]
    s, where = min(sizes, key=lambda x: x[0])
    inertia = density * s**5 / 12.0
    if inertia < MIN_LINK_INERTIA:
        smallest = (12.0 * MIN_LINK_INERTIA / density) ** 0.2
        sink.add(where, f"a phalanx {s / ls:.6g} {unit} in size at {density:g} kg/m^3 has an inertia of about {inertia:.2g} kg m^2, "
                        f"below the {MIN_LINK_INERTIA:g} the physics engines accept; at this density, make every phalanx "
                        f"length, width and height at least {smallest / ls:.3g} {unit} (the width and height default to "
                        "1/8 and 1/6 of the finger's length), or raise 'density'")


def _phalanx_types(table: DHTable) -> tuple[str, ...]:
    """base for links without length; proximal, middle..., distal for the others."""
    carrying = [k for k in range(table.n_joints) if abs(table.a[k]) + abs(table.d[k]) > 0]
    out = []
    for k in range(table.n_joints):
        if k not in carrying:
            out.append("base")
        elif k == carrying[-1]:
            out.append("distal")
        elif k == carrying[0]:
            out.append("proximal")
        else:
            out.append("middle")
    return tuple(out)


def _resolve_posture(
    name: str, posture: dict[str, tuple[float, ...]], fingers: "Sequence[FingerSpec | ChainSpec]", ang: float, sink: _Sink
) -> np.ndarray:
    by_name = {f.name: f for f in fingers}
    parts = []
    for f in fingers:
        q = np.clip(np.zeros(f.n_joints), f.joint_limits[:, 0], f.joint_limits[:, 1])
        if f.name in posture:
            values = posture[f.name]
            loc = ("postures", name, f.name)
            if len(values) != f.n_joints:
                sink.add(loc, f"expected {f.n_joints} joint angles for finger {f.name!r}, got {len(values)}")
            else:
                q = np.asarray(values, dtype=float) * ang
                for k, (v, (lo, hi)) in enumerate(zip(q, f.joint_limits)):
                    if not lo - 1e-12 <= v <= hi + 1e-12:
                        unit = 1.0 / ang
                        sink.add(
                            loc + (k,),
                            f"joint {f.joint_names[k]} = {v * unit:g} is outside its limits "
                            f"[{lo * unit:g}, {hi * unit:g}]",
                        )
        parts.append(q)
    for finger in posture:
        if finger not in by_name:
            sink.add(("postures", name, finger), f"unknown finger {finger!r}; fingers: {', '.join(by_name)}")
    out = np.concatenate(parts)
    out.setflags(write=False)
    return out


def resolved_config(spec: HandSpec) -> HandConfig:
    """The config with every default filled in, in m and rad (written as resolved.yaml).

    Resolving it again gives the same :class:`HandSpec`, bit for bit.
    """
    cfg = spec.config
    ls, ang = LENGTH_SCALE[cfg.units], ANGLE_SCALE[cfg.angles]
    postures = {
        name: {f.name: tuple(float(v) for v in q) for f, q in zip(spec.fingers, spec.split(qq).values())}
        for name, qq in spec.postures.items()
    }
    if spec.imported is not None:
        # The model path is absolute already; only the config's own sections (the file's are
        # imported again when this is read back).
        from handpipe.model.import_hand import sections_si

        return HandConfig(
            name=cfg.name, units="m", angles="rad", density=cfg.density, frame=_pose_si(cfg.frame, ls, ang),
            model=cfg.model, postures=postures, reference_posture=cfg.reference_posture,
            **{**sections_si(cfg, ls, ang), "joints": effective_joints(cfg, spec)},
        )
    fingers = []
    for fc, f in zip(cfg.fingers, spec.dh_fingers):
        fingers.append(
            FingerConfig(
                name=f.name,
                type=f.type,
                lengths=f.lengths,
                width=f.width,
                height=f.height,
                base=_pose_si(fc.base, ls, ang),
                joint_offset=tuple(float(v) for v in f.joint_offset),
                joint_limits=tuple((float(lo), float(hi)) for lo, hi in f.joint_limits),
                style=f.style,
            )
        )
    styles = {
        n: PhalanxStyle(
            axis=s.axis, **{("stl" if k == "*" else k): str(p) for k, p in s.files.items()}
        )
        for n, s in spec.styles.items()
        if n in cfg.styles
    }
    return HandConfig(
        name=cfg.name,
        units="m",
        angles="rad",
        density=cfg.density,
        frame=_pose_si(cfg.frame, ls, ang),
        palm=PalmConfig(
            margin=spec.palm.margin,
            length=spec.palm.length,
            thickness=spec.palm.thickness,
            rpy=(float(cfg.palm.rpy[0]) * ang, float(cfg.palm.rpy[1]) * ang, float(cfg.palm.rpy[2]) * ang),
            length_from=cfg.palm.length_from,
        ),
        fingers=tuple(fingers),
        postures=postures,
        finger_types={n: _finger_type_si(t, ls, ang) for n, t in cfg.finger_types.items()},
        styles=styles,
        **_tendon_sections_si(cfg, spec, ls, ang),
    )


def _tendon_sections_si(cfg: HandConfig, spec: HandSpec, ls: float, ang: float) -> dict[str, Any]:
    """The tendon-related sections in m and rad, rest lengths and actuators made explicit."""
    ts = spec.tendon_set

    def joint(p: JointProps) -> JointProps:
        return scale_joint_props(p, ang)

    def actuator(a: Actuator) -> Actuator:
        return Actuator(
            max_pull=a.max_pull * ls if a.max_pull is not None else None, min_pull=a.min_pull * ls,
            max_speed=a.max_speed * ls if a.max_speed is not None else None, max_force=a.max_force,
            time_constant=a.time_constant,
        )

    tendons = []
    for t, r in zip(cfg.tendons, ts.tendons):
        tendons.append(
            t.model_copy(
                update={
                    "actuator": t.actuator,
                    "pulleys": tuple(
                        p.model_copy(update={"radius": p.radius * ls, "wrap_angle": p.wrap_angle * ang if p.wrap_angle is not None else None})
                        for p in t.pulleys
                    ) if t.pulleys else None,
                    "free_length": r.free_length if t.pulleys else None,
                    "path": tuple(scale_via_point(v, ls) for v in t.path) if t.path else None,
                    "rest_length": r.rest_length,
                    "taut_at": None,
                    "sheath": t.sheath.model_copy(
                        update={
                            "bend": r.sheath.bend, "path": None, "compliance": t.sheath.compliance * ls,
                        }
                    ) if t.sheath is not None and r.sheath is not None else None,
                    "presliding": r.presliding if r.has_friction else None,
                }
            )
        )
    return {
        "reference_posture": cfg.reference_posture,
        "joint_defaults": joint(cfg.joint_defaults),
        "joints": effective_joints(cfg, spec),
        "couplings": tuple(c.model_copy(update={"offset": c.offset * ang}) for c in cfg.couplings),
        "actuators": {n: actuator(a) for n, a in cfg.actuators.items()},
        "tendons": tuple(tendons),
    }


def effective_joints(cfg: HandConfig, spec: HandSpec) -> dict[str, JointProps]:
    """The config's joint entries with the values they resolved to (SI; what an entry left out
    is written as the default it took), so that the resolved config resolves to the same hand."""
    ts = spec.tendon_set
    index = {j: k for k, j in enumerate(spec.joint_names)}
    return {
        n: JointProps(stiffness=float(ts.joint_stiffness[index[n]]), rest=float(ts.joint_rest[index[n]]),
                      damping=float(ts.joint_damping[index[n]]))
        for n in cfg.joints if n in index
    }


def scale_joint_props(p: JointProps, ang: float) -> JointProps:
    """A joint entry with its rest angle times ``ang`` (to rad), keeping only the fields it gives
    (what it leaves out comes from joint_defaults)."""
    values = {f: (getattr(p, f) * ang if f == "rest" else getattr(p, f)) for f in p.model_fields_set}
    return JointProps(**values)


def scale_via_point(v: ViaPoint, ls: float) -> ViaPoint:
    """A via point or wrap surface with its lengths times ``ls`` (to SI, from the file's unit: its
    axis is a direction, unchanged): the one conversion of a path item's lengths."""
    def m(xyz: Any) -> Any:
        return tuple(float(x) * ls for x in xyz) if xyz is not None else None

    def s(x: Optional[float]) -> Optional[float]:
        return float(x) * ls if x is not None else None

    return v.model_copy(update={
        "xyz": m(v.xyz), "side": m(v.side), "radius": v.radius * ls if v.radius is not None else None,
        "palmar": s(v.palmar), "distal": s(v.distal), "across": s(v.across),
    })


def _pose_si(p: Pose, ls: float, ang: float) -> Pose:
    if p.matrix is not None:
        rows = [list(r) for r in p.matrix]
        for r in rows[:3]:
            r[3] *= ls
        return Pose(matrix=tuple((r[0], r[1], r[2], r[3]) for r in rows))
    x, y, z = p.xyz or (0.0, 0.0, 0.0)
    return Pose(
        xyz=(x * ls, y * ls, z * ls),
        rpy=(p.rpy[0] * ang, p.rpy[1] * ang, p.rpy[2] * ang) if p.rpy is not None else None,
    )


def _finger_type_si(t: FingerType, ls: float, ang: float) -> FingerType:
    def row(r: DHRow) -> DHRow:
        def length(v: float | str) -> float | str:
            return v if isinstance(v, str) else v * ls

        return DHRow(
            a=length(r.a), alpha=r.alpha * ang, d=length(r.d), theta=r.theta * ang, motion=r.motion,
            limits=(r.limits[0] * ang, r.limits[1] * ang) if r.limits else None,
        )

    return FingerType(description=t.description, head=tuple(row(r) for r in t.head), repeat=row(t.repeat) if t.repeat else None)


def config_to_plain(cfg: Any) -> Any:
    """A config model as plain YAML-ready data (tuples as lists, no None fields)."""
    return plain_data(cfg.model_dump(mode="python", exclude_none=True))


def plain_data(x: Any) -> Any:
    """Nested dicts, lists and tuples as dicts and lists (what YAML and JSON write)."""
    if isinstance(x, dict):
        return {k: plain_data(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain_data(v) for v in x]
    return x
