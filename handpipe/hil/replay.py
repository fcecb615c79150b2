"""Replay a trajectory on CiA 402 drives over CAN, with a watchdog and a controlled stop.

Order of a run: pre-flight check of every setpoint against the limits (refuse
or clamp) -> open the bus -> NMT and the 402 state machine to OPERATION
ENABLED -> one cycle per period: watchdog checks, then the RPDO setpoints and
a SYNC -> the end (hold, rest or disable) or a fault -> quick stop, then
disable. Every frame sent and received goes to the bus log. A cycle that
starts more than a period late is skipped (counted as missed): setpoints are
never sent late.

The watchdog also watches the bus (handpipe.hil.bus.BusMonitor): an error
frame or a bus state saying error passive or bus off, or a send that raises,
ends the run as "bus_error"; warnings are only counted. A drive that does not
get to OPERATION ENABLED (DBC: sends no feedback) ends it as "enable_failed":
the others are disabled, hil.json is written, then HardwareError is raised.
hil.json is written however a run that opened the bus ends.
"""

from __future__ import annotations

import bisect
import contextlib
import gc
import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Iterator, Optional

import numpy as np

from handpipe import atomic
from handpipe.errors import HardwareError
from handpipe.hil.bus import SOCKETCAN_LAYOUT, BusMonitor
from handpipe.hil.protocols import cia402 as p402
from handpipe.hil.records import cycle_stats, tracking
from handpipe.hil.safety import limits_from_config, preflight, violations_table
from handpipe.hil.simdrive import EDS_PATH

if TYPE_CHECKING:
    import can

    from handpipe.config.hardware import Hardware

HIL_JSON = "hil.json"


@dataclass
class _Watch:
    """What the callbacks saw, shared with the loop."""

    heartbeat: dict[int, float] = field(default_factory=dict)
    feedback: dict[int, tuple[float, int, int]] = field(default_factory=dict)  # node -> (time, statusword, position)
    emcy: list[tuple[int, int, float]] = field(default_factory=list)  # (node, code, time)
    lock: threading.Lock = field(default_factory=threading.Lock)


@dataclass(frozen=True)
class ReplayResult:
    """How a replay went (also written as hil.json)."""

    reason: str
    ended_at_s: float
    cycles: int
    summary: dict


def replay(
    hw: "Hardware",
    times: np.ndarray,
    targets: dict[str, np.ndarray],
    out_dir: Path,
    *,
    bus: "Optional[can.BusABC]" = None,
    log_name: str = "bus.blf",
    mode: str = "refuse",
    dry_run: bool = False,
    stop: Optional[threading.Event] = None,
    enable_timeout_s: float = 2.0,
) -> ReplayResult:
    """Replay ``targets`` (drive name -> SI values at ``times`` [s]) on the drives of ``hw``.

    Raises:
        HardwareError: the pre-flight check refused the trajectory, or a drive did not get
            ready (no answer, no feedback, not OPERATION ENABLED within ``enable_timeout_s`` [s]
            per state change); hil.json says why. Any other way a run ends is in the result.
    """
    import can

    cfg = hw.config
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    drives = list(cfg.actuators)
    rate = cfg.loop.rate_hz
    period = 1.0 / rate
    if cfg.loop.on_end == "rest":
        times, targets = _with_move_to_rest(hw, np.asarray(times, dtype=float), targets)
    pre = preflight(times, targets, limits_from_config(cfg), rate, mode=mode)
    if not pre.ok:
        summary = {"reason": "refused", "violations": len(pre.violations), "table": violations_table(pre)}
        atomic.write_text(out_dir / HIL_JSON, json.dumps(summary, indent=2) + "\n")
        raise HardwareError("the trajectory breaks the drives' limits; nothing was sent:\n" + violations_table(pre))
    counts = {d.name: np.array([d.to_counts(v) for v in pre.setpoints[d.name]], dtype=np.int64) for d in drives}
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
        summary = {"reason": "dry_run", "cycles": n, "frames": n * per_cycle, "log": log_name}
        atomic.write_text(out_dir / HIL_JSON, json.dumps(summary, indent=2) + "\n")
        return ReplayResult("dry_run", 0.0, n, summary)
    protocols = {d.protocol for d in drives}
    if protocols not in ({"dbc"}, {"cia402"}):
        raise HardwareError("one run drives either CiA 402 or DBC drives; this config mixes them")
    loop = _run_dbc if protocols == {"dbc"} else _run
    with _no_long_gc_pauses():
        return loop(hw, pre, counts, out_dir, bus, log_path, stop or threading.Event(), enable_timeout_s)


@contextlib.contextmanager
def _no_long_gc_pauses() -> Iterator[None]:
    """Collect, then freeze what is alive for the run: the collector's full passes then skip it.

    A full pass over a process with many objects (a pipeline that built and
    simulated first, a test session) holds the GIL for 100 ms and more: every
    thread stops, SYNCs and feedback stall, and the watchdog stops the run.
    gc.freeze is process-wide, so it is undone after the run, and left alone
    if someone else froze objects already.
    """
    if gc.get_freeze_count():
        yield
        return
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _with_move_to_rest(hw: "Hardware", times: np.ndarray, targets: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Append a minimum-jerk move from the last setpoints to the rest posture (slow enough for every drive)."""
    cfg = hw.config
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


def _wait_for_cycle(t0: float, k: int, period: float) -> Optional[float]:
    """Sleep until cycle k is due (t0 + k period [s]); its start time, or None if it is already a period late."""
    due = t0 + k * period
    now = time.perf_counter()
    if now < due:
        # A plain sleep: waking early on a bus alarm (threading.Event, select) cut the reaction to an
        # error frame from ~1 period to ~1 ms but tripled the cycle jitter of 16 drives in bench_hil.
        time.sleep(due - now)
        now = time.perf_counter()
    return None if now - due > period else now


def _dbc_protocol(hw: "Hardware"):  # type: ignore[no-untyped-def]
    from handpipe.hil.protocols.dbc import DbcChannel, DbcProtocol, load_dbc

    if hw.dbc_path is None:
        raise HardwareError("DBC drives need 'dbc_file' in the hardware config")
    channels = [
        DbcChannel(d.name, d.setpoint_message, d.setpoint_signal, d.feedback_message, d.feedback_signal)
        for d in hw.config.actuators
    ]
    return DbcProtocol(load_dbc(hw.dbc_path), channels)


class _EnableFailed(Exception):
    """A drive that did not get ready: no answer, no feedback, or not OPERATION ENABLED in time."""

    def __init__(self, name: str, node_id: int, what: str):
        super().__init__(f"drive {name!r} (node {node_id}) {what}")
        self.name, self.node_id = name, node_id


#: The final state of a drive that never answered (so was never enabled).
NO_ANSWER = "no answer"


def _urgent(stop: threading.Event, monitor: BusMonitor) -> tuple[str, str]:
    """The checks that run every cycle, on time or late: a stop request, a bus in trouble."""
    if stop.is_set():
        return "interrupted", "stop requested (Ctrl-C)"
    report = monitor.stop_report()
    if report is not None:
        return "bus_error", f"{report['source']}: {report['description']}"
    return "", ""


def _open_own_bus(cfg):  # type: ignore[no-untyped-def]
    from handpipe.hil.bus import open_bus

    opened = open_bus(cfg.bus)
    return getattr(opened, "bus", opened)  # the python-can bus itself (NoEcho wraps one)


def _run_dbc(hw, pre, counts, out_dir: Path, bus, log_path: Path, stop: threading.Event, enable_timeout_s: float) -> ReplayResult:  # type: ignore[no-untyped-def]
    """The replay loop for DBC drives: setpoint frames each cycle, feedback frames back."""
    import can

    cfg = hw.config
    drives = list(cfg.actuators)
    period = 1.0 / cfg.loop.rate_hz
    proto = _dbc_protocol(hw)
    own_bus = bus is None
    if own_bus:
        bus = _open_own_bus(cfg)
    logger = _ChannelFreeLog(can.Logger(str(log_path)))
    monitor = BusMonitor(socketcan_layout=cfg.bus.interface in SOCKETCAN_LAYOUT)
    latest: dict[str, tuple[float, object]] = {}
    lock = threading.Lock()

    def on_frame(msg) -> None:  # type: ignore[no-untyped-def]
        if msg.is_error_frame or msg.is_remote_frame:  # an error frame's id is its class, not a message's
            return
        fb = proto.decode_feedback(msg)
        if fb is not None:
            with lock:
                latest[fb.actuator] = (time.perf_counter(), fb)

    notifier = can.Notifier(bus, [logger, on_frame, monitor], timeout=0.01)

    def send(frame) -> None:  # type: ignore[no-untyped-def]
        bus.send(frame)
        frame.timestamp = time.time()  # the bus stamps its own copy; the log's clock is time.time(), as received frames'
        logger(frame)

    commanded = {d.name: [] for d in drives}
    measured = {d.name: [] for d in drives}
    starts: list[float] = []
    reason, detail, failure = "completed", "", None
    t_start = time.perf_counter()
    k = 0
    try:
        _await_dbc_feedback(drives, latest, lock, enable_timeout_s, stop)
        t0 = time.perf_counter()
        n = len(pre.times)
        while k < n:
            now = _wait_for_cycle(t0, k, period)
            monitor.poll(bus)
            reason, detail = _urgent(stop, monitor)
            if not reason and now is not None:
                with lock:
                    snapshot = dict(latest)
                reason, detail = _check_dbc(cfg, drives, snapshot, commanded, now, period)
            if reason:
                break
            if now is None:  # late: drop this cycle rather than send it late (the checks above still ran)
                k += 1
                continue
            for d in drives:
                send(proto.encode_setpoint(d.name, int(counts[d.name][k]), enable=True, counter=k))
            # Recorded once every frame of the cycle went out, so a send that fails leaves no partial cycle.
            starts.append(now)
            for d in drives:
                commanded[d.name].append(pre.setpoints[d.name][k])
                measured[d.name].append(d.from_counts(snapshot[d.name][1].position))  # type: ignore[attr-defined]
            k += 1
        else:
            reason, detail = "completed", ""
    except BaseException as e:  # noqa: BLE001 - classified, the stop below runs, then re-raised unless a bus error
        reason, detail, failure = _classify(e, monitor)
    finally:
        stopped_at = time.perf_counter()
        ended = stopped_at - t_start
        # The controlled stop: every drive told to disable, twice, a cycle apart (a DBC has no quick stop).
        stop_failures = 0
        for _ in range(2):
            for d in drives:
                last = int(counts[d.name][min(k, len(counts[d.name]) - 1)])
                try:
                    send(proto.encode_setpoint(d.name, last, enable=False, counter=k))
                except Exception:  # a dead bus: nothing more can be sent
                    stop_failures += 1
            time.sleep(2 * period)
        with lock:
            final = {d.name: _dbc_state(latest.get(d.name)) for d in drives}
        notifier.stop()  # stops (and closes) the bus log too
        if own_bus:
            bus.shutdown()
    summary = _summary(reason, detail, ended, k, starts, period, commanded, measured, final, hw, monitor, t_start)
    summary.update(stopped_at_perf_counter_s=stopped_at, stop_send_failures=stop_failures)
    for d in drives:
        summary["drives"][d.name]["protocol"] = "dbc"
    return _finish(out_dir, hw, summary, starts, commanded, measured, failure)


def _dbc_state(got) -> str:  # type: ignore[no-untyped-def]
    """A DBC drive's final state from its last feedback: enabled, disabled, or no answer."""
    if got is None:
        return NO_ANSWER
    return "enabled" if got[1].enabled else "disabled"


def _await_dbc_feedback(drives, latest, lock, timeout_s: float, stop: threading.Event) -> None:  # type: ignore[no-untyped-def]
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


def _check_dbc(cfg, drives, snapshot, commanded, now: float, period: float) -> tuple[str, str]:  # type: ignore[no-untyped-def]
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


def _classify(exc: BaseException, monitor: BusMonitor) -> tuple[str, str, Optional[BaseException]]:
    """(reason, detail, exception to raise after the stop) for an exception out of a replay loop.

    A send that raised is the bus failing (python-can raises CanError, some
    drivers OSError): the run ends as a bus error, nothing to raise. A drive
    that did not get ready ends it as enable_failed, raised as HardwareError
    once hil.json is written. Anything else is re-raised as it is.
    """
    import can

    if isinstance(exc, _EnableFailed):
        report = monitor.stop_report()  # a drive that does not answer on a bus in trouble: say both
        return "enable_failed", str(exc) + (f"; the bus reported {report['description']}" if report else ""), exc
    if isinstance(exc, (can.CanError, OSError)):
        monitor.send_failed(exc)
        return "bus_error", f"send failed: {exc}", None
    if isinstance(exc, Exception):
        return "error", f"{type(exc).__name__}: {exc}", exc
    return "interrupted", f"{type(exc).__name__}", exc  # KeyboardInterrupt, SystemExit


def _finish(out_dir: Path, hw, summary: dict, starts, commanded, measured, failure: Optional[BaseException]) -> ReplayResult:  # type: ignore[no-untyped-def]
    """Write feedback.parquet and hil.json (atomically), then return the result or raise what ended the run."""
    if isinstance(failure, _EnableFailed):
        summary["failed_drive"] = {"name": failure.name, "node_id": failure.node_id}
    _write_feedback(out_dir, hw, starts, commanded, measured)
    atomic.write_text(out_dir / HIL_JSON, json.dumps(summary, indent=2, default=float) + "\n")
    if isinstance(failure, _EnableFailed):
        raise HardwareError(f"{failure}; every drive that answered was disabled" if summary["all_disabled"]
                            else f"{failure}; NOT every drive could be disabled: {summary['final_states']}") from failure
    if failure is not None:
        raise failure
    return ReplayResult(summary["reason"], summary["ended_after_s"], summary["cycles_planned"], summary)


def _rpdo_frame(node_id: int, controlword: int, target: int, timestamp: float) -> "can.Message":
    import can

    data = int(controlword).to_bytes(2, "little") + int(target).to_bytes(4, "little", signed=True)
    return can.Message(arbitration_id=0x200 + node_id, data=data, is_extended_id=False, timestamp=timestamp)


def _run(hw, pre, counts, out_dir: Path, bus, log_path: Path, stop: threading.Event, enable_timeout_s: float) -> ReplayResult:  # type: ignore[no-untyped-def]
    """The replay loop for CiA 402 drives: enable, then RPDO setpoints and a SYNC each cycle, TPDO feedback back."""
    import can
    import canopen

    cfg = hw.config
    drives = list(cfg.actuators)
    period = 1.0 / cfg.loop.rate_hz
    timeout = cfg.loop.feedback_timeout_s
    hb_timeout = max(timeout, 2.5 * cfg.loop.heartbeat_ms / 1000.0)
    own_bus = bus is None
    if own_bus:
        bus = _open_own_bus(cfg)
    logger = _ChannelFreeLog(can.Logger(str(log_path)))
    # canopen's own listener drops error frames: the monitor hears them beside it.
    monitor = BusMonitor(socketcan_layout=cfg.bus.interface in SOCKETCAN_LAYOUT)
    watch = _Watch()
    net = canopen.Network(bus)
    net.NOTIFIER_CYCLE = 0.05
    net.listeners.extend([logger, monitor])
    send = net.send_message

    def logged_send(can_id: int, data: bytes, remote: bool = False) -> None:
        send(can_id, data, remote)
        logger(can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=can_id > 0x7FF, timestamp=time.time()))

    net.send_message = logged_send  # type: ignore[method-assign]
    net.connect()
    nodes: dict = {}
    answered: set[str] = set()
    t_start = time.perf_counter()
    reason, detail, failure = "completed", "", None
    commanded = {d.name: [] for d in drives}
    measured = {d.name: [] for d in drives}
    starts: list[float] = []
    syncs: list[float] = []
    k = 0
    try:
        _add_402_nodes(net, drives, nodes, watch, enable_timeout_s)
        _enable_402(net, drives, nodes, watch, period, enable_timeout_s, answered)
        t0 = time.perf_counter()
        with watch.lock:  # a drive that has not beaten yet gets the timeout from now
            for d in drives:
                watch.heartbeat.setdefault(d.node_id, t0)
        n = len(pre.times)
        while k < n:
            now = _wait_for_cycle(t0, k, period)
            monitor.poll(bus)
            reason, detail = _urgent(stop, monitor)
            if not reason and now is not None:
                reason, detail = _check(watch, cfg, drives, commanded, syncs, now, timeout, hb_timeout)
            if reason:
                break
            if now is None:  # late: drop this cycle rather than send it late (the checks above still ran)
                k += 1
                continue
            with watch.lock:  # the feedback to the previous SYNC, before this cycle's SYNC brings new
                fbs = {d.name: watch.feedback.get(d.node_id) for d in drives}
            for d in drives:
                node = nodes[d.name]
                node.rpdo[1]["Controlword"].raw = p402.controlword(p402.Command.ENABLE_OPERATION)
                node.rpdo[1]["Target position"].raw = int(counts[d.name][k])
                node.rpdo[1].transmit()
            syncs.append(time.perf_counter())  # before the SYNC: its answer can only come later
            net.sync.transmit()
            # Recorded once the SYNC went out: synchronous RPDOs take effect at the SYNC, so a cycle
            # whose sends failed part way was never applied.
            starts.append(now)
            for d in drives:
                commanded[d.name].append(pre.setpoints[d.name][k])
                measured[d.name].append(d.from_counts(fbs[d.name][2]) if fbs[d.name] else math.nan)
            k += 1
        else:
            reason, detail = "completed", ""
        if reason == "completed" and cfg.loop.on_end == "hold":
            reason, detail = _hold(net, nodes, drives, counts, period, 0.5, stop, monitor, bus)
    except BaseException as e:  # noqa: BLE001 - classified, the stop below runs, then re-raised unless a bus error
        reason, detail, failure = _classify(e, monitor)
    finally:
        stopped_at = time.perf_counter()
        ended = stopped_at - t_start
        # Quick stop first unless the run ended as planned or nothing moved yet (enabling failed).
        stop_failures = _controlled_stop(net, nodes, period, quick=reason not in ("completed", "enable_failed"))
        final = _states_by_sdo(nodes, answered | _beating(watch, drives)) if reason == "enable_failed" else _states_by_tpdo(nodes)
        net.sync.stop()
        net.disconnect()  # its notifier stops (and closes) the bus log it was given
        if own_bus:
            bus.shutdown()
    summary = _summary(reason, detail, ended, k, starts, period, commanded, measured, final, hw, monitor, t_start)
    summary.update(stopped_at_perf_counter_s=stopped_at, stop_send_failures=stop_failures)  # when setpoints stopped
    return _finish(out_dir, hw, summary, starts, commanded, measured, failure)


def _add_402_nodes(net, drives, nodes: dict, watch: _Watch, timeout_s: float) -> None:  # type: ignore[no-untyped-def]
    """A canopen BaseNode402 per drive, with heartbeat and EMCY callbacks into ``watch``."""
    import canopen

    for d in drives:
        node = canopen.BaseNode402(d.node_id, str(EDS_PATH))
        # canopen's defaults (0.4 s per transition) are tight for a loaded bus or a busy host.
        node.TIMEOUT_SWITCH_STATE_SINGLE = timeout_s
        node.TIMEOUT_SWITCH_STATE_FINAL = 2 * timeout_s
        net.add_node(node)
        nodes[d.name] = node
        node.nmt.add_heartbeat_callback(lambda state, nid=d.node_id: _beat(watch, nid))
        node.emcy.add_callback(lambda err, nid=d.node_id: _emcy(watch, nid, err))


def _enable_402(net, drives, nodes: dict, watch: _Watch, period: float, timeout_s: float, answered: set) -> None:  # type: ignore[no-untyped-def]
    """Every drive to OPERATION ENABLED in CSP [period, timeout_s: s]; _EnableFailed names the first that does not.

    Every drive is configured (SDO) before any is enabled, so a drive that does
    not answer leaves all of them disabled. ``answered`` collects the drives
    that answered their configuration.
    """
    import canopen

    for d in drives:
        node = nodes[d.name]
        node.nmt.state = "PRE-OPERATIONAL"  # canopen needs it before setup_402_state_machine
        try:
            node.setup_402_state_machine()
        except canopen.SdoCommunicationError as e:
            raise _EnableFailed(d.name, d.node_id, f"does not answer ({e})") from e
        except canopen.SdoAbortedError as e:
            answered.add(d.name)
            raise _EnableFailed(d.name, d.node_id, f"refuses its configuration ({e})") from e
        answered.add(d.name)
        node.sdo[p402.OD_MODES_OF_OPERATION].raw = p402.MODE_CSP
        node.sdo[p402.OD_COMM_CYCLE_PERIOD].raw = int(period * 1e6)
        node.tpdo[1].add_callback(lambda m, nid=node.id: _feedback(watch, nid, m))
    net.nmt.state = "OPERATIONAL"
    net.sync.start(period)
    for d in drives:
        node = nodes[d.name]
        if not node.tpdo[1].wait_for_reception(timeout_s):
            raise _EnableFailed(d.name, d.node_id, "sends no feedback")
        node.rpdo[1]["Target position"].raw = node.tpdo[1]["Position actual value"].raw  # bumpless
        try:
            node.state = "OPERATION ENABLED"
        except (RuntimeError, ValueError) as e:  # canopen's state-change timeout, an illegal transition
            raise _EnableFailed(d.name, d.node_id, f"did not reach OPERATION ENABLED ({e}; it is in {node.state})") from e
    net.sync.stop()


class _ChannelFreeLog:
    """Forwards frames to a python-can log writer without their channel.

    A virtual bus names its channel with a string; BLF stores a 16-bit channel
    number and python-can parses trailing digits of the name into it, which can
    overflow. The log has one bus anyway.
    """

    def __init__(self, writer):  # type: ignore[no-untyped-def]
        self.writer = writer

    def __call__(self, msg) -> None:  # type: ignore[no-untyped-def]
        import copy

        m = copy.copy(msg)
        m.channel = None
        self.writer(m)

    on_message_received = __call__

    def stop(self) -> None:
        self.writer.stop()

    def on_error(self, exc: Exception) -> None:  # python-can's Listener interface
        raise exc


def _beat(watch: _Watch, nid: int) -> None:
    with watch.lock:
        watch.heartbeat[nid] = time.perf_counter()


def _emcy(watch: _Watch, nid: int, err) -> None:  # type: ignore[no-untyped-def]
    if getattr(err, "code", 0) == 0:  # an EMCY reset (no error) is not a fault
        return
    with watch.lock:
        watch.emcy.append((nid, int(err.code), time.perf_counter()))


def _feedback(watch: _Watch, nid: int, pdo) -> None:  # type: ignore[no-untyped-def]
    with watch.lock:
        watch.feedback[nid] = (time.perf_counter(), int(pdo["Statusword"].raw), int(pdo["Position actual value"].raw))


def _unanswered_for(syncs: list[float], answered_at: float, now: float) -> float:
    """How long [s] the oldest SYNC sent after ``answered_at`` has gone unanswered (0 if none was sent).

    A drive sends its feedback on SYNC: a loop that stalled (a busy host) and
    sent no SYNC has no feedback to expect, and must not blame the drives for it.
    """
    i = bisect.bisect_right(syncs, answered_at)
    return now - syncs[i] if i < len(syncs) else 0.0


def _check(watch, cfg, drives, commanded, syncs: list[float], now: float, timeout: float, hb_timeout: float) -> tuple[str, str]:  # type: ignore[no-untyped-def]
    """The CiA 402 watchdog: the first reason to stop, or ("", "").

    ``syncs``: when each SYNC went out, ``now``: perf_counter [s]; timeouts [s].
    """
    with watch.lock:
        if watch.emcy:
            nid, code, _ = watch.emcy[0]
            return "emcy", f"EMCY 0x{code:04X} from node {nid}"
        for d in drives:
            hb = watch.heartbeat.get(d.node_id)
            if hb is None or now - hb > hb_timeout:
                return "heartbeat", f"no heartbeat from {d.name!r} (node {d.node_id}) for {hb_timeout:.3f} s"
            fb = watch.feedback.get(d.node_id)
            if fb is None or _unanswered_for(syncs, fb[0], now) > timeout:
                return "feedback_timeout", f"no feedback from {d.name!r} (node {d.node_id}) for {timeout:.3f} s"
            state = p402.state_from_statusword(fb[1])
            if state is not p402.State.OPERATION_ENABLED:
                return "fault", f"{d.name!r} (node {d.node_id}) is in {state.value}"
            if commanded[d.name]:
                err = abs(d.from_counts(fb[2]) - commanded[d.name][-1])
                if err > cfg.loop.following_error_max:
                    return "following_error", f"{d.name!r} is {err:.4g} from its setpoint (limit {cfg.loop.following_error_max})"
    return "", ""


def _hold(net, nodes, drives, counts, period: float, seconds: float, stop, monitor: BusMonitor, bus) -> tuple[str, str]:  # type: ignore[no-untyped-def]
    """Keep sending the last setpoints for ``seconds`` [s]; ("completed", "") or why the hold ended early."""
    for _ in range(int(seconds / period)):
        monitor.poll(bus)
        reason, detail = _urgent(stop, monitor)
        if reason:
            return reason, detail
        for d in drives:
            nodes[d.name].rpdo[1]["Target position"].raw = int(counts[d.name][-1])
            nodes[d.name].rpdo[1].transmit()
        net.sync.transmit()
        time.sleep(period)
    return "completed", ""


def _controlled_stop(net, nodes, period: float, quick: bool) -> int:  # type: ignore[no-untyped-def]
    """Quick stop (after a fault), then disable every drive [period: s]; the number of sends that failed."""
    failures = 0
    for cmd in ((p402.Command.QUICK_STOP,) if quick else ()) + (p402.Command.DISABLE_VOLTAGE,):
        for node in nodes.values():
            try:
                node.rpdo[1]["Controlword"].raw = p402.controlword(cmd)
                node.rpdo[1].transmit()
            except Exception:  # a dead bus: nothing more can be sent; the others are still tried
                failures += 1
        try:
            net.sync.transmit()
        except Exception:
            failures += 1
        time.sleep(2 * period)
    return failures


def _states_by_tpdo(nodes) -> dict[str, str]:  # type: ignore[no-untyped-def]
    """Each drive's state from its last TPDO (sent on the stop's SYNCs)."""
    out = {}
    for name, node in nodes.items():
        try:
            out[name] = p402.state_from_statusword(int(node.tpdo[1]["Statusword"].raw)).value
        except Exception as e:
            out[name] = f"unknown ({e})"
    return out


def _states_by_sdo(nodes, answered: set) -> dict[str, str]:  # type: ignore[no-untyped-def]
    """Each drive's state read by SDO (no TPDOs flow before NMT OPERATIONAL); NO_ANSWER for the silent ones."""
    out = {}
    for name, node in nodes.items():
        if name not in answered:
            out[name] = NO_ANSWER
            continue
        try:
            out[name] = p402.state_from_statusword(int(node.sdo[p402.OD_STATUSWORD].raw)).value
        except Exception as e:
            out[name] = f"unknown ({e})"
    return out


def _beating(watch: _Watch, drives) -> set[str]:  # type: ignore[no-untyped-def]
    """The drives heard from by heartbeat."""
    with watch.lock:
        return {d.name for d in drives if d.node_id in watch.heartbeat}


def _all_disabled(states: dict[str, str]) -> bool:
    """True if every drive that answered reports a known state other than enabled."""
    known_off = ({s.value for s in p402.State} - {p402.State.OPERATION_ENABLED.value}) | {"disabled"}
    return all(s in known_off for s in states.values() if s != NO_ANSWER)


def _summary(reason, detail, ended, cycles, starts, period, commanded, measured, final, hw, monitor: BusMonitor, t_start: float) -> dict:  # type: ignore[no-untyped-def]
    """hil.json's content [s]; bus reports get their time since the run started."""
    track = tracking({k: np.array(v) for k, v in commanded.items()}, {k: np.array(v) for k, v in measured.items()})
    bus = monitor.as_dict()
    for event in bus["first"]:
        event["at_s"] = event["perf_counter_s"] - t_start
    return {
        "reason": reason,
        "detail": detail,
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


def _write_feedback(out_dir: Path, hw, starts, commanded, measured) -> None:  # type: ignore[no-untyped-def]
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


def targets_from_trajectory(traj, hw: "Hardware") -> tuple[np.ndarray, dict[str, np.ndarray]]:  # type: ignore[no-untyped-def]
    """Each drive's targets from a trajectory [s, SI]: joints from q/<joint>, actuators from u/<actuator>."""
    out = {}
    for d in hw.config.actuators:
        column = f"q/{d.name}" if d.kind == "joint" else f"u/{d.name}"
        if column not in traj.columns:
            raise HardwareError(f"the trajectory has no column {column!r} for drive {d.name!r}")
        out[d.name] = np.asarray(traj.columns[column], dtype=float)
    return np.asarray(traj.time, dtype=float), out

