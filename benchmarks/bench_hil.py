"""HIL cycle rate: 16 simulated CiA 402 drives on a python-can virtual bus, in one process.

    .venv/bin/python benchmarks/bench_hil.py              # rates 100..1000 Hz, 1 s each
    .venv/bin/python benchmarks/bench_hil.py --quick

For each cycle rate, one replay of a slow sine on all 16 joints of the paper hand
(16 RPDOs + 1 SYNC out, 16 TPDOs back per cycle). Reported: p99 period, the p99
jitter as a fraction of the period, missed cycles, and the frames/s on the bus
against the theoretical frame rate of a 1 Mbit/s classic CAN bus (a frame with
6 data bytes and 11-bit identifier: 44 + 8*6 = 92 bits + up to 19 stuff bits +
3 interframe bits = 114 bits, so at most ~8770 frames/s). The highest rate with
p99 jitter under 10 % of the period is the answer.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import uuid
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

BITS_PER_FRAME = 114


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rates", default="100,200,300,500,750,1000")
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", metavar="PATH")
    a = p.parse_args(argv)
    if a.quick:
        a.rates, a.seconds = "100,200", 0.3
    import logging

    import can

    from handpipe.config.hardware import load_hardware
    from handpipe.hil.replay import replay
    from handpipe.hil.simdrive import run_drives
    from handpipe.model.resolve import load_hand

    logging.getLogger("canopen").setLevel(logging.ERROR)
    hand = load_hand(C.CONFIGS / "paper_hand.yaml")
    tmp = Path(tempfile.mkdtemp(prefix="handpipe-bench-hil-"))
    rows = []
    for rate in [float(r) for r in a.rates.split(",")]:
        lines = [f"hand: {C.CONFIGS / 'paper_hand.yaml'}", "bus: {interface: virtual, channel: bench}", "actuators:"]
        for k, (j, (lo, hi)) in enumerate(zip(hand.joint_names, hand.joint_limits)):
            lines.append(
                f"  - {{name: {j}, kind: joint, node_id: {k + 1}, protocol: cia402, units_per_count: 1.0e-5, "
                f"min: {lo + 0.01}, max: {hi - 0.01}, max_velocity: 5.0, max_acceleration: 100.0}}"
            )
        lines.append(f"loop: {{rate_hz: {rate}, feedback_timeout_s: 0.1, heartbeat_ms: 100, following_error_max: 1.0}}")
        (tmp / "hw.yaml").write_text("\n".join(lines) + "\n")
        hw = load_hardware(tmp / "hw.yaml")
        t = np.linspace(0, a.seconds, int(a.seconds * 200) + 1)
        targets = {}
        for d in hw.config.actuators:
            mid = 0.5 * (d.min + d.max)
            amp = 0.1 * (d.max - d.min)
            targets[d.name] = np.clip(mid * 0 + amp * np.sin(2 * np.pi * t / a.seconds) * np.minimum(1, t / 0.2) ** 2, d.min, d.max)
        channel = f"bench-{uuid.uuid4().hex}"
        drive_bus = can.Bus(interface="virtual", channel=channel)
        host = run_drives(drive_bus, [d.node_id for d in hw.config.actuators], heartbeat_ms=100,
                          following_error_window=10_000_000, max_speed_counts_s=100_000_000)
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            res = replay(hw, t, targets, tmp / f"r{int(rate)}", bus=bus, mode="clamp")
        finally:
            bus.shutdown()
            host.close()
            drive_bus.shutdown()
        c = res.summary["cycle"]
        frames_per_s = 33 * c["cycles"] / max(c["cycles"] / rate, 1e-9)
        rows.append([rate, res.reason, c["p99_period_s"] * 1e3, c["p99_jitter_fraction"], c["missed_cycles"], frames_per_s])
    theoretical = 1_000_000 / BITS_PER_FRAME
    ok = [r for r in rows if r[1] == "completed" and r[3] is not None and r[3] < 0.10 and r[4] == 0]
    env = C.environment()
    print(C.format_environment(env))
    print(f"16 drives, {a.seconds:g} s per rate; a classic 1 Mbit/s CAN bus carries at most {theoretical:.0f} frames/s\n")
    print(C.table(
        ["rate [Hz]", "end", "p99 period [ms]", "p99 jitter", "missed", "frames/s", "of 1 Mbit/s"],
        [[f"{r[0]:g}", r[1], f"{r[2]:.3f}", f"{r[3]:.1%}", r[4], f"{r[5]:.0f}", f"{r[5] / theoretical:.0%}"] for r in rows],
        align="rlrrrrr",
    ))
    best = max((r[0] for r in ok), default=None)
    print(f"\nhighest rate with p99 jitter < 10% and no missed cycle: {best:g} Hz" if best else "\nno rate met the jitter bound")
    C.write_json(a.json, {"environment": env, "rows": rows, "best_hz": best})
    json.dumps(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
