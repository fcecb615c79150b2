"""What both replay loops (CiA 402 and DBC) share: cycle timing, the bus watch, and how a run ends.

A cycle that starts more than a period late is skipped (counted as missed):
setpoints are never sent late, and the trajectory waits (the next cycle sends
the sample the skipped one would have), so a drive never sees a doubled step. Every cycle, on time or late, checks for a stop
request and for the bus (handpipe.hil.bus.BusMonitor): an error frame or a bus
state saying error passive or bus off, or a send that raises, ends the run as
"bus_error"; warnings are only counted. A drive that does not get ready ends
it as "enable_failed": hil.json is written, then HardwareError is raised.

Start-up (:func:`_plan_start`): once enabled, every drive holds where it is;
its actual position is read and joined to the first setpoint by the safety
limiter (handpipe.hil.safety.plan_start). Beyond ``loop.start_tolerance``
the run is refused ("start_mismatch": nothing moved, drives disabled, the
distances in hil.json) unless the caller asked to move to the start.
hil.json (and feedback.parquet) is written however a run that opened the bus
ends.

How each ending stops the drives (hil.json "stop"):

* a stop request (Ctrl-C, the ``stop`` Event: "interrupted"), or a run that
  ends as planned while still moving (a feasible trajectory never does; the
  check is the pre-flight's rule for the last setpoint, safety.holds): a
  **stop ramp** (:class:`_Stream`, safety.plan_stop), the same limiter as
  every other setpoint from each drive's last commanded position and
  velocity, the shortest stop within max_acceleration, one setpoint per cycle
  on the loop's clock with the watchdog running, then the disable (CiA 402:
  disable voltage; DBC: its disable frames). The bus and the drives are
  fine, so the host's ramp brakes within the limits the run was checked
  against, and its setpoints are in the commanded stream (hil.json
  tracking, feedback.parquet, the bus log) like any other. A watchdog check
  that trips during the ramp ends it as it would end the run: that reason,
  and the fault's stop.
* a fault (EMCY, following error, feedback timeout, heartbeat, a drive out of
  OPERATION ENABLED or reporting a fault): **the drive's own quick stop**
  (CiA 402; a DBC has none, its disable frames), then the disable. A drive
  or a link that failed cannot be trusted to follow a host's ramp; braking is
  the drive's job, at its own quick-stop deceleration.
* a bus error: nothing can be relied on to get out; the quick stop and the
  disable are tried all the same (hil.json counts the sends that failed).
* an enable that failed, a refused start: nothing moved; disable only.
* an exception out of the loop (a KeyboardInterrupt outside the CLI's handler,
  a bug): quick stop, then disable; it is raised once hil.json is written.
"""

from __future__ import annotations

import contextlib
import gc
import json
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Mapping, NamedTuple, Optional

import numpy as np

from handpipe import atomic
from handpipe.errors import HardwareError
from handpipe.hil.bus import BusMonitor
from handpipe.config.hardware import INT32_RANGE
from handpipe.hil.protocols import cia402 as p402
from handpipe.hil.records import cycle_stats, tracking
from handpipe.hil.safety import Preflight, holds, limits_from_config, plan_start, plan_stop, start_table
from handpipe.hil.timing import sleep_until

if TYPE_CHECKING:
    import can

    from handpipe.config.hardware import Hardware, HardwareConfig


HIL_JSON = "hil.json"


@dataclass(frozen=True)
class ReplayResult:
    """How a replay went (also written as hil.json)."""

    reason: str
    ended_at_s: float
    cycles: int
    summary: dict


class _StartRefused(Exception):
    """The drives are not where the setpoints start (or outside their limits): nothing is sent."""

    def __init__(self, message: str, report: dict):
        super().__init__(message)
        self.report = report


def _plan_start(hw: "Hardware", pre: Preflight, actual_counts: dict[str, int], move: bool) -> tuple["_Stream", dict]:
    """(the stream of setpoints to send, hil.json's "start") from each drive's actual position [counts].

    The setpoints get the limiter's move from where each drive is in front
    (nothing when every drive rests on its first sample). Raises _StartRefused
    when a drive is beyond ``loop.start_tolerance`` [SI] and ``move`` is False,
    or outside its limits.
    """
    cfg = hw.config
    if pre.setpoints is None:  # a refused pre-flight never gets here (replay raises first)
        raise HardwareError("the pre-flight check refused the setpoints; nothing was sent")
    tol = cfg.loop.start_tolerance
    actual = {d.name: d.from_counts(actual_counts[d.name]) for d in cfg.actuators}
    plan = plan_start(actual, pre.setpoints, limits_from_config(cfg), cfg.loop.rate_hz, tol, move)
    report = {"tolerance": tol, "move_to_start": move, "cycles_added": plan.cycles_added,
              "actual_counts": dict(actual_counts), "drives": {k: dict(v) for k, v in plan.drives.items()}}
    if not plan.ok or plan.setpoints is None:  # refused: no setpoints
        hint = "" if move else " (--move-to-start moves them there at the limits)"
        raise _StartRefused("the drives are not where the trajectory starts; nothing was sent" + hint + ":\n"
                            + start_table(plan, tol), report)
    setpoints = dict(plan.setpoints)
    return _Stream(hw, setpoints, counts_for(hw, setpoints), actual), report


class _Stream:
    """The setpoints a loop sends, one sample per cycle: the start move, the trajectory and, once the run is to
    end (a stop request, or the end reached while moving), the limiter's stop ramp in place of what is left.

    Attributes:
        setpoints: drive -> positions [SI]; counts: drive -> the same as encoder counts.
        k: the next sample to send (the loop advances it once a sample went out).
        before: drive -> its actual position before sample 0 [SI] (where the drive held when enabled).
        stop: hil.json's "ramp" once a stop was planned (why, at which sample, its cycles, the velocities it
            started from [SI/s]); empty before.
    """

    def __init__(self, hw, setpoints: dict[str, np.ndarray], counts: dict[str, np.ndarray], before: dict[str, float]):
        self.hw, self.setpoints, self.counts, self.before = hw, setpoints, counts, before
        self.stop: dict = {}
        self.k = 0  # the next sample to send

    @property
    def n(self) -> int:
        """Samples in the stream (the trajectory's, or up to the end of the stop ramp once planned)."""
        return len(next(iter(self.counts.values())))

    @property
    def stopping(self) -> bool:
        return bool(self.stop)

    def state(self, k: int) -> dict[str, tuple[float, float]]:
        """Each drive's last setpoint [SI] and its velocity [SI/s] once samples 0..k-1 went out (at rest before any)."""
        dt = 1.0 / self.hw.config.loop.rate_hz
        out = {}
        for name, x in self.setpoints.items():
            last = float(x[k - 1]) if k >= 1 else self.before[name]
            previous = float(x[k - 2]) if k >= 2 else self.before[name]
            out[name] = (last, (last - previous) / dt)
        return out

    def moving(self, k: int) -> bool:
        """True if some drive may not hold its setpoint after samples 0..k-1 (safety.holds: the pre-flight's rule)."""
        dt = 1.0 / self.hw.config.loop.rate_hz
        state = self.state(k)
        return any(not holds(state[d.name][1], d.max_acceleration, dt) for d in self.hw.config.actuators)

    def begin_stop(self, k: int, why: str) -> int:
        """Replace the samples from ``k`` on by the stop ramp from the state after sample k-1 (safety.plan_stop).

        ``why``: the ending that asked for it ("interrupted", "completed"). Returns the ramp's cycles
        (0: every drive may hold where it is, nothing more to send).
        """
        cfg = self.hw.config
        state = self.state(k)
        ramp = plan_stop(state, limits_from_config(cfg), cfg.loop.rate_hz)
        cycles = len(next(iter(ramp.values())))
        # Only the ramp is encoded: this runs inside a cycle, with the drives moving (the stream may be hours long).
        ramp_counts = counts_for(self.hw, ramp)
        self.setpoints = {name: np.concatenate([x[:k], ramp[name]]) for name, x in self.setpoints.items()}
        self.counts = {name: np.concatenate([c[:k], ramp_counts[name]]) for name, c in self.counts.items()}
        self.stop = {"from": why, "at_sample": k, "cycles": cycles,
                     "velocities": {name: v for name, (_x, v) in state.items()}}
        return cycles


def counts_for(hw, setpoints) -> dict[str, np.ndarray]:
    """Each drive's setpoints [SI] as encoder counts (int64); HardwareError if one leaves the drive's range.

    load_hardware checks that [min, max] fits the protocol's range (int32 for
    CiA 402, the setpoint signal's for a DBC); this is the last check before a
    frame is encoded, so that no conversion can overflow.
    """
    out = {}
    for d in hw.config.actuators:
        lo, hi = hw.count_ranges.get(d.name, INT32_RANGE)
        values = [d.to_counts(float(v)) for v in setpoints[d.name]]
        bad = [c for c in values if not lo <= c <= hi]
        if bad:
            raise HardwareError(f"drive {d.name!r}: setpoint {bad[0]} counts is outside its range {lo}..{hi}; nothing was sent")
        out[d.name] = np.array(values, dtype=np.int64)
    return out


class _Ending(NamedTuple):
    """How :func:`_run_cycles` ended: why, and when [perf_counter s]."""

    reason: str
    detail: str
    reacted_at: float
    """When the loop reacted to what ended the run: the setpoints of the trajectory stopped (a stop ramp may follow)."""
    next_due: float
    """When the next cycle is due: a disable after a ramp goes out on the loop's clock, one cycle after the last setpoint."""


def _run_cycles(
    stream: _Stream,
    t0: float,
    period: float,
    stop: threading.Event,
    monitor: BusMonitor,
    bus,
    check: Callable[[float], tuple[str, str]],
    send: Callable[[int, float], None],
) -> _Ending:
    """One cycle per ``period`` [s] from ``t0`` [perf_counter s] until the stream is sent or a check trips.

    Every cycle: the urgent checks (a stop request, the bus), then, on time, ``check(now)`` (the protocol's
    watchdog: a reason or ""), then ``send(k, now)``, which sends sample k of the stream and records it
    once every frame went out. A stop request, or the end reached with a drive still moving, puts the
    limiter's stop ramp in place of what is left (:meth:`_Stream.begin_stop`); the same cycles send it,
    the watchdog still running and a further stop request ignored. An exception (a send that failed) goes
    to the caller; ``stream.k`` is then the next sample that was not sent.
    """
    cycle, reacted = 0, None
    detail = ""
    _freeze_setup()
    while True:
        if stream.k == stream.n:
            if stream.stopping or not stream.moving(stream.k):
                break
            reacted = time.perf_counter()  # should not happen (the pre-flight checks the last setpoint): ramp down
            detail = f"ended while moving: a stop ramp of {stream.begin_stop(stream.k, 'completed')} cycles"
            continue
        now = _wait_for_cycle(t0, cycle, period)
        cycle += 1
        monitor.poll(bus)
        reason, why = _urgent(None if stream.stopping else stop, monitor)
        if reason == "interrupted":  # ramp down from here, this very cycle
            reacted, detail, reason = time.perf_counter(), why, ""
            stream.begin_stop(stream.k, "interrupted")
            if stream.k == stream.n:  # every drive holds where it is: nothing to ramp
                break
        if not reason and now is not None:
            reason, why = check(now)
        if reason:
            if stream.stopping:  # the ramp ends here; the fault gets the fault's stop
                stream.stop["ended_by"] = reason
                why += f" (during the stop ramp after {stream.stop['from']})"
            return _Ending(reason, why, time.perf_counter(), t0 + cycle * period)
        if now is None:  # late: drop this cycle rather than send it late (the checks above still ran);
            continue     # the stream waits: the next cycle sends this sample, so no step is ever doubled
        send(stream.k, now)
        stream.k += 1
    end = time.perf_counter()
    return _Ending(stream.stop.get("from", "completed"), detail, reacted or end, t0 + cycle * period)


def came_to_rest(reason: str) -> bool:
    """True for the endings after which the commanded stream itself left every drive at rest, so no quick stop
    is needed: "completed" (the last setpoint holds, or the ramp after it), "interrupted" (the stop ramp's end)."""
    return reason in ("completed", "interrupted")


def _stop_report(stream: Optional[_Stream], quick_stop: bool) -> dict:
    """hil.json's "stop": its kind (ramp, quick_stop, disable) and, once planned, the ramp (cycles planned and sent)."""
    ramp = dict(stream.stop) if stream is not None and stream.stop else {}
    if ramp:
        ramp["sent"] = stream.k - ramp["at_sample"]  # type: ignore[union-attr]
    ramped = ramp.get("cycles", 0) > 0 and "ended_by" not in ramp
    report: dict = {"kind": "quick_stop" if quick_stop else "ramp" if ramped else "disable"}
    if ramp:
        report["ramp"] = ramp
    return report


class _EnableFailed(Exception):
    """A drive that did not get ready: no answer, no feedback, or not OPERATION ENABLED in time."""

    def __init__(self, name: str, node_id: int, what: str):
        super().__init__(f"drive {name!r} (node {node_id}) {what}")
        self.name, self.node_id = name, node_id


#: The final state of a drive that never answered (so was never enabled).
NO_ANSWER = "no answer"


_FREEZE_OWNED = threading.Event()  # set while a replay's no_long_gc_pauses froze the objects (and will unfreeze them)


@contextlib.contextmanager
def no_long_gc_pauses() -> Iterator[None]:
    """Collect, then freeze what is alive for the run: the collector's full passes then skip it.

    A full pass over a process with many objects (a pipeline that built and
    simulated first, a test session) holds the GIL for 100 ms and more: every
    thread stops, SYNCs and feedback stall, and the watchdog stops the run.
    gc.freeze is process-wide, so it is undone after the run, and left alone
    if someone else froze objects already. What the loop sets up is frozen too
    once its cycles start (:func:`_freeze_setup`).
    """
    if gc.get_freeze_count():
        yield
        return
    gc.collect()
    gc.freeze()
    _FREEZE_OWNED.set()
    try:
        yield
    finally:
        _FREEZE_OWNED.clear()
        gc.unfreeze()


def _freeze_setup() -> None:
    """Freeze what the loop set up (canopen's network and nodes with their object dictionaries, the bus
    threads' state) when :func:`no_long_gc_pauses` owns the freeze: left young, the first generation-1 pass
    over it took 2.4-7 ms at about 1 s into a 265 Hz run of 16 drives (the worst late cycles of those runs;
    the full collection a replay starts with took 21-52 ms there). gc.freeze only moves lists: no pause."""
    if _FREEZE_OWNED.is_set():
        gc.freeze()


def _wait_for_cycle(t0: float, k: int, period: float) -> Optional[float]:
    """Wait until cycle k is due (t0 + k period [s], a fixed schedule that never drifts); its start time,
    or None if it is already a period late."""
    due = t0 + k * period
    # A wait on the clock alone: waking early on a bus alarm (threading.Event, select) cut the reaction to
    # an error frame from ~1 period to ~1 ms but tripled the cycle jitter of 16 drives in bench_hil.
    sleep_until(due)
    now = time.perf_counter()
    return None if now - due > period else now


def _urgent(stop: Optional[threading.Event], monitor: BusMonitor) -> tuple[str, str]:
    """The checks that run every cycle, on time or late: a stop request (``stop``: None during the stop ramp), a bus in trouble."""
    if stop is not None and stop.is_set():
        return "interrupted", "stop requested (Ctrl-C)"
    report = monitor.stop_report()
    if report is not None:
        return "bus_error", f"{report['source']}: {report['description']}"
    return "", ""


def _open_own_bus(cfg: "HardwareConfig") -> "can.BusABC":
    from handpipe.hil.bus import NoEcho, open_bus

    opened = open_bus(cfg.bus)
    return opened.bus if isinstance(opened, NoEcho) else opened  # the python-can bus itself (NoEcho wraps one)


class _ChannelFreeLog:
    """Forwards frames to a python-can log writer without their channel, one frame at a time.

    A virtual bus names its channel with a string; BLF stores a 16-bit channel
    number and python-can parses trailing digits of the name into it, which can
    overflow. The log has one bus anyway. Frames come from two threads (the loop
    logs what it sends, the bus's receive thread what it hears); python-can's
    writers are not thread-safe (BLFWriter's container flush can drop the header
    of a frame appended meanwhile: one 265 Hz bench_hil log no longer parsed), so
    a lock keeps them apart.
    """

    def __init__(self, writer):
        self.writer = writer
        self._lock = threading.Lock()

    def __call__(self, msg) -> None:
        import copy

        m = copy.copy(msg)
        m.channel = None
        self.write(m)

    def write(self, msg) -> None:
        """Log ``msg`` as it is (a frame without a channel: one built by the loop)."""
        with self._lock:
            self.writer(msg)

    on_message_received = __call__

    def stop(self) -> None:
        with self._lock:
            self.writer.stop()

    def on_error(self, exc: Exception) -> None:  # python-can's Listener interface
        raise exc


def _classify(exc: BaseException, monitor: BusMonitor) -> tuple[str, str, Optional[BaseException]]:
    """(reason, detail, exception to raise after the stop) for an exception out of a replay loop.

    A send that raised is the bus failing (python-can raises CanError, some
    drivers OSError): the run ends as a bus error, nothing to raise. A drive
    that did not get ready ends it as enable_failed, raised as HardwareError
    once hil.json is written. Anything else is re-raised as it is.
    """
    import can

    if isinstance(exc, _StartRefused):
        return "start_mismatch", str(exc), exc
    if isinstance(exc, _EnableFailed):
        report = monitor.stop_report()  # a drive that does not answer on a bus in trouble: say both
        return "enable_failed", str(exc) + (f"; the bus reported {report['description']}" if report else ""), exc
    if isinstance(exc, (can.CanError, OSError)):
        monitor.send_failed(exc)
        return "bus_error", f"send failed: {exc}", None
    if isinstance(exc, Exception):
        return "error", f"{type(exc).__name__}: {exc}", exc
    return "interrupted", f"{type(exc).__name__}", exc  # KeyboardInterrupt, SystemExit


def _finish(out_dir: Path, hw, summary: dict, starts, commanded, measured, failure: Optional[BaseException]) -> ReplayResult:
    """Write feedback.parquet and hil.json (atomically), then return the result or raise what ended the run."""
    if isinstance(failure, _EnableFailed):
        summary["failed_drive"] = {"name": failure.name, "node_id": failure.node_id}
    if isinstance(failure, _StartRefused):
        summary["start"] = failure.report
    _write_feedback(out_dir, hw, starts, commanded, measured)
    atomic.write_text(out_dir / HIL_JSON, json.dumps(summary, indent=2, default=float) + "\n")
    if isinstance(failure, _EnableFailed):
        raise HardwareError(f"{failure}; every drive that answered was disabled" if summary["all_disabled"]
                            else f"{failure}; NOT every drive could be disabled: {summary['final_states']}") from failure
    if isinstance(failure, _StartRefused):
        raise HardwareError(f"{failure}\n" + ("every drive was disabled" if summary["all_disabled"]
                            else f"NOT every drive could be disabled: {summary['final_states']}")) from failure
    if failure is not None:
        raise failure
    return ReplayResult(summary["reason"], summary["ended_after_s"], summary["cycles_planned"], summary)


def _summary(reason, detail, ended, cycles, starts, period, commanded, measured, final, hw, monitor: BusMonitor, t_start: float,
             extra: Optional[Mapping[str, Any]] = None) -> dict:
    """hil.json's content [s]; bus reports get their time since the run started; ``extra`` (what was replayed,
    the clamp report) after the reason."""
    track = tracking({k: np.array(v) for k, v in commanded.items()}, {k: np.array(v) for k, v in measured.items()})
    bus = monitor.as_dict()
    for event in bus["first"]:
        event["at_s"] = event["perf_counter_s"] - t_start
    return {
        "reason": reason,
        "detail": detail,
        **(extra or {}),
        "ended_after_s": ended,
        "cycles_sent": len(starts),
        "cycles_planned": cycles,
        "cycle": cycle_stats(starts, period).as_dict(),
        "tracking": track,
        "final_states": final,
        "all_disabled": _all_disabled(final),
        "bus": bus,
        "drives": {d.name: {"node_id": d.node_id, "kind": d.kind} for d in hw.config.actuators},
    }


def _all_disabled(states: dict[str, str]) -> bool:
    """True if every drive that answered reports a known state other than enabled."""
    known_off = ({s.value for s in p402.State} - {p402.State.OPERATION_ENABLED.value}) | {"disabled"}
    return all(s in known_off for s in states.values() if s != NO_ANSWER)


def _write_feedback(out_dir: Path, hw, starts, commanded, measured) -> None:
    from handpipe.trajectory import build_trajectory, write_parquet

    if len(starts) < 1:
        return
    t = np.asarray(starts) - starts[0]
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        return
    groups: dict[str, dict[str, np.ndarray]] = {"q_ref": {}, "q": {}, "u_ref": {}, "u": {}}
    for d in hw.config.actuators:
        ref, meas = ("q_ref", "q") if d.kind == "joint" else ("u_ref", "u")
        groups[ref][d.name] = np.asarray(commanded[d.name], dtype=float)
        groups[meas][d.name] = np.asarray(measured[d.name], dtype=float)
    groups = {g: v for g, v in groups.items() if v}
    write_parquet(build_trajectory(t, groups, {"hardware": str(hw.source)}), out_dir / "feedback.parquet")
