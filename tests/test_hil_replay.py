"""Replays on simulated CiA 402 drives (canopen LocalNodes) over a real python-can virtual bus."""

from __future__ import annotations

import json
import threading
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from handpipe.config.hardware import load_hardware
from handpipe.errors import HardwareError
from handpipe.hil.replay import replay, targets_from_trajectory
from handpipe.hil.simdrive import run_drives

ROOT = Path(__file__).resolve().parent.parent
HW = ROOT / "configs" / "hardware"
TAU = 0.02


@pytest.fixture()
def paper_rig():
    hw = load_hardware(HW / "sim_paper_hand.yaml")
    channel = f"hil-{uuid.uuid4().hex}"
    drive_bus = can.Bus(interface="virtual", channel=channel)
    host = run_drives(drive_bus, [d.node_id for d in hw.config.actuators], time_constant_s=TAU,
                      heartbeat_ms=hw.config.loop.heartbeat_ms, following_error_window=100_000,
                      max_speed_counts_s=100_000_000)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        yield hw, bus, host
    finally:
        bus.shutdown()
        host.close()
        drive_bus.shutdown()


def _ramp(hw, seconds=0.6, amp=0.1):
    t = np.linspace(0, seconds, int(seconds * 200) + 1)
    targets = {}
    for k, d in enumerate(hw.config.actuators):
        lo, hi = d.min, d.max
        mid = 0.5 * (lo + hi)
        targets[d.name] = mid + amp * (hi - lo) * np.sin(2 * np.pi * t / seconds + k) * np.minimum(1, t / 0.2)
    # Start where the drives are (0 counts) and ease in, so no acceleration limit is needed.
    for d in hw.config.actuators:
        targets[d.name] = np.clip(targets[d.name] * np.minimum(1, t / 0.3) ** 2, d.min, d.max)
    return t, targets


def test_replay_reaches_operation_enabled_tracks_and_disables(paper_rig, tmp_path):
    hw, bus, host = paper_rig
    t, targets = _ramp(hw)
    res = replay(hw, t, targets, tmp_path, bus=bus, mode="clamp")
    s = res.summary
    assert res.reason == "completed", s
    assert s["all_disabled"] and set(s["final_states"].values()) == {"SWITCH ON DISABLED"}
    assert all(host[d.node_id].state.value == "SWITCH ON DISABLED" for d in hw.config.actuators)
    # Tracking: a first-order drive lags a setpoint moving at v by about v * tau (plus one cycle of feedback delay).
    period = 1.0 / hw.config.loop.rate_hz
    for d in hw.config.actuators:
        v = np.abs(np.gradient(targets[d.name], t)).max()
        assert s["tracking"][d.name]["max"] <= v * (TAU + 3 * period) + 1e-4, (d.name, s["tracking"][d.name], v)
        assert s["tracking"][d.name]["samples"] >= 0.9 * len(np.arange(0, 0.6, period))
    # The bus log reads back with python-can and holds SYNC, every RPDO and TPDO.
    ids = [m.arbitration_id for m in can.BLFReader(str(tmp_path / "bus.blf"))]
    assert ids.count(0x80) >= s["cycles_sent"]
    for d in hw.config.actuators:
        assert ids.count(0x200 + d.node_id) >= s["cycles_sent"] and ids.count(0x180 + d.node_id) >= s["cycles_sent"] * 0.9
    assert json.loads((tmp_path / "hil.json").read_text())["reason"] == "completed"
    assert s["cycle"]["cycles"] == s["cycles_sent"]


def test_out_of_limit_trajectory_is_refused_before_any_frame(paper_rig, tmp_path):
    hw, bus, host = paper_rig
    t, targets = _ramp(hw)
    d0 = hw.config.actuators[0]
    targets[d0.name] = targets[d0.name] + (d0.max - d0.min)  # far beyond the limit
    with pytest.raises(HardwareError, match="nothing was sent"):
        replay(hw, t, targets, tmp_path, bus=bus)
    assert json.loads((tmp_path / "hil.json").read_text())["reason"] == "refused"
    assert not (tmp_path / "bus.blf").exists()
    # The drives heard nothing: no NMT start, still in PRE-OPERATIONAL.
    assert all(host[d.node_id].nmt_state == "PRE-OPERATIONAL" for d in hw.config.actuators)


@pytest.mark.parametrize("fault", ["emcy", "freeze", "heartbeat", "interrupt"])
def test_faults_end_in_a_controlled_stop(paper_rig, tmp_path, fault):
    hw, bus, host = paper_rig
    # Slow enough that a first-order drive's lag (speed x (tau + a feedback cycle)) stays well under the
    # config's 0.05 rad following-error limit: only the injected fault may stop the run.
    t, targets = _ramp(hw, seconds=1.5, amp=0.05)
    stop = threading.Event()
    node = hw.config.actuators[1].node_id

    def inject():
        if fault == "emcy":
            host[node].raise_emcy(0x3210)
        elif fault == "freeze":
            host[node].freeze()
        elif fault == "heartbeat":
            host[node].stop_heartbeat()
        else:
            stop.set()

    injected = {}

    def timed_inject():
        injected["t"] = __import__("time").perf_counter()
        inject()

    timer = threading.Timer(0.5, timed_inject)
    timer.start()
    try:
        res = replay(hw, t, targets, tmp_path, bus=bus, mode="clamp", stop=stop)
    finally:
        timer.cancel()
    expected = {"emcy": {"emcy", "fault"}, "freeze": {"following_error", "fault", "emcy"},
                "heartbeat": {"heartbeat"}, "interrupt": {"interrupted"}}[fault]
    assert res.reason in expected, res.summary
    # Ended soon after the fault, not at the trajectory's end: within two cycles of its detection
    # window (the heartbeat timeout for a lost heartbeat, none for an EMCY or a stop request).
    period = 1.0 / hw.config.loop.rate_hz
    window = {"heartbeat": max(hw.config.loop.feedback_timeout_s, 2.5 * hw.config.loop.heartbeat_ms / 1000),
              "emcy": 0.0, "interrupt": 0.0, "freeze": 0.8}[fault]
    reaction = res.summary["stopped_at_perf_counter_s"] - injected["t"]
    assert 0 <= reaction <= window + 2 * period + 0.1, (fault, reaction)  # + scheduling slack of a busy host
    assert all(host[d.node_id].state.value != "OPERATION ENABLED" for d in hw.config.actuators)
    assert json.loads((tmp_path / "hil.json").read_text())["reason"] == res.reason
    # No setpoint outside the limits ever went on the bus.
    for m in can.BLFReader(str(tmp_path / "bus.blf")):
        for d in hw.config.actuators:
            if m.arbitration_id == 0x200 + d.node_id and len(m.data) >= 6:
                value = d.from_counts(int.from_bytes(m.data[2:6], "little", signed=True))
                assert d.min - 1e-9 <= value <= d.max + 1e-9


def test_dry_run_writes_the_setpoint_frames_without_a_bus(tmp_path):
    hw = load_hardware(HW / "sim_paper_hand.yaml")
    t, targets = _ramp(hw)
    res = replay(hw, t, targets, tmp_path, mode="clamp", dry_run=True, log_name="dry.asc")
    frames = list(can.ASCReader(str(tmp_path / "dry.asc")))
    assert res.reason == "dry_run" and len(frames) == res.summary["frames"]
    rpdo = [m for m in frames if m.arbitration_id == 0x200 + hw.config.actuators[0].node_id]
    assert len(rpdo) == res.cycles


def test_replay_a_simulated_gripper_run(tmp_path):
    from handpipe.simulate.experiment import load_experiment
    from handpipe.simulate.stage import run_simulation

    hw = load_hardware(HW / "sim_gripper.yaml")
    traj = run_simulation(load_experiment(ROOT / "configs" / "experiments" / "tendon_sweep.yaml"), tmp_path / "sim").result.trajectory
    times, targets = targets_from_trajectory(traj, hw)
    channel = f"hil-{uuid.uuid4().hex}"
    drive_bus = can.Bus(interface="virtual", channel=channel)
    host = run_drives(drive_bus, [1], time_constant_s=TAU, heartbeat_ms=hw.config.loop.heartbeat_ms,
                      following_error_window=100_000, max_speed_counts_s=100_000_000)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        res = replay(hw, times[:201], {k: v[:201] for k, v in targets.items()}, tmp_path / "hil", bus=bus, mode="clamp")
    finally:
        bus.shutdown()
        host.close()
        drive_bus.shutdown()
    assert res.reason == "completed" and res.summary["all_disabled"]
    from handpipe.trajectory import read_parquet

    fb = read_parquet(tmp_path / "hil" / "feedback.parquet")
    assert fb.actuator_names() == ("close",)
    assert np.abs(fb.matrix("u") - fb.matrix("u_ref")).max() < 0.002  # 2 mm on a 25 mm pull over 2 s


def test_hil_command_on_the_shipped_simulated_gripper(tmp_path, capsys):
    from handpipe.cli import main
    from handpipe.trajectory import build_trajectory, read_parquet, write_csv

    t = np.linspace(0, 1.0, 101)  # a minimum-jerk 20 mm pull in 0.8 s: 47 mm/s, 0.18 m/s^2 at most
    s = np.minimum(1, t / 0.8)
    write_csv(build_trajectory(t, {"u": {"close": 0.02 * s**3 * (10 - 15 * s + 6 * s**2)}}, {}), tmp_path / "pull.csv")
    assert main(["hil", str(HW / "sim_gripper.yaml"), str(tmp_path / "pull.csv"), "-o", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "hil completed" in out and "SWITCH ON DISABLED" in out
    fb = read_parquet(tmp_path / "out" / "feedback.parquet")
    assert fb.matrix("u_ref")[-1, 0] == pytest.approx(0.02, abs=1e-6)
    # Too fast for the drive's limits: refused, exit 1 for a stage that would not run, nothing on the bus.
    write_csv(build_trajectory(t, {"u": {"close": 0.02 * (t > 0.1)}}, {}), tmp_path / "step.csv")
    assert main(["hil", str(HW / "sim_gripper.yaml"), str(tmp_path / "step.csv"), "-o", str(tmp_path / "out2")]) == 1
    assert "nothing was sent" in capsys.readouterr().err
    assert not (tmp_path / "out2" / "bus.blf").exists()


def _netns_available() -> bool:
    import shutil
    import subprocess

    if not shutil.which("unshare") or not shutil.which("ip"):
        return False
    return subprocess.run(["unshare", "--net", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _netns_available(), reason="needs unshare --net and iproute2 (network namespaces) on this machine")
def test_replay_across_processes_over_udp_multicast(tmp_path):
    """Drives in one process (handpipe hil-sim), the replay in another, over udp_multicast inside a
    private network namespace (never the host's network)."""
    import subprocess
    import sys

    from handpipe.trajectory import build_trajectory, write_csv

    text = (HW / "sim_gripper.yaml").read_text()
    text = text.replace("hand: ../hands/gripper3.yaml", f"hand: {ROOT / 'configs' / 'hands' / 'gripper3.yaml'}")
    text = text.replace("interface: virtual", "interface: udp_multicast").replace("channel: handpipe_sim", "channel: 239.74.163.2")
    (tmp_path / "udp.yaml").write_text(text)
    t = np.linspace(0, 1.0, 101)
    s = np.minimum(1, t / 0.8)
    write_csv(build_trajectory(t, {"u": {"close": 0.02 * s**3 * (10 - 15 * s + 6 * s**2)}}, {}), tmp_path / "pull.csv")
    py = sys.executable
    script = f"""
set -e
ip link set lo up multicast on
ip route add 224.0.0.0/4 dev lo
{py} -m handpipe hil-sim {tmp_path / 'udp.yaml'} > {tmp_path / 'sim.log'} 2>&1 &
SIM=$!
for i in $(seq 1 100); do grep -q "simulated drives" {tmp_path / 'sim.log'} && break; sleep 0.2; done
sleep 0.3
set +e
timeout 40 {py} -m handpipe hil {tmp_path / 'udp.yaml'} {tmp_path / 'pull.csv'} -o {tmp_path / 'out'}
RC=$?
kill -TERM $SIM
wait $SIM
exit $RC
"""
    res = subprocess.run(["unshare", "--net", "bash", "-c", script], capture_output=True, text=True, timeout=90)
    assert res.returncode == 0, res.stdout + res.stderr + (tmp_path / "sim.log").read_text()
    summary = json.loads((tmp_path / "out" / "hil.json").read_text())
    assert summary["reason"] == "completed" and summary["all_disabled"]
    assert summary["tracking"]["close"]["max"] < 0.003
    ids = [m.arbitration_id for m in can.BLFReader(str(tmp_path / "out" / "bus.blf"))]
    # SYNC and setpoints sent here, TPDOs and heartbeats from the other process.
    assert ids.count(0x80) >= 90 and ids.count(0x201) >= 90 and ids.count(0x181) >= 80 and ids.count(0x701) >= 5


def test_on_end_rest_moves_to_the_rest_posture_then_disables(paper_rig, tmp_path):
    hw, bus, host = paper_rig
    assert hw.config.loop.on_end == "rest"
    t, targets = _ramp(hw)
    res = replay(hw, t, targets, tmp_path, bus=bus, mode="clamp")
    assert res.reason == "completed" and res.summary["all_disabled"]
    from handpipe.trajectory import read_parquet

    fb = read_parquet(tmp_path / "feedback.parquet")
    rest = hw.hand.postures[hw.config.loop.rest_posture]
    for d in hw.config.actuators:
        goal = rest[hw.hand.joint_names.index(d.name)]
        assert fb.matrix("q_ref", [d.name])[-1, 0] == pytest.approx(goal, abs=1e-9)
        assert fb.matrix("q", [d.name])[-1, 0] == pytest.approx(goal, abs=2e-3)  # the drive got there
    assert fb.time[-1] > t[-1]  # the move came after the trajectory


def _dbc_hw(tmp_path):
    from handpipe.hil.protocols.dbc import SHIPPED_DBC

    lines = [
        f"hand: {ROOT / 'configs' / 'hands' / 'paper_hand.yaml'}",
        f"dbc_file: {SHIPPED_DBC}",
        "bus: {interface: virtual, channel: dbc_sim}",
        "actuators:",
        "  - {name: f2_j1, kind: joint, node_id: 1, protocol: dbc, units_per_count: 1.0e-5, min: 0.0, max: 1.5,"
        " max_velocity: 3.0, max_acceleration: 60.0, setpoint_message: SETPOINT_1, setpoint_signal: position,"
        " feedback_message: FEEDBACK_1, feedback_signal: position}",
        "  - {name: f2_j2, kind: joint, node_id: 2, protocol: dbc, units_per_count: 1.0e-5, min: 0.0, max: 1.5,"
        " max_velocity: 3.0, max_acceleration: 60.0, setpoint_message: SETPOINT_2, setpoint_signal: position,"
        " feedback_message: FEEDBACK_2, feedback_signal: position}",
        "loop: {rate_hz: 100, feedback_timeout_s: 0.05, heartbeat_ms: 100, following_error_max: 0.2, on_end: disable}",
    ]
    (tmp_path / "dbc_hw.yaml").write_text("\n".join(lines) + "\n")
    return load_hardware(tmp_path / "dbc_hw.yaml")


def test_dbc_replay_decodes_back_to_the_commanded_values(tmp_path):
    import cantools

    from handpipe.hil.replay import _dbc_protocol
    from handpipe.hil.simdbc import SimulatedDbcDevice

    hw = _dbc_hw(tmp_path)
    t = np.linspace(0, 0.8, 81)
    s = np.minimum(1, t / 0.6)
    targets = {"f2_j1": 0.8 * s**3 * (10 - 15 * s + 6 * s**2), "f2_j2": 0.5 * s**3 * (10 - 15 * s + 6 * s**2)}
    channel = f"dbc-{uuid.uuid4().hex}"
    device_bus = can.Bus(interface="virtual", channel=channel)
    device = SimulatedDbcDevice(device_bus, _dbc_protocol(hw), time_constant_s=TAU, rate_hz=200)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        res = replay(hw, t, targets, tmp_path / "out", bus=bus)
    finally:
        bus.shutdown()
        device.close()
        device_bus.shutdown()
    assert res.reason == "completed" and res.summary["all_disabled"], res.summary
    db = cantools.database.load_file(str(hw.dbc_path))
    sent = {"f2_j1": [], "f2_j2": []}
    for m in can.BLFReader(str(tmp_path / "out" / "bus.blf")):
        if m.arbitration_id in (512, 513):
            v = db.decode_message(m.arbitration_id, m.data)
            if v["enable"]:
                sent["f2_j1" if m.arbitration_id == 512 else "f2_j2"].append(v["position"])
    # Every setpoint on the bus decodes back (cantools) to the commanded counts.
    from handpipe.hil.safety import limits_from_config, preflight

    pre = preflight(t, targets, limits_from_config(hw.config), hw.config.loop.rate_hz)
    for d in hw.config.actuators:
        expected = [d.to_counts(v) for v in pre.setpoints[d.name]][: len(sent[d.name])]
        assert sent[d.name] == expected and len(sent[d.name]) >= 0.9 * len(pre.setpoints[d.name])
    assert res.summary["tracking"]["f2_j1"]["max"] < 0.8 * (TAU + 0.03) * 2.5  # lag of a first-order drive


def test_dry_run_frames_equal_the_real_run_setpoints(paper_rig, tmp_path):
    hw, bus, host = paper_rig
    t, targets = _ramp(hw)
    replay(hw, t, targets, tmp_path / "dry", mode="clamp", dry_run=True)
    replay(hw, t, targets, tmp_path / "real", bus=bus, mode="clamp")
    node = hw.config.actuators[0].node_id

    def targets_in(path):
        return [int.from_bytes(m.data[2:6], "little", signed=True) for m in can.BLFReader(str(path))
                if m.arbitration_id == 0x200 + node and len(m.data) == 6 and m.data[0] == 0x0F]

    dry, real = targets_in(tmp_path / "dry" / "bus.blf"), targets_in(tmp_path / "real" / "bus.blf")
    # The real run's cyclic setpoints (controlword ENABLE OPERATION) are the dry run's, in order.
    cyclic = real[-len(dry):] if len(real) >= len(dry) else real
    assert len(real) >= len(dry) and cyclic == dry


def test_sigint_mid_run_is_a_controlled_stop(tmp_path):
    """A real SIGINT to a running `handpipe hil` process: quick stop, disable, exit 1, hil.json says so."""
    import signal
    import subprocess
    import sys
    import time

    from handpipe.trajectory import build_trajectory, write_csv

    t = np.linspace(0, 4.0, 401)
    s = np.minimum(1, t / 3.0)
    write_csv(build_trajectory(t, {"u": {"close": 0.02 * s**3 * (10 - 15 * s + 6 * s**2)}}, {}), tmp_path / "pull.csv")
    proc = subprocess.Popen([sys.executable, "-m", "handpipe", "hil", str(HW / "sim_gripper.yaml"), str(tmp_path / "pull.csv"),
                             "-o", str(tmp_path / "out")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # The CLI announces the simulated drives after installing its SIGINT handler: wait for that line.
    first = proc.stdout.readline()
    assert "simulated CiA 402 drives" in first, first
    time.sleep(1.5)  # enabling, then part of the 4 s replay
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 1, out + err
    assert "Traceback" not in err and "interrupted" in err
    summary = json.loads((tmp_path / "out" / "hil.json").read_text())
    assert summary["reason"] == "interrupted" and summary["all_disabled"]
    assert summary["cycles_sent"] < 400  # it did stop early
