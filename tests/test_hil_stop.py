"""HIL stop: a stop request mid-move (and an end reached while moving) brakes through the limiter, then disables.

Real parts only: python-can's virtual bus, simulated CiA 402 drives (canopen LocalNodes) and a simulated
DBC device answering on it, the stop requested from a thread once the drive's own feedback on the bus shows
it moving at speed, and the bus log read back with python-can.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import uuid
from pathlib import Path
from typing import Callable, Iterator, Optional

import can
import numpy as np
import pytest

from handpipe.config.hardware import Hardware, load_hardware
from handpipe.hil.replay import replay
from handpipe.hil.safety import ActuatorLimits, limits_from_config, plan_stop, stop_ramp, stopping_distance, stopping_velocity
from handpipe.hil.simdrive import run_drives

ROOT = Path(__file__).resolve().parent.parent
HW = ROOT / "configs" / "hardware"
HANDS = ROOT / "configs" / "hands"
CW_ENABLE_OPERATION, CW_QUICK_STOP, CW_DISABLE_VOLTAGE = 0x0F, 0x02, 0x00
TAU = 0.02  # the simulated drives' first-order time constant [s]


@pytest.fixture(autouse=True)
def _shipped_configs_are_inside_the_config_root(monkeypatch):
    """Test rigs written to tmp_path name the shipped hands by absolute path: allow configs/ and handpipe/data/ (the shipped DBC) as config roots."""
    monkeypatch.setenv("HANDPIPE_CONFIG_ROOT", os.pathsep.join([str(ROOT / "configs"), str(ROOT / "handpipe" / "data")]))


# --------------------------------------------------------------------------- checks on what went on the bus
def _steps(counts: list[int], units_per_count: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity [unit/s] of every consecutive pair and acceleration [unit/s^2] of every triple of setpoints one cycle ``dt`` apart."""
    x = np.asarray(counts, dtype=float) * units_per_count
    v = np.diff(x) / dt
    return v, np.diff(v) / dt


def _assert_ramp_within_limits(counts: list[int], ramp_from: int, d, dt: float) -> tuple[float, float]:
    """Every pair and triple of ``counts`` (the drive at rest before the first) within ``d``'s limits; (max |v|, max |a|) of the ramp.

    The trajectory's setpoints are checked in SI by the pre-flight, so their rounding to counts may add one
    count per cycle to a speed and two per cycle squared to an acceleration (README: the count margin); the
    ramp is planned with that margin inside the limits, so from its first setpoint on (every pair and triple
    that ends in the ramp) the counts must obey the limits themselves.
    """
    q = d.units_per_count
    x = [counts[0]] + list(counts)  # at rest on the first setpoint before it
    v, a = _steps(x, q, dt)
    r = ramp_from + 1  # index of the ramp's first setpoint in x
    assert np.all(np.abs(v[: r - 1]) <= d.max_velocity * (1 + 1e-9) + q / dt), np.abs(v).max()
    assert np.all(np.abs(a[: r - 2]) <= d.max_acceleration * (1 + 1e-9) + 2 * q / dt**2), np.abs(a).max()
    v_ramp, a_ramp = np.abs(v[r - 1:]), np.abs(a[r - 2:])  # the pairs and triples that end in a ramp setpoint
    assert v_ramp.max() <= d.max_velocity * (1 + 1e-9), (v_ramp.max(), d.max_velocity)
    assert a_ramp.max() <= d.max_acceleration * (1 + 1e-9), (a_ramp.max(), d.max_acceleration)
    return float(v_ramp.max()), float(a_ramp.max())


class _StopWhenMoving(threading.Thread):
    """Sets ``stop`` once ``speed(frame)`` [unit/s] of frames seen on its own bus endpoint reaches ``at_least``
    twice running (the drive's feedback at speed, not a guess of when it is); gives up after ``timeout`` s."""

    def __init__(self, watch: can.BusABC, stop: threading.Event, speed: Callable[[can.Message], Optional[float]],
                 at_least: float, timeout: float = 30.0):
        super().__init__(daemon=True)
        self.watch, self.stop, self.speed, self.at_least = watch, stop, speed, at_least
        self.deadline = time.perf_counter() + timeout
        self.seen: Optional[float] = None  # the speed that triggered the stop [unit/s]

    def run(self) -> None:
        running = 0
        while time.perf_counter() < self.deadline and not self.stop.is_set():
            m = self.watch.recv(0.05)
            s = self.speed(m) if m is not None and not m.is_error_frame else None
            if s is None:
                continue
            running = running + 1 if abs(s) >= self.at_least else 0
            if running >= 2:
                self.seen = s
                self.stop.set()


# --------------------------------------------------------------------------- CiA 402
def _gripper(folder: Path) -> Hardware:
    """The shipped gripper rig, slower (40 mm/s, 0.2 m/s^2) so a stop from full speed takes ~20 cycles, and a
    10 mm following-error limit so that a busy host's feedback delay cannot end a move at full speed."""
    text = (HW / "sim_gripper.yaml").read_text().replace("hand: ../hands/", f"hand: {HANDS}/")
    for old, new in [("following_error_max: 0.002", "following_error_max: 0.01"),
                     ("max_velocity: 0.06 ", "max_velocity: 0.04 "), ("max_acceleration: 1.2 ", "max_acceleration: 0.2 ")]:
        assert old in text, old
        text = text.replace(old, new)
    path = folder / f"rig-{uuid.uuid4().hex[:6]}.yaml"
    path.write_text(text)
    return load_hardware(path)


@contextlib.contextmanager
def _drives(hw: Hardware) -> Iterator[tuple[str, can.BusABC, object]]:
    """Simulated CiA 402 drives for ``hw`` on a fresh virtual channel; (channel, the replay's bus, the drive host)."""
    channel = f"stop-{uuid.uuid4().hex}"
    drive_bus = can.Bus(interface="virtual", channel=channel)
    host = run_drives(drive_bus, [d.node_id for d in hw.config.actuators], time_constant_s=TAU,
                      heartbeat_ms=hw.config.loop.heartbeat_ms, following_error_window=1_000_000,
                      max_speed_counts_s=100_000_000)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        yield channel, bus, host
    finally:
        bus.shutdown()
        host.close()
        drive_bus.shutdown()


def _rpdo1(path: Path, node_id: int) -> list[tuple[int, int]]:
    """(controlword, target position [counts]) of every RPDO 1 to ``node_id`` in a bus log, in order."""
    return [(m.data[0] | m.data[1] << 8, int.from_bytes(m.data[2:6], "little", signed=True))
            for m in can.BLFReader(str(path)) if m.arbitration_id == 0x200 + node_id and not m.is_error_frame and len(m.data) == 6]


def _tpdo_speed(node_id: int, units_per_count: float, dt: float) -> Callable[[can.Message], Optional[float]]:
    """Speed [unit/s] from consecutive TPDO 1 positions of ``node_id`` (one per SYNC, ``dt`` [s] apart on the drive's clock)."""
    last: list[int] = []

    def speed(m: can.Message) -> Optional[float]:
        if m.arbitration_id != 0x180 + node_id or len(m.data) < 6:
            return None
        x = int.from_bytes(m.data[2:6], "little", signed=True)
        v = (x - last[-1]) * units_per_count / dt if last else None
        last[:] = [x]
        return v

    return speed


def test_a_stop_request_mid_move_ramps_the_cia402_drive_to_rest_within_the_limits_then_disables(tmp_path):
    from handpipe.trajectory import read_parquet

    hw = _gripper(tmp_path)
    d = hw.config.actuators[0]
    dt = 1.0 / hw.config.loop.rate_hz
    # A 30 mm pull clamped to 40 mm/s and 0.2 m/s^2: ~0.55 s at full speed, so a stop lands mid-move.
    t = np.array([0.0, 0.02, 2.5])
    targets = {"close": np.array([0.0, 0.030, 0.030])}
    stop = threading.Event()
    with _drives(hw) as (channel, bus, host):
        watch = can.Bus(interface="virtual", channel=channel)
        trigger = _StopWhenMoving(watch, stop, _tpdo_speed(d.node_id, d.units_per_count, dt), 0.9 * d.max_velocity)
        trigger.start()
        try:
            res = replay(hw, t, targets, tmp_path, bus=bus, mode="clamp", stop=stop)
        finally:
            trigger.join(5)
            watch.shutdown()
        state, final_counts = host[d.node_id].state.value, host[d.node_id].position
    s = res.summary
    assert trigger.seen is not None, "the drive never reached speed"
    assert res.reason == "interrupted" and s["stop"]["kind"] == "ramp", s
    assert state == "SWITCH ON DISABLED" and s["all_disabled"] and s["final_states"] == {"close": "SWITCH ON DISABLED"}
    ramp = s["stop"]["ramp"]
    v0 = ramp["velocities"]["close"]
    assert v0 >= 0.5 * d.max_velocity and ramp["from"] == "interrupted" and ramp["sent"] == ramp["cycles"], ramp
    # The shortest stop: no faster than the acceleration limit allows, no crawl (the count margin, the hold cycle).
    assert v0 / d.max_acceleration <= ramp["cycles"] * dt <= v0 / (d.max_acceleration - 2 * d.units_per_count / dt**2) + 3 * dt

    frames = _rpdo1(tmp_path / "bus.blf", d.node_id)
    cws = [cw for cw, _ in frames]
    assert CW_QUICK_STOP not in cws and cws[-1] == CW_DISABLE_VOLTAGE, cws[-5:]  # braked by the host, not the drive
    disable = cws.index(CW_DISABLE_VOLTAGE, cws.index(CW_ENABLE_OPERATION))
    cyclic = [c for cw, c in frames[:disable] if cw == CW_ENABLE_OPERATION][-s["cycles_sent"]:]
    assert len(cyclic) == s["cycles_sent"] == ramp["at_sample"] + ramp["cycles"]
    v_max, a_max = _assert_ramp_within_limits(cyclic, ramp["at_sample"], d, dt)
    assert cyclic[-1] == cyclic[-2] and frames[disable][1] == cyclic[-1]  # at rest before the disable, which holds it there
    assert cyclic[-1] < 30_000  # stopped short of the trajectory's end
    # The ramp is in the commanded stream: feedback.parquet's u_ref and hil.json's tracking, cycle by cycle.
    fb = read_parquet(tmp_path / "feedback.parquet")
    u_ref = fb.matrix("u_ref", ["close"])[:, 0]
    assert [d.to_counts(u) for u in u_ref] == cyclic and s["tracking"]["close"]["samples"] == len(cyclic)
    # The drive followed it to rest: a first-order drive braking at a lags tau^2 a behind when the setpoint stops
    # (e = tau v + tau^2 a); the hold cycle only shrinks that (the simulated drive steps once per SYNC, not by the clock).
    assert abs(final_counts - cyclic[-1]) * d.units_per_count <= TAU**2 * d.max_acceleration + 2 * d.units_per_count
    print(f"\nCiA 402 stop: from {v0:.4f} m/s, {ramp['cycles']} cycles, max |v| {v_max:.4f} (limit {d.max_velocity}), "
          f"max |a| {a_max:.4f} (limit {d.max_acceleration}), drive {final_counts - cyclic[-1]} counts from the rest target")


def test_a_run_that_ends_while_moving_is_ramped_to_rest_not_left_to_the_drive(tmp_path):
    """Setpoints that end at full speed (never from the pre-flight; handed straight to the loop here): ramped, then disabled."""
    from handpipe.hil.loop_cia402 import _run
    from handpipe.hil.safety import Preflight

    hw = _gripper(tmp_path)
    d = hw.config.actuators[0]
    dt = 1.0 / hw.config.loop.rate_hz
    lim = limits_from_config(hw.config)["close"]
    # From rest, up to full speed at the limits, and the setpoints end there: 0.02 m/s^2 short of 0.2 per cycle.
    v = np.minimum(np.arange(1, 41) * 0.18 * dt, 0.035)
    x = np.concatenate([[0.0], np.cumsum(v) * dt])
    assert x[-1] < lim.max - stopping_distance(v[-1], lim.max_acceleration, dt) - 1e-3
    x.setflags(write=False)
    pre = Preflight(True, "refuse", 100.0, np.arange(len(x)) * dt, {"close": x}, ())
    with _drives(hw) as (_channel, bus, host):
        res = _run(hw, pre, tmp_path, bus, tmp_path / "bus.blf", threading.Event(), 2.0)
        state = host[d.node_id].state.value
    s = res.summary
    assert res.reason == "completed" and "ended while moving" in s["detail"] and s["stop"]["kind"] == "ramp", s
    assert s["stop"]["ramp"]["from"] == "completed" and s["stop"]["ramp"]["at_sample"] == len(x)
    assert state == "SWITCH ON DISABLED" and s["all_disabled"]
    frames = _rpdo1(tmp_path / "bus.blf", d.node_id)
    assert CW_QUICK_STOP not in [cw for cw, _ in frames] and frames[-1][0] == CW_DISABLE_VOLTAGE
    cyclic = [c for cw, c in frames if cw == CW_ENABLE_OPERATION][-s["cycles_sent"]:]
    _assert_ramp_within_limits(cyclic, len(x), d, dt)
    assert cyclic[-1] == cyclic[-2] == frames[-1][1]


# --------------------------------------------------------------------------- DBC
def _dbc_hw(folder: Path) -> Hardware:
    """Two DBC joint drives (the shipped DBC), 1 rad/s and 5 rad/s^2: a stop from full speed takes ~20 cycles."""
    from handpipe.hil.protocols.dbc import SHIPPED_DBC

    drive = ("  - {{name: f2_j{n}, kind: joint, node_id: {n}, protocol: dbc, units_per_count: 1.0e-5, min: 0.0, max: 1.5,"
             " max_velocity: 1.0, max_acceleration: 5.0, setpoint_message: SETPOINT_{n}, setpoint_signal: position,"
             " feedback_message: FEEDBACK_{n}, feedback_signal: position}}")
    lines = [f"hand: {HANDS / 'paper_hand.yaml'}", f"dbc_file: {SHIPPED_DBC}", "bus: {interface: virtual, channel: dbc_stop}",
             "actuators:", drive.format(n=1), drive.format(n=2),
             "loop: {rate_hz: 100, feedback_timeout_s: 0.1, heartbeat_ms: 100, following_error_max: 0.2, on_end: disable}"]
    path = folder / f"dbc-{uuid.uuid4().hex[:6]}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return load_hardware(path)


def test_a_stop_request_mid_move_ramps_the_dbc_drives_to_rest_within_the_limits_then_disables(tmp_path):
    from handpipe.hil.replay import _dbc_protocol
    from handpipe.hil.simdbc import SimulatedDbcDevice

    hw = _dbc_hw(tmp_path)
    dt = 1.0 / hw.config.loop.rate_hz
    proto = _dbc_protocol(hw)
    t = np.array([0.0, 0.02, 2.5])  # clamped to 1 rad/s, 5 rad/s^2: ~1 s at full speed for f2_j1
    targets = {"f2_j1": np.array([0.0, 1.2, 1.2]), "f2_j2": np.array([0.0, 0.8, 0.8])}
    last: dict[str, tuple[float, float]] = {}

    def speed(m: can.Message) -> Optional[float]:  # f2_j1's fed back speed [rad/s], by the frames' own timestamps
        fb = proto.decode_feedback(m)
        if fb is None or fb.actuator != "f2_j1":
            return None
        x = hw.config.actuators[0].from_counts(int(round(fb.position)))
        v = (x - last["x"][1]) / (m.timestamp - last["x"][0]) if "x" in last and m.timestamp > last["x"][0] else None
        last["x"] = (m.timestamp, x)
        return v

    stop = threading.Event()
    channel = f"dbc-stop-{uuid.uuid4().hex}"
    device_bus = can.Bus(interface="virtual", channel=channel)
    device = SimulatedDbcDevice(device_bus, proto, time_constant_s=TAU, rate_hz=200)
    bus, watch = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    trigger = _StopWhenMoving(watch, stop, speed, 0.9 * hw.config.actuators[0].max_velocity)
    trigger.start()
    try:
        res = replay(hw, t, targets, tmp_path, bus=bus, mode="clamp", stop=stop)
        enabled = {a: ax.enabled for a, ax in device.axes.items()}
    finally:
        trigger.join(5)
        for b in (bus, watch):
            b.shutdown()
        device.close()
        device_bus.shutdown()
    s = res.summary
    assert trigger.seen is not None, "f2_j1 never reached speed"
    assert res.reason == "interrupted" and s["stop"]["kind"] == "ramp", s
    assert enabled == {"f2_j1": False, "f2_j2": False} and s["all_disabled"]
    ramp = s["stop"]["ramp"]
    assert ramp["velocities"]["f2_j1"] >= 0.5 and ramp["sent"] == ramp["cycles"] > 0, ramp
    frames = [sp for m in can.BLFReader(str(tmp_path / "bus.blf")) if not m.is_error_frame and (sp := proto.decode_setpoint(m)) is not None]
    for d in hw.config.actuators:
        mine = [(int(round(pos)), en) for name, pos, en, _counter in frames if name == d.name]
        n_on = next(i for i, (_, en) in enumerate(mine) if not en)
        assert all(en for _, en in mine[:n_on]) and not any(en for _, en in mine[n_on:]) and len(mine) - n_on == 2, mine[-4:]
        cyclic = [c for c, _ in mine[:n_on]]
        assert len(cyclic) == s["cycles_sent"] == ramp["at_sample"] + ramp["cycles"]
        v_max, a_max = _assert_ramp_within_limits(cyclic, ramp["at_sample"], d, dt)
        assert cyclic[-1] == cyclic[-2] and {c for c, _ in mine[n_on:]} == {cyclic[-1]}  # at rest, disabled there
        print(f"\nDBC stop {d.name}: from {ramp['velocities'][d.name]:.3f} rad/s, {ramp['cycles']} cycles, max |v| {v_max:.3f} "
              f"(limit {d.max_velocity}), max |a| {a_max:.3f} (limit {d.max_acceleration})")


# --------------------------------------------------------------------------- the ramp itself
def test_stop_ramps_are_the_shortest_stop_within_the_limits_in_counts():
    """From random moving states, rounded to counts as the loop sends them: within the limits, at rest at the end, minimum time."""
    rng = np.random.default_rng(3)
    lim = ActuatorLimits(0.0, 0.03, 0.04, 0.2, tolerance=1e-5, resolution=1e-6)
    dt, q = 0.01, 1e-6
    margin_a = 0.2 - 2 * q / dt**2  # the count margin the limiter's moves keep (0.18 m/s^2 here)
    edge = 0
    for i in range(300):
        v = rng.uniform(-0.04, 0.04)
        # A third anywhere with room to brake with the margin, a third just that room before the limit ahead,
        # a third braking towards it at the limit itself (as clamp mode's setpoints do): the least room a
        # state the limiter allows has.
        room = stopping_distance(v, lim.max_acceleration if i % 3 == 2 else margin_a, dt)
        x = float(rng.uniform(room, 0.03 - room)) if i % 3 == 0 else (room if v < 0 else 0.03 - room)
        r = stop_ramp(x, v, lim, dt)
        if abs(v) <= lim.max_acceleration * dt:  # it may hold where it is
            assert len(r) == 0
            continue
        counts = np.rint(np.concatenate([[x - v * dt, x], r]) / q)
        vv, aa = _steps(list(counts), q, dt)
        tight = not (lim.min <= x + np.sign(v) * stopping_distance(v, margin_a, dt) <= lim.max)
        edge += tight
        slack_v, slack_a = (q / dt, 2 * q / dt**2) if tight else (0.0, 0.0)  # no room for the margin: the trajectory's rounding
        assert np.abs(vv[1:]).max() <= lim.max_velocity + slack_v and np.abs(aa).max() <= lim.max_acceleration * (1 + 1e-9) + slack_a
        assert lim.min <= r.min() and r.max() <= lim.max
        assert r[-1] == r[-2] and np.all(np.sign(np.diff(np.concatenate([[x], r]))) * np.sign(v) >= 0)  # never back
        assert abs(v) / lim.max_acceleration <= len(r) * dt <= abs(v) / margin_a + 2 * dt
    assert edge >= 20  # the edge case was exercised
    # stopping_distance is the inverse of stopping_velocity: from there the limiter brakes at the limit.
    for v in (0.5, 1.0, 2.95, 3.0):
        assert stopping_velocity(stopping_distance(v, 30.0, dt), 30.0, dt) == pytest.approx(v - 0.3, abs=1e-12)
    # Drives stop together: the one at rest first holds its rest position.
    both = plan_stop({"a": (0.01, 0.04), "b": (0.02, 0.0)}, {"a": lim, "b": lim}, 100.0)
    assert len(both["a"]) == len(both["b"]) > 0 and set(both["b"]) == {0.02}
    assert all(len(r) == 0 for r in plan_stop({"a": (0.01, 0.001)}, {"a": lim}, 100.0).values())


class _CtrlCTwice(threading.Thread):
    """Plays a user at the terminal: Ctrl-C (SIGINT to this process) once the drive's feedback shows it moving
    at ``at_least`` [unit/s], then again once ``frames_between`` more RPDOs of the stop ramp went out."""

    def __init__(self, watch: can.BusABC, speed: Callable[[can.Message], Optional[float]], at_least: float,
                 node_id: int, frames_between: int = 5, timeout: float = 30.0):
        super().__init__(daemon=True)
        self.watch, self.speed, self.at_least, self.node_id, self.between = watch, speed, at_least, node_id, frames_between
        self.deadline = time.perf_counter() + timeout
        self.sent = 0

    def run(self) -> None:
        import signal

        running, after = 0, 0
        while time.perf_counter() < self.deadline and self.sent < 2:
            m = self.watch.recv(0.05)
            if m is None or m.is_error_frame:
                continue
            if self.sent == 0:
                s = self.speed(m)
                running = running + 1 if s is not None and abs(s) >= self.at_least else 0 if s is not None else running
                if running >= 2:
                    os.kill(os.getpid(), signal.SIGINT)
                    self.sent = 1
            elif m.arbitration_id == 0x200 + self.node_id:
                after += 1
                if after >= self.between:
                    os.kill(os.getpid(), signal.SIGINT)
                    self.sent = 2


def test_a_second_ctrl_c_during_the_stop_ramp_is_the_drives_quick_stop(tmp_path, capsys):
    """handpipe hil: the first Ctrl-C starts the host's stop ramp, a second one while it runs hands the stop to the
    drive (quick stop, then disable); exit 130, hil.json says interrupted with a quick stop, no traceback."""
    from handpipe.cli import main
    from handpipe.trajectory import build_trajectory, write_csv

    channel = f"ctrlc-{uuid.uuid4().hex[:8]}"
    text = (HW / "sim_gripper.yaml").read_text().replace("hand: ../hands/", f"hand: {HANDS}/")
    # A gentle acceleration limit: the ramp from ~15 mm/s lasts ~0.7 s, time for a second Ctrl-C within it.
    for old, new in [("channel: handpipe_sim", f"channel: {channel}"), ("following_error_max: 0.002", "following_error_max: 0.01"),
                     ("max_acceleration: 1.2 ", "max_acceleration: 0.02 ")]:
        assert old in text, old
        text = text.replace(old, new)
    (tmp_path / "rig.yaml").write_text(text)
    hw = load_hardware(tmp_path / "rig.yaml")
    d = hw.config.actuators[0]
    write_csv(build_trajectory(np.array([0.0, 0.02, 6.0]), {"u": {"close": np.array([0.0, 0.030, 0.030])}}, {}),
              tmp_path / "pull.csv")
    watch = can.Bus(interface="virtual", channel=channel)
    user = _CtrlCTwice(watch, _tpdo_speed(d.node_id, d.units_per_count, 1.0 / hw.config.loop.rate_hz), 0.012, d.node_id)
    user.start()
    try:
        code = main(["hil", str(tmp_path / "rig.yaml"), str(tmp_path / "pull.csv"), "-o", str(tmp_path / "out"), "--clamp"])
    finally:
        user.join(5)
        watch.shutdown()
    err = capsys.readouterr().err
    assert user.sent == 2, "the drive never reached speed, or the ramp ended before the second Ctrl-C"
    assert code == 130 and "Traceback" not in err and "Ctrl-C again: quick stop" in err, err
    s = __import__("json").loads((tmp_path / "out" / "hil.json").read_text())
    assert s["reason"] == "interrupted" and s["stop"]["kind"] == "quick_stop" and s["all_disabled"], s["stop"]
    cws = [cw for cw, _ in _rpdo1(tmp_path / "out" / "bus.blf", d.node_id)]
    assert CW_QUICK_STOP in cws and cws[-1] == CW_DISABLE_VOLTAGE
