"""Simulation speed: the tendon-driven five-finger hand against raw PyBullet stepping, in one run.

    .venv/bin/python benchmarks/bench_simulate.py            # 3000 steps x 5 repeats
    .venv/bin/python benchmarks/bench_simulate.py --quick

Cases, all on the human hand's URDF (20 joints, 26 links), PyBullet DIRECT, dt = 1 ms, gravity:
  (a) raw: loadURDF + stepSimulation only, no Python work per step (the baseline); joints start
      mid-range and gravity is off, so no joint-limit constraint is ever active (the cheapest step)
  (a2) the same with gravity on: the idle fingers fall onto their limits (shows what limits cost)
  (b) raw + Python PD: getJointStates, one numpy PD, setJointMotorControlArray(TORQUE_CONTROL)
  (c) handpipe, tendon drive: its 25 tendons pull (FDPs of all fingers pulled in), tensions,
      R(q)^T f, implicit springs/damping via Pinocchio CRBA + RNEA, TORQUE_CONTROL, recording at 100 Hz
  (d) as (c) with physics.substeps = 8: the tendons and the controller run at 1 kHz, PyBullet
      integrates at 8 kHz with the torques held (control decimation); counted in physics steps
  (a8) raw stepping at the same 0.125 ms physics step, no limits active (the baseline of (d))
Ratio = physics steps/s of the case over those of its raw baseline. The target is >= 0.5: the
tendon work costs no more than the stepping itself.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

EXPERIMENT = """
name: bench_tendon
hand: {hand}
units: mm
angles: deg
physics: {{dt: 0.001, duration: {duration}, substeps: {substeps}}}
drive:
  mode: tendon
  interpolation: linear
  keyframes:
    - {{t: 0, pull: {{}}}}
    - {{t: {duration}, pull: {{index_fdp: 15, middle_fdp: 15, ring_fdp: 15, little_fdp: 15, thumb_fpl: 10}}}}
outputs: {{rate: 100}}
"""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", metavar="PATH")
    a = p.parse_args(argv)
    if a.quick:
        a.steps, a.repeats = 300, 1

    from handpipe.build import build
    from handpipe.resolve import load_hand
    from handpipe.simulate.engine import import_pybullet, simulate
    from handpipe.simulate.experiment import load_experiment

    pb = import_pybullet()
    tmp = Path(tempfile.mkdtemp(prefix="handpipe-bench-sim-"))
    hand = load_hand(C.CONFIGS / "human_hand.yaml")
    urdf = build(hand, tmp / "build").urdf
    duration = a.steps / 1000.0
    (tmp / "exp.yaml").write_text(EXPERIMENT.format(hand=C.CONFIGS / "human_hand.yaml", duration=duration, substeps=1))
    exp = load_experiment(tmp / "exp.yaml")
    (tmp / "exp8.yaml").write_text(EXPERIMENT.format(hand=C.CONFIGS / "human_hand.yaml", duration=duration / 8, substeps=8))
    exp8 = load_experiment(tmp / "exp8.yaml")

    def raw(pd: bool, gravity: bool = True, dt: float = 0.001) -> float:
        c = pb.connect(pb.DIRECT)
        pb.setPhysicsEngineParameter(fixedTimeStep=dt, numSolverIterations=50, physicsClientId=c)
        pb.setGravity(0, 0, -9.81 if gravity else 0.0, physicsClientId=c)
        body = pb.loadURDF(str(urdf), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        joints = [i for i in range(pb.getNumJoints(body, physicsClientId=c)) if pb.getJointInfo(body, i, physicsClientId=c)[2] == pb.JOINT_REVOLUTE]
        pb.setJointMotorControlArray(body, joints, pb.VELOCITY_CONTROL, forces=[0.0] * len(joints), physicsClientId=c)
        for j in joints:
            lo, hi = pb.getJointInfo(body, j, physicsClientId=c)[8:10]
            pb.resetJointState(body, j, (lo + hi) / 2, 0.0, physicsClientId=c)
        kp, kd = np.full(len(joints), 0.05), np.full(len(joints), 0.001)
        t0 = C.now_ns()
        for _ in range(a.steps):
            if pd:
                st = pb.getJointStates(body, joints, physicsClientId=c)
                q = np.array([s[0] for s in st]); qd = np.array([s[1] for s in st])
                tau = kp * (0.3 - q) - kd * qd
                pb.setJointMotorControlArray(body, joints, pb.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
        dt = (C.now_ns() - t0) / 1e9
        pb.disconnect(c)
        return a.steps / dt

    def ours(e=exp, substeps: int = 1) -> float:  # type: ignore[no-untyped-def]
        res = simulate(e, urdf)
        return res.steps * substeps / res.wall_s

    r_raw, r_raw_g, r_pd, r_ours, r_raw8, r_ours8 = [], [], [], [], [], []
    for _ in range(a.repeats):  # interleaved, so machine noise hits all cases alike
        r_raw.append(raw(False, gravity=False))
        r_raw_g.append(raw(False))
        r_pd.append(raw(True))
        r_ours.append(ours())
        r_raw8.append(raw(False, gravity=False, dt=0.000125))
        r_ours8.append(ours(exp8, 8))
    base = C.median(r_raw)
    rows = [
        ["(a) raw PyBullet stepSimulation, no limits active", base, 1.0],
        ["(a2) raw, gravity on: fingers resting on limits", C.median(r_raw_g), C.median(r_raw_g) / base],
        ["(b) raw + Python PD (states, numpy, TORQUE_CONTROL)", C.median(r_pd), C.median(r_pd) / base],
        ["(c) handpipe tendon drive, 25 tendons, recording", C.median(r_ours), C.median(r_ours) / base],
        ["(a8) raw PyBullet at a 0.125 ms step, no limits active", C.median(r_raw8), 1.0],
        ["(d) handpipe tendon drive, control 1 kHz, physics 8 kHz", C.median(r_ours8), C.median(r_ours8) / C.median(r_raw8)],
    ]
    env = C.environment()
    print(C.format_environment(env))
    print(f"{a.steps} steps x {a.repeats} repeats (interleaved); medians of steps/s\n")
    print(C.table(["case", "physics steps/s", "ratio vs raw"], [[r[0], f"{r[1]:.0f}", f"{r[2]:.2f}"] for r in rows], align="lrr"))
    C.write_json(a.json, {"environment": env, "rows": [dict(zip(["case", "steps_per_s", "ratio"], r)) for r in rows]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
