"""ExperimentConfig (user units) -> ExperimentSpec (SI, names checked, schedules built).

Also where the stability of the chosen time step is checked: the explicit
joint PD goes unstable when its bandwidth times the step grows; such a config
is refused with the largest time step that would work.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import numpy as np

from handpipe.config.bounds import MAX_STEPS, bound_problems
from handpipe.config.experiment import ExperimentConfig
from handpipe.config.paths import ConfigRoot, locate, mesh_problem, reference_problem, resolve_reference, root_for
from handpipe.config.load import Marks, load_model
from handpipe.errors import ConfigError, Issue
from handpipe.model.resolve import HandSpec, load_hand, pose_to_matrix
from handpipe.simulate.drive import Schedule
from handpipe.simulate.physics_checks import thresholds
from handpipe.model.templates import ANGLE_SCALE, LENGTH_SCALE

#: Largest w dt accepted (explicit integration of a stiff joint goes unstable near 1).
MAX_OMEGA_DT = 0.5


@dataclass(frozen=True)
class ObjectSpec:
    """A scene object in SI: shape, dimensions [m], mass [kg], friction, world pose (4x4)."""

    name: str
    shape: str
    size: Optional[np.ndarray]
    radius: Optional[float]
    height: Optional[float]
    stl: Optional[Path]
    scale: float
    mass: float
    friction: float
    pose: np.ndarray
    held_until: Optional[float] = None

    def dimension(self, name: Literal["radius", "height"]) -> float:
        """``radius`` or ``height`` [m] of a sphere or cylinder (the config requires them for those shapes)."""
        value = self.radius if name == "radius" else self.height
        if value is None:
            raise ValueError(f"object {self.name!r} ({self.shape}) has no {name}")
        return value

    def mesh_file(self) -> Path:
        """The STL file of a mesh object (the config requires it for that shape)."""
        if self.stl is None:
            raise ValueError(f"object {self.name!r} ({self.shape}) has no STL file")
        return self.stl


@dataclass(frozen=True)
class TableSpec:
    """The table top: height [m], size [m], centre xy [m], friction."""

    height: float
    size: tuple[float, float]
    xy: tuple[float, float]
    friction: float


@dataclass(frozen=True)
class ExperimentSpec:
    """A resolved experiment.

    Attributes:
        mode: "joint" or "tendon" (a file drive resolves to one of them by its columns).
        targets: joint mode: (n,) joint targets over time; tendon mode: (actuators,) pull-ins [m].
        force_tendons: indices of force-controlled tendons; tensions: their tension schedule [N].
        base: positions of the hand base over time (3,) [m], or None for a fixed base.
        keyframe_times: the keyframes' times [s] (for metrics at keyframes).
    """

    name: str
    config: ExperimentConfig
    source: Optional[Path]
    hand: HandSpec
    hand_path: Path
    engine: str
    dt: float
    duration: float
    gravity: np.ndarray
    solver_iterations: int
    substeps: int
    seed: int
    inextensible_stiffness: Optional[float]
    contact_stiffness: float
    contact_damping: float
    world_T_hand: np.ndarray
    table: Optional[TableSpec]
    objects: tuple[ObjectSpec, ...]
    mode: str
    targets: Schedule
    base: Optional[Schedule]
    force_tendons: tuple[int, ...]
    tensions: Optional[Schedule]
    keyframe_times: np.ndarray
    bandwidth: float
    damping_ratio: float
    feedforward: bool
    output_rate: float
    hold_window: tuple[float, float]
    length_scale: float
    physics_checks: dict[str, Optional[float]]

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def record_every(self) -> int:
        """Steps between two recorded samples: the output rate rounded to whole steps (at least 1)."""
        return max(1, int(round(1.0 / (self.output_rate * self.dt))))


def load_experiment(path: Path | str, *, root: Optional[ConfigRoot] = None) -> ExperimentSpec:
    """Read, validate and resolve an experiment file (and the hand it names).

    Args:
        root: the config root its references (hand, meshes, drive file, hardware)
            must stay inside; default: the file's own, as when it is named on the
            command line (:func:`handpipe.config.paths.config_root`).

    Raises:
        ConfigError: every problem, with file:line and field path.
    """
    path = Path(path)
    cfg, marks = load_model(ExperimentConfig, path)
    return resolve_experiment(cfg, marks=marks, base_dir=path.parent, source=path, root=root)


def load_recorded_experiment(path: Path | str) -> ExperimentSpec:
    """Load the experiment as a run recorded it (a run folder's experiment.yaml).

    handpipe wrote it, with absolute references that were checked against the
    config root when the run was made; they are not confined again (the run
    folder is elsewhere), but special files are still refused.
    """
    return load_experiment(path, root=ConfigRoot.anywhere())


def resolve_experiment(
    cfg: ExperimentConfig,
    *,
    marks: Optional[Marks] = None,
    base_dir: Optional[Path] = None,
    source: Optional[Path] = None,
    hand: Optional[HandSpec] = None,
    root: Optional[ConfigRoot] = None,
) -> ExperimentSpec:
    """Resolve a validated experiment config into SI, checking names against its hand.

    ``hand``, when given, is used instead of loading ``cfg.hand`` (a hand with overrides applied,
    its reference checked by the caller). ``root``: the config root of the references (default:
    the root of ``source``, or of ``base_dir``).
    """
    marks = marks or Marks(source)
    base_dir = base_dir or (source.parent if source is not None else Path.cwd())
    root = root or root_for(source, base_dir)
    issues: list[Issue] = []

    def add(loc: tuple, msg: str) -> None:
        issues.append(marks.issue(loc, msg))

    _check_ranges(cfg, add)
    if issues:  # before the hand is loaded and anything is computed from these numbers
        raise ConfigError(issues)

    if hand is None:
        hand_path = resolve_reference(base_dir, cfg.hand, marks, ("hand",), kind="hand config", root=root)
        hand = load_hand(hand_path, root=root)  # its own errors name the hand file
    else:
        hand_path = locate(base_dir, cfg.hand)
    if cfg.hil is not None:
        problem, _ = reference_problem(base_dir, cfg.hil.hardware, kind="hardware config", root=root)
        if problem:
            add(("hil", "hardware"), problem)
    ls, ang = LENGTH_SCALE[cfg.units], ANGLE_SCALE[cfg.angles]
    ph = cfg.physics

    world_T_hand = pose_to_matrix(cfg.scene.hand_pose, ls, ang) @ hand.world_T_hand
    table = None
    if cfg.scene.table is not None:
        tb = cfg.scene.table
        table = TableSpec(tb.height * ls, (tb.size[0] * ls, tb.size[1] * ls), (tb.xy[0] * ls, tb.xy[1] * ls), tb.friction)
    objects = []
    seen: set[str] = set()
    for i, o in enumerate(cfg.scene.objects):
        if o.name in seen:
            add(("scene", "objects", i, "name"), f"duplicate object name {o.name!r}")
        seen.add(o.name)
        stl = None
        if o.stl is not None:
            problem, stl = reference_problem(base_dir, o.stl, kind="STL file", root=root)
            if not problem:
                why = mesh_problem(stl)
                problem = f"{stl} is not a usable STL mesh: {why}" if why else ""
            if problem:
                add(("scene", "objects", i, "stl"), problem)
        objects.append(
            ObjectSpec(
                name=o.name, shape=o.shape, size=np.asarray(o.size) * ls if o.size else None,
                radius=o.radius * ls if o.radius else None, height=o.height * ls if o.height else None,
                stl=stl, scale=o.scale, mass=o.mass, friction=o.friction, pose=pose_to_matrix(o.pose, ls, ang),
                held_until=o.held_until,
            )
        )

    drive = cfg.drive
    n = hand.n_joints
    mode: str = drive.mode  # a file drive: joint or tendon, by the file's columns
    force_tendons: tuple[int, ...] = ()
    tension_rows: list[np.ndarray] = []
    times: list[float] = []
    rows: list[np.ndarray] = []
    base_rows: list[Optional[np.ndarray]] = []
    if drive.mode == "joint":
        current = np.clip(np.zeros(n), hand.joint_limits[:, 0], hand.joint_limits[:, 1])
        for k, kf in enumerate(drive.keyframes):
            loc = ("drive", "keyframes", k)
            if kf.posture is not None:
                if kf.posture not in hand.postures:
                    add(loc + ("posture",), f"unknown posture {kf.posture!r}; postures of {hand.name}: {', '.join(hand.postures) or '(none)'}")
                else:
                    current = hand.postures[kf.posture].copy()
            target = current.copy()
            for name, v in (kf.q or {}).items():
                if name not in hand.joint_names:
                    add(loc + ("q", name), f"unknown joint {name!r}; joints: {', '.join(hand.joint_names)}")
                    continue
                j = hand.joint_names.index(name)
                target[j] = v * ang
                lo, hi = hand.joint_limits[j]
                if not lo - 1e-12 <= target[j] <= hi + 1e-12:
                    add(loc + ("q", name), f"{v:g} is outside the joint's limits [{lo / ang:g}, {hi / ang:g}]")
            target = _couple(hand, target)
            current = target
            times.append(kf.t)
            rows.append(target)
            base_rows.append(np.asarray(kf.hand_xyz) * ls if kf.hand_xyz is not None else None)
    elif drive.mode == "tendon":
        if not hand.tendons:
            add(("drive", "mode"), f"hand {hand.name!r} has no tendons; use mode 'joint'")
        acts = hand.actuator_names
        for k, kf in enumerate(drive.keyframes):
            row = np.zeros(len(acts))
            for name, v in (kf.pull or {}).items():
                if name not in acts:
                    add(("drive", "keyframes", k, "pull", name), f"unknown actuator {name!r}; actuators: {', '.join(acts) or '(none)'}")
                    continue
                a = hand.tendon_set.actuators[name]
                row[acts.index(name)] = v * ls
                if not a.min_pull - 1e-12 <= v * ls <= a.max_pull + 1e-12:
                    add(("drive", "keyframes", k, "pull", name), f"pull-in {v:g} is outside the actuator's range [{a.min_pull / ls:g}, {a.max_pull / ls:g}]")
            times.append(kf.t)
            rows.append(row)
            base_rows.append(np.asarray(kf.hand_xyz) * ls if kf.hand_xyz is not None else None)
        force_tendons, tension_rows = _tension_rows(hand, drive.keyframes, add)
    else:
        mode, times, rows, base_rows = _file_targets(hand, base_dir, drive.file or "", root, add)

    if issues:
        raise ConfigError(issues)
    base = _base_schedule(times, base_rows, world_T_hand, drive.interpolation)
    targets = Schedule(np.asarray(times), np.asarray(rows), drive.interpolation)
    tensions = Schedule(np.asarray(times), np.asarray(tension_rows), drive.interpolation) if force_tendons else None
    window = cfg.metrics.hold_window or (0.8 * ph.duration, ph.duration)
    if not (0 <= window[0] < window[1] <= ph.duration + 1e-12):
        raise ConfigError([marks.issue(("metrics", "hold_window"), f"hold window {list(window)} must lie within [0, duration = {ph.duration}] and be increasing")])
    spec = ExperimentSpec(
        name=cfg.name, config=cfg, source=source, hand=hand, hand_path=hand_path, engine=ph.engine, dt=ph.dt,
        duration=ph.duration,
        gravity=np.asarray(ph.gravity, dtype=float), solver_iterations=ph.solver_iterations, substeps=ph.substeps,
        seed=ph.seed,
        inextensible_stiffness=ph.inextensible_stiffness, contact_stiffness=ph.contact_stiffness,
        contact_damping=ph.contact_damping, world_T_hand=world_T_hand, table=table,
        objects=tuple(objects), mode=mode, targets=targets, base=base,
        force_tendons=force_tendons, tensions=tensions,
        keyframe_times=np.asarray(times, dtype=float), bandwidth=drive.gains.bandwidth,
        damping_ratio=drive.gains.damping_ratio, feedforward=drive.gains.feedforward,
        output_rate=cfg.outputs.rate, hold_window=(float(window[0]), float(window[1])), length_scale=ls,
        physics_checks=thresholds(cfg.physics_checks, ls, ang),
    )
    _check_success(spec, marks)
    _check_stability(spec, marks)
    _check_sampling(spec, marks)
    return spec


def _check_ranges(cfg: ExperimentConfig, add) -> None:
    """Values outside their physical bounds (in the file's units), a time step that does
    not fit the duration, and runs too long to be meant."""
    ls, ang = LENGTH_SCALE[cfg.units], ANGLE_SCALE[cfg.angles]
    problems = bound_problems(cfg, ls, ang, cfg.units, cfg.angles)
    for loc, problem in problems:
        add(loc, problem)
    ph = cfg.physics
    if any(loc[:1] == ("physics",) for loc, _ in problems):
        return  # the step count of values out of range says nothing more
    if ph.dt >= ph.duration:
        # round(duration / dt) would be 0 or 1 steps: nothing simulated, every criterion vacuous.
        add(("physics", "dt"), f"time step {ph.dt:g} s is not shorter than the duration {ph.duration:g} s; "
                               "a run needs many steps (dt is typically 0.001 s)")
    elif ph.duration / ph.dt * ph.substeps > MAX_STEPS:
        add(("physics", "dt"), f"duration {ph.duration:g} s / dt {ph.dt:g} s x {ph.substeps} substep(s) = "
                               f"{ph.duration / ph.dt * ph.substeps:.3g} engine steps, more than the {MAX_STEPS:.0e} a run may take; "
                               "use a larger dt or a shorter duration")


def _couple(hand: HandSpec, q: np.ndarray) -> np.ndarray:
    """Make followers agree with their leaders."""
    for c in hand.tendon_set.couplings:
        q[c.follower] = c.ratio * q[c.leader] + c.offset
    return q


def _base_schedule(times, base_rows, world_T_hand, interpolation) -> Optional[Schedule]:
    if all(b is None for b in base_rows):
        return None
    current = world_T_hand[:3, 3].copy()
    filled = []
    for b in base_rows:
        if b is not None:
            current = b
        filled.append(current)
    return Schedule(np.asarray(times), np.asarray(filled), interpolation)


def _tension_rows(hand: HandSpec, keyframes, add) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Force-controlled tendons (named in any keyframe's 'tension') and their tension per keyframe [N]."""
    names = hand.tendon_names
    force: list[int] = []
    for k, kf in enumerate(keyframes):
        for name in kf.tension or {}:
            if name not in names:
                add(("drive", "keyframes", k, "tension", name), f"unknown tendon {name!r}; tendons: {', '.join(names) or '(none)'}")
            elif names.index(name) not in force:
                force.append(names.index(name))
    rows, current = [], np.zeros(len(force))
    for k, kf in enumerate(keyframes):
        for name, v in (kf.tension or {}).items():
            if name in names:
                i = names.index(name)
                current[force.index(i)] = v
                hi = hand.tendons[i].tension_limits[1]
                if v > hi:
                    add(("drive", "keyframes", k, "tension", name), f"tension {v:g} N is above the tendon's limit {hi:g} N")
        rows.append(current.copy())
    return tuple(force), rows


#: Suffixes of trajectory files: only a file named as a trajectory is read (its reader quotes cells in errors).
TRAJECTORY_SUFFIXES = (".csv", ".parquet")


def _file_targets(hand: HandSpec, base_dir: Path, value: str, root: ConfigRoot, add) -> tuple[str, list[float], list[np.ndarray], list]:
    """Targets from a trajectory file: joint space with q/<joint>, tendon space with u/<actuator>."""
    from handpipe import trajectory as tr

    dummy = ("joint", [0.0], [np.zeros(hand.n_joints)], [None])
    problem, path = reference_problem(base_dir, value, kind="trajectory file", root=root)
    if not problem and path.suffix.lower() not in TRAJECTORY_SUFFIXES:
        problem = f"{value} is not a trajectory file: expected a {' or '.join(TRAJECTORY_SUFFIXES)} file"
    if problem:
        add(("drive", "file"), problem)
        return dummy
    try:
        traj = tr.read_parquet(path) if path.suffix.lower() == ".parquet" else tr.read_csv(path)
    except ConfigError as e:
        shown = "; ".join(str(i) for i in e.issues[:3]) + (f"; and {len(e.issues) - 3} more" if len(e.issues) > 3 else "")
        add(("drive", "file"), f"{path} does not read as a trajectory: {shown}")
        return dummy
    missing_q = [j for j in hand.joint_names if j not in traj.joint_names()]
    if not missing_q:
        return "joint", list(traj.time), list(traj.matrix("q", hand.joint_names)), [None] * len(traj.time)
    missing_u = [a for a in hand.actuator_names if a not in traj.actuator_names()]
    if hand.actuator_names and not missing_u:
        return "tendon", list(traj.time), list(traj.matrix("u", hand.actuator_names)), [None] * len(traj.time)
    add(
        ("drive", "file"),
        f"{path} needs q/<joint> columns for every joint (missing: {', '.join(missing_q[:6])}"
        f"{'...' if len(missing_q) > 6 else ''}) or u/<actuator> columns for every actuator",
    )
    return dummy


def _check_success(spec: ExperimentSpec, marks: Marks) -> None:
    s = spec.config.success
    issues = []
    names = [o.name for o in spec.objects]
    if s.lifted is not None and s.lifted not in names:
        issues.append(marks.issue(("success", "lifted"), f"unknown object {s.lifted!r}; objects: {', '.join(names) or '(none)'}"))
    valid = set(spec.hand.frame_names) | {f.name for f in spec.hand.fingers} | {spec.hand.palm_link}
    for i, t in enumerate(s.touching):
        if t not in valid:
            issues.append(marks.issue(("success", "touching", i), f"unknown link or finger {t!r}; fingers: {', '.join(f.name for f in spec.hand.fingers)}"))
    if s.final_posture is not None and s.final_posture not in spec.hand.postures:
        issues.append(marks.issue(("success", "final_posture"), f"unknown posture {s.final_posture!r}; postures: {', '.join(spec.hand.postures)}"))
    if issues:
        raise ConfigError(issues)


def _check_sampling(spec: ExperimentSpec, marks: Marks) -> None:
    """Refuse an output rate that leaves fewer than two samples in the hold window (its slip would be undefined)."""
    interval = spec.record_every * spec.dt
    w0, w1 = spec.hold_window
    if interval > (w1 - w0) / 2:
        raise ConfigError([marks.issue(("outputs", "rate"), (
            f"{spec.output_rate:g} samples/s records every {interval:g} s, fewer than two samples in the hold window "
            f"[{w0:g}, {w1:g}] s; use a rate of at least {2.0 / (w1 - w0):.3g}"))])


def _check_stability(spec: ExperimentSpec, marks: Marks) -> None:
    """Refuse a time step at which the explicit joint PD would go unstable.

    The PD is a computed-torque law, so every joint sees the same bandwidth
    ``w`` whatever its inertia; explicit integration needs ``w dt`` well below
    1. Tendon stiffness, joint springs and damping are integrated implicitly by
    the engine and set no such limit.
    """
    if spec.mode == "tendon":
        return
    wdt = spec.bandwidth * spec.dt
    if wdt > MAX_OMEGA_DT:
        raise ConfigError(
            [
                marks.issue(
                    ("physics", "dt"),
                    f"time step {spec.dt:g} s is too large for the joint PD: bandwidth {spec.bandwidth:g} rad/s gives "
                    f"w dt = {wdt:.2f} > {MAX_OMEGA_DT} (unstable); use dt <= {MAX_OMEGA_DT / spec.bandwidth:.6g} s "
                    "or a lower drive.gains.bandwidth",
                )
            ]
        )
