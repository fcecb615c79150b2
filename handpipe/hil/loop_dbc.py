"""The replay loop for DBC drives: setpoint frames each cycle, feedback frames back.

Order of a run: open the bus -> wait until every drive has sent feedback (one
that does not ends the run as "enable_failed"; no drive is sent an enabled
setpoint before all of them answer) -> each drive's fed back position joined
to the first setpoint (loop_common._plan_start: the limiter's move, or
"start_mismatch" before any enabled frame) -> one cycle per period
(loop_common._run_cycles): watchdog checks (feedback timeout, a fault,
following error), then each drive's setpoint frame -> the end, a stop
request (first a stop ramp through the limiter, on the same cycles, to
rest), or a fault (at once) -> every drive told to disable, twice, a cycle
apart. A DBC has no quick stop: after a fault the disable is all there is
(see loop_common for which ending gets which stop). Every frame sent and
received goes to the bus log.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Optional

from handpipe.errors import HardwareError
from handpipe.hil.bus import SOCKETCAN_LAYOUT, BusMonitor
from handpipe.hil.loop_common import (NO_ANSWER, ReplayResult, _ChannelFreeLog, _classify, _EnableFailed, _finish, _open_own_bus,
                                      _plan_start, _run_cycles, _stop_report, _summary, came_to_rest)

if TYPE_CHECKING:
    import can

    from handpipe.config.hardware import Hardware
    from handpipe.hil.safety import Preflight
    from handpipe.hil.protocols.dbc import DbcProtocol, Feedback


def _dbc_protocol(hw: "Hardware") -> "DbcProtocol":
    from handpipe.hil.protocols.dbc import DbcChannel, DbcProtocol, load_dbc

    if hw.dbc_path is None:
        raise HardwareError("DBC drives need 'dbc_file' in the hardware config")
    channels = [DbcChannel(d.name, *d.dbc_names()) for d in hw.config.actuators]
    return DbcProtocol(load_dbc(hw.dbc_path), channels)


def _run_dbc(hw: "Hardware", pre: "Preflight", out_dir: Path, bus: "Optional[can.BusABC]", log_path: Path, stop: threading.Event, enable_timeout_s: float, move_to_start: bool = False,
         extra: Optional[Mapping[str, Any]] = None, on_start: Optional[Callable[[int], None]] = None) -> ReplayResult:
    """The replay loop for DBC drives: setpoint frames each cycle, feedback frames back."""
    import can

    cfg = hw.config
    drives = list(cfg.actuators)
    period = 1.0 / cfg.loop.rate_hz
    proto = _dbc_protocol(hw)
    own_bus = bus is None
    if bus is None:
        bus = _open_own_bus(cfg)
    logger = _ChannelFreeLog(can.Logger(str(log_path)))
    monitor = BusMonitor(socketcan_layout=cfg.bus.interface in SOCKETCAN_LAYOUT)
    latest: dict[str, tuple[float, Feedback]] = {}  # drive -> (perf_counter, its last feedback)
    lock = threading.Lock()

    def on_frame(msg) -> None:
        if msg.is_error_frame or msg.is_remote_frame:  # an error frame's id is its class, not a message's
            return
        fb = proto.decode_feedback(msg)
        if fb is not None:
            with lock:
                latest[fb.actuator] = (time.perf_counter(), fb)

    notifier = can.Notifier(bus, [logger, on_frame, monitor], timeout=0.01)

    def send(frame) -> None:
        bus.send(frame)
        frame.timestamp = time.time()  # the bus stamps its own copy; the log's clock is time.time(), as received frames'
        logger(frame)

    commanded: dict[str, list[float]] = {d.name: [] for d in drives}
    measured: dict[str, list[float]] = {d.name: [] for d in drives}
    starts: list[float] = []
    reason, detail, failure = "completed", "", None
    t_start = time.perf_counter()
    stream, end = None, None
    start: dict = {}
    at_rest = False  # the drives were brought to rest by the commanded stream
    try:
        _await_dbc_feedback(drives, latest, lock, enable_timeout_s, stop)
        with lock:
            actual = {d.name: int(round(latest[d.name][1].position)) for d in drives}
        stream, start = _plan_start(hw, pre, actual, move_to_start)
        snapshot: dict[str, tuple[float, Feedback]] = {}

        def check(now: float) -> tuple[str, str]:
            with lock:
                snapshot.clear()
                snapshot.update(latest)  # the feedback this cycle records with its setpoint
            return _check_dbc(cfg, drives, snapshot, commanded, now, period)

        def send_cycle(k: int, now: float) -> None:
            for d in drives:
                send(proto.encode_setpoint(d.name, int(stream.counts[d.name][k]), enable=True, counter=k))
            # Recorded once every frame of the cycle went out, so a send that fails leaves no partial cycle.
            starts.append(now)
            for d in drives:
                commanded[d.name].append(stream.setpoints[d.name][k])
                measured[d.name].append(d.from_counts(snapshot[d.name][1].position))

        if on_start is not None:
            on_start(stream.n)  # before the first cycle's clock starts (a print must not make it late)
        end = _run_cycles(stream, time.perf_counter(), period, stop, monitor, bus, check, send_cycle)
        reason, detail = end.reason, end.detail
        at_rest = came_to_rest(reason)
    except BaseException as e:  # noqa: BLE001 - classified, the stop below runs, then re-raised unless a bus error
        reason, detail, failure = _classify(e, monitor)
    finally:
        finished = time.perf_counter()
        stopped_at = end.reacted_at if end is not None else finished
        ended = finished - t_start
        # The controlled stop: every drive told to disable, twice, a cycle apart (a DBC has no quick stop);
        # after a stop ramp, on the loop's clock, a cycle after its last setpoint.
        if at_rest and end is not None:
            time.sleep(max(0.0, end.next_due - time.perf_counter()))
        stop_failures = 0
        with lock:  # before any setpoint, the disable frame carries where each drive is
            here = {d.name: int(round(latest[d.name][1].position)) if d.name in latest else 0 for d in drives}
        for _ in range(2):
            for d in drives:
                last = int(stream.counts[d.name][stream.k - 1]) if stream is not None and stream.k else here[d.name]
                try:
                    send(proto.encode_setpoint(d.name, last, enable=False, counter=stream.k if stream else 0))
                except Exception:  # a dead bus: nothing more can be sent
                    stop_failures += 1
            time.sleep(2 * period)
        with lock:
            final = {d.name: _dbc_state(latest.get(d.name)) for d in drives}
        notifier.stop()  # stops (and closes) the bus log too
        if own_bus:
            bus.shutdown()
    summary = _summary(reason, detail, ended, stream.k if stream else 0, starts, period, commanded, measured, final, hw, monitor, t_start, extra)
    # stopped_at: when the loop reacted to what ended the run (the trajectory's setpoints stopped; a stop ramp may follow).
    summary.update(stopped_at_perf_counter_s=stopped_at, stop_send_failures=stop_failures, start=start,
                   stop=_stop_report(stream, quick_stop=False))
    for d in drives:
        summary["drives"][d.name]["protocol"] = "dbc"
    return _finish(out_dir, hw, summary, starts, commanded, measured, failure)


def _dbc_state(got) -> str:
    """A DBC drive's final state from its last feedback: enabled, disabled, or no answer."""
    if got is None:
        return NO_ANSWER
    return "enabled" if got[1].enabled else "disabled"


def _await_dbc_feedback(drives, latest, lock, timeout_s: float, stop: threading.Event) -> None:
    """Wait [at most timeout_s] until every DBC drive has sent feedback; _EnableFailed names one that has not.

    No drive gets an enabled setpoint before all of them answer, as no CiA 402
    drive is enabled before all of them are configured.
    """
    deadline = time.perf_counter() + timeout_s
    while not stop.is_set():
        with lock:
            missing = [d for d in drives if d.name not in latest]
        if not missing:
            return
        if time.perf_counter() > deadline:
            d = missing[0]
            raise _EnableFailed(d.name, d.node_id, f"sends no feedback ({d.feedback_message}) within {timeout_s:.3g} s")
        time.sleep(0.005)


def _check_dbc(cfg, drives, snapshot, commanded, now: float, period: float) -> tuple[str, str]:
    """The DBC watchdog [now: perf_counter s]: the first reason to stop, or ("", "")."""
    timeout = cfg.loop.feedback_timeout_s
    for d in drives:
        got = snapshot.get(d.name)
        if got is None or now - got[0] > timeout + period:
            return "feedback_timeout", f"no feedback from {d.name!r} for {timeout:.3f} s"
        if got[1].fault:
            return "fault", f"{d.name!r} reports a fault"
        if commanded[d.name] and abs(d.from_counts(got[1].position) - commanded[d.name][-1]) > cfg.loop.following_error_max:
            return "following_error", f"{d.name!r} is too far from its setpoint"
    return "", ""
