"""HIL cycle rate: 16 simulated CiA 402 drives, 33 frames a cycle, against baselines timed in the same run.

    .venv/bin/python benchmarks/bench_hil.py                       # rates 100..500 Hz, 1 s each, 3 repeats
    .venv/bin/python benchmarks/bench_hil.py --rates 250,265 --repeats 5
    .venv/bin/python benchmarks/bench_hil.py --against a3096e5     # also the replay of handpipe at a git revision
    .venv/bin/python benchmarks/bench_hil.py --quick               # smoke run

For each cycle rate, one replay of a slow motion (sin^2, 10 % of each joint's range) on all 16 joints
of the paper hand: 16 RPDOs + 1 SYNC out, 16 TPDOs back per cycle, and 16 heartbeats every 100 ms.
Cases, interleaved rate by rate in each repeat:

  (f)  the machine's floor: a thread doing nothing but handpipe.hil.timing.sleep_until to the same due times,
       under SCHED_FIFO (priority RT_PRIORITY): no bus, no GIL shared; its late cycles are the host's
  (b0) baseline: a bare loop, no canopen master: the same 17 frames a cycle (replay._rpdo_frame and a
       SYNC) sent with python-can's bus.send, time.sleep to each cycle's due time (the replay's wait
       before issue 18), 16 simulated drives in the same process answering on a virtual bus
  (b1) the same bare loop with the replay's timing (handpipe.hil.timing): sleep_until (time.sleep, then a
       spin on the clock) and the thread switch interval a replay runs with
  (r)  handpipe's replay (hil.replay: canopen master, watchdog, bus log), drives in the same process,
       python-can virtual bus
  (p)  handpipe's replay, the drives in a process of their own (simdrive.DriveProcess), python-can
       udp_multicast between the two, inside a private network namespace (``unshare --net``; needs
       root or user namespaces; skipped with the reason otherwise)
  (R), (P): (r), (p) with the replay under SCHED_FIFO (replay's realtime_priority), in (P) the drive process
       too, one priority below; needs root or CAP_SYS_NICE, else hil.json says why not
  (a)  with --against REV: (r) with handpipe as of REV (git archive, in a child interpreter)

Reported per case and rate: p99 period, p99 jitter |p99 period - T| / T, missed cycles
(records.cycle_stats, the numbers hil.json has), the frames/s on the bus (counted in the bus log between
the first and the last cyclic SYNC; for (b*) the frames sent and received), and the CPU the master
and the drives used over the cycles [% of one core] (per-thread run time from /proc/<pid>/task/*/schedstat,
sampled every 20 ms). A classic 1 Mbit/s CAN bus carries at most ~8770 frames/s (6 data bytes,
11-bit identifier: 44 + 48 = 92 bits + up to 19 stuff bits + 3 interframe bits = 114 bits), so 33 frames
a cycle fit up to ~265 Hz. Also measured once per run: time.sleep's overshoot on this machine, and the CPU of
the master's per-cycle canopen work (master_parts: RPDOs out, TPDOs in) the old way and handpipe's.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

BITS_PER_FRAME = 114
N_DRIVES = 16
MCAST_GROUP = "239.74.163.7"  # inside the private network namespace only
DRIVE_KW: dict[str, Any] = {"heartbeat_ms": 100, "following_error_window": 10_000_000, "max_speed_counts_s": 100_000_000}
RT_PRIORITY = 50  # SCHED_FIFO priority of the (R) and (P) cases (the drive process's: one below)
CASES = {"f": "floor: sleep_until alone, SCHED_FIFO, no bus", "b0": "bare loop, time.sleep (baseline)", "b1": "bare loop, handpipe.hil.timing", "r": "replay, drives in process (virtual)",
         "p": "replay, drives in own process (udp_multicast)", "R": "(r), the replay under SCHED_FIFO",
         "P": "(p) under SCHED_FIFO", "a": "replay at REV, drives in process (virtual)"}


# --- the rig -----------------------------------------------------------------------------------------


def _hardware(tmp: Path, rate: float, interface: str, channel: str):
    """The 16 joint drives of the paper hand at ``rate`` [Hz] on the given bus (each at 0 = inside its limits)."""
    from handpipe.config.hardware import load_hardware
    from handpipe.model.resolve import load_hand

    hand = load_hand(C.CONFIGS / "paper_hand.yaml")
    lines = [f"hand: {C.CONFIGS / 'paper_hand.yaml'}", f"bus: {{interface: {interface}, channel: '{channel}'}}", "actuators:"]
    for k, (j, (lo, hi)) in enumerate(zip(hand.joint_names, hand.joint_limits)):
        lines.append(f"  - {{name: {j}, kind: joint, node_id: {k + 1}, protocol: cia402, units_per_count: 1.0e-5, "
                     f"min: {lo}, max: {hi - 0.01}, max_velocity: 5.0, max_acceleration: 100.0}}")
    lines.append(f"loop: {{rate_hz: {rate}, feedback_timeout_s: 0.1, heartbeat_ms: {DRIVE_KW['heartbeat_ms']}, following_error_max: 1.0}}")
    path = tmp / f"hw-{uuid.uuid4().hex[:8]}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return load_hardware(path)


def _motion(hw, seconds: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """sin^2 over ``seconds`` [s], 10 % of each drive's range [rad]: starts and ends at rest on 0."""
    t = np.linspace(0, seconds, int(seconds * 200) + 1)
    return t, {d.name: 0.1 * (d.max - d.min) * np.sin(np.pi * t / seconds) ** 2 for d in hw.config.actuators}


#: The CPU sampler's own process (so that it holds no GIL the loop waits for): every 20 ms, the run time [ns] of
#: every thread of the given processes (/proc/<pid>/task/<tid>/schedstat) stamped with time.perf_counter()
#: (CLOCK_MONOTONIC: the same clock in every process); the samples as JSON on stdout once stdin closes.
_SAMPLER = """
import json, os, sys, threading, time
pids = json.loads(sys.argv[1])
samples, done = [], threading.Event()
def read():
    out = []
    for who, pid in pids.items():
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tids:
            try:
                with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                    run = int(f.read().split()[0])
                with open(f"/proc/{pid}/task/{tid}/comm") as f:
                    name = f.read().strip()
            except (OSError, ValueError, IndexError):
                continue
            out.append([who, int(tid), name, run])
    return out
def loop():
    while not done.is_set():
        samples.append([time.perf_counter(), read()])
        time.sleep(0.02)
threading.Thread(target=loop, daemon=True).start()
print("ready", flush=True)
sys.stdin.read()
done.set()
print(json.dumps(samples))
"""


class _CpuSampler:
    """Per-thread run time of some processes, sampled every 20 ms by a process of its own (_SAMPLER)."""

    def __init__(self, pids: dict[str, int]):
        self.proc = subprocess.Popen([sys.executable, "-c", _SAMPLER, json.dumps(pids)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None and self.proc.stdout.readline().strip() == "ready"
        self.samples: list = []

    def stop(self) -> None:
        out, _ = self.proc.communicate("")
        self.samples = [(t, {(who, tid, name): run for who, tid, name, run in threads})
                        for t, threads in json.loads(out.strip().splitlines()[-1])]

    def share(self, t0: float, t1: float, drive_thread: Optional[int] = None) -> dict[str, float]:
        """CPU of the master and of the drives between perf_counter t0 and t1 [fraction of a core].

        In one process the drives are ``drive_thread`` (their bus's receive thread, where their model runs on
        each frame) and their heartbeat senders (python-can's "Cyclic send task" threads; the master's own
        SYNC sender is stopped during the cycles); the rest is the master's.
        """
        inside = [s for s in self.samples if t0 <= s[0] <= t1]
        if len(inside) < 2:
            return {}
        (ta, a), (tb, b) = inside[0], inside[-1]
        out: dict[str, float] = {}
        for (who, tid, name), run in b.items():
            if (who, tid, name) not in a:
                continue
            frac = (run - a[(who, tid, name)]) / 1e9 / (tb - ta)
            if drive_thread is not None and (tid == drive_thread or name.startswith("Cyclic send")):
                who = "drives"
            out[who] = out.get(who, 0.0) + frac
        return out


def _log_frames(path: Path, cycles: int) -> Optional[float]:
    """Frames per second in a replay's bus log between its first and its ``cycles``-th SYNC (the cyclic ones:
    the master logs the SYNCs it sends itself; those of enabling come from canopen's cyclic sender, unlogged)."""
    import can

    stamps = [m.timestamp for m in can.BLFReader(str(path)) if not m.is_error_frame]
    syncs = [m.timestamp for m in can.BLFReader(str(path)) if m.arbitration_id == 0x80 and not m.is_error_frame]
    if cycles < 2 or len(syncs) < cycles:
        return None
    t0, t1 = syncs[0], syncs[cycles - 1]
    return sum(t0 <= s < t1 for s in stamps) / (t1 - t0)


# --- the cases ---------------------------------------------------------------------------------------


def _replay_row(case: str, rate: float, seconds: float, tmp: Path, drives_pid: Optional[int], bus, hw,
                drive_thread: Optional[int], priority: Optional[int] = None) -> dict:
    """One replay (bus: the master's, None to let replay open the config's; ``priority``: its
    realtime_priority); its row."""
    from handpipe.hil.replay import replay

    t, targets = _motion(hw, seconds)
    out = tmp / f"{case}-{int(rate)}-{uuid.uuid4().hex[:6]}"
    sampler = _CpuSampler({"master": os.getpid(), **({"drives": drives_pid} if drives_pid else {})})
    try:
        res = replay(hw, t, targets, out, bus=bus, mode="clamp",
                     **({"realtime_priority": priority} if priority is not None else {}))
    finally:
        sampler.stop()
    s, c = res.summary, res.summary["cycle"]
    t1 = s["stopped_at_perf_counter_s"]
    cpu = sampler.share(t1 - c["cycles"] / rate, t1, drive_thread)
    return {"case": case, "rate": rate, "end": res.reason, "cycles": c["cycles"], "p99_period_s": c["p99_period_s"],
            "p99_jitter": c["p99_jitter_fraction"], "missed": c["missed_cycles"], "frames_per_s": _log_frames(out / "bus.blf", c["cycles"]),
            "cpu_master": cpu.get("master"), "cpu_drives": cpu.get("drives"), "all_disabled": s["all_disabled"],
            "realtime": s.get("realtime"),
            "handpipe": str(Path(sys.modules["handpipe"].__file__ or "").parent)}


def case_replay_in_process(rate: float, seconds: float, tmp: Path, case: str = "r", priority: Optional[int] = None) -> dict:
    """(r): the replay and the drives in this process, on a python-can virtual bus; (R) with ``priority``: the
    replay under SCHED_FIFO (its loop and bus thread), the drives' threads under the ordinary scheduler (started
    under SCHED_FIFO too, the drives' SDO answers timed out during enabling beside two other jobs)."""
    import can

    from handpipe.hil.simdrive import run_drives

    channel = f"bench-{uuid.uuid4().hex}"
    hw = _hardware(tmp, rate, "virtual", channel)
    drive_bus = can.Bus(interface="virtual", channel=channel)
    host = run_drives(drive_bus, [d.node_id for d in hw.config.actuators], **DRIVE_KW)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        readers = getattr(host.network.notifier, "_readers", [])
        tid = next((r.native_id for r in readers if isinstance(r, threading.Thread)), None)
        return _replay_row(case, rate, seconds, tmp, None, bus, hw, tid, priority)
    finally:
        bus.shutdown()
        host.close()
        drive_bus.shutdown()


def case_replay_drive_process(rate: float, seconds: float, tmp: Path, case: str = "p", priority: Optional[int] = None) -> dict:
    """(p): the drives in a process of their own, udp_multicast (this process must be in a network namespace);
    (P) with ``priority``: the replay under SCHED_FIFO at it, the drive process one below."""
    from handpipe.hil.simdrive import DriveProcess

    hw = _hardware(tmp, rate, "udp_multicast", MCAST_GROUP)
    with DriveProcess("udp_multicast", MCAST_GROUP, [d.node_id for d in hw.config.actuators],
                      realtime_priority=None if priority is None else priority - 1, **DRIVE_KW) as drives:
        row = _replay_row(case, rate, seconds, tmp, drives.pid, None, hw, None, priority)
        return {**row, "drives_realtime": drives.realtime}


def case_bare(rate: float, seconds: float, tmp: Path, case: str) -> dict:
    """(b0), (b1): 17 frames a cycle from a plain python-can loop to drives enabled by raw NMT, SDO and RPDO frames."""
    import can

    from handpipe.hil.timing import SWITCH_INTERVAL_S, sleep_until, switch_interval
    from handpipe.hil.protocols import cia402 as p402
    from handpipe.hil.records import cycle_stats
    from handpipe.hil.replay import _rpdo_frame
    from handpipe.hil.simdrive import run_drives

    def plain_sleep(due: float) -> None:  # the replay's wait before issue 18 (loop_common._wait_for_cycle at a3096e5)
        now = time.perf_counter()
        if now < due:
            time.sleep(due - now)

    wait: Callable[[float], None] = plain_sleep if case == "b0" else sleep_until
    interval = sys.getswitchinterval() if case == "b0" else SWITCH_INTERVAL_S  # b1: the replay's timing
    period = 1.0 / rate
    channel = f"bench-{uuid.uuid4().hex}"
    hw = _hardware(tmp, rate, "virtual", channel)
    nodes = [d.node_id for d in hw.config.actuators]
    drive_bus = can.Bus(interface="virtual", channel=channel)
    host = run_drives(drive_bus, nodes, **DRIVE_KW)
    bus = can.Bus(interface="virtual", channel=channel)
    received = [0]
    stop = threading.Event()

    def count() -> None:
        while not stop.is_set():
            received[0] += bus.recv(0.05) is not None

    sync = can.Message(arbitration_id=0x80, data=b"", is_extended_id=False)
    try:
        for nid in nodes:  # CSP (0x6060 = 8) and the cycle period (0x1006 [us]) by expedited SDO, then NMT start
            bus.send(can.Message(arbitration_id=0x600 + nid, is_extended_id=False, data=[0x2F, 0x60, 0x60, 0, p402.MODE_CSP, 0, 0, 0]))
            bus.send(can.Message(arbitration_id=0x600 + nid, is_extended_id=False,
                                 data=[0x23, 0x06, 0x10, 0, *int(period * 1e6).to_bytes(4, "little")]))
        bus.send(can.Message(arbitration_id=0x000, is_extended_id=False, data=[0x01, 0]))
        for cmd in (p402.Command.SHUTDOWN, p402.Command.SWITCH_ON, p402.Command.ENABLE_OPERATION):
            for nid in nodes:
                bus.send(_rpdo_frame(nid, p402.controlword(cmd), 0, 0.0))
            bus.send(sync)
            time.sleep(0.05)
        if not all(host[n].state is p402.State.OPERATION_ENABLED for n in nodes):
            raise RuntimeError(f"bare loop: drives not enabled: {[host[n].state.value for n in nodes]}")
        t, targets = _motion(hw, seconds)
        counts = {d.node_id: [d.to_counts(float(x)) for x in targets[d.name]] for d in hw.config.actuators}
        n = int(seconds * rate)
        enable = p402.controlword(p402.Command.ENABLE_OPERATION)
        reader = threading.Thread(target=count, daemon=True)
        reader.start()
        sampler = _CpuSampler({"master": os.getpid()})
        starts, sent = [], 0
        t0 = time.perf_counter() + 0.01
        with switch_interval(interval):
            for k in range(n):
                due = t0 + k * period
                wait(due)
                now = time.perf_counter()
                if now - due > period:
                    continue  # late: skipped, as the replay does
                i = min(int(k / rate * 200), len(t) - 1)
                for nid in nodes:
                    bus.send(_rpdo_frame(nid, enable, counts[nid][i], 0.0))
                bus.send(sync)
                sent += len(nodes) + 1
                starts.append(now)
        t_end = time.perf_counter()
        sampler.stop()
        stop.set()
        reader.join()
        c = cycle_stats(starts, period).as_dict()
        tid = next((r.native_id for r in getattr(host.network.notifier, "_readers", []) if isinstance(r, threading.Thread)), None)
        cpu = sampler.share(t0, t_end, tid)
        return {"case": case, "rate": rate, "end": "completed", "cycles": c["cycles"], "p99_period_s": c["p99_period_s"],
                "p99_jitter": c["p99_jitter_fraction"], "missed": c["missed_cycles"], "frames_per_s": (sent + received[0]) / (t_end - t0),
                "cpu_master": cpu.get("master"), "cpu_drives": cpu.get("drives"), "all_disabled": None}
    finally:
        stop.set()
        bus.shutdown()
        host.close()
        drive_bus.shutdown()


def case_floor(rate: float, seconds: float) -> dict:
    """(f): sleep_until to each due time under SCHED_FIFO, nothing else: the host's own late cycles."""
    from handpipe.hil.records import cycle_stats
    from handpipe.hil.timing import realtime, sleep_until

    period, starts = 1.0 / rate, []
    with realtime(RT_PRIORITY) as got:
        t0 = time.perf_counter() + 0.01
        for k in range(int(seconds * rate)):
            due = t0 + k * period
            sleep_until(due)
            now = time.perf_counter()
            if now - due <= period:  # a period late: skipped, as the replay does
                starts.append(now)
    c = cycle_stats(starts, period).as_dict()
    return {"case": "f", "rate": rate, "end": "completed", "cycles": c["cycles"], "p99_period_s": c["p99_period_s"],
            "p99_jitter": c["p99_jitter_fraction"], "missed": c["missed_cycles"], "frames_per_s": None,
            "cpu_master": None, "cpu_drives": None, "realtime": got}


def master_parts(repeats: int = 7, cycles: int = 300) -> dict[str, list[float]]:
    """CPU [us per cycle, time.thread_time] of the master's per-cycle canopen work for 16 drives, one repeat a value:
    the RPDOs written and sent by canopen's ``.raw`` setters and ``transmit`` (handpipe before issue 18) against
    loop_cia402._SetpointPdo, and 16 TPDOs through canopen (with p402's own callback) read by ``.raw`` against
    loop_cia402._feedback_callback; on a virtual bus nobody reads (drained between repeats)."""
    import struct

    import can
    import canopen

    from handpipe.hil.loop_cia402 import _feedback_callback, _SetpointPdo, _Watch
    from handpipe.hil.simdrive import EDS_PATH

    channel = f"bench-{uuid.uuid4().hex}"
    bus, sink = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    out: dict[str, list[float]] = {k: [] for k in ("rpdo .raw", "rpdo _SetpointPdo", "tpdo .raw", "tpdo _feedback_callback")}
    try:
        nets = {}
        for kind in ("raw", "new"):
            net = canopen.Network(bus)
            nodes = [canopen.BaseNode402(i, str(EDS_PATH)) for i in range(1, N_DRIVES + 1)]
            watch = _Watch()
            for n in nodes:
                net.add_node(n)
                n.rpdo.read(from_od=True)
                n.tpdo.read(from_od=True)
                n._init_tpdo_values()  # p402's TPDO callback, as setup_402_state_machine adds it
                m = n.tpdo[1]
                if kind == "raw":
                    def read_raw(pdo, nid=n.id):  # what loop_cia402 read before issue 18
                        with watch.lock:
                            watch.feedback[nid] = (time.perf_counter(), int(pdo["Statusword"].raw), int(pdo["Position actual value"].raw))
                    m.add_callback(read_raw)
                else:
                    m.add_callback(_feedback_callback(watch, n.id, m))
            nets[kind] = (net, nodes, [_SetpointPdo(n) for n in nodes])
        tpdo = struct.pack("<Hi", 0x27, 12345)

        def rpdo_raw(k: int) -> None:
            for n in nets["raw"][1]:
                n.rpdo[1]["Controlword"].raw = 15
                n.rpdo[1]["Target position"].raw = 1000 + k
                n.rpdo[1].transmit()

        def rpdo_new(k: int) -> None:
            for sp in nets["new"][2]:
                sp.send(15, 1000 + k)

        def tpdos(kind: str) -> Callable[[int], None]:
            maps = [n.tpdo[1] for n in nets[kind][1]]

            def receive(_k: int) -> None:
                for m in maps:
                    m.on_message(m.cob_id, tpdo, 1.0)
            return receive

        cases = {"rpdo .raw": rpdo_raw, "rpdo _SetpointPdo": rpdo_new, "tpdo .raw": tpdos("raw"), "tpdo _feedback_callback": tpdos("new")}
        for _ in range(repeats):
            for name, fn in cases.items():
                a = time.thread_time()
                for k in range(cycles):
                    fn(k)
                out[name].append((time.thread_time() - a) / cycles * 1e6)
                while sink.recv(0) is not None:
                    pass
    finally:
        bus.shutdown()
        sink.shutdown()
    return out


def sleep_overshoot(requested_s: float, n: int = 300) -> dict[str, float]:
    """time.sleep(requested_s) minus what was asked [s]: median, p99, max over n calls."""
    over = []
    for _ in range(n):
        a = time.perf_counter()
        time.sleep(requested_s)
        over.append(time.perf_counter() - a - requested_s)
    o = np.array(over)
    return {"requested_s": requested_s, "median_s": float(np.median(o)), "p99_s": float(np.percentile(o, 99)), "max_s": float(o.max())}


# --- running the cases in the right place --------------------------------------------------------------


def _worker(case: str, rates: list[float], seconds: float, env: Optional[dict] = None, netns: Optional[list[str]] = None) -> list[dict]:
    """Run ``case`` at ``rates`` in a child interpreter (in a network namespace with ``netns``); its rows."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", case, "--rates", ",".join(f"{r:g}" for r in rates),
           "--seconds", f"{seconds:g}"]
    if netns:
        script = "ip link set lo up multicast on && ip route add 224.0.0.0/4 dev lo && exec " + " ".join(f"'{c}'" for c in cmd)
        cmd = [*netns, "bash", "-c", script]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=C.ROOT, timeout=600)
    if res.returncode != 0:  # a run that did not get going (an enable that timed out): a row that says so
        last = (res.stderr.strip().splitlines() or ["?"])[-1]
        print(f"case {case} at {rates} Hz failed: {last}", file=sys.stderr)
        return [{"case": case, "rate": r, "end": "error", "error": last, "cycles": 0, "p99_period_s": float("nan"),
                 "p99_jitter": float("nan"), "missed": -1, "frames_per_s": None, "cpu_master": None, "cpu_drives": None}
                for r in rates]
    return json.loads(res.stdout.strip().splitlines()[-1])


def _tree_at(rev: str, tmp: Path) -> Path:
    """handpipe/ as of git revision ``rev``, unpacked into tmp (for PYTHONPATH)."""
    root = tmp / f"handpipe-{rev}"
    root.mkdir()
    archive = subprocess.run(["git", "archive", rev, "handpipe"], cwd=C.ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(root)], input=archive, check=True)
    return root


def _run_worker(case: str, rates: list[float], seconds: float) -> list[dict]:
    logging.getLogger("canopen").setLevel(logging.ERROR)
    tmp = Path(tempfile.mkdtemp(prefix="handpipe-bench-hil-"))
    rows = []
    for rate in rates:
        if case == "f":
            rows.append(case_floor(rate, seconds))
        elif case in ("b0", "b1"):
            rows.append(case_bare(rate, seconds, tmp, case))
        elif case in ("p", "P"):
            rows.append(case_replay_drive_process(rate, seconds, tmp, case, RT_PRIORITY if case == "P" else None))
        else:
            rows.append(case_replay_in_process(rate, seconds, tmp, case, RT_PRIORITY if case == "R" else None))
    shutil.rmtree(tmp, ignore_errors=True)
    return rows


def _load() -> dict[str, Any]:
    """The load average and the busiest other processes right now (what else ran beside the benchmark)."""
    la = Path("/proc/loadavg").read_text().split()[:3]
    ps = subprocess.run(["ps", "-eo", "pid,pcpu,args", "--sort=-pcpu"], capture_output=True, text=True).stdout.splitlines()[1:]
    mine = {os.getpid(), os.getppid()}
    busy = [line.strip()[:100] for line in ps if line.split()[0].isdigit() and int(line.split()[0]) not in mine
            and float(line.split()[1]) >= 20.0]
    return {"loadavg": [float(x) for x in la], "busy": busy[:5]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rates", default="100,200,250,265,300,500")
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--cases", default="f,b0,b1,r,p,R,P", help="of f, b0, b1, r, p, R, P (a: with --against)")
    p.add_argument("--against", metavar="REV", help="also (a): the in-process replay with handpipe as of this git revision")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    rates = [float(r) for r in a.rates.split(",")]
    if a.worker:
        print(json.dumps(_run_worker(a.worker, rates, a.seconds)))
        return 0
    if a.quick:
        rates, a.seconds, a.repeats = [100.0, 200.0], 0.3, 1
    cases = [c for c in a.cases.split(",") if c]
    if a.against:
        cases.append("a")
    from handpipe.hil.bus import netns_prefix

    netns, why = netns_prefix() if {"p", "P"} & set(cases) else ([], "")
    tmp = Path(tempfile.mkdtemp(prefix="handpipe-bench-hil-"))
    against_env = None
    if a.against:
        tree = _tree_at(a.against, tmp)
        against_env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), os.environ.get("PYTHONPATH", "")])}
    env = C.environment()
    overshoot = [sleep_overshoot(s) for s in (1.0 / 265 - 0.0002, 0.001)]
    parts = master_parts(repeats=1 if a.quick else 7)
    rows: list[dict] = []
    loads = [_load()]
    for rep in range(a.repeats):
        for rate in rates:  # interleaved: every case at one rate, then the next rate
            for case in cases:
                if case in ("p", "P") and not netns:
                    continue
                got = (_worker(case, [rate], a.seconds, netns=netns) if case in ("p", "P")
                       else _worker("a", [rate], a.seconds, env=against_env) if case == "a"
                       else _worker(case, [rate], a.seconds))
                rows += [{**r, "repeat": rep} for r in got]
        loads.append(_load())
    shutil.rmtree(tmp, ignore_errors=True)

    theoretical = 1_000_000 / BITS_PER_FRAME
    print(C.format_environment(env))
    print(f"{N_DRIVES} drives, {a.seconds:g} s per rate, {a.repeats} repeat(s); a classic 1 Mbit/s CAN bus carries at most "
          f"{theoretical:.0f} frames/s; command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    for o in overshoot:
        print(f"time.sleep({o['requested_s'] * 1e3:.2f} ms) overshoot: median {o['median_s'] * 1e6:.0f} us, p99 {o['p99_s'] * 1e6:.0f} us, "
              f"max {o['max_s'] * 1e6:.0f} us")
    print("the master's canopen work per cycle for 16 drives, CPU [us], median (range) of the repeats: " + "; ".join(
        f"{k} {np.median(v):.0f} ({min(v):.0f}-{max(v):.0f})" for k, v in parts.items()))
    print("load average before / after each repeat: " + ", ".join("/".join(f"{x:.2f}" for x in ld["loadavg"]) for ld in loads))
    for k, ld in enumerate(loads):
        if ld["busy"]:
            print(f"  other processes above 20 % CPU {'before repeat 1' if k == 0 else f'after repeat {k}'}: " + "; ".join(ld["busy"]))
    if {"p", "P"} & set(cases) and not netns:
        print(f"(p), (P) skipped: {why}")
    if a.against:
        print(f"(a) = handpipe at {a.against}")
    print()

    def pct(x: Optional[float]) -> str:
        return "-" if x is None else f"{x:.0%}"

    table = []
    for r in rows:
        fps = r["frames_per_s"]
        table.append([r["repeat"] + 1, f"{r['rate']:g}", f"({r['case']}) {CASES[r['case']]}", r["end"], f"{r['p99_period_s'] * 1e3:.3f}",
                      f"{r['p99_jitter']:.1%}", r["missed"], "-" if fps is None else f"{fps:.0f}",
                      "-" if fps is None else f"{fps / theoretical:.0%}", pct(r["cpu_master"]), pct(r["cpu_drives"])])
    print(C.table(["rep", "rate [Hz]", "case", "end", "p99 period [ms]", "p99 jitter", "missed", "frames/s", "of 1 Mbit/s",
                   "CPU master", "CPU drives"], table, align="rrllrrrrrrr"))
    print("\nthe rates with p99 jitter < 10 % and no missed cycle in every repeat, and the p99 jitter at each rate "
          "(range over the repeats; ratio: median of the repeats over (b0)'s at that rate, same run):")
    for case in cases:
        mine = [r for r in rows if r["case"] == case]
        if not mine:
            continue
        ok = [rate for rate in rates if all(r["end"] == "completed" and r["p99_jitter"] < 0.10 and r["missed"] == 0
                                            for r in mine if r["rate"] == rate)]
        parts = []
        for rate in rates:
            js = [r["p99_jitter"] for r in mine if r["rate"] == rate]
            base = [r["p99_jitter"] for r in rows if r["case"] == "b0" and r["rate"] == rate]
            missed = [r["missed"] for r in mine if r["rate"] == rate]
            ratio = f", {np.median(js) / np.median(base):.2f}x (b0)" if base and case != "b0" and np.median(base) > 0 else ""
            parts.append(f"{rate:g} Hz {min(js):.1%}-{max(js):.1%} (missed {min(missed)}-{max(missed)}{ratio})")
        print(f"  ({case}) {CASES[case]}: " + (", ".join(f"{r:g}" for r in ok) + " Hz" if ok else "none") + "; " + "; ".join(parts))
    C.write_json(a.json, {"environment": env, "command": sys.argv, "sleep_overshoot": overshoot, "master_parts_us": parts,
                          "load": loads, "rows": rows,
                          "netns": netns or why})
    return 0


if __name__ == "__main__":
    sys.exit(main())
