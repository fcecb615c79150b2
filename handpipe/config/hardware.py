"""Hardware config: how a hand's joints and actuators map onto drives on a CAN bus.

Every quantity is SI in the unit of what the drive moves: a ``kind: joint``
drive moves a hand joint (positions in rad, velocities in rad/s, torque in
N m), a ``kind: actuator`` drive moves a tendon actuator's pull-in (m, m/s, N).
Encoder positions are integer counts: ``SI = direction * (counts - zero_offset)
* units_per_count``. ``hand`` and ``dbc_file`` are paths relative to the YAML.
``hand_name`` (default: the name of the hand config ``hand`` points to) and an
optional ``build_sha256`` pin say which hand, and which build of it, the drives
are for: ``handpipe hil`` refuses a run of another (handpipe.hil.target).

:func:`check_against_hand` does the checks that need the resolved hand (names,
limits inside the hand's); :func:`load_hardware` runs both and raises one
:class:`~handpipe.errors.ConfigError` with file:line for every problem.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, Mapping, Optional

from pydantic import Field, StringConstraints, ValidationError, ValidationInfo, field_validator, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from handpipe.config.base import Model, Name
from handpipe.hil.safety import MAX_DURATION_S, RATE_HZ_RANGE

if TYPE_CHECKING:  # pragma: no cover
    from handpipe.model.resolve import HandSpec

Positive = Annotated[float, Field(gt=0)]
Loc = tuple[str | int, ...]

#: Fields an actuator needs when (and only when) its protocol is ``dbc``.
DBC_FIELDS = ("setpoint_message", "setpoint_signal", "feedback_message", "feedback_signal")
_DBC_WHAT = {
    "setpoint_message": "message that carries the position setpoint",
    "setpoint_signal": "signal of setpoint_message holding the setpoint",
    "feedback_message": "message carrying the drive's position",
    "feedback_signal": "signal of feedback_message holding the position",
}


def _errors_at(title: str, errors: list[tuple[Loc, str, Any]]) -> ValidationError:
    """A ValidationError whose errors sit at nested paths (pydantic prefixes the field's own path)."""
    return ValidationError.from_exception_data(
        title,
        [
            # input None: the message already shows the value (load.py then adds no ", got ...").
            InitErrorDetails(type=PydanticCustomError("value_error", "{message}", {"message": msg}), loc=loc, input=None)
            for loc, msg, _value in errors
        ],
    )


class Bus(Model):
    """The CAN bus, as python-can opens it (``can.Bus(interface=..., channel=..., bitrate=..., fd=...)``)."""

    interface: Annotated[str, Field(min_length=1)]
    """python-can interface: socketcan, pcan, kvaser, vector, slcan, virtual, udp_multicast, ..."""
    channel: Annotated[str, Field(min_length=1)]
    """Channel of that interface, e.g. 'can0', 'PCAN_USBBUS1', or any name for 'virtual'."""
    bitrate: Annotated[int, Field(gt=0)] = 1_000_000
    """Nominal (arbitration) bit rate [bit/s]."""
    fd: bool = False
    """Use CAN FD frames."""


class DriveConfig(Model):
    """One drive (one CAN node) moving one hand joint or one tendon actuator."""

    name: Name
    """The hand joint (kind joint, e.g. left_j1) or actuator (kind actuator, e.g. close) it moves."""
    kind: Literal["joint", "actuator"]
    """Whether 'name' is a hand joint (SI unit rad) or a tendon actuator (SI unit m)."""
    node_id: Annotated[int, Field(ge=1, le=127)]
    """CAN node id (1..127), unique on the bus."""
    protocol: Literal["cia402", "dbc"]
    """cia402: CANopen CiA 402 profile position over SDO/PDO; dbc: messages and signals from 'dbc_file'."""
    units_per_count: Positive
    """SI unit (rad or m) per encoder count."""
    direction: Literal[1, -1] = 1
    """+1 if counts grow with the hand's positive direction, -1 if they shrink."""
    zero_offset: int = 0
    """Encoder reading at the hand's zero position [counts]."""
    min: float
    """Lowest commanded position [rad or m]."""
    max: float
    """Highest commanded position [rad or m]; above 'min'."""
    max_velocity: Positive
    """Speed limit [rad/s or m/s]."""
    max_acceleration: Positive
    """Acceleration limit [rad/s^2 or m/s^2]."""
    max_torque: Optional[Positive] = None
    """Torque (joint, N m) or force (actuator, N) limit sent to the drive. Default: the drive's own."""
    setpoint_message: Optional[str] = Field(default=None, validate_default=True)
    """dbc only: name of the message that carries the position setpoint."""
    setpoint_signal: Optional[str] = Field(default=None, validate_default=True)
    """dbc only: signal of 'setpoint_message' holding the setpoint [counts]."""
    feedback_message: Optional[str] = Field(default=None, validate_default=True)
    """dbc only: name of the message the drive sends its position in."""
    feedback_signal: Optional[str] = Field(default=None, validate_default=True)
    """dbc only: signal of 'feedback_message' holding the position [counts]."""

    @field_validator("max")
    @classmethod
    def _above_min(cls, v: float, info: ValidationInfo) -> float:
        lo = info.data.get("min")
        if lo is not None and not v > lo:
            raise ValueError(f"must be above min ({lo})")
        return v

    @field_validator(*DBC_FIELDS)
    @classmethod
    def _dbc_only(cls, v: Optional[str], info: ValidationInfo) -> Optional[str]:
        protocol = info.data.get("protocol")
        if protocol == "dbc" and not v:
            what = _DBC_WHAT[info.field_name] if info.field_name is not None else "name"
            raise ValueError(f"required for protocol dbc: the {what} in dbc_file")
        if protocol == "cia402" and v is not None:
            raise ValueError("only for protocol dbc; a cia402 drive uses its object dictionary, remove this key")
        return v

    @model_validator(mode="after")
    def _counts_fit_int32(self) -> "DriveConfig":
        # A CiA 402 target position (0x607A) is an int32; a DBC signal's range is checked at load_hardware.
        if self.protocol == "cia402":
            problem = counts_problem(self, INT32_RANGE, "a CiA 402 target position (int32)")
            if problem is not None:
                raise _errors_at("DriveConfig", [problem])
        return self

    def to_counts(self, position: float) -> int:
        """Encoder counts for a position [rad or m] (rounded to the nearest count)."""
        return int(round(self.direction * position / self.units_per_count)) + self.zero_offset

    def from_counts(self, counts: float) -> float:
        """Position [rad or m] for an encoder reading [counts] (a DBC signal's value may be fractional)."""
        return self.direction * (counts - self.zero_offset) * self.units_per_count

    def dbc_names(self) -> tuple[str, str, str, str]:
        """(setpoint_message, setpoint_signal, feedback_message, feedback_signal) of a dbc drive (validation requires them)."""
        sm, ss, fm, fs = self.setpoint_message, self.setpoint_signal, self.feedback_message, self.feedback_signal
        if sm is None or ss is None or fm is None or fs is None:
            raise ValueError(f"drive {self.name!r} (protocol {self.protocol}) names no DBC messages and signals")
        return sm, ss, fm, fs


#: The counts a CiA 402 drive takes: target position 0x607A is an int32.
INT32_RANGE = (-(2**31), 2**31 - 1)


def counts_problem(d: DriveConfig, counts: tuple[float, float], what: str) -> Optional[tuple[Loc, str, Any]]:
    """(field, message, None) if zero_offset, or min..max in counts, leaves ``counts`` (lo, hi); else None."""
    lo, hi = counts
    if not lo <= d.zero_offset <= hi:
        return (("zero_offset",), f"{d.zero_offset} counts is outside {what}: {lo:.0f}..{hi:.0f}", None)
    ends = sorted(d.direction * x / d.units_per_count + d.zero_offset for x in (d.min, d.max))
    if ends[0] < lo - 0.5 or ends[1] > hi + 0.5:
        return (
            ("units_per_count",),
            f"min..max [{d.min:g}, {d.max:g}] is {ends[0]:.4g}..{ends[1]:.4g} counts at units_per_count "
            f"{d.units_per_count:g} and zero_offset {d.zero_offset}, outside {what}: {lo:.0f}..{hi:.0f}",
            None,
        )
    return None


class LoopConfig(Model):
    """The real-time replay loop."""

    rate_hz: Annotated[float, Field(ge=RATE_HZ_RANGE[0], le=RATE_HZ_RANGE[1])] = 100.0
    """Cycle rate: one setpoint per drive per cycle [Hz], 1..2000."""
    max_duration_s: Annotated[float, Field(gt=0, le=7 * 86400.0)] = MAX_DURATION_S
    """Longest trajectory a replay accepts [s] (the pre-flight refuses a longer one before allocating it)."""
    start_tolerance: Annotated[float, Field(ge=0)] = 1e-4
    """Largest distance between a drive's actual position and the first sample that a run starts from
    without --move-to-start [SI unit of each drive: rad or m]; the way there is rate limited either way."""
    limit_tolerance: Annotated[float, Field(ge=0, le=1e-3)] = 1e-5
    """A target at most this far outside a drive's [min, max] is clipped onto the limit without a report
    [rad or m] (a simulated joint resting on a limit dips a few micro-radians past it)."""
    feedback_timeout_s: Positive = 0.05
    """Stop when a drive's position feedback is older than this [s]."""
    heartbeat_ms: Annotated[int, Field(gt=0)] = 100
    """Heartbeat / node-guarding period expected from every drive [ms]."""
    following_error_max: Positive
    """Stop when |setpoint - feedback| exceeds this [SI unit of each drive: rad or m]."""
    on_end: Literal["hold", "rest", "disable"] = "disable"
    """At the end: hold the last setpoint, move to 'rest_posture', or disable the drives."""
    rest_posture: Optional[Name] = Field(default=None, validate_default=True)
    """Posture of the hand to move to when on_end is rest (required then, not allowed otherwise)."""
    realtime_priority: Optional[Annotated[int, Field(ge=1, le=99)]] = None
    """Run the replay loop and its bus threads under SCHED_FIFO at this priority, 1..99 (Linux; root or
    CAP_SYS_NICE; refused: the run goes on under the ordinary scheduler and says so). On a shared host the
    ordinary scheduler let other processes delay a cycle by milliseconds (benchmarks/README.md, HIL).
    Default: the ordinary scheduler. ``handpipe hil --realtime-priority`` overrides it."""

    @field_validator("rest_posture")
    @classmethod
    def _rest(cls, v: Optional[str], info: ValidationInfo) -> Optional[str]:
        on_end = info.data.get("on_end")
        if on_end == "rest" and v is None:
            raise ValueError("required when on_end is rest: the hand posture to move to at the end")
        if on_end in ("hold", "disable") and v is not None:
            raise ValueError(f"only used when on_end is rest (on_end is {on_end!r}); remove it")
        return v


class HardwareConfig(Model):
    """A hand's drives on one CAN bus, and how the replay loop runs them."""

    hand: Annotated[str, Field(min_length=1)]
    """Hand config the drives belong to (path relative to this file)."""
    hand_name: Optional[Name] = None
    """The hand's ``name`` (e.g. gripper3): the drives are set up for that hand, and ``handpipe hil``
    refuses a run of any other (the run's build/build.json says which hand it simulated). Must be the
    name of the hand config ``hand`` points to. Default: that hand config's name."""
    build_sha256: Optional[Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{64}$")]] = None
    """Pin one build of the hand: the ``input_sha256`` of its build/build.json (``handpipe build``). A run
    whose build has another hash (the hand config changed since), or that names no build, is refused.
    Default: no pin (the hand's name is compared, not its build)."""
    bus: Bus
    """The CAN bus."""
    actuators: Annotated[tuple[DriveConfig, ...], Field(min_length=1)]
    """One entry per drive; names and node ids unique."""
    loop: LoopConfig
    """The replay loop."""
    dbc_file: Optional[str] = None
    """DBC database for dbc drives (path relative to this file); required when any drive uses dbc."""

    @field_validator("actuators")
    @classmethod
    def _unique(cls, drives: tuple[DriveConfig, ...]) -> tuple[DriveConfig, ...]:
        errors: list[tuple[Loc, str, Any]] = []
        names: dict[str, int] = {}
        nodes: dict[int, int] = {}
        for i, d in enumerate(drives):
            if d.name in names:
                errors.append(((i, "name"), f"duplicate name {d.name!r} (also actuators[{names[d.name]}])", d.name))
            names.setdefault(d.name, i)
            if d.node_id in nodes:
                errors.append(
                    ((i, "node_id"), f"duplicate node_id {d.node_id} (also actuators[{nodes[d.node_id]}])", d.node_id)
                )
            nodes.setdefault(d.node_id, i)
        if errors:
            raise _errors_at("HardwareConfig", errors)
        return drives

    @model_validator(mode="after")
    def _dbc_file(self) -> "HardwareConfig":
        if self.dbc_file is None and any(d.protocol == "dbc" for d in self.actuators):
            users = [d.name for d in self.actuators if d.protocol == "dbc"]
            raise _errors_at(
                "HardwareConfig",
                [(("dbc_file",), f"required: drives {', '.join(users)} use protocol dbc", None)],
            )
        return self

    def drive(self, name: str) -> DriveConfig:
        """The drive called ``name``."""
        for d in self.actuators:
            if d.name == name:
                return d
        raise KeyError(f"no drive {name!r}; drives: {', '.join(d.name for d in self.actuators)}")


@dataclass(frozen=True)
class HardwareIssue:
    """One problem found by :func:`check_against_hand`: field path and message."""

    loc: Loc
    message: str

    def __iter__(self):  # lets callers unpack ``loc, message = issue``
        return iter((self.loc, self.message))


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def check_against_hand(cfg: HardwareConfig, hand: "HandSpec") -> list[HardwareIssue]:
    """Problems of ``cfg`` that need the resolved hand; empty when the config fits it.

    Each drive must name a joint (kind joint) or an actuator (kind actuator) of
    the hand; a joint drive's [min, max] must lie inside the joint limits
    [rad]; an actuator drive's [min, max] inside [min_pull, max_pull] [m], its
    max_velocity at most max_speed [m/s] and its max_torque at most max_force
    [N]. A ``rest_posture`` must be a posture of the hand.
    """
    out: list[HardwareIssue] = []
    joints = {n: tuple(float(x) for x in lim) for n, lim in zip(hand.joint_names, hand.joint_limits)}
    actuators = hand.tendon_set.actuators
    tol = 1e-12
    for i, d in enumerate(cfg.actuators):
        loc: Loc = ("actuators", i)
        if d.kind == "joint":
            if d.name not in joints:
                hint = " (it is an actuator of the hand: use kind actuator)" if d.name in actuators else ""
                out.append(
                    HardwareIssue(
                        loc + ("name",),
                        f"{d.name!r} is not a joint of hand {hand.name!r}{hint}; joints: {', '.join(joints)}",
                    )
                )
                continue
            lo, hi = joints[d.name]
            what = f"joint limits of {d.name} [{_fmt(lo)}, {_fmt(hi)}] rad"
        else:
            if d.name not in actuators:
                hint = " (it is a joint of the hand: use kind joint)" if d.name in joints else ""
                valid = ", ".join(actuators) or "none (the hand has no actuators)"
                out.append(
                    HardwareIssue(loc + ("name",), f"{d.name!r} is not an actuator of hand {hand.name!r}{hint}; actuators: {valid}")
                )
                continue
            a = actuators[d.name]
            lo, hi = a.min_pull, a.max_pull
            what = f"pull range of actuator {d.name} [{_fmt(lo)}, {_fmt(hi)}] m"
            if d.max_velocity > a.max_speed + tol:
                out.append(
                    HardwareIssue(
                        loc + ("max_velocity",),
                        f"{_fmt(d.max_velocity)} m/s is above the actuator's max_speed {_fmt(a.max_speed)} m/s",
                    )
                )
            if d.max_torque is not None and d.max_torque > a.max_force + tol:
                out.append(
                    HardwareIssue(
                        loc + ("max_torque",), f"{_fmt(d.max_torque)} N is above the actuator's max_force {_fmt(a.max_force)} N"
                    )
                )
        if d.min < lo - tol:
            out.append(HardwareIssue(loc + ("min",), f"min {_fmt(d.min)} is outside the {what}"))
        if d.max > hi + tol:
            out.append(HardwareIssue(loc + ("max",), f"max {_fmt(d.max)} is outside the {what}"))
    if cfg.loop.rest_posture is not None and cfg.loop.rest_posture not in hand.postures:
        out.append(
            HardwareIssue(
                ("loop", "rest_posture"),
                f"no posture {cfg.loop.rest_posture!r} in hand {hand.name!r}; postures: {', '.join(hand.postures) or 'none'}",
            )
        )
    return out


@dataclass(frozen=True)
class Hardware:
    """A loaded hardware config with its resolved hand and absolute paths."""

    config: HardwareConfig
    hand: "HandSpec"
    source: Path
    dbc_path: Optional[Path]
    count_ranges: Mapping[str, tuple[int, int]] = field(default_factory=dict)
    """Drive -> the encoder counts its protocol carries (lo, hi); int32 when absent (CiA 402)."""


def load_hardware(path: Path | str) -> Hardware:
    """Read a hardware config, load its hand, check one against the other.

    Raises:
        ConfigError: one issue per problem, with file:line and field path.
    """
    from handpipe.config.load import load_model
    from handpipe.errors import ConfigError
    from handpipe.model.resolve import load_hand
    from handpipe.config.paths import config_root, resolve_reference

    path = Path(path)
    cfg, marks = load_model(HardwareConfig, path)
    hand_path = resolve_reference(path.parent, cfg.hand, marks, ("hand",), kind="hand config", root=config_root(path))
    if not hand_path.is_file():
        raise ConfigError([marks.issue(("hand",), f"hand config not found: {hand_path}")])
    hand = load_hand(hand_path)
    issues = [marks.issue(i.loc, i.message) for i in check_against_hand(cfg, hand)]
    if cfg.hand_name is not None and cfg.hand_name != hand.name:
        issues.append(marks.issue(("hand_name",), f"the hand config {hand_path} is hand {hand.name!r}, not {cfg.hand_name!r}: "
                                  "point 'hand' at the hand the drives belong to, or correct 'hand_name'"))
    dbc_path = None
    ranges: dict[str, tuple[int, int]] = {}
    if cfg.dbc_file is not None:
        dbc_path = resolve_reference(path.parent, cfg.dbc_file, marks, ("dbc_file",), kind="DBC file", root=config_root(path))
        if not dbc_path.is_file():
            issues.append(marks.issue(("dbc_file",), f"DBC file not found: {dbc_path}"))
        else:
            problems, ranges = check_dbc(cfg, dbc_path)
            issues += [marks.issue(loc, message) for loc, message in problems]
    if issues:
        raise ConfigError(issues)
    return Hardware(cfg, hand, path, dbc_path, ranges)


def check_dbc(cfg: HardwareConfig, dbc_path: Path) -> tuple[list[tuple[Loc, str]], dict[str, tuple[int, int]]]:
    """Parse the DBC; (problems as (field path, message), drive -> counts its setpoint signal carries).

    Each dbc drive's messages and signals must exist, and its [min, max] in
    counts must fit the setpoint signal. Messages never quote the file.
    """
    from handpipe.errors import HardwareError
    from handpipe.hil.protocols.dbc import load_dbc, signal_range

    try:
        db = load_dbc(dbc_path)
    except HardwareError as e:
        return [(("dbc_file",), str(e))], {}
    problems: list[tuple[Loc, str]] = []
    ranges: dict[str, tuple[int, int]] = {}
    messages = {m.name: m for m in db.messages}
    for i, d in enumerate(cfg.actuators):
        if d.protocol != "dbc":
            continue
        found = True
        for msg_field, sig_field in (("setpoint_message", "setpoint_signal"), ("feedback_message", "feedback_signal")):
            name, sig = getattr(d, msg_field), getattr(d, sig_field)
            if name not in messages:
                problems.append((("actuators", i, msg_field), f"no message {name!r} in the DBC; messages: {', '.join(messages) or 'none'}"))
                found = False
            elif sig not in [s.name for s in messages[name].signals]:
                problems.append((("actuators", i, sig_field), f"message {name!r} has no signal {sig!r}; signals: "
                                 + ", ".join(s.name for s in messages[name].signals)))
                found = False
        if not found:
            continue
        setpoint_message, setpoint_signal, _, _ = d.dbc_names()
        ranges[d.name] = signal_range(db, setpoint_message, setpoint_signal)
        problem = counts_problem(d, ranges[d.name], f"the range of signal {setpoint_signal!r} of {setpoint_message!r}")
        if problem is not None:
            problems.append((("actuators", i) + problem[0], problem[1]))
    return problems, ranges

