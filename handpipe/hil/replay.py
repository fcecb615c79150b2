"""Replay a trajectory on CiA 402 drives over CAN, with a watchdog and a controlled stop.

Order of a run: pre-flight check of every setpoint against the limits (refuse
or clamp) -> open the bus -> NMT and the 402 state machine to OPERATION
ENABLED -> one cycle per period: watchdog checks, then the RPDO setpoints and
a SYNC -> the end (hold, rest or disable) or a fault -> quick stop, then
disable. Every frame sent and received goes to the bus log. A cycle that
starts more than a period late is skipped (counted as missed): setpoints are
never sent late.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np

from handpipe import atomic
from handpipe.errors import HardwareError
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
        HardwareError: the pre-flight check refused the trajectory (hil.json says why).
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
    if protocols == {"dbc"}:
        return _run_dbc(hw, pre, counts, out_dir, bus, log_path, stop or threading.Event())
    if protocols != {"cia402"}:
        raise HardwareError("one run drives either CiA 402 or DBC drives; this config mixes them")
    return _run(hw, pre, counts, out_dir, bus, log_path, stop or threading.Event(), enable_timeout_s)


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


def _run_dbc(hw, pre, counts, out_dir: Path, bus, log_path: Path, stop: threading.Event) -> ReplayResult:  # type: ignore[no-untyped-def]
    """The replay loop for DBC drives: setpoint frames each cycle, feedback frames back."""
    import can

    cfg = hw.config
    drives = list(cfg.actuators)
    period = 1.0 / cfg.loop.rate_hz
    timeout = cfg.loop.feedback_timeout_s
    proto = _dbc_protocol(hw)
    own_bus = bus is None
    if own_bus:
        from handpipe.hil.bus import open_bus

        opened = open_bus(cfg.bus)
        bus = getattr(opened, "bus", opened)
    logger = _ChannelFreeLog(can.Logger(str(log_path)))
    latest: dict[str, tuple[float, object]] = {}
    lock = threading.Lock()

    def on_frame(msg) -> None:  # type: ignore[no-untyped-def]
        fb = proto.decode_feedback(msg)
        if fb is not None:
            with lock:
                latest[fb.actuator] = (time.perf_counter(), fb)

    notifier = can.Notifier(bus, [logger, on_frame], timeout=0.01)

    def send(frame) -> None:  # type: ignore[no-untyped-def]
        bus.send(frame)
        logger(frame)

    commanded = {d.name: [] for d in drives}
    measured = {d.name: [] for d in drives}
    starts: list[float] = []
    reason, detail = "completed", ""
    t_start = time.perf_counter()
    k = 0
    try:
        t0 = time.perf_counter()
        n = len(pre.times)
        while k < n:
            now = _wait_for_cycle(t0, k, period)
            if now is None:  # late: drop this cycle rather than send it late
                k += 1
                continue
            if stop.is_set():
                reason, detail = "interrupted", "stop requested (Ctrl-C)"
                break
            with lock:
                snapshot = dict(latest)
            for d in drives:
                got = snapshot.get(d.name)
                if got is None:
                    if now - t0 > timeout + period:
                        reason, detail = "feedback_timeout", f"no feedback from {d.name!r} for {timeout:.3f} s"
                elif now - got[0] > timeout + period:
                    reason, detail = "feedback_timeout", f"no feedback from {d.name!r} for {timeout:.3f} s"
                elif got[1].fault:  # type: ignore[attr-defined]
                    reason, detail = "fault", f"{d.name!r} reports a fault"
                elif commanded[d.name] and abs(d.from_counts(got[1].position) - commanded[d.name][-1]) > cfg.loop.following_error_max:  # type: ignore[attr-defined]
                    reason, detail = "following_error", f"{d.name!r} is too far from its setpoint"
                if reason != "completed":
                    break
            if reason != "completed":
                break
            starts.append(now)
            for d in drives:
                send(proto.encode_setpoint(d.name, int(counts[d.name][k]), enable=True, counter=k))
                commanded[d.name].append(pre.setpoints[d.name][k])
                got = snapshot.get(d.name)
                measured[d.name].append(d.from_counts(got[1].position) if got else pre.setpoints[d.name][0])  # type: ignore[attr-defined]
            k += 1
    finally:
        ended = time.perf_counter() - t_start
        # The controlled stop: every drive told to disable, twice, a cycle apart.
        for _ in range(2):
            for d in drives:
                last = int(counts[d.name][min(k, len(counts[d.name]) - 1)])
                try:
                    send(proto.encode_setpoint(d.name, last, enable=False, counter=k))
                except Exception:  # a dead bus: nothing more can be sent
                    pass
            time.sleep(2 * period)
        with lock:
            final = {d.name: ("disabled" if d.name in latest and not latest[d.name][1].enabled else "enabled")  # type: ignore[attr-defined]
                     for d in drives}
        notifier.stop()  # stops (and closes) the bus log too
        if own_bus:
            bus.shutdown()
    track = tracking({k_: np.array(v) for k_, v in commanded.items()}, {k_: np.array(v) for k_, v in measured.items()})
    summary = {
        "reason": reason, "detail": detail, "ended_after_s": ended, "cycles_sent": len(starts), "cycles_planned": k,
        "cycle": cycle_stats(starts, period).as_dict(), "tracking": track, "final_states": final,
        "all_disabled": all(v == "disabled" for v in final.values()),
        "drives": {d.name: {"node_id": d.node_id, "kind": d.kind, "protocol": "dbc"} for d in drives},
    }
    _write_feedback(out_dir, hw, starts, commanded, measured)
    atomic.write_text(out_dir / HIL_JSON, json.dumps(summary, indent=2, default=float) + "\n")
    return ReplayResult(reason, ended, k, summary)


def _rpdo_frame(node_id: int, controlword: int, target: int, timestamp: float) -> "can.Message":
    import can

    data = int(controlword).to_bytes(2, "little") + int(target).to_bytes(4, "little", signed=True)
    return can.Message(arbitration_id=0x200 + node_id, data=data, is_extended_id=False, timestamp=timestamp)


def _run(hw, pre, counts, out_dir: Path, bus, log_path: Path, stop: threading.Event, enable_timeout_s: float) -> ReplayResult:  # type: ignore[no-untyped-def]
    import can
    import canopen

    cfg = hw.config
    drives = list(cfg.actuators)
    period = 1.0 / cfg.loop.rate_hz
    timeout = cfg.loop.feedback_timeout_s
    hb_timeout = max(timeout, 2.5 * cfg.loop.heartbeat_ms / 1000.0)
    own_bus = bus is None
    if own_bus:
        from handpipe.hil.bus import open_bus

        opened = open_bus(cfg.bus)
        bus = getattr(opened, "bus", opened)  # the python-can bus itself (NoEcho wraps one)
    logger = _ChannelFreeLog(can.Logger(str(log_path)))
    watch = _Watch()
    net = canopen.Network(bus)
    net.NOTIFIER_CYCLE = 0.05
    net.listeners.append(logger)
    send = net.send_message

    def logged_send(can_id: int, data: bytes, remote: bool = False) -> None:
        send(can_id, data, remote)
        logger(can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=can_id > 0x7FF, timestamp=time.time()))

    net.send_message = logged_send  # type: ignore[method-assign]
    net.connect()
    nodes = {}
    t_start = time.perf_counter()
    reason, detail = "completed", ""
    commanded = {d.name: [] for d in drives}
    measured = {d.name: [] for d in drives}
    starts: list[float] = []
    sent_counts: dict[str, list[int]] = {d.name: [] for d in drives}
    k = 0
    try:
        for d in drives:
            node = canopen.BaseNode402(d.node_id, str(EDS_PATH))
            # canopen's defaults (0.4 s per transition) are tight for a loaded bus or a busy host.
            node.TIMEOUT_SWITCH_STATE_SINGLE = enable_timeout_s
            node.TIMEOUT_SWITCH_STATE_FINAL = 2 * enable_timeout_s
            net.add_node(node)
            nodes[d.name] = node
            node.nmt.add_heartbeat_callback(lambda state, nid=d.node_id: _beat(watch, nid))
            node.emcy.add_callback(lambda err, nid=d.node_id: _emcy(watch, nid, err))
        for name, node in nodes.items():
            node.nmt.state = "PRE-OPERATIONAL"  # canopen needs it before setup_402_state_machine
            node.setup_402_state_machine()
            node.sdo[p402.OD_MODES_OF_OPERATION].raw = p402.MODE_CSP
            node.sdo[0x1006].raw = int(period * 1e6)
            node.tpdo[1].add_callback(lambda m, nid=node.id: _feedback(watch, nid, m))
        net.nmt.state = "OPERATIONAL"
        net.sync.start(period)
        for name, node in nodes.items():
            if not node.tpdo[1].wait_for_reception(enable_timeout_s):
                raise HardwareError(f"drive {name!r} (node {node.id}) sends no feedback")
            node.rpdo[1]["Target position"].raw = node.tpdo[1]["Position actual value"].raw
            try:
                node.state = "OPERATION ENABLED"
            except RuntimeError as e:  # canopen's state-change timeout
                raise HardwareError(f"drive {name!r} (node {node.id}) did not reach OPERATION ENABLED: {e}") from e
        net.sync.stop()
        t0 = time.perf_counter()
        with watch.lock:  # a drive that has not beaten yet gets the timeout from now
            for d in drives:
                watch.heartbeat.setdefault(d.node_id, t0)
        n = len(pre.times)
        while k < n:
            now = _wait_for_cycle(t0, k, period)
            if now is None:  # late: drop this cycle rather than send it late
                k += 1
                continue
            reason, detail = _check(watch, cfg, drives, nodes, commanded, measured, stop, now, timeout, hb_timeout, bus)
            if reason:
                break
            starts.append(now)
            for d in drives:
                c = int(counts[d.name][k])
                node = nodes[d.name]
                node.rpdo[1]["Controlword"].raw = p402.controlword(p402.Command.ENABLE_OPERATION)
                node.rpdo[1]["Target position"].raw = c
                node.rpdo[1].transmit()
                sent_counts[d.name].append(c)
                commanded[d.name].append(pre.setpoints[d.name][k])
                with watch.lock:
                    fb = watch.feedback.get(d.node_id)
                measured[d.name].append(d.from_counts(fb[2]) if fb else math.nan)
            net.sync.transmit()
            k += 1
        else:
            reason = "completed"
        if reason == "completed" and cfg.loop.on_end == "hold":
            _hold(net, nodes, drives, counts, period, 0.5)
    finally:
        stopped_at = time.perf_counter()
        ended = stopped_at - t_start
        disabled = _controlled_stop(net, nodes, period, quick=reason not in ("completed",))
        net.sync.stop()
        net.disconnect()  # its notifier stops (and closes) the bus log it was given
        if own_bus:
            bus.shutdown()
    summary = _summary(reason or "completed", detail, ended, k, starts, period, commanded, measured, disabled, hw)
    summary["stopped_at_perf_counter_s"] = stopped_at  # when the loop stopped sending setpoints
    _write_feedback(out_dir, hw, starts, commanded, measured)
    atomic.write_text(out_dir / HIL_JSON, json.dumps(summary, indent=2, default=float) + "\n")
    return ReplayResult(summary["reason"], ended, k, summary)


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


def _check(watch, cfg, drives, nodes, commanded, measured, stop, now, timeout, hb_timeout, bus) -> tuple[str, str]:  # type: ignore[no-untyped-def]
    """The watchdog: the first reason to stop, or ("", "")."""
    import can

    if stop.is_set():
        return "interrupted", "stop requested (Ctrl-C)"
    with watch.lock:
        if watch.emcy:
            nid, code, _ = watch.emcy[0]
            return "emcy", f"EMCY 0x{code:04X} from node {nid}"
        for d in drives:
            hb = watch.heartbeat.get(d.node_id)
            if hb is None or now - hb > hb_timeout:
                return "heartbeat", f"no heartbeat from {d.name!r} (node {d.node_id}) for {hb_timeout:.3f} s"
            fb = watch.feedback.get(d.node_id)
            if fb is None or now - fb[0] > timeout + 1.0 / cfg.loop.rate_hz:
                return "feedback_timeout", f"no feedback from {d.name!r} (node {d.node_id}) for {timeout:.3f} s"
            state = p402.state_from_statusword(fb[1])
            if state is not p402.State.OPERATION_ENABLED:
                return "fault", f"{d.name!r} (node {d.node_id}) is in {state.value}"
            if commanded[d.name]:
                err = abs(d.from_counts(fb[2]) - commanded[d.name][-1])
                if err > cfg.loop.following_error_max:
                    return "following_error", f"{d.name!r} is {err:.4g} from its setpoint (limit {cfg.loop.following_error_max})"
    state = getattr(bus, "state", None)
    if state in (can.BusState.ERROR, getattr(can.BusState, "PASSIVE", None)):
        return "bus_error", f"bus state {state}"
    return "", ""


def _hold(net, nodes, drives, counts, period: float, seconds: float) -> None:  # type: ignore[no-untyped-def]
    for _ in range(int(seconds / period)):
        for d in drives:
            nodes[d.name].rpdo[1]["Target position"].raw = int(counts[d.name][-1])
            nodes[d.name].rpdo[1].transmit()
        net.sync.transmit()
        time.sleep(period)


def _controlled_stop(net, nodes, period: float, quick: bool) -> dict[str, str]:  # type: ignore[no-untyped-def]
    """Quick stop (after a fault), then disable every drive; report each drive's final state."""
    out = {}
    for cmd in ((p402.Command.QUICK_STOP,) if quick else ()) + (p402.Command.DISABLE_VOLTAGE,):
        for node in nodes.values():
            try:
                node.rpdo[1]["Controlword"].raw = p402.controlword(cmd)
                node.rpdo[1].transmit()
            except Exception:  # a dead bus: nothing more can be sent
                pass
        try:
            net.sync.transmit()
        except Exception:
            pass
        time.sleep(2 * period)
    for name, node in nodes.items():
        try:
            out[name] = p402.state_from_statusword(int(node.tpdo[1]["Statusword"].raw)).value
        except Exception as e:
            out[name] = f"unknown ({e})"
    return out


def _summary(reason, detail, ended, cycles, starts, period, commanded, measured, disabled, hw) -> dict:  # type: ignore[no-untyped-def]
    track = tracking({k: np.array(v) for k, v in commanded.items()}, {k: np.array(v) for k, v in measured.items()})
    return {
        "reason": reason,
        "detail": detail,
        "ended_after_s": ended,
        "cycles_sent": len(starts),
        "cycles_planned": cycles,
        "cycle": cycle_stats(starts, period).as_dict(),
        "tracking": track,
        "final_states": disabled,
        "all_disabled": all(s != p402.State.OPERATION_ENABLED.value for s in disabled.values()),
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

