"""Replays on simulated CiA 402 drives (canopen LocalNodes) over a real python-can virtual bus."""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading
import time
import uuid
from pathlib import Path

import can
from can.interfaces.virtual import VirtualBus
import numpy as np
import pytest

from handpipe.config.hardware import load_hardware
from handpipe.errors import HardwareError
from handpipe.hil.bus import netns_prefix
from handpipe.hil.replay import replay, targets_from_trajectory
from handpipe.hil.simdrive import run_drives

ROOT = Path(__file__).resolve().parent.parent
HW = ROOT / "configs" / "hardware"
TAU = 0.02

#: Configs written into tmp folders reference the shipped ones by absolute path (see conftest).
pytestmark = pytest.mark.usefixtures("shipped_configs_root")


@pytest.fixture(autouse=True)
def _shipped_configs_are_inside_the_config_root(monkeypatch):
    """Test rigs written to tmp_path name the shipped hands by absolute path: allow configs/ and handpipe/data/ (the shipped DBC) as config roots."""
    monkeypatch.setenv("HANDPIPE_CONFIG_ROOT", os.pathsep.join([str(ROOT / "configs"), str(ROOT / "handpipe" / "data")]))


@contextlib.contextmanager
def _rig(hw, node_ids, master=None):
    """Simulated CiA 402 drives with ``node_ids`` on a fresh virtual channel, and the replay's bus on it
    (``master(channel)``: a python-can bus class, the plain virtual bus by default)."""
    channel = f"hil-{uuid.uuid4().hex}"
    drive_bus = can.Bus(interface="virtual", channel=channel)
    host = run_drives(drive_bus, node_ids, time_constant_s=TAU, heartbeat_ms=hw.config.loop.heartbeat_ms,
                      following_error_window=100_000, max_speed_counts_s=100_000_000)
    bus = master(channel) if master is not None else can.Bus(interface="virtual", channel=channel)
    try:
        yield bus, host
    finally:
        bus.shutdown()
        host.close()
        drive_bus.shutdown()


def _paper_hw(folder: Path):
    """The shipped paper-hand rig with slower drives (1 rad/s, so the on_end rest move is slow too) and
    a 0.1 s feedback timeout: no check but the one a test injects trouble for trips on a busy host."""
    text = (HW / "sim_paper_hand.yaml").read_text()
    for old, new in [("hand: ../hands/paper_hand.yaml", f"hand: {ROOT / 'configs' / 'hands' / 'paper_hand.yaml'}"),
                     ("max_velocity: 3.0", "max_velocity: 1.0"), ("feedback_timeout_s: 0.05", "feedback_timeout_s: 0.1")]:
        assert old in text, old
        text = text.replace(old, new)
    (folder / "paper_rig.yaml").write_text(text)
    return load_hardware(folder / "paper_rig.yaml")


@pytest.fixture()
def paper_rig(tmp_path_factory):
    hw = _paper_hw(tmp_path_factory.mktemp("rig"))
    with _rig(hw, [d.node_id for d in hw.config.actuators]) as (bus, host):
        yield hw, bus, host


def _ramp(hw, seconds=1.0, amp=0.02):
    """Each drive from where it starts (0 counts) to 10 % into its range, a minimum-jerk move over
    ``seconds`` [s] with a sine of ``amp`` x its range on top: at most 0.6 rad / ``seconds`` per s, so
    a first-order drive's lag (speed x (tau + a cycle per cycle of feedback delay)) stays far under
    the config's 0.05 rad following-error limit even when a busy host delays the feedback by several
    cycles: only injected faults stop a run."""
    t = np.linspace(0, seconds, int(seconds * 200) + 1)
    s = t / seconds
    ease = s**3 * (10 - 15 * s + 6 * s**2)
    targets = {}
    for k, d in enumerate(hw.config.actuators):
        span = d.max - d.min
        targets[d.name] = np.clip(ease * (d.min + 0.1 * span + amp * span * np.sin(2 * np.pi * s + k)), d.min, d.max)
    return t, targets


def _tracking_from_feedback(fb, kind: str, name: str) -> tuple[float, float, int]:
    """Max and RMS of |measured - commanded| of one drive, and the samples with both, from
    feedback.parquet's ``<kind>`` and ``<kind>_ref`` columns (recomputed here, not hil.json's)."""
    err = fb.matrix(kind, [name])[:, 0] - fb.matrix(f"{kind}_ref", [name])[:, 0]
    err = err[np.isfinite(err)]
    return float(np.abs(err).max()), float(np.sqrt(np.mean(err**2))), int(err.size)


def test_replay_reaches_operation_enabled_tracks_and_disables(paper_rig, tmp_path):
    hw, bus, host = paper_rig
    t, targets = _ramp(hw)
    res = replay(hw, t, targets, tmp_path, bus=bus, mode="clamp")
    s = res.summary
    assert res.reason == "completed", s
    assert s["all_disabled"] and set(s["final_states"].values()) == {"SWITCH ON DISABLED"}
    assert all(host[d.node_id].state.value == "SWITCH ON DISABLED" for d in hw.config.actuators)
    # Tracking: a first-order drive lags a setpoint moving at v by about v * tau (plus one cycle of feedback
    # delay); v of what was sent, the trajectory and the move to rest after it.
    from handpipe.trajectory import read_parquet

    fb = read_parquet(tmp_path / "feedback.parquet")
    period = 1.0 / hw.config.loop.rate_hz
    for d in hw.config.actuators:
        v = np.abs(np.diff(fb.matrix("q_ref", [d.name])[:, 0])).max() / period
        worst, rms, n = _tracking_from_feedback(fb, "q", d.name)
        assert worst <= v * (TAU + 3 * period) + 1e-4, (d.name, worst, v)
        # hil.json's tracking is that of the feedback the drives sent
        assert s["tracking"][d.name] == {"max": pytest.approx(worst, abs=1e-15), "rms": pytest.approx(rms, abs=1e-15), "samples": n}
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
    stop = threading.Event()
    node = hw.config.actuators[1].node_id

    def inject(_watch):
        if fault == "emcy":
            host[node].raise_emcy(0x3210)
        elif fault == "freeze":
            host[node].freeze()
        elif fault == "heartbeat":
            host[node].stop_heartbeat()
        else:
            stop.set()

    # Injected once every drive is enabled and 50 cycles (SYNCs) of the run went by, mid-move: a fixed
    # timer fired during enabling on a loaded host, and then measured the enabling, not the reaction.
    res, inj = _replay_with(hw, bus, tmp_path, inject, _all_enabled(hw, host), stop=stop, frames=50)
    expected = {"emcy": {"emcy", "fault"}, "freeze": {"following_error", "fault", "emcy"},
                "heartbeat": {"heartbeat"}, "interrupt": {"interrupted"}}[fault]
    assert res.reason in expected, res.summary
    # The safety bound, in cycles of the loop (what a loaded host does not stretch: a late cycle is
    # skipped, not sent): after the fault, at most the cycles of its detection window (the heartbeat
    # timeout for a lost heartbeat, the following-error build-up for a frozen drive, none for an EMCY)
    # plus two setpoints per drive go out, then the quick stop and the disable. A stop request ramps
    # the drives down instead (cyclic setpoints on the way to rest): only that it ended is checked there.
    period = 1.0 / hw.config.loop.rate_hz
    window = {"heartbeat": max(hw.config.loop.feedback_timeout_s, 2.5 * hw.config.loop.heartbeat_ms / 1000),
              "emcy": 0.0, "interrupt": 0.0, "freeze": 0.8}[fault]
    if fault != "interrupt":
        _assert_stopped_after(hw, tmp_path / "bus.blf", inj.wall, cycles=int(math.ceil(window / period)) + 2)
    assert res.summary["stopped_at_perf_counter_s"] >= inj.at
    assert all(host[d.node_id].state.value != "OPERATION ENABLED" for d in hw.config.actuators)
    assert json.loads((tmp_path / "hil.json").read_text())["reason"] == res.reason
    # A fault gets the drives' own quick stop; a stop request the host's ramp (or, for a drive slow enough
    # to hold, just the disable), and no quick stop.
    rpdos = {d.name: [cw for _, cw, _ in _rpdos(tmp_path / "bus.blf", d.node_id)] for d in hw.config.actuators}
    if fault == "interrupt":
        assert res.summary["stop"]["kind"] in ("ramp", "disable"), res.summary["stop"]
        assert all(CW_QUICK_STOP not in cws and cws[-1] == CW_DISABLE_VOLTAGE for cws in rpdos.values()), rpdos
    else:
        assert res.summary["stop"]["kind"] == "quick_stop", res.summary["stop"]
        assert all(cws[-2:] == [CW_QUICK_STOP, CW_DISABLE_VOLTAGE] for cws in rpdos.values()), rpdos
    # No setpoint outside the limits ever went on the bus.
    _assert_no_setpoint_beyond_limits(hw, tmp_path / "bus.blf")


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


# The cross-process tests run in a private network namespace (handpipe.hil.bus.netns_prefix), skipped only
# where none can be made, saying why.
NETNS, NETNS_WHY = netns_prefix()


@pytest.mark.skipif(not NETNS, reason=NETNS_WHY or "no network namespace")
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
set +e
timeout 40 {py} -m handpipe hil {tmp_path / 'udp.yaml'} {tmp_path / 'pull.csv'} -o {tmp_path / 'out'}
RC=$?
kill -TERM $SIM
wait $SIM
exit $RC
"""
    res = subprocess.run([*NETNS, "bash", "-c", script], capture_output=True, text=True, timeout=90)
    assert res.returncode == 0, res.stdout + res.stderr + (tmp_path / "sim.log").read_text()
    summary = json.loads((tmp_path / "out" / "hil.json").read_text())
    assert summary["reason"] == "completed" and summary["all_disabled"]
    from handpipe.trajectory import read_parquet

    worst, rms, n = _tracking_from_feedback(read_parquet(tmp_path / "out" / "feedback.parquet"), "u", "close")
    assert worst < 0.003 and summary["tracking"]["close"] == {"max": pytest.approx(worst, abs=1e-15), "rms": pytest.approx(rms, abs=1e-15), "samples": n}
    ids = [m.arbitration_id for m in can.BLFReader(str(tmp_path / "out" / "bus.blf"))]
    # SYNC and setpoints sent here, TPDOs and heartbeats from the other process.
    assert ids.count(0x80) >= 90 and ids.count(0x201) >= 90 and ids.count(0x181) >= 80 and ids.count(0x701) >= 5


#: The replay in a network namespace with the drives in a process of their own (handpipe.hil.simdrive.DriveProcess),
#: over udp_multicast; argv[1]: JSON {hw, trajectory (.npz), out, drive_kwargs, fault (optional)}; prints a JSON line.
_DRIVE_PROCESS_REPLAY = """
import json, sys, threading, time
import can, numpy as np
from handpipe.config.hardware import load_hardware
from handpipe.hil.replay import replay
from handpipe.hil.simdrive import DriveProcess

a = json.loads(sys.argv[1])
hw = load_hardware(a["hw"])
data = np.load(a["trajectory"])
targets = {k: data[k] for k in data.files if k != "t"}
nodes = [d.node_id for d in hw.config.actuators]
injected = {}
with DriveProcess(hw.config.bus.interface, hw.config.bus.channel, nodes, **a["drive_kwargs"]) as drives:
    fault = a.get("fault")
    if fault:  # once every drive is enabled and some SYNCs of the run went by (as _Injector does)
        watch = can.Bus(interface="udp_multicast", channel=hw.config.bus.channel)

        def inject():
            deadline = time.monotonic() + 30
            while not all(drives.call(n, "state") == "OPERATION ENABLED" for n in nodes):
                if time.monotonic() > deadline:
                    return
                time.sleep(0.005)
            while watch.recv(0) is not None:
                pass
            seen = 0
            while seen < fault["after_syncs"] and time.monotonic() < deadline:
                m = watch.recv(0.05)
                seen += m is not None and not m.is_error_frame and m.arbitration_id == 0x80
            injected.update(at=time.perf_counter(), wall=time.time())
            drives.call(fault["node"], fault["call"], *fault["args"])

        injector = threading.Thread(target=inject, daemon=True)
        injector.start()
    res = replay(hw, data["t"], targets, a["out"], mode="clamp")
    if fault:
        injector.join(5)
        watch.shutdown()
    states = {n: drives.call(n, "state") for n in nodes}
print(json.dumps({"reason": res.reason, "injected": injected, "drive_states": states}))
"""

#: The drive model's arguments of _rig, for the drive process too.
_RIG_DRIVES = {"time_constant_s": TAU, "following_error_window": 100_000, "max_speed_counts_s": 100_000_000}


def _replay_with_drive_process(hw_path: Path, t, targets, out: Path, fault=None) -> dict:
    """Run _DRIVE_PROCESS_REPLAY under NETNS (loopback up, multicast routed to it); what it printed."""
    import subprocess
    import sys

    np.savez(out.parent / f"{out.name}-trajectory.npz", t=t, **targets)
    hw = load_hardware(hw_path)
    args = {"hw": str(hw_path), "trajectory": str(out.parent / f"{out.name}-trajectory.npz"), "out": str(out),
            "drive_kwargs": {**_RIG_DRIVES, "heartbeat_ms": hw.config.loop.heartbeat_ms}, "fault": fault}
    (out.parent / f"{out.name}-replay.py").write_text(_DRIVE_PROCESS_REPLAY)
    script = ("ip link set lo up multicast on && ip route add 224.0.0.0/4 dev lo && "
              f"exec {sys.executable} {out.parent / f'{out.name}-replay.py'} '{json.dumps(args)}'")
    res = subprocess.run([*NETNS, "bash", "-c", script], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def _udp_paper_hw(folder: Path, group: str):
    """The paper rig of _paper_hw on udp_multicast (group ``group``, inside a network namespace)."""
    _paper_hw(folder)
    text = (folder / "paper_rig.yaml").read_text().replace("interface: virtual", "interface: udp_multicast")
    text = text.replace("channel: handpipe_sim", f"channel: '{group}'")
    (folder / "paper_rig_udp.yaml").write_text(text)
    return folder / "paper_rig_udp.yaml"


def _tpdo_positions(path: Path, node_id: int) -> list[int]:
    """The position actual value of every TPDO 1 (statusword u16, position i32) of ``node_id`` in a bus log, in order."""
    return [int.from_bytes(m.data[2:6], "little", signed=True) for m in can.BLFReader(str(path))
            if m.arbitration_id == 0x180 + node_id and not m.is_error_frame and len(m.data) >= 6]


def _moving_part(seq: list[int]) -> tuple[int, list[int], int]:
    """(first value, what lies between its leading and trailing repeats, last value): the repeats count the SYNCs
    of enabling and of the stop, which depend on timing; the motion between them does not."""
    i, j = 0, len(seq)
    while i < j and seq[i] == seq[0]:
        i += 1
    while j > i and seq[j - 1] == seq[-1]:
        j -= 1
    return seq[0], seq[i:j], seq[-1]


@pytest.mark.skipif(not NETNS, reason=NETNS_WHY or "no network namespace")
def test_drives_in_their_own_process_answer_frame_for_frame_as_in_the_replay_s_process(paper_rig, tmp_path):
    """The same replay with the drives in the replay's process (virtual bus) and in a DriveProcess (udp_multicast,
    in a network namespace): the same setpoints go out, and each drive answers the k-th SYNC of the run with the
    same position (the model steps by the configured cycle period, applying the RPDO that came before its SYNC)."""
    from handpipe.trajectory import read_parquet

    hw, bus, host = paper_rig
    t, targets = _ramp(hw)
    here = replay(hw, t, targets, tmp_path / "here", bus=bus, mode="clamp")
    there = _replay_with_drive_process(_udp_paper_hw(tmp_path, "239.74.163.3"), t, targets, tmp_path / "there")
    assert here.reason == "completed" and there["reason"] == "completed", (here.summary["detail"], there)
    summary = json.loads((tmp_path / "there" / "hil.json").read_text())
    assert summary["all_disabled"] and set(there["drive_states"].values()) == {"SWITCH ON DISABLED"}
    fb_here, fb_there = read_parquet(tmp_path / "here" / "feedback.parquet"), read_parquet(tmp_path / "there" / "feedback.parquet")
    names = [d.name for d in hw.config.actuators]
    # A cycle a busy host skipped is sent by the next one: the commanded stream is the same sample for sample.
    assert np.array_equal(fb_here.matrix("q_ref", names), fb_there.matrix("q_ref", names))
    for d in hw.config.actuators:
        first, moving, last = _moving_part(_tpdo_positions(tmp_path / "there" / "bus.blf", d.node_id))
        assert (first, moving, last) == _moving_part(_tpdo_positions(tmp_path / "here" / "bus.blf", d.node_id)), d.name
        assert first == 0 and len(moving) > 100 and d.from_counts(last) == pytest.approx(fb_there.matrix("q_ref", [d.name])[-1, 0], abs=2e-3)
        # hil.json's tracking is that of the feedback.parquet the drives' TPDOs filled, as in the replay's own process.
        worst, rms, n = _tracking_from_feedback(fb_there, "q", d.name)
        assert summary["tracking"][d.name] == {"max": pytest.approx(worst, abs=1e-15), "rms": pytest.approx(rms, abs=1e-15), "samples": n}
        assert n >= 0.9 * summary["cycles_sent"]


@pytest.mark.skipif(not NETNS, reason=NETNS_WHY or "no network namespace")
def test_an_emcy_from_a_drive_in_its_own_process_ends_in_the_quick_stop_within_the_counted_cycles(tmp_path):
    """An EMCY raised in the drive process mid-run (DriveProcess.call): the replay reacts as to one from a drive in
    its own process: at most two setpoints per drive after it, then quick stop and disable, every drive out of
    OPERATION ENABLED, no setpoint beyond the limits."""
    hw_path = _udp_paper_hw(tmp_path, "239.74.163.4")
    hw = load_hardware(hw_path)
    t, targets = _ramp(hw, seconds=1.5)
    got = _replay_with_drive_process(hw_path, t, targets, tmp_path / "out",
                                     fault={"node": hw.config.actuators[1].node_id, "call": "raise_emcy", "args": [0x3210], "after_syncs": 50})
    assert got["injected"], got
    summary = json.loads((tmp_path / "out" / "hil.json").read_text())
    assert got["reason"] in ("emcy", "fault"), summary["detail"]
    assert summary["stopped_at_perf_counter_s"] >= got["injected"]["at"]
    _assert_stopped_after(hw, tmp_path / "out" / "bus.blf", got["injected"]["wall"], cycles=2)
    assert summary["stop"]["kind"] == "quick_stop"
    assert "OPERATION ENABLED" not in got["drive_states"].values()
    _assert_no_setpoint_beyond_limits(hw, tmp_path / "out" / "bus.blf")


def test_a_replay_asked_to_run_under_sched_fifo_says_what_it_got_and_gives_the_thread_back(paper_rig, tmp_path):
    """realtime_priority: the run completes as any other, hil.json's "realtime" says what the system granted (SCHED_FIFO
    as root or with CAP_SYS_NICE, else why not) and the calling thread has its old scheduler back; without it hil.json
    has no "realtime" (the default output is as it was)."""
    hw, bus, host = paper_rig
    t, targets = _ramp(hw)
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    res = replay(hw, t, targets, tmp_path / "rt", bus=bus, mode="clamp", realtime_priority=10)
    assert res.reason == "completed" and res.summary["all_disabled"], res.summary["detail"]
    got = json.loads((tmp_path / "rt" / "hil.json").read_text())["realtime"]
    assert got == {"policy": "SCHED_FIFO", "priority": 10} or (got["priority"] == 10 and got["error"]), got
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    with _rig(hw, [d.node_id for d in hw.config.actuators]) as (bus2, _host2):  # a replay closes the bus it was given
        plain = replay(hw, t, targets, tmp_path / "plain", bus=bus2, mode="clamp")
    assert plain.reason == "completed" and "realtime" not in json.loads((tmp_path / "plain" / "hil.json").read_text())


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
        "loop: {rate_hz: 100, feedback_timeout_s: 0.1, heartbeat_ms: 100, following_error_max: 0.2, on_end: disable}",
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
                sent["f2_j1" if m.arbitration_id == 512 else "f2_j2"].append((v["counter"], v["position"]))
    # Every setpoint on the bus decodes back (cantools) to the commanded counts of its cycle (the frame's
    # counter: fewer than 256 cycles here); a cycle a busy host missed is left out, never sent late.
    from handpipe.hil.safety import limits_from_config, preflight

    pre = preflight(t, targets, limits_from_config(hw.config), hw.config.loop.rate_hz)
    for d in hw.config.actuators:
        expected = [d.to_counts(v) for v in pre.setpoints[d.name]]
        cycles = [k for k, _ in sent[d.name]]
        # every cycle sent is in the log once, in order, within the plan (how many a loaded host
        # skipped is the scheduler's business: bench_hil.py measures it)
        assert cycles == sorted(set(cycles)) and len(cycles) == res.summary["cycles_sent"] and cycles[-1] < len(expected)
        assert [p for _, p in sent[d.name]] == [expected[k] for k in cycles]
    # The device's lag is its own thread's (200 Hz on the wall clock: a loaded host makes it lag more),
    # so what is checked is what holds at any speed: hil.json's tracking is feedback.parquet's, and the
    # feedback of a first-order drive under a rising command rises and never passes the command's end.
    from handpipe.trajectory import read_parquet

    fb = read_parquet(tmp_path / "out" / "feedback.parquet")
    count = 1.0e-5  # units_per_count of both axes
    for name, end in (("f2_j1", 0.8), ("f2_j2", 0.5)):
        worst, _, n = _tracking_from_feedback(fb, "q", name)
        assert n > 0 and worst == pytest.approx(res.summary["tracking"][name]["max"], abs=1e-12), name
        q = fb.matrix("q", [name])[:, 0]
        q = q[np.isfinite(q)]
        assert np.all(np.diff(q) >= -count) and q.min() >= -count and q.max() <= end + count, name
        assert q.max() >= 0.5 * end, (name, q.max())  # it did follow (lagging by 0.11 at worst beside two busy loops)


def test_dry_run_frames_equal_the_real_run_setpoints(paper_rig, tmp_path):
    hw, bus, host = paper_rig
    t, targets = _ramp(hw)
    replay(hw, t, targets, tmp_path / "dry", mode="clamp", dry_run=True)
    res = replay(hw, t, targets, tmp_path / "real", bus=bus, mode="clamp")
    node = hw.config.actuators[0].node_id

    def targets_in(path):
        return [int.from_bytes(m.data[2:6], "little", signed=True) for m in can.BLFReader(str(path))
                if m.arbitration_id == 0x200 + node and len(m.data) == 6 and m.data[0] == 0x0F]

    dry, real = targets_in(tmp_path / "dry" / "bus.blf"), targets_in(tmp_path / "real" / "bus.blf")
    # The real run's cyclic setpoints (controlword ENABLE OPERATION, after those of enabling) are the dry
    # run's, in order; a cycle a busy host missed is left out, never sent late or changed.
    n = res.summary["cycles_sent"]
    cyclic, remaining = real[-n:], iter(dry)
    assert res.reason == "completed" and 0 < n <= len(dry) and all(c in remaining for c in cyclic)
    assert cyclic == dry or n < len(dry)


def test_sigint_mid_run_is_a_controlled_stop(tmp_path):
    """A real SIGINT to a running `handpipe hil` process: the stop ramp (no quick stop), disable, exit 1, hil.json says so."""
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
    # The CLI announces the simulated drives after installing its SIGINT handler, and "drives ready" once
    # they are enabled and the cycles begin: the interrupt comes then (a condition, not a guessed time).
    first = proc.stdout.readline()
    assert "simulated CiA 402 drives" in first, first
    seen = [first]
    while not seen[-1].startswith("drives ready"):
        seen.append(proc.stdout.readline())
        assert seen[-1], "".join(seen) + proc.stderr.read()  # (EOF: the CLI ended before replaying)
    assert seen[-1].startswith("drives ready: replaying 401 cycles at 100 Hz"), seen[-1]
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 1, out + err
    assert "Traceback" not in err and "interrupted" in err
    summary = json.loads((tmp_path / "out" / "hil.json").read_text())
    assert summary["reason"] == "interrupted" and summary["all_disabled"]
    assert summary["cycles_sent"] < 400  # it did stop early
    cws = [cw for _, cw, _ in _rpdos(tmp_path / "out" / "bus.blf", 1)]
    assert CW_QUICK_STOP not in cws and cws[-1] == CW_DISABLE_VOLTAGE  # braked by the host's ramp, then disabled


# --- bus trouble: error frames, bus states, failed sends ----------------------------------------

CW_ENABLE_OPERATION, CW_QUICK_STOP, CW_DISABLE_VOLTAGE = 0x0F, 0x02, 0x00


def _error_frame(cls: int, data1: int = 0) -> can.Message:
    """An error frame as python-can's SocketCAN interface delivers it (linux/can/error.h numbers)."""
    return can.Message(arbitration_id=cls, is_extended_id=False, is_error_frame=True, dlc=8,
                       data=bytes([0, data1, 0, 0, 0, 0, 0, 0]))


class _Injector(threading.Thread):
    """Runs ``action`` once the drives are ready (``ready()``) and ``frames`` more frames with
    ``frame_id`` went by on ``watch`` (a bus endpoint of its own): mid-run on a busy host too."""

    def __init__(self, watch: can.BusABC, ready, action, frame_id: int = 0x80, frames: int = 20, timeout: float = 20.0):
        super().__init__(daemon=True)
        self.watch, self.ready, self.action, self.frame_id, self.frames = watch, ready, action, frame_id, frames
        self.deadline = time.perf_counter() + timeout
        self.at = self.wall = None  # when the action ran: perf_counter, time.time() (a bus log's clock) [s]

    def run(self) -> None:
        while not self.ready():
            if time.perf_counter() > self.deadline:
                return
            time.sleep(0.002)
        while self.watch.recv(0) is not None:  # what went by before the drives were ready
            pass
        seen = 0
        while seen < self.frames and time.perf_counter() < self.deadline:
            m = self.watch.recv(0.05)
            seen += m is not None and not m.is_error_frame and m.arbitration_id == self.frame_id
        self.at, self.wall = time.perf_counter(), time.time()
        self.action()


def _all_enabled(hw, host):
    return lambda: all(host[d.node_id].state.value == "OPERATION ENABLED" for d in hw.config.actuators)


def _replay_with(hw, bus, out, action, ready, stop=None, **kw):
    """Replay a slow motion (only injected trouble may stop it) with ``action`` run mid-run from a
    third endpoint on the bus's channel (``stop``: the replay's stop Event); (result, the injector)."""
    t, targets = _ramp(hw, seconds=1.5)
    watch = can.Bus(interface="virtual", channel=bus.channel_id)
    inj = _Injector(watch, ready, lambda: action(watch), **kw)
    inj.start()
    try:
        res = replay(hw, t, targets, out, bus=bus, mode="clamp", stop=stop)
    finally:
        inj.join(5)
        watch.shutdown()
    assert inj.at is not None, "the drives never got ready"
    return res, inj


def _rpdos(path, node_id):
    """(timestamp [s], controlword, target [counts]) of every RPDO 1 to ``node_id`` in a bus log."""
    return [(m.timestamp, m.data[0] | m.data[1] << 8, int.from_bytes(m.data[2:6], "little", signed=True))
            for m in can.BLFReader(str(path)) if m.arbitration_id == 0x200 + node_id and not m.is_error_frame and len(m.data) == 6]


def _assert_no_setpoint_beyond_limits(hw, path):
    for d in hw.config.actuators:
        for _, _, c in _rpdos(path, d.node_id):
            assert d.min - 1e-9 <= d.from_counts(c) <= d.max + 1e-9, (d.name, c)


def _assert_stopped_after(hw, path, t_frame, quick=True, cycles=2):
    """After ``t_frame`` [s, the log's clock] at most ``cycles`` cyclic setpoints per drive, then the stop."""
    for d in hw.config.actuators:
        after = [(ts, cw) for ts, cw, _ in _rpdos(path, d.node_id) if ts > t_frame]
        cyclic = [cw for _, cw in after if cw == CW_ENABLE_OPERATION]
        assert len(cyclic) <= cycles, (d.name, after)
        stop = [cw for _, cw in after if cw != CW_ENABLE_OPERATION]
        assert stop == ([CW_QUICK_STOP] if quick else []) + [CW_DISABLE_VOLTAGE], (d.name, after)


@pytest.mark.parametrize("kind,cls,data1,words", [
    ("error_passive", 0x004, 0x10, "RX error passive"),   # CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE
    ("error_passive", 0x004, 0x20, "TX error passive"),   # CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE
    ("bus_off", 0x040, 0x00, "bus off"),                  # CAN_ERR_BUSOFF
])
def test_an_error_frame_of_a_bus_in_trouble_ends_in_a_controlled_stop(paper_rig, tmp_path, kind, cls, data1, words):
    hw, bus, host = paper_rig
    frame = _error_frame(cls, data1)
    res, inj = _replay_with(hw, bus, tmp_path, lambda ctl: ctl.send(frame), _all_enabled(hw, host))
    s = res.summary
    assert res.reason == "bus_error" and words in s["detail"], s
    assert s["bus"][kind] == 1 and s["bus"]["first"][0]["can_id"] == f"0x{cls:03X}"
    # The watchdog looks at every cycle's start: stopped within two cycles of the frame (counted in the
    # bus log below, _assert_stopped_after), whatever the host's load does to their wall-clock length.
    assert s["stopped_at_perf_counter_s"] >= inj.at
    assert s["cycles_sent"] < 100  # of about 210 (1.5 s and the move to rest): it did stop early
    assert all(host[d.node_id].state.value == "SWITCH ON DISABLED" for d in hw.config.actuators)
    assert s["all_disabled"] and set(s["final_states"].values()) == {"SWITCH ON DISABLED"}
    assert json.loads((tmp_path / "hil.json").read_text())["reason"] == "bus_error"
    # The bus log holds the error frame as it came (BLF keeps class and data), then the stop.
    errors = [m for m in can.BLFReader(str(tmp_path / "bus.blf")) if m.is_error_frame]
    assert len(errors) == 1 and errors[0].arbitration_id == cls and bytes(errors[0].data) == bytes(frame.data)
    _assert_stopped_after(hw, tmp_path / "bus.blf", errors[0].timestamp)
    _assert_no_setpoint_beyond_limits(hw, tmp_path / "bus.blf")


def test_warning_frames_are_counted_and_do_not_stop(paper_rig, tmp_path):
    hw, bus, host = paper_rig
    frames = [_error_frame(0x004, 0x04), _error_frame(0x004, 0x08),  # RX, TX warning level
              _error_frame(0x088)]  # CAN_ERR_PROT | CAN_ERR_BUSERROR: one bus error, counted as other

    def send_all(ctl):
        for f in frames:
            ctl.send(f)

    res, _ = _replay_with(hw, bus, tmp_path, send_all, _all_enabled(hw, host))
    s = json.loads((tmp_path / "hil.json").read_text())
    assert res.reason == "completed" and s["reason"] == "completed", s
    assert (s["bus"]["warning"], s["bus"]["other"], s["bus"]["error_passive"], s["bus"]["bus_off"]) == (2, 1, 0, 0)
    assert [e["kind"] for e in s["bus"]["first"]] == ["warning", "warning", "other"]
    assert "TX warning level" in s["bus"]["first"][1]["description"]
    assert s["all_disabled"] and sum(m.is_error_frame for m in can.BLFReader(str(tmp_path / "bus.blf"))) == 3


class _FaultyController(VirtualBus):
    """The replay's own controller on a virtual bus, with a real controller's failures: sends refused
    (python-can's SocketCAN raises CanOperationError("Transmit buffer full") once a bus-off
    controller's queue is full) and a bus state that changes (pcan and ixxat report one)."""

    def __init__(self, channel):
        super().__init__(channel=channel)
        self.refuse_sends = 0
        self._state = can.BusState.ACTIVE

    def send(self, msg, timeout=None):
        if self.refuse_sends > 0:
            self.refuse_sends -= 1
            raise can.CanOperationError("Transmit buffer full")
        super().send(msg, timeout)

    @property
    def state(self):
        return self._state

    @state.setter
    def state(self, value):
        self._state = value


@pytest.mark.parametrize("trouble", ["one_send_fails", "bus_state_passive", "every_send_fails"])
def test_a_controller_in_trouble_ends_the_run_as_a_bus_error(tmp_path, trouble):
    hw = _paper_hw(tmp_path)
    with _rig(hw, [d.node_id for d in hw.config.actuators], master=_FaultyController) as (bus, host):
        def act(_):
            if trouble == "bus_state_passive":
                bus.state = can.BusState.PASSIVE
            else:
                bus.refuse_sends = 1 if trouble == "one_send_fails" else 10**9

        res, inj = _replay_with(hw, bus, tmp_path, act, _all_enabled(hw, host))
        states = {d.name: host[d.node_id].state.value for d in hw.config.actuators}
    s = json.loads((tmp_path / "hil.json").read_text())  # written, whatever happened to the bus
    assert res.reason == "bus_error" and s["reason"] == "bus_error", s
    assert s["stopped_at_perf_counter_s"] >= inj.at  # how soon, in cycles: _assert_stopped_after below
    if trouble == "bus_state_passive":
        assert s["bus"]["error_passive"] == 1 and "bus state PASSIVE" in s["detail"]
    else:
        assert s["bus"]["send_failures"] >= 1 and "Transmit buffer full" in s["detail"]
    if trouble == "every_send_fails":
        # Nothing gets out, not even the stop: hil.json says so, and that the drives may still be enabled.
        assert s["stop_send_failures"] == 2 * (len(hw.config.actuators) + 1) and not s["all_disabled"]
    else:
        assert s["stop_send_failures"] == 0 and s["all_disabled"]
        assert set(states.values()) == {"SWITCH ON DISABLED"}
        _assert_stopped_after(hw, tmp_path / "bus.blf", inj.wall)  # quick stop, then disable
    _assert_no_setpoint_beyond_limits(hw, tmp_path / "bus.blf")


def test_a_drive_that_stops_answering_syncs_is_a_feedback_timeout(paper_rig, tmp_path):
    """Measured from the first SYNC left unanswered: a loop that stalls sends none and blames no drive."""
    hw, bus, host = paper_rig
    lost = hw.config.actuators[1]
    res, inj = _replay_with(hw, bus, tmp_path, lambda _: host[lost.node_id].close(), _all_enabled(hw, host))
    s = res.summary
    assert res.reason == "feedback_timeout" and f"node {lost.node_id}" in s["detail"], s
    period = 1.0 / hw.config.loop.rate_hz
    # Stopped within the feedback timeout's cycles and two more, counted in the bus log.
    _assert_stopped_after(hw, tmp_path / "bus.blf", inj.wall, cycles=int(math.ceil(hw.config.loop.feedback_timeout_s / period)) + 2)
    others = [d for d in hw.config.actuators if d is not lost]
    assert all(host[d.node_id].state.value == "SWITCH ON DISABLED" for d in others)
    assert s["final_states"][lost.name] == "OPERATION ENABLED" and not s["all_disabled"]  # its last word


# --- enabling that fails ------------------------------------------------------------------------

def test_a_drive_that_never_answers_fails_enabling_with_every_drive_disabled(tmp_path):
    hw = _paper_hw(tmp_path)
    missing = hw.config.actuators[-1]
    present = [d for d in hw.config.actuators if d is not missing]
    t, targets = _ramp(hw)
    with _rig(hw, [d.node_id for d in present]) as (bus, host):
        t0 = time.perf_counter()
        with pytest.raises(HardwareError, match=rf"drive '{missing.name}' \(node {missing.node_id}\) does not answer"):
            replay(hw, t, targets, tmp_path, bus=bus, mode="clamp", enable_timeout_s=0.5)
        took = time.perf_counter() - t0
        states = {d.name: host[d.node_id].state.value for d in present}
    s = json.loads((tmp_path / "hil.json").read_text())
    assert s["reason"] == "enable_failed" and s["failed_drive"] == {"name": missing.name, "node_id": missing.node_id}
    assert missing.name in s["detail"] and s["all_disabled"] and s["cycles_sent"] == 0
    assert s["final_states"] == {**{d.name: "SWITCH ON DISABLED" for d in present}, missing.name: "no answer"}
    assert set(states.values()) == {"SWITCH ON DISABLED"}
    # Every drive is configured before any is enabled: no drive was ever told to enable.
    for d in present:
        assert all(cw != CW_ENABLE_OPERATION for _, cw, _ in _rpdos(tmp_path / "bus.blf", d.node_id))
    assert took < 60.0  # a guard against a hang, not a timing claim (enable_timeout_s is 0.5 s)


def test_a_drive_that_cannot_enable_fails_enabling_and_the_enabled_ones_are_disabled(paper_rig, tmp_path):
    hw, bus, host = paper_rig
    stuck = hw.config.actuators[2]
    before = hw.config.actuators[:2]  # enabled one after the other: these get to OPERATION ENABLED first
    host[stuck.node_id].safe_torque_off()
    t, targets = _ramp(hw)
    with pytest.raises(HardwareError, match=rf"drive '{stuck.name}' \(node {stuck.node_id}\) did not reach OPERATION ENABLED"):
        replay(hw, t, targets, tmp_path, bus=bus, mode="clamp", enable_timeout_s=0.3)
    s = json.loads((tmp_path / "hil.json").read_text())
    assert s["reason"] == "enable_failed" and s["failed_drive"]["node_id"] == stuck.node_id and s["all_disabled"]
    assert all(host[d.node_id].state.value == "SWITCH ON DISABLED" for d in hw.config.actuators)
    assert set(s["final_states"].values()) == {"SWITCH ON DISABLED"}
    from handpipe.hil.protocols.cia402 import State, state_from_statusword

    log = list(can.BLFReader(str(tmp_path / "bus.blf")))
    for d in before:  # they were enabled (their TPDOs said so), then told to disable
        tpdo_states = {state_from_statusword(m.data[0] | m.data[1] << 8) for m in log if m.arbitration_id == 0x180 + d.node_id}
        assert State.OPERATION_ENABLED in tpdo_states
        assert _rpdos(tmp_path / "bus.blf", d.node_id)[-1][1] == CW_DISABLE_VOLTAGE


# --- the DBC loop -------------------------------------------------------------------------------

@contextlib.contextmanager
def _dbc_rig(hw, actuators=None):
    """A simulated DBC device for ``actuators`` (all by default) on a fresh virtual channel, and the replay's bus."""
    from handpipe.hil.protocols.dbc import DbcProtocol
    from handpipe.hil.replay import _dbc_protocol
    from handpipe.hil.simdbc import SimulatedDbcDevice

    proto = _dbc_protocol(hw)
    if actuators is not None:
        proto = DbcProtocol(proto.db, [proto.channels[a] for a in actuators])
    channel = f"dbc-{uuid.uuid4().hex}"
    device_bus = can.Bus(interface="virtual", channel=channel)
    device = SimulatedDbcDevice(device_bus, proto, time_constant_s=TAU, rate_hz=200)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        yield bus, device
    finally:
        bus.shutdown()
        device.close()
        device_bus.shutdown()


def _dbc_motion():
    t = np.linspace(0, 1.5, 151)
    s = np.minimum(1, t / 1.2)
    shape = s**3 * (10 - 15 * s + 6 * s**2)
    return t, {"f2_j1": 0.6 * shape, "f2_j2": 0.4 * shape}


def _dbc_setpoints(hw, path):
    """(timestamp [s], actuator, enable, position [counts]) of every DBC setpoint frame in a bus log."""
    import cantools

    db = cantools.database.load_file(str(hw.dbc_path))
    ids = {512: "f2_j1", 513: "f2_j2"}
    out = []
    for m in can.BLFReader(str(path)):
        if m.arbitration_id in ids and not m.is_error_frame:
            v = db.decode_message(m.arbitration_id, m.data)
            out.append((m.timestamp, ids[m.arbitration_id], bool(v["enable"]), v["position"]))
    return out


def test_dbc_error_passive_frame_ends_in_a_disable_and_warnings_are_counted(tmp_path):
    hw = _dbc_hw(tmp_path)
    period = 1.0 / hw.config.loop.rate_hz
    t, targets = _dbc_motion()
    with _dbc_rig(hw) as (bus, device):
        watch = can.Bus(interface="virtual", channel=bus.channel_id)

        passive_at = []

        def trouble(ctl):
            ctl.send(_error_frame(0x004, 0x08))  # TX warning: counted
            time.sleep(0.1)
            passive_at.append(time.perf_counter())
            ctl.send(_error_frame(0x004, 0x20))  # TX error passive: stop

        inj = _Injector(watch, lambda: all(a.enabled for a in device.axes.values()), lambda: trouble(watch), frame_id=512)
        inj.start()
        try:
            res = replay(hw, t, targets, tmp_path / "out", bus=bus)
        finally:
            inj.join(5)
            watch.shutdown()
        enabled = {a: ax.enabled for a, ax in device.axes.items()}
    s = json.loads((tmp_path / "out" / "hil.json").read_text())
    assert res.reason == "bus_error" and s["reason"] == "bus_error" and "TX error passive" in s["detail"], s
    assert (s["bus"]["warning"], s["bus"]["error_passive"]) == (1, 1)
    assert 0 <= s["stopped_at_perf_counter_s"] - passive_at[0] <= 2 * period + 0.1
    assert enabled == {"f2_j1": False, "f2_j2": False} and s["all_disabled"]
    log = list(can.BLFReader(str(tmp_path / "out" / "bus.blf")))
    passive = [m for m in log if m.is_error_frame and m.data[1] == 0x20]
    assert len(passive) == 1
    sent = _dbc_setpoints(hw, tmp_path / "out" / "bus.blf")
    for a in ("f2_j1", "f2_j2"):
        after = [e for ts, name, e, _ in sent if name == a and ts > passive[0].timestamp]
        assert after.count(True) <= 2 and after[-2:] == [False, False], (a, after)
        d = next(d for d in hw.config.actuators if d.name == a)
        assert all(d.min - 1e-9 <= d.from_counts(p) <= d.max + 1e-9 for _, name, _, p in sent if name == a)


def test_dbc_device_that_never_sends_feedback_fails_enabling(tmp_path):
    hw = _dbc_hw(tmp_path)
    t, targets = _dbc_motion()
    with _dbc_rig(hw, actuators=["f2_j1"]) as (bus, device):  # nothing answers for f2_j2 (node 2)
        with pytest.raises(HardwareError, match=r"drive 'f2_j2' \(node 2\) sends no feedback"):
            replay(hw, t, targets, tmp_path / "out", bus=bus, enable_timeout_s=0.3)
        assert not device.axes["f2_j1"].enabled
    s = json.loads((tmp_path / "out" / "hil.json").read_text())
    assert s["reason"] == "enable_failed" and s["failed_drive"] == {"name": "f2_j2", "node_id": 2}
    assert s["final_states"] == {"f2_j1": "disabled", "f2_j2": "no answer"} and s["all_disabled"]
    # No drive got an enabled setpoint while one of them was missing.
    assert [e for _, _, e, _ in _dbc_setpoints(hw, tmp_path / "out" / "bus.blf")] == [False] * 4


def test_hil_command_hosts_a_simulated_dbc_device_on_a_virtual_bus(tmp_path, capsys):
    """``handpipe hil`` on a DBC config over a virtual bus: the device answers, the run completes, every frame decodes."""
    import cantools

    from handpipe.cli import main
    from handpipe.trajectory import build_trajectory, write_parquet

    hw = _dbc_hw(tmp_path)
    t = np.linspace(0, 0.6, 61)
    s = np.minimum(1, t / 0.5)
    shape = s**3 * (10 - 15 * s + 6 * s**2)
    write_parquet(build_trajectory(t, {"q": {"f2_j1": 0.5 * shape, "f2_j2": 0.3 * shape}}, {}), tmp_path / "traj.parquet")
    assert main(["hil", str(hw.source), str(tmp_path / "traj.parquet"), "-o", str(tmp_path / "out")]) == 0
    assert "a simulated DBC device" in capsys.readouterr().out
    summary = json.loads((tmp_path / "out" / "hil.json").read_text())
    assert summary["reason"] == "completed" and summary["all_disabled"]
    db = cantools.database.load_file(str(hw.dbc_path))
    last = {}
    for m in can.BLFReader(str(tmp_path / "out" / "bus.blf")):
        if m.arbitration_id == db.get_message_by_name("SETPOINT_1").frame_id:
            last = db.decode_message(m.arbitration_id, m.data)
    assert last and last["position"] == round(0.5 / 1e-5)  # the final setpoint, in counts
