"""Replay a trajectory on CiA 402 or DBC drives over CAN, with a watchdog and a controlled stop.

Order of a run: the log name checked (a plain file name, LOG_SUFFIXES) ->
pre-flight: duration and rate bounds (before anything is allocated), every
setpoint against the limits (refuse or clamp; with on_end "rest", a move to
the rest posture appended first), every count inside the protocol's range ->
a dry run only writes the frames it would send to the bus log (it reads no
drive, so it assumes each rests on the first sample; hil.json says so) -> otherwise
one loop drives the run, with the garbage collector's long pauses kept out:
handpipe.hil.loop_cia402 (NMT and the 402 state machine, RPDO setpoints and a
SYNC each cycle) or handpipe.hil.loop_dbc (DBC setpoint and feedback frames).
What both loops share (cycle timing, the bus watch, how a run ends, hil.json
and feedback.parquet) is in handpipe.hil.loop_common.

A refused trajectory writes hil.json and raises HardwareError; nothing is
sent. hil.json is written however a run that opened the bus ends.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, NoReturn, Optional

import numpy as np

from handpipe import atomic
from handpipe.errors import ConfigError, HardwareError, Issue
from handpipe.hil.loop_cia402 import _run
from handpipe.hil.loop_common import HIL_JSON, NO_ANSWER, ReplayResult, counts_for, no_long_gc_pauses  # noqa: F401 - NO_ANSWER: still importable from here
from handpipe.hil import timing
from handpipe.hil.loop_dbc import _dbc_protocol, _run_dbc
from handpipe.hil.protocols import cia402 as p402
from handpipe.hil.timing import realtime, switch_interval
from handpipe.hil.safety import (BoundsError, Mode, Preflight, check_bounds, clamp_report, limits_from_config, preflight,
                                  violations_table)

if TYPE_CHECKING:
    import can

    from handpipe.config.hardware import Hardware


def replay(
    hw: "Hardware",
    times: np.ndarray,
    targets: dict[str, np.ndarray],
    out_dir: Path,
    *,
    bus: "Optional[can.BusABC]" = None,
    log_name: str = "bus.blf",
    mode: Mode = "refuse",
    dry_run: bool = False,
    stop: Optional[threading.Event] = None,
    enable_timeout_s: float = 2.0,
    move_to_start: bool = False,
    record: Optional[Mapping[str, Any]] = None,
    realtime_priority: Optional[int] = None,
    on_start: Optional[Callable[[int], None]] = None,
) -> ReplayResult:
    """Replay ``targets`` (drive name -> SI values at ``times`` [s]) on the drives of ``hw``.

    ``record``: entries written into hil.json as they are, however the run ends (the CLI's
    "target": what was replayed, of which hand). In clamp mode hil.json's "clamp" reports
    every sample clamping changed (:func:`handpipe.hil.safety.clamp_report`).

    Once enabled, each drive's actual position is read: a drive more than
    ``loop.start_tolerance`` [SI] from the first sample refuses the run
    ("start_mismatch") unless ``move_to_start``, which moves it there at its
    limits first. The way there is rate limited either way.

    ``on_start(n)``: called once the drives are ready, just before the first of the ``n`` cycles (the
    CLI says "replaying"; a stop request from then on gets the stop ramp).

    ``realtime_priority`` (1-99, Linux, root or CAP_SYS_NICE; default: the config's loop.realtime_priority): the loop's thread, and the bus threads it
    starts, run under SCHED_FIFO at that priority for the run, so other processes on the host cannot
    delay a cycle (:func:`handpipe.hil.timing.realtime`); hil.json's "realtime" says what was asked and got. Default: the
    ordinary scheduler, and no "realtime" entry.

    Raises:
        ConfigError: ``log_name`` is not a plain file name with a suffix of LOG_SUFFIXES
            (checked before anything is created).
        HardwareError: the pre-flight check refused the trajectory (limits, duration, rate,
            counts), a drive is not where the trajectory starts, or a drive did not get
            ready (no answer, no feedback, not OPERATION ENABLED within ``enable_timeout_s`` [s]
            per state change); hil.json says why. Any other way a run ends is in the result.
    """
    import can

    check_log_name(log_name)
    cfg = hw.config
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    drives = list(cfg.actuators)
    rate = cfg.loop.rate_hz
    period = 1.0 / rate
    extra = dict(record or {})
    pre = _preflight(hw, np.asarray(times, dtype=float), targets, mode, out_dir, extra)
    if mode == "clamp":
        extra["clamp"] = clamp_report(pre, {d.name: "rad" if d.kind == "joint" else "m" for d in drives})
    try:
        counts = counts_for(hw, pre.setpoints)
    except HardwareError as e:
        _refuse(out_dir, {"reason": "count_range", "detail": str(e), **extra}, e)
    n = len(pre.times)
    log_path = out_dir / log_name
    if dry_run:
        proto = _dbc_protocol(hw) if all(d.protocol == "dbc" for d in drives) else None
        with can.Logger(str(log_path)) as log:
            for k in range(n):
                for d in drives:
                    if proto is not None:
                        frame = proto.encode_setpoint(d.name, int(counts[d.name][k]), enable=True, counter=k)
                        frame.timestamp = k * period
                        log(frame)
                    else:
                        log(_rpdo_frame(d.node_id, p402.controlword(p402.Command.ENABLE_OPERATION), int(counts[d.name][k]), k * period))
                if proto is None:
                    log(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False, timestamp=k * period))
        per_cycle = len(drives) + (0 if all(d.protocol == "dbc" for d in drives) else 1)
        summary = {"reason": "dry_run", "cycles": n, "frames": n * per_cycle, "log": log_name,
                   "start": {"assumed": "every drive at rest on the first sample: a dry run reads no drive"}, **extra}
        atomic.write_text(out_dir / HIL_JSON, json.dumps(summary, indent=2) + "\n")
        return ReplayResult("dry_run", 0.0, n, summary)
    protocols = {d.protocol for d in drives}
    if protocols not in ({"dbc"}, {"cia402"}):
        raise HardwareError("one run drives either CiA 402 or DBC drives; this config mixes them")
    loop = _run_dbc if protocols == {"dbc"} else _run
    if realtime_priority is None:
        realtime_priority = cfg.loop.realtime_priority
    with no_long_gc_pauses(), switch_interval(timing.SWITCH_INTERVAL_S), realtime(realtime_priority) as got:
        if realtime_priority is not None:
            extra["realtime"] = got
        return loop(hw, pre, out_dir, bus, log_path, stop or threading.Event(), enable_timeout_s, move_to_start, extra,
                    on_start=on_start)


#: Bus log formats (python-can's can.Logger picks the writer by suffix); BLF and CSV keep error frames' data.
LOG_SUFFIXES = (".blf", ".asc", ".log", ".csv")


def log_name_problem(name: str) -> Optional[str]:
    """Why ``name`` is not a bus log file name (a plain name, no folder, a suffix of LOG_SUFFIXES), or None."""
    if not name or "/" in name or "\\" in name or name in (".", "..") or name.startswith(".") or "\0" in name:
        return f"{name!r} is not a plain file name (no folders, no leading dot); e.g. bus.blf"
    suffix = Path(name).suffix.lower()
    if suffix not in LOG_SUFFIXES:
        return f"{name!r} has suffix {suffix or '(none)'!r}; bus logs are {', '.join(LOG_SUFFIXES)}"
    return None


def check_log_name(name: str, field: str = "log_name") -> None:
    """Raise ConfigError (at ``field``) if ``name`` is not a bus log file name."""
    problem = log_name_problem(name)
    if problem is not None:
        raise ConfigError([Issue((field,), problem)])


def _refuse(out_dir: Path, summary: dict, error: Exception) -> NoReturn:
    """Write hil.json for a run refused before the bus, then raise HardwareError."""
    atomic.write_text(out_dir / HIL_JSON, json.dumps(summary, indent=2) + "\n")
    raise HardwareError(summary.get("detail") or str(error)) from error


def _preflight(hw: "Hardware", times: np.ndarray, targets: dict[str, np.ndarray], mode: Mode, out_dir: Path,
               extra: Mapping[str, Any]) -> Preflight:
    """The pre-flight check (bounds first, then the move to rest, then limits); hil.json (with ``extra``) and
    HardwareError if refused."""
    cfg = hw.config
    try:
        check_bounds(times, cfg.loop.rate_hz, cfg.loop.max_duration_s)
    except BoundsError as e:
        _refuse(out_dir, {"reason": "bounds", "detail": f"refused before any allocation: {e}; nothing was sent", **extra}, e)
    if cfg.loop.on_end == "rest":
        times, targets = _with_move_to_rest(hw, times, targets)
    try:
        pre = preflight(times, targets, limits_from_config(cfg), cfg.loop.rate_hz, mode=mode, max_duration_s=math.inf)
    except BoundsError as e:  # unreachable after check_bounds above; kept so no BoundsError escapes as a traceback
        _refuse(out_dir, {"reason": "bounds", "detail": f"{e}; nothing was sent", **extra}, e)
    if not pre.ok:
        summary = {"reason": "refused", "violations": len(pre.violations), "table": violations_table(pre),
                   "detail": "the trajectory breaks the drives' limits; nothing was sent:\n" + violations_table(pre), **extra}
        _refuse(out_dir, summary, HardwareError(summary["detail"]))
    return pre


def _with_move_to_rest(hw: "Hardware", times: np.ndarray, targets: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Append a minimum-jerk move from the last setpoints to the rest posture (slow enough for every drive)."""
    cfg = hw.config
    if cfg.loop.rest_posture is None:  # the config requires it with on_end "rest"
        raise ConfigError([Issue(("loop", "rest_posture"), "required when on_end is rest")])
    rest_q = dict(zip(hw.hand.joint_names, hw.hand.postures[cfg.loop.rest_posture]))
    # Minimum jerk peaks at 1.875 x the mean speed and 5.77 x distance / T^2 in acceleration.
    duration = 0.2
    for d in cfg.actuators:
        goal = rest_q.get(d.name, 0.0) if d.kind == "joint" else 0.0
        dist = abs(goal - targets[d.name][-1])
        duration = max(duration, 1.875 * dist / d.max_velocity * 1.1, np.sqrt(5.77 * dist / d.max_acceleration) * 1.1)
    s = np.linspace(0.0, 1.0, max(int(duration * cfg.loop.rate_hz), 2) + 1)[1:]
    shape = s**3 * (10 - 15 * s + 6 * s**2)
    out = {}
    for d in cfg.actuators:
        goal = rest_q.get(d.name, 0.0) if d.kind == "joint" else 0.0
        last = targets[d.name][-1]
        out[d.name] = np.concatenate([targets[d.name], last + (goal - last) * shape, [goal] * 5])
    tail = times[-1] + duration * s
    extra = tail[-1] + np.arange(1, 6) / cfg.loop.rate_hz
    return np.concatenate([times, tail, extra]), out


def _rpdo_frame(node_id: int, controlword: int, target: int, timestamp: float) -> "can.Message":
    import can

    data = int(controlword).to_bytes(2, "little") + int(target).to_bytes(4, "little", signed=True)
    return can.Message(arbitration_id=0x200 + node_id, data=data, is_extended_id=False, timestamp=timestamp)


def targets_from_trajectory(traj, hw: "Hardware") -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Each drive's targets from a trajectory [s, SI]: joints from q/<joint>, actuators from u/<actuator>."""
    out = {}
    for d in hw.config.actuators:
        column = f"q/{d.name}" if d.kind == "joint" else f"u/{d.name}"
        if column not in traj.columns:
            raise HardwareError(f"the trajectory has no column {column!r} for drive {d.name!r}")
        out[d.name] = np.asarray(traj.columns[column], dtype=float)
    return np.asarray(traj.time, dtype=float), out
