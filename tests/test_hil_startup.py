"""HIL start-up: no jump on the bus from any starting state; counts, duration and rate within bounds.

Real parts only: python-can's virtual bus, simulated CiA 402 drives (canopen
LocalNodes) answering on it, the bus log read back with python-can.
"""

from __future__ import annotations

import contextlib
import json
import os
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from handpipe.config.hardware import load_hardware
from handpipe.errors import ConfigError, HardwareError
from handpipe.hil.replay import replay
from handpipe.hil.safety import ActuatorLimits, move_time, move_to, plan_start
from handpipe.hil.simdrive import run_drives

ROOT = Path(__file__).resolve().parent.parent
HW = ROOT / "configs" / "hardware"
HANDS = ROOT / "configs" / "hands"


@pytest.fixture(autouse=True)
def _shipped_configs_are_inside_the_config_root(monkeypatch):
    """Test rigs written to tmp_path name the shipped hands by absolute path: allow configs/ and handpipe/data/ (the shipped DBC) as config roots."""
    monkeypatch.setenv("HANDPIPE_CONFIG_ROOT", os.pathsep.join([str(ROOT / "configs"), str(ROOT / "handpipe" / "data")]))


def _gripper(folder: Path, **replace: str) -> "object":
    """The shipped gripper rig (hand path made absolute), with ``old=new`` text replacements; a 10 mm
    following-error limit so that a busy host's feedback delay cannot stop a move at full speed."""
    text = (HW / "sim_gripper.yaml").read_text().replace("hand: ../hands/", f"hand: {HANDS}/")
    text = text.replace("following_error_max: 0.002", "following_error_max: 0.01")
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    path = folder / f"rig-{uuid.uuid4().hex[:6]}.yaml"
    path.write_text(text)
    return path


@contextlib.contextmanager
def _rig(hw, initial_position: int = 0):
    """One simulated CiA 402 drive per node of ``hw`` resting at ``initial_position`` [counts], on a fresh
    channel; yields (a function that opens a new bus for one replay: a replay's canopen network shuts its
    bus down, the drive host)."""
    channel = f"start-{uuid.uuid4().hex}"
    drive_bus = can.Bus(interface="virtual", channel=channel)
    host = run_drives(drive_bus, [d.node_id for d in hw.config.actuators], time_constant_s=0.02,
                      heartbeat_ms=hw.config.loop.heartbeat_ms, following_error_window=1_000_000,
                      max_speed_counts_s=100_000_000, initial_position=initial_position)
    buses: list = []

    def bus() -> can.BusABC:
        buses.append(can.Bus(interface="virtual", channel=channel))
        return buses[-1]

    try:
        yield bus, host
    finally:
        for b in buses:
            b.shutdown()
        host.close()
        drive_bus.shutdown()


def _targets(path: Path, node_id: int) -> np.ndarray:
    """Every RPDO 1 target position [counts] sent to ``node_id``, in log order (read back with python-can)."""
    return np.array([int.from_bytes(m.data[2:6], "little", signed=True) for m in can.BLFReader(str(path))
                     if m.arbitration_id == 0x200 + node_id and not m.is_error_frame and len(m.data) == 6])


def _max_v_a(counts: np.ndarray, units_per_count: float, dt: float) -> tuple[float, float]:
    """Largest |v| [unit/s] and |a| [unit/s^2] of consecutive setpoints one cycle apart (from rest before the first)."""
    x = np.concatenate([[counts[0]], counts, [counts[-1]]]).astype(float) * units_per_count
    v = np.diff(x) / dt
    return float(np.abs(v).max()), float(np.abs(np.diff(v) / dt).max())


def _held(value: float, seconds: float = 2.0) -> tuple[np.ndarray, dict]:
    t = np.linspace(0.0, seconds, int(seconds * 100) + 1)
    return t, {"close": np.full(len(t), value)}


def test_a_trajectory_20_mm_away_is_refused_then_reached_within_the_limits(tmp_path):
    hw = load_hardware(_gripper(tmp_path))
    d = hw.config.actuators[0]
    t, targets = _held(0.020)
    with _rig(hw) as (bus, host):
        with pytest.raises(HardwareError, match="not where the trajectory starts"):
            replay(hw, t, targets, tmp_path / "refused", bus=bus())
        info = json.loads((tmp_path / "refused" / "hil.json").read_text())
        assert info["reason"] == "start_mismatch" and info["all_disabled"]
        start = info["start"]["drives"]["close"]
        assert start["distance"] == pytest.approx(0.020) and start["actual"] == 0.0
        assert start["move_s"] == pytest.approx(0.020 / 0.06 + 0.06 / 1.2)  # trapezoid at 60 mm/s, 1.2 m/s^2
        # The drive was enabled where it sat and told nothing else: every target it got is 0 counts.
        assert set(_targets(tmp_path / "refused" / "bus.blf", d.node_id)) == {0}
        assert host[d.node_id].state.value == "SWITCH ON DISABLED" and host[d.node_id].position == 0

        res = replay(hw, t, targets, tmp_path / "moved", bus=bus(), move_to_start=True)
    assert res.reason == "completed", res.summary
    sent = _targets(tmp_path / "moved" / "bus.blf", d.node_id)
    assert sent[0] == 0 and sent[-1] == 20_000  # from where the drive sat to the first sample
    v, a = _max_v_a(sent, d.units_per_count, 1.0 / hw.config.loop.rate_hz)
    assert v <= d.max_velocity * (1 + 1e-9) and a <= d.max_acceleration * (1 + 1e-9), (v, a)
    assert v > 0.9 * d.max_velocity  # the move ran at the limits, not crawling
    assert res.summary["start"]["cycles_added"] >= int(0.38 * hw.config.loop.rate_hz)


def test_a_one_row_trajectory_is_moved_to_at_the_limits(tmp_path):
    hw = load_hardware(_gripper(tmp_path))
    d = hw.config.actuators[0]
    with _rig(hw) as (bus, _host):
        with pytest.raises(HardwareError, match="start"):
            replay(hw, np.array([0.0]), {"close": np.array([0.015])}, tmp_path / "a", bus=bus())
        res = replay(hw, np.array([0.0]), {"close": np.array([0.015])}, tmp_path / "b", bus=bus(), move_to_start=True)
    assert res.reason == "completed", res.summary
    sent = _targets(tmp_path / "b" / "bus.blf", d.node_id)
    v, a = _max_v_a(sent, d.units_per_count, 0.01)
    assert sent[-1] == 15_000 and v <= d.max_velocity * (1 + 1e-9) and a <= d.max_acceleration * (1 + 1e-9)


def test_a_start_within_the_tolerance_runs_and_is_rate_limited(tmp_path):
    hw = load_hardware(_gripper(tmp_path))
    d = hw.config.actuators[0]
    t, targets = _held(0.00008, 0.5)  # 80 counts away: inside the 0.1 mm default tolerance
    with _rig(hw) as (bus, _host):
        res = replay(hw, t, targets, tmp_path, bus=bus())
    assert res.reason == "completed"
    sent = _targets(tmp_path / "bus.blf", d.node_id)
    v, a = _max_v_a(sent, d.units_per_count, 0.01)
    # A jump of 80 counts in one cycle would be 0.8 m/s^2 twice over (on and off): the limiter spreads it.
    assert a <= d.max_acceleration * (1 + 1e-9) and sent[-1] == 80


def test_a_huge_zero_offset_is_refused_not_moved_2e9_counts(tmp_path):
    hw = load_hardware(_gripper(tmp_path, **{"zero_offset: 0": "zero_offset: 2100000000"}))
    d = hw.config.actuators[0]
    t, targets = _held(0.0, 0.5)
    with _rig(hw) as (bus, host):
        for move in (False, True):  # a drive outside its limits is never moved, asked or not
            with pytest.raises(HardwareError, match="OUTSIDE its limits"):
                replay(hw, t, targets, tmp_path / str(move), bus=bus(), move_to_start=move)
            info = json.loads((tmp_path / str(move) / "hil.json").read_text())
            assert info["reason"] == "start_mismatch" and not info["start"]["drives"]["close"]["inside_limits"]
            assert info["start"]["drives"]["close"]["actual"] == pytest.approx(-2100.0)  # m: 0 counts - 2.1e9
            assert set(_targets(tmp_path / str(move) / "bus.blf", d.node_id)) == {0}
        assert host[d.node_id].position == 0


def test_plan_start_moves_obey_the_limits_in_counts():
    """The prepended move, rounded to counts as the loop sends it, never breaks a limit (random starts)."""
    rng = np.random.default_rng(0)
    lim = ActuatorLimits(0.0, 0.03, 0.06, 1.2, tolerance=1e-5, resolution=1e-6)
    dt = 0.01
    for _ in range(50):
        a, b = rng.uniform(0, 0.03, 2)
        x = move_to(a, b, lim, dt)
        counts = np.rint(np.concatenate([[a], x]) / lim.resolution)
        v, acc = _max_v_a(counts, lim.resolution, dt)
        assert v <= lim.max_velocity and acc <= lim.max_acceleration and x[-1] == b
        assert len(x) * dt <= move_time(b - a, 0.06 - 1e-4, 1.2 - 0.02) + 3 * dt  # minimum time, within cycles
    plan = plan_start({"close": 0.0}, {"close": np.full(3, 0.02)}, {"close": lim}, 100.0, 1e-4, move=False)
    assert not plan.ok and plan.setpoints is None and plan.drives["close"]["distance"] == 0.02


# --------------------------------------------------------------------------- counts, duration, rate
@pytest.mark.parametrize("old,new,field", [
    ("units_per_count: 1.0e-6 ", "units_per_count: 1.0e-12 ", "actuators[0].units_per_count"),
    ("zero_offset: 0", "zero_offset: 3000000000", "actuators[0].zero_offset"),
    ("rate_hz: 100", "rate_hz: 0.001", "loop.rate_hz"),
    ("rate_hz: 100", "rate_hz: 5000", "loop.rate_hz"),
])
def test_counts_and_rate_out_of_range_are_refused_at_their_line(tmp_path, old, new, field):
    path = _gripper(tmp_path, **{old: new})
    with pytest.raises(ConfigError) as e:
        load_hardware(path)
    (issue,) = [i for i in e.value.issues if i.dotted_path == field]
    line = next(n for n, text in enumerate(path.read_text().splitlines(), 1) if new.strip() in text)
    assert issue.line == line and issue.file == path


def test_a_1e7_s_trajectory_is_refused_before_any_allocation(tmp_path):
    hw = load_hardware(_gripper(tmp_path))
    with pytest.raises(HardwareError, match="max_duration_s"):
        replay(hw, np.array([0.0, 1e7]), {"close": np.array([0.0, 0.01])}, tmp_path, dry_run=True)
    info = json.loads((tmp_path / "hil.json").read_text())
    assert info["reason"] == "bounds" and "1e+07 s" in info["detail"]
    assert not (tmp_path / "bus.blf").exists()


def test_dry_run_says_what_it_assumed_and_never_overflows(tmp_path):
    hw = load_hardware(_gripper(tmp_path, **{"zero_offset: 0": "zero_offset: 2147000000"}))
    t, targets = _held(0.030, 0.2)  # at max: 2147030000 counts, still an int32
    res = replay(hw, t, targets, tmp_path, dry_run=True)
    assert "first sample" in res.summary["start"]["assumed"]
    frames = [m for m in can.BLFReader(str(tmp_path / "bus.blf")) if m.arbitration_id == 0x201]
    assert {int.from_bytes(m.data[2:6], "little", signed=True) for m in frames} == {2_147_030_000}


# --------------------------------------------------------------------------- log names
@pytest.mark.parametrize("name", ["bus.exe", "../../../X.blf", "sub/bus.blf", ".blf", "bus"])
def test_a_log_name_that_is_not_a_plain_log_file_is_exit_2_before_anything_is_created(tmp_path, capsys, name):
    from handpipe.cli import main

    t, targets = _held(0.0, 0.1)
    from handpipe.trajectory import build_trajectory, write_csv

    write_csv(build_trajectory(t, {"u": targets}, {}), tmp_path / "t.csv")
    out = tmp_path / "deep" / "a" / "b" / "out"
    assert main(["hil", str(HW / "sim_gripper.yaml"), str(tmp_path / "t.csv"), "-o", str(out), "--log", name, "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "--log" in err and "Traceback" not in err and ".blf" in err
    assert not (tmp_path / "deep").exists() and not (tmp_path / "X.blf").exists()


# --------------------------------------------------------------------------- shipped configs together
EXPERIMENTS = sorted((ROOT / "configs" / "experiments").glob("*.yaml"))
HARDWARE = sorted(HW.glob("*.yaml"))


@pytest.fixture(scope="module")
def shipped_runs(tmp_path_factory):
    """(experiment, hardware config) for every shipped pair of the same hand, each experiment simulated once
    with its shipped settings (``handpipe run --stages build,simulate``); -> [(exp path, hw path, sim dir)]."""
    from handpipe.cli import main
    from handpipe.simulate.experiment import load_experiment

    out = tmp_path_factory.mktemp("shipped")
    hands = {hw: load_hardware(hw).hand.name for hw in HARDWARE}
    pairs = []
    for exp in EXPERIMENTS:
        spec = load_experiment(exp)
        mine = [hw for hw, hand in hands.items() if hand == spec.hand.name]
        if mine:
            assert main(["run", str(exp), "--stages", "build,simulate", "-o", str(out)]) == 0, exp
            pairs += [(exp, hw, out / spec.name / "default" / "sim") for hw in mine]
    # Every shipped hardware config has a shipped experiment to replay.
    assert {hw for _, hw, _ in pairs} == set(HARDWARE)
    return pairs


def test_every_shipped_experiment_passes_preflight_and_a_dry_run_on_its_hand_s_hardware(shipped_runs, tmp_path):
    from handpipe.hil.replay import targets_from_trajectory
    from handpipe.trajectory import read_parquet

    for exp, hw_path, sim in shipped_runs:
        hw = load_hardware(hw_path)
        times, targets = targets_from_trajectory(read_parquet(sim / "trajectory.parquet"), hw)
        out = tmp_path / f"{exp.stem}-{hw_path.stem}"
        res = replay(hw, times, targets, out, dry_run=True)  # refuse mode: nothing may break a limit
        assert res.reason == "dry_run" and res.cycles >= times[-1] * hw.config.loop.rate_hz, (exp, hw_path)
        for d in hw.config.actuators:  # every frame inside the drive's limits
            sent = _targets(out / "bus.blf", d.node_id)
            assert len(sent) == res.cycles
            assert d.min <= d.from_counts(int(sent.min())) and d.from_counts(int(sent.max())) <= d.max + d.units_per_count


def test_a_shipped_gripper_run_replays_on_the_virtual_bus_from_the_cli(shipped_runs, tmp_path, capsys):
    from handpipe.cli import main

    (sim,) = [sim for exp, hw, sim in shipped_runs if exp.stem == "tendon_sweep" and hw.name == "sim_gripper.yaml"]
    assert main(["hil", str(HW / "sim_gripper.yaml"), str(sim), "-o", str(tmp_path)]) == 0, capsys.readouterr().err
    info = json.loads((tmp_path / "hil.json").read_text())
    assert info["reason"] == "completed" and info["start"]["cycles_added"] == 0  # the simulated drive rests at 0
    sent = _targets(tmp_path / "bus.blf", 1)
    v, a = _max_v_a(sent, 1e-6, 0.01)
    assert v <= 0.06 * (1 + 1e-9) and a <= 1.2 * (1 + 1e-9), (v, a)


def test_the_config_s_realtime_priority_is_used_and_the_cli_says_what_the_system_granted(shipped_runs, tmp_path, capsys):
    """loop.realtime_priority in the hardware config runs the replay under SCHED_FIFO (root here; without the
    privilege hil.json and the CLI say it was refused and the run goes on), --realtime-priority overrides it,
    and a priority outside 1..99 is refused at its line before anything runs."""
    from handpipe.cli import main

    (sim,) = [sim for exp, hw, sim in shipped_runs if exp.stem == "tendon_sweep" and hw.name == "sim_gripper.yaml"]
    text = (HW / "sim_gripper.yaml").read_text().replace("../hands/", f"{ROOT / 'configs' / 'hands'}/")
    assert "\nloop:\n  rate_hz:" in text
    cfg = tmp_path / "rt.yaml"
    cfg.write_text(text.replace("\nloop:\n", "\nloop:\n  realtime_priority: 7\n", 1))
    assert main(["hil", str(cfg), str(sim), "-o", str(tmp_path / "a")]) == 0, capsys.readouterr().err
    got = json.loads((tmp_path / "a" / "hil.json").read_text())
    assert got["reason"] == "completed"
    root = os.geteuid() == 0
    assert got["realtime"] == {"policy": "SCHED_FIFO", "priority": 7} if root else "error" in got["realtime"], got["realtime"]
    out = capsys.readouterr().out
    assert ("scheduler: SCHED_FIFO priority 7" if root else "refused") in out, out
    assert main(["hil", str(cfg), str(sim), "-o", str(tmp_path / "b"), "--realtime-priority", "3"]) == 0
    assert json.loads((tmp_path / "b" / "hil.json").read_text())["realtime"]["priority"] == 3
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("\nloop:\n", "\nloop:\n  realtime_priority: 0\n", 1))
    issue = _issue_at(bad, "loop.realtime_priority")
    line = next(k for k, l in enumerate(bad.read_text().splitlines(), 1) if "realtime_priority" in l)
    assert issue.line == line and "greater than or equal to 1" in issue.message, (issue.line, issue.message)


# --------------------------------------------------------------------------- DBC drives
def _dbc_config(tmp_path: Path, dbc: Path, units_per_count: str = "1.0e-5", message: str = "SETPOINT_1") -> Path:
    lines = [
        f"hand: {HANDS / 'paper_hand.yaml'}",
        f"dbc_file: {dbc}",
        "bus: {interface: virtual, channel: dbc_start}",
        "actuators:",
        f"  - {{name: f2_j1, kind: joint, node_id: 1, protocol: dbc, units_per_count: {units_per_count}, min: 0.0, max: 1.5,"
        f" max_velocity: 3.0, max_acceleration: 30.0, setpoint_message: {message}, setpoint_signal: position,"
        " feedback_message: FEEDBACK_1, feedback_signal: position}",
        "loop: {rate_hz: 100, feedback_timeout_s: 0.1, heartbeat_ms: 100, following_error_max: 0.3, on_end: disable}",
    ]
    path = tmp_path / f"dbc-{uuid.uuid4().hex[:6]}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _issue_at(path: Path, field: str) -> "object":
    with pytest.raises(ConfigError) as e:
        load_hardware(path)
    (issue,) = [i for i in e.value.issues if i.dotted_path == field]
    return issue


def test_a_dbc_file_that_is_not_a_dbc_is_refused_at_its_line_without_quoting_it(tmp_path):
    bad = tmp_path / "not.dbc"
    bad.write_text("root:x:0:0:SECRET_TOKEN=abc\n")
    path = _dbc_config(tmp_path, bad)
    issue = _issue_at(path, "dbc_file")
    assert issue.line == 2 and "at line 1, column" in issue.message and "SECRET" not in issue.message and "x:0:0" not in issue.message


def test_dbc_names_and_count_ranges_are_checked_at_load(tmp_path):
    from handpipe.hil.protocols.dbc import SHIPPED_DBC

    issue = _issue_at(_dbc_config(tmp_path, SHIPPED_DBC, message="NOPE"), "actuators[0].setpoint_message")
    assert "SETPOINT_1" in issue.message and issue.line == 5
    # The shipped DBC's position signal is an int32: 1.5 rad at 1e-12 rad per count does not fit.
    issue = _issue_at(_dbc_config(tmp_path, SHIPPED_DBC, units_per_count="1.0e-12"), "actuators[0].units_per_count")
    assert "2147483647" in issue.message
    assert load_hardware(_dbc_config(tmp_path, SHIPPED_DBC)).count_ranges == {"f2_j1": (-(2**31), 2**31 - 1)}


def test_a_dbc_drive_away_from_the_start_is_refused_then_moved_within_the_limits(tmp_path):
    from handpipe.hil.protocols.dbc import SHIPPED_DBC
    from handpipe.hil.replay import _dbc_protocol
    from handpipe.hil.simdbc import SimulatedDbcDevice

    hw = load_hardware(_dbc_config(tmp_path, SHIPPED_DBC))
    proto = _dbc_protocol(hw)
    t = np.linspace(0, 0.5, 51)
    targets = {"f2_j1": np.full(len(t), 0.5)}  # 0.5 rad from where the device sits (0)
    channel = f"dbc-{uuid.uuid4().hex}"
    dev_bus = can.Bus(interface="virtual", channel=channel)
    dev = SimulatedDbcDevice(dev_bus, proto, limits={"f2_j1": (0, 150_000)})
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(2)]
    try:
        with pytest.raises(HardwareError, match="not where the trajectory starts"):
            replay(hw, t, targets, tmp_path / "a", bus=buses[0])
        assert json.loads((tmp_path / "a" / "hil.json").read_text())["reason"] == "start_mismatch"
        assert all(not proto.decode_setpoint(m)[2] for m in can.BLFReader(str(tmp_path / "a" / "bus.blf"))
                   if proto.decode_setpoint(m) is not None)  # no enabled setpoint ever went out
        res = replay(hw, t, targets, tmp_path / "b", bus=buses[1], move_to_start=True)
    finally:
        for b in buses:
            b.shutdown()
        dev.close()
        dev_bus.shutdown()
    assert res.reason == "completed", res.summary
    sent = np.array([sp[1] for m in can.BLFReader(str(tmp_path / "b" / "bus.blf"))
                     if (sp := proto.decode_setpoint(m)) is not None and sp[2]])
    v, a = _max_v_a(np.concatenate([[0], sent]), 1e-5, 0.01)  # from where the device sat: no enable frame before
    assert sent[-1] == 50_000 and v <= 3.0 * (1 + 1e-9) and a <= 30.0 * (1 + 1e-9), (v, a)
