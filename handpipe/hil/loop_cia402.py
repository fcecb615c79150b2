"""The replay loop for CiA 402 drives: RPDO setpoints and a SYNC each cycle, TPDO feedback back.

Order of a run: open the bus -> NMT and the 402 state machine to OPERATION
ENABLED (every drive configured before any is enabled; a drive that does not
get there ends the run as "enable_failed", the others are disabled) -> each
drive's position actual value (0x6064, by SDO) joined to the first setpoint
(loop_common._plan_start: the limiter's move, or "start_mismatch") -> one
cycle per period (loop_common._run_cycles): watchdog checks (EMCY,
heartbeat, feedback timeout, drive state, following error), then the RPDO
setpoints and a SYNC -> the end (a hold for on_end "hold"; a move to rest is
already in the setpoints), then disable voltage. A stop request (or the end
reached while moving) first ramps every drive to rest through the limiter,
on the same cycles; after a fault (and a bus error, where anything still
gets out) the drives' own quick stop comes first: see loop_common for why
each ending gets its stop. Every frame sent and received goes to the bus log.
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Optional

from handpipe.hil.bus import SOCKETCAN_LAYOUT, BusMonitor
from handpipe.hil.loop_common import (NO_ANSWER, ReplayResult, _ChannelFreeLog, _classify, _EnableFailed, _finish, _open_own_bus,
                                      _plan_start, _run_cycles, _stop_report, _summary, _urgent, came_to_rest)
from handpipe.hil.protocols import cia402 as p402
from handpipe.hil.simdrive import EDS_PATH

if TYPE_CHECKING:
    import can

    from handpipe.config.hardware import Hardware
    from handpipe.hil.safety import Preflight


@dataclass
class _Watch:
    """What the callbacks saw, shared with the loop."""

    heartbeat: dict[int, float] = field(default_factory=dict)
    feedback: dict[int, tuple[float, int, int]] = field(default_factory=dict)  # node -> (time, statusword, position)
    emcy: list[tuple[int, int, float]] = field(default_factory=list)  # (node, code, time)
    lock: threading.Lock = field(default_factory=threading.Lock)


def _run(hw: "Hardware", pre: "Preflight", out_dir: Path, bus: "Optional[can.BusABC]", log_path: Path, stop: threading.Event, enable_timeout_s: float, move_to_start: bool = False,
         extra: Optional[Mapping[str, Any]] = None, on_start: Optional[Callable[[int], None]] = None) -> ReplayResult:
    """The replay loop for CiA 402 drives: enable, then RPDO setpoints and a SYNC each cycle, TPDO feedback back."""
    import can
    import canopen

    cfg = hw.config
    drives = list(cfg.actuators)
    period = 1.0 / cfg.loop.rate_hz
    timeout = cfg.loop.feedback_timeout_s
    hb_timeout = max(timeout, 2.5 * cfg.loop.heartbeat_ms / 1000.0)
    own_bus = bus is None
    if bus is None:
        bus = _open_own_bus(cfg)
    logger = _ChannelFreeLog(can.Logger(str(log_path)))
    # canopen's own listener drops error frames: the monitor hears them beside it.
    monitor = BusMonitor(socketcan_layout=cfg.bus.interface in SOCKETCAN_LAYOUT)
    watch = _Watch()
    net = canopen.Network(bus)
    net.NOTIFIER_CYCLE = 0.05
    # canopen infers Network.listeners as list[MessageListener] (unannotated); can.Notifier takes any listener.
    net.listeners.extend([logger, monitor])  # type: ignore[list-item]
    def logged_send(can_id: int, data: bytes, remote: bool = False) -> None:
        # canopen's Network.send_message (one frame under its send lock, then its receive-thread check), with
        # that same frame logged: no second can.Message and copy of it per frame for the log.
        msg = can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=can_id > 0x7FF, is_remote_frame=remote)
        with net.send_lock:
            bus.send(msg)
        net.check()
        msg.timestamp = time.time()
        logger.write(msg)  # a frame built here has no channel: no copy without it needed

    net.send_message = logged_send  # type: ignore[method-assign]
    net.connect()
    nodes: dict = {}
    answered: set[str] = set()
    t_start = time.perf_counter()
    reason, detail, failure = "completed", "", None
    commanded: dict[str, list[float]] = {d.name: [] for d in drives}
    measured: dict[str, list[float]] = {d.name: [] for d in drives}
    starts: list[float] = []
    syncs: list[float] = []
    stream, end = None, None
    start: dict = {}
    at_rest = False  # the drives were brought to rest by the commanded stream (no quick stop needed)
    try:
        _add_402_nodes(net, drives, nodes, watch, enable_timeout_s)
        _enable_402(net, drives, nodes, watch, period, enable_timeout_s, answered)
        stream, start = _plan_start(hw, pre, _actual_positions(drives, nodes), move_to_start)
        setpoint_pdos = {d.name: _SetpointPdo(nodes[d.name]) for d in drives}
        enable_operation = p402.controlword(p402.Command.ENABLE_OPERATION)
        if on_start is not None:
            on_start(stream.n)  # before the first cycle's clock starts (a print must not make it late)
        t0 = time.perf_counter()
        with watch.lock:  # a drive that has not beaten yet gets the timeout from now
            for d in drives:
                watch.heartbeat.setdefault(d.node_id, t0)

        def check(now: float) -> tuple[str, str]:
            return _check(watch, cfg, drives, commanded, syncs, now, timeout, hb_timeout)

        def send_cycle(k: int, now: float) -> None:
            with watch.lock:  # the feedback to the previous SYNC, before this cycle's SYNC brings new
                fbs = {d.name: watch.feedback.get(d.node_id) for d in drives}
            for d in drives:
                setpoint_pdos[d.name].send(enable_operation, int(stream.counts[d.name][k]))
            syncs.append(time.perf_counter())  # before the SYNC: its answer can only come later
            net.sync.transmit()
            # Recorded once the SYNC went out: synchronous RPDOs take effect at the SYNC, so a cycle
            # whose sends failed part way was never applied.
            starts.append(now)
            for d in drives:
                commanded[d.name].append(stream.setpoints[d.name][k])
                fb = fbs[d.name]
                measured[d.name].append(d.from_counts(fb[2]) if fb else math.nan)

        end = _run_cycles(stream, t0, period, stop, monitor, bus, check, send_cycle)
        reason, detail = end.reason, end.detail
        at_rest = came_to_rest(reason)
        if reason == "completed" and cfg.loop.on_end == "hold":
            reason, detail = _hold(net, nodes, drives, stream.counts, period, 0.5, stop, monitor, bus)
            at_rest = came_to_rest(reason)  # a stop request during the hold: the drives hold, at rest
    except BaseException as e:  # noqa: BLE001 - classified, the stop below runs, then re-raised unless a bus error
        reason, detail, failure = _classify(e, monitor)
        at_rest = False
    finally:
        finished = time.perf_counter()
        stopped_at = end.reacted_at if end is not None else finished
        ended = finished - t_start
        # Quick stop first unless the drives are at rest (a ramp brought them there) or nothing moved yet
        # (enabling failed, a refused start); a ramp's disable goes out on the loop's clock, a cycle after its last setpoint.
        quick = not (at_rest or reason in ("enable_failed", "start_mismatch"))
        stop_failures, last_sync = _controlled_stop(net, nodes, period, quick=quick, not_before=None if quick or end is None else end.next_due)
        if reason == "enable_failed":
            final = _states_by_sdo(nodes, answered | _beating(watch, drives))
        else:
            _await_answers(watch, drives, last_sync, timeout)
            final = _states_by_tpdo(nodes)
        net.sync.stop()
        net.disconnect()  # its notifier stops (and closes) the bus log it was given
        if own_bus:
            bus.shutdown()
    summary = _summary(reason, detail, ended, stream.k if stream else 0, starts, period, commanded, measured, final, hw, monitor, t_start, extra)
    # stopped_at: when the loop reacted to what ended the run (the trajectory's setpoints stopped; a stop ramp may follow).
    summary.update(stopped_at_perf_counter_s=stopped_at, stop_send_failures=stop_failures, start=start,
                   stop=_stop_report(stream, quick_stop=quick))
    return _finish(out_dir, hw, summary, starts, commanded, measured, failure)


def _add_402_nodes(net, drives, nodes: dict, watch: _Watch, timeout_s: float) -> None:
    """A canopen BaseNode402 per drive, with heartbeat and EMCY callbacks into ``watch``."""
    import canopen

    for d in drives:
        node = canopen.BaseNode402(d.node_id, str(EDS_PATH))
        # canopen's defaults (0.4 s per transition) are tight for a loaded bus or a busy host.
        node.TIMEOUT_SWITCH_STATE_SINGLE = timeout_s
        node.TIMEOUT_SWITCH_STATE_FINAL = 2 * timeout_s
        net.add_node(node)
        nodes[d.name] = node

        def on_beat(state: int, nid: int = d.node_id) -> None:
            _beat(watch, nid)

        def on_emcy(err: "canopen.emcy.EmcyError", nid: int = d.node_id) -> None:
            _emcy(watch, nid, err)

        node.nmt.add_heartbeat_callback(on_beat)
        node.emcy.add_callback(on_emcy)


def _enable_402(net, drives, nodes: dict, watch: _Watch, period: float, timeout_s: float, answered: set) -> None:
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
        node.tpdo[1].add_callback(_feedback_callback(watch, node.id, node.tpdo[1]))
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


def _actual_positions(drives, nodes: dict) -> dict[str, int]:
    """Each enabled drive's position actual value (0x6064) [counts], read by SDO: where it holds now."""
    out = {}
    for d in drives:
        try:
            out[d.name] = int(nodes[d.name].sdo[p402.OD_POSITION_ACTUAL_VALUE].raw)
        except Exception as e:  # noqa: BLE001 - an SDO timeout or abort: the drive is not ready to start
            raise _EnableFailed(d.name, d.node_id, f"does not report its position ({e})") from e
    return out


def _beat(watch: _Watch, nid: int) -> None:
    with watch.lock:
        watch.heartbeat[nid] = time.perf_counter()


def _emcy(watch: _Watch, nid: int, err) -> None:
    if getattr(err, "code", 0) == 0:  # an EMCY reset (no error) is not a fault
        return
    with watch.lock:
        watch.emcy.append((nid, int(err.code), time.perf_counter()))


def _feedback_callback(watch: _Watch, nid: int, pdo) -> Callable[[Any], None]:
    """The TPDO callback that puts (time [perf_counter s], statusword, position [counts]) of node ``nid`` into ``watch``.

    The two variables are looked up once and decoded from the map's data by their object dictionary
    entries: canopen's ``.raw`` getter formats a debug message on every read, logged or not (bench_hil's
    master_parts: 16 TPDOs read by ``.raw`` 175 us of CPU a cycle, by this callback 95 us).
    """
    sw, pos = pdo["Statusword"], pdo["Position actual value"]

    def on_tpdo(_pdo) -> None:
        with watch.lock:
            watch.feedback[nid] = (time.perf_counter(), int(sw.od.decode_raw(sw.get_data())), int(pos.od.decode_raw(pos.get_data())))

    return on_tpdo


class _SetpointPdo:
    """A drive's RPDO 1 (controlword, target position [counts]) written and sent each cycle.

    The values are encoded by their object dictionary entries into canopen's own map
    (``PdoVariable.set_data``: what the ``.raw`` setter does, without formatting a debug message per
    write; bench_hil's master_parts: 198 us of CPU a cycle for 16 drives by ``.raw``, 139 us by this), so
    ``node.rpdo[1]`` holds what went out last, as the stop's controlwords expect.
    """

    def __init__(self, node) -> None:
        self.pdo = node.rpdo[1]
        self.controlword, self.target = self.pdo["Controlword"], self.pdo["Target position"]

    def send(self, controlword: int, target: int) -> None:
        """Set both values and transmit the RPDO once."""
        self.controlword.set_data(self.controlword.od.encode_raw(controlword))
        self.target.set_data(self.target.od.encode_raw(target))
        self.pdo.transmit()


def _unanswered_for(syncs: list[float], answered_at: float, now: float) -> float:
    """How long [s] the oldest SYNC sent after ``answered_at`` has gone unanswered (0 if none was sent).

    A drive sends its feedback on SYNC: a loop that stalled (a busy host) and
    sent no SYNC has no feedback to expect, and must not blame the drives for it.
    """
    i = bisect.bisect_right(syncs, answered_at)
    return now - syncs[i] if i < len(syncs) else 0.0


def _check(watch, cfg, drives, commanded, syncs: list[float], now: float, timeout: float, hb_timeout: float) -> tuple[str, str]:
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


def _hold(net, nodes, drives, counts, period: float, seconds: float, stop, monitor: BusMonitor, bus) -> tuple[str, str]:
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


def _controlled_stop(net, nodes, period: float, quick: bool, not_before: float | None = None) -> tuple[int, float]:
    """Quick stop (after a fault), then disable every drive [period: s]; the number of sends that failed, and
    when [perf_counter s] the last SYNC went out (the drives' final TPDOs answer it).

    ``not_before`` [perf_counter s]: the first command waits until then (the next cycle after a stop
    ramp: its last setpoint gets its cycle before the drives are disabled).
    """
    failures = 0
    if not_before is not None:
        time.sleep(max(0.0, not_before - time.perf_counter()))
    for cmd in ((p402.Command.QUICK_STOP,) if quick else ()) + (p402.Command.DISABLE_VOLTAGE,):
        for node in nodes.values():
            try:
                node.rpdo[1]["Controlword"].raw = p402.controlword(cmd)
                node.rpdo[1].transmit()
            except Exception:  # a dead bus: nothing more can be sent; the others are still tried
                failures += 1
        last_sync = time.perf_counter()
        try:
            net.sync.transmit()
        except Exception:
            failures += 1
        time.sleep(2 * period)
    return failures, last_sync


def _await_answers(watch: _Watch, drives, since: float, timeout_s: float) -> None:
    """Wait until every drive's TPDO came after ``since`` [perf_counter s] or ``timeout_s`` [s] went by.

    The final states are read from the TPDOs that answer the stop's last SYNC; two periods after it were not
    always enough for them at 265 Hz with the drives in another process on a busy host (a run that had
    disabled every drive reported OPERATION ENABLED). A drive that no longer answers costs the timeout.
    """
    deadline = time.perf_counter() + timeout_s
    while True:
        with watch.lock:
            if all(watch.feedback.get(d.node_id, (-math.inf,))[0] > since for d in drives):
                return
        if time.perf_counter() > deadline:
            return
        time.sleep(0.001)


def _states_by_tpdo(nodes) -> dict[str, str]:
    """Each drive's state from its last TPDO (sent on the stop's SYNCs)."""
    out = {}
    for name, node in nodes.items():
        try:
            out[name] = p402.state_from_statusword(int(node.tpdo[1]["Statusword"].raw)).value
        except Exception as e:
            out[name] = f"unknown ({e})"
    return out


def _states_by_sdo(nodes, answered: set) -> dict[str, str]:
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


def _beating(watch: _Watch, drives) -> set[str]:
    """The drives heard from by heartbeat."""
    with watch.lock:
        return {d.name for d in drives if d.node_id in watch.heartbeat}
