"""Experiment config: what the hand does, in which scene, for how long, and what counts as success.

Lengths in the file's ``units``, angles in its ``angles``; time in s, mass in
kg, force in N. The hand is a path to a hand config, relative to this file.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Optional, Union

from pydantic import Field, field_validator, model_validator

from handpipe.config import bounds as B
from handpipe.config.base import Model, Name
from handpipe.config.compare import CompareSection
from handpipe.config.hand import Angle, AngleUnit, Coord, LengthUnit, Pose, Size
from handpipe.config.sweep import SweepSection

Positive = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]


class Physics(Model):
    """Integration settings."""

    dt: Annotated[Positive, B.DT] = 0.001
    """Time step [s]; shorter than the duration."""
    duration: Annotated[Positive, B.DURATION] = 2.0
    """Simulated time [s]."""
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    """Gravity in the world [m/s^2], at most 1000 m/s^2 in magnitude."""
    solver_iterations: Annotated[int, Field(ge=1, le=1000)] = 50
    """PyBullet constraint solver iterations per step."""
    substeps: Annotated[int, Field(ge=1, le=64)] = 1
    """Physics substeps per control step: PyBullet integrates dt / substeps with the
    torques held, while tendons and controllers run once per dt (control decimation)."""
    seed: int = 0
    """Seed of every random choice (recorded with the trajectory)."""
    inextensible_stiffness: Optional[Annotated[Positive, B.TENDON_STIFFNESS]] = None
    """Stiffness [N/m] given to inextensible tendons in dynamics; default: each one's
    largest tension (its limit, or its motor's force limit if lower) over 0.01 mm, so that
    it stretches at most 0.01 mm (handpipe.model.tension_law)."""
    contact_stiffness: Annotated[Positive, B.CONTACT_STIFFNESS] = 1e5
    """Normal stiffness of every contact [N/m] (hand links, objects, table): 0.6 mm of
    overlap carries 60 N. Bullet integrates it implicitly (as its ERP and CFM)."""
    contact_damping: Annotated[Positive, B.CONTACT_DAMPING] = 60.0
    """Normal damping of every contact [N s/m]."""
    engine: Literal["pybullet", "mujoco"] = "pybullet"
    """Physics engine: PyBullet (the default) or MuJoCo, from the build's URDF or MJCF
    (``handpipe simulate --engine`` overrides it)."""

    @field_validator("gravity")
    @classmethod
    def _gravity(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        norm = math.hypot(*v)  # no overflow for components near 1e308
        if norm > B.MAX_GRAVITY:
            raise ValueError(f"|gravity| = {norm:.6g} m/s^2 is above {B.MAX_GRAVITY:g} m/s^2 (100 g)")
        return v


class Table(Model):
    """A fixed table under the hand."""

    height: Coord = 0.0
    """Top surface z [length unit]."""
    size: tuple[Size, Size] = (600.0, 600.0)
    """Top surface x, y extent [length unit]."""
    xy: tuple[Coord, Coord] = (0.0, 0.0)
    """Centre of the top surface [length unit]."""
    friction: Annotated[NonNeg, B.FRICTION] = 0.8
    """Lateral friction coefficient."""


class SceneObject(Model):
    """A rigid object: box, sphere, cylinder or an STL mesh."""

    name: Name
    shape: Literal["box", "sphere", "cylinder", "mesh"]
    """Shape; box needs size, sphere radius, cylinder radius and height, mesh stl (+ scale)."""
    size: Optional[tuple[Size, Size, Size]] = None
    """Box extents [length unit]."""
    radius: Optional[Size] = None
    """Sphere or cylinder radius [length unit]."""
    height: Optional[Size] = None
    """Cylinder height (along its z) [length unit]."""
    stl: Optional[str] = None
    """Mesh file, relative to the experiment file; its own unit times 'scale' gives metres."""
    scale: Annotated[Positive, B.SCALE] = 1.0
    """Mesh scale to metres (e.g. 0.001 for an STL in mm)."""
    mass: Annotated[Positive, B.MASS] = 0.1
    """Mass [kg]."""
    friction: Annotated[NonNeg, B.FRICTION] = 0.8
    """Lateral friction coefficient."""
    pose: Pose = Pose()
    """Initial pose in the world."""
    held_until: Optional[Annotated[NonNeg, B.TIME]] = None
    """Hold the object fixed at its pose until this time [s] (handed over, then released)."""

    @model_validator(mode="after")
    def _dimensions(self) -> "SceneObject":
        need = {"box": ("size",), "sphere": ("radius",), "cylinder": ("radius", "height"), "mesh": ("stl",)}[self.shape]
        missing = [f for f in need if getattr(self, f) is None]
        if missing:
            raise ValueError(f"a {self.shape} needs {' and '.join(need)}; missing: {', '.join(missing)}")
        return self


class Scene(Model):
    """Where the hand is and what is around it."""

    hand_pose: Pose = Pose()
    """Pose of the hand frame in the world at t = 0."""
    table: Optional[Table] = None
    """A table, or none."""
    objects: tuple[SceneObject, ...] = ()


class Keyframe(Model):
    """A target at a time: a named posture, joint values, actuator pull-ins or tendon tensions."""

    t: Annotated[NonNeg, B.TIME]
    """Time [s]."""
    posture: Optional[Name] = None
    """Joint space: a named posture of the hand."""
    q: Optional[dict[Name, Angle]] = None
    """Joint space: joint values by name [angle unit]; joints not named keep the posture's (or 0)."""
    pull: Optional[dict[Name, Coord]] = None
    """Tendon space: actuator pull-ins by actuator name [length unit]; others 0."""
    tension: Optional[dict[Name, Annotated[NonNeg, B.FORCE]]] = None
    """Tendon space: tensions by tendon name [N]; a tendon named in any keyframe is
    force-controlled for the whole run (it keeps its last commanded tension)."""
    hand_xyz: Optional[tuple[Coord, Coord, Coord]] = None
    """Move the hand base to this position [length unit] (a driven base), keeping its orientation."""


class Gains(Model):
    """Joint PD gains, scaled to each joint's inertia: kp = M_jj w^2, kd = 2 zeta M_jj w."""

    bandwidth: Annotated[Positive, B.BANDWIDTH] = 40.0
    """w [rad/s]; the validator refuses w dt > 0.5, where the explicit PD would go unstable."""
    damping_ratio: Annotated[Positive, B.DAMPING_RATIO] = 1.0
    """zeta."""
    feedforward: bool = True
    """Add inverse-dynamics torques (Pinocchio RNEA) of the reference motion."""


class Drive(Model):
    """How the hand is driven (the paper's drive)."""

    mode: Literal["joint", "tendon", "file"]
    """joint: PD on interpolated joint keyframes; tendon: actuator pull-ins, tendons pull the joints;
    file: targets read from a trajectory file (CSV or Parquet)."""
    keyframes: tuple[Keyframe, ...] = ()
    """Targets at times, in increasing time."""
    interpolation: Literal["linear", "cubic", "min_jerk"] = "min_jerk"
    """Between keyframes: linear, cubic (C1, zero end velocities) or minimum jerk (C2)."""
    file: Optional[str] = None
    """file mode: CSV or Parquet with 'time' and q/<joint> columns for every joint (joint-space
    targets) or u/<actuator> columns for every actuator (pull-in targets, tendon space)."""
    gains: Gains = Gains()

    @field_validator("keyframes")
    @classmethod
    def _ordered(cls, v: tuple[Keyframe, ...]) -> tuple[Keyframe, ...]:
        for k, (a, b) in enumerate(zip(v[:-1], v[1:])):
            if b.t <= a.t:
                raise ValueError(f"keyframe times must increase: keyframes[{k + 1}].t = {b.t} follows {a.t}")
        return v

    @model_validator(mode="after")
    def _mode(self) -> "Drive":
        if self.mode == "file":
            if self.file is None:
                raise ValueError("mode 'file' needs 'file' (a CSV or Parquet trajectory)")
        elif not self.keyframes:
            raise ValueError(f"mode {self.mode!r} needs at least one keyframe")
        for k, kf in enumerate(self.keyframes):
            joint = kf.posture is not None or kf.q is not None
            if self.mode == "joint" and (kf.pull is not None or kf.tension is not None):
                raise ValueError(f"keyframes[{k}]: 'pull' and 'tension' are for mode 'tendon'; joint mode takes posture or q")
            if self.mode == "tendon" and joint:
                raise ValueError(f"keyframes[{k}]: posture/q are for mode 'joint'; tendon mode takes pull or tension")
        return self


class Success(Model):
    """Criteria the run must meet; a failed one makes ``handpipe simulate`` exit with code 3."""

    max_tracking_rms: Optional[Annotated[Positive, B.ANGLE_TOL]] = None
    """Largest RMS joint tracking error [rad] (joint mode)."""
    max_tension_limit_hits: Optional[Annotated[int, Field(ge=0)]] = None
    """Most samples in which a tendon sits at its upper tension limit."""
    lifted: Optional[Name] = None
    """This object must be lifted by at least min_lift and held over the hold window."""
    min_lift: Annotated[Positive, B.COORD] = 20.0
    """[length unit]."""
    max_slip: Annotated[Positive, B.COORD] = 5.0
    """Largest object displacement over the hold window [length unit]."""
    min_contacts: Optional[Annotated[int, Field(ge=0)]] = None
    """Fewest finger links touching objects at the end."""
    touching: tuple[Name, ...] = ()
    """Links (or fingers: any of their links) that must touch an object at the end."""
    final_posture: Optional[Name] = None
    """The final posture must be within final_posture_tol of this named posture."""
    final_posture_tol: Annotated[Positive, B.ANGLE_TOL] = 0.05
    """[rad], per joint."""


Check = Optional[Union[NonNeg, Literal["off"]]]


class PhysicsChecks(Model):
    """Thresholds of the physics health every run measures (``metrics.json`` ``physics``).

    A run beyond one is not a pass (``handpipe simulate`` exits with code 3 and
    names the check). Unset: the default (in brackets, SI); ``off``: measured
    and reported, not checked.
    """

    max_limit_overshoot: Check = None
    """Furthest any joint may go past its limits [angle unit] (1 deg)."""
    max_coupling_error: Check = None
    """Largest |q_follower - (ratio q_leader + offset)| of any coupling [angle unit] (0.5 deg)."""
    max_penetration: Check = None
    """Deepest overlap of any two bodies [length unit] (1 mm)."""
    max_contact_force_ratio: Check = None
    """Largest total contact force on an object over its weight (50)."""
    max_hand_contact_force: Check = None
    """Largest total contact force on the hand [N] (off)."""
    max_energy_gain: Check = None
    """Most energy the hand may gain beyond the work of its joint torques in free motion,
    fixed-base hands only [J] (1e-4 J)."""
    max_inextensible_stretch: Check = None
    """Most an inextensible tendon may stretch under its tension in dynamics [length unit] (0.1 mm)."""
    max_contact_force_step: Check = None
    """Largest one-step change of the hand's total contact force [N] (off)."""
    max_tension_step: Check = None
    """Largest one-step change of a tendon's tension [N] (off)."""
    max_velocity_step: Check = None
    """Largest one-step change of a joint velocity [angle unit/s] (off)."""

    @field_validator("*", mode="before")
    @classmethod
    def _number_or_off(cls, v: object) -> object:
        # One message for the two forms, instead of one per member of the union.
        if v is None or v == "off" or (isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0):
            return v
        raise ValueError(f"expected a number >= 0 (in the file's units) or 'off', got {v!r}")


class CameraConfig(Model):
    """A camera: a preset (front, side, top, iso) or a free camera with a position."""

    name: Name = "iso"
    """Preset name, or any name for a free camera (then give position)."""
    position: Optional[tuple[Coord, Coord, Coord]] = None
    """Free camera position in the world [length unit]."""
    look_at: Optional[tuple[Coord, Coord, Coord]] = None
    """Point looked at [length unit]; default: the hand's centre."""
    fov: Annotated[float, Field(gt=1, lt=179)] = 45.0
    """Vertical field of view [deg]."""


class RenderConfig(Model):
    """Pictures of the run (handpipe render)."""

    cameras: tuple[CameraConfig, ...] = (CameraConfig(),)
    """Cameras; frames and video come from each (the first one makes the contact sheet)."""
    width: Annotated[int, Field(ge=16, le=4096)] = 640
    """Image width [px]."""
    height: Annotated[int, Field(ge=16, le=4096)] = 480
    """Image height [px]."""
    fps: Annotated[Positive, B.FPS] = 30.0
    """Frames per second of simulated time, for frames/ and video.mp4."""
    tendons: bool = True
    """Draw tendon routes coloured by tension."""
    contacts: bool = True
    """Draw contact forces as arrows."""
    video: bool = True
    """Write video.mp4."""


class Outputs(Model):
    """What to record."""

    rate: Annotated[Positive, B.RATE] = 100.0
    """Samples per second in the trajectory [1/s]; at most one sample per time step is recorded,
    and at least two must fall in the hold window."""


class Metrics(Model):
    """How metrics are computed."""

    hold_window: Optional[Annotated[tuple[NonNeg, NonNeg], B.TIME]] = None
    """[start, end] time [s] over which the object must not move; default: the last 20% of the run."""


class Tolerance(Model):
    """How far a value may move from its baseline and still pass: |run - baseline| <= abs + rel |baseline|.

    SI, in the unit of the value compared (the suffix of a metric's name: _m, _n,
    _rad, _s; a trajectory column's unit), not in this file's ``units``: the values
    compared come from metrics.json and the trajectory, which are SI.
    """

    abs: NonNeg = 0.0
    """Absolute tolerance [SI unit of the value]."""
    rel: NonNeg = 0.0
    """Relative tolerance, a fraction of |baseline| (0.01 = 1 %)."""


#: Trajectory groups that ``handpipe check`` samples at the keyframes.
TrajectoryGroup = Literal["q", "u", "tension", "object"]


class Regression(Model):
    """Tolerances of ``handpipe check`` (a run against a baseline); SI, like metrics.json.

    Metric names are dotted paths into metrics.json (``objects.can.lift_m``,
    ``tendons.peak_n.left_flexor``, list items as ``final_xyz_m[2]``); patterns
    are shell-style (``*`` matches any text, dots included; ``?`` one character).
    A baseline file's own ``tolerances`` (same fields) take precedence over these.
    """

    default: Tolerance = Tolerance(abs=1e-9, rel=1e-6)
    """Tolerance of a metric that no pattern in 'metrics' matches; the default leaves room
    for rounding only (a rerun on one machine repeats the run bit for bit)."""
    metrics: dict[str, Tolerance] = {}
    """Tolerance by metric name or pattern, e.g. ``"objects.*.lift_m": {abs: 0.002}``; an exact
    name wins over patterns, then the first pattern that matches in the order written."""
    ignore: tuple[str, ...] = ()
    """Metrics not compared at all (names or patterns), e.g. ``contacts.max_total_normal_force_n``."""
    trajectory: dict[TrajectoryGroup, Tolerance] = {}
    """Tolerance of the trajectory samples at the keyframes, by column group (q [rad],
    u [m], tension [N], object [m and 1]); a group not named takes 'default'."""

    @field_validator("metrics", "ignore")
    @classmethod
    def _patterns(cls, v: "dict[str, Tolerance] | tuple[str, ...]") -> "dict[str, Tolerance] | tuple[str, ...]":
        for p in v:
            if not p.strip() or p != p.strip():
                raise ValueError(f"metric name or pattern {p!r} is empty or has surrounding spaces")
        return v


class HilRequest(Model):
    """Replay the simulated trajectory on hardware as the pipeline's last stage (``handpipe run``)."""

    hardware: str
    """Hardware config file, relative to this file (``configs/hardware/*.yaml``)."""
    clamp: bool = False
    """Clamp out-of-limit setpoints (with a report) instead of refusing the trajectory."""
    move_to_start: bool = False
    """Drives not resting at the trajectory's first sample are moved there first, at their
    velocity and acceleration limits (else such a run is refused: handpipe hil --move-to-start)."""


class ExperimentConfig(Model):
    """An experiment: a hand, a scene, a drive, outputs, metrics and success criteria."""

    name: Name
    """Experiment name; the output folder is named after it."""
    hand: str
    """Hand config file, relative to this file."""
    units: LengthUnit
    """Length unit of this file."""
    angles: AngleUnit
    """Angle unit of this file."""
    description: str = ""
    physics: Physics = Physics()
    scene: Scene = Scene()
    drive: Drive
    outputs: Outputs = Outputs()
    metrics: Metrics = Metrics()
    success: Success = Success()
    physics_checks: PhysicsChecks = PhysicsChecks()
    """Thresholds of the physics health (limits, couplings, contacts, energy): a run beyond one fails."""
    render: RenderConfig = RenderConfig()
    regression: Regression = Regression()
    """Tolerances of ``handpipe check`` against a baseline."""
    compare: CompareSection = CompareSection()
    """Tolerances of ``handpipe compare`` (two runs of this experiment), in this file's units."""
    hil: Optional[HilRequest] = None
    """Ask ``handpipe run`` for the hil stage on this hardware (``--hardware`` overrides it)."""
    sweep: Optional[SweepSection] = None
    """A sweep of this experiment, run by ``handpipe sweep`` on this file (``handpipe run`` ignores it)."""
