"""Simulation speed: the tendon-driven five-finger hand against raw PyBullet stepping, in one run.

    .venv/bin/python benchmarks/bench_simulate.py            # 3000 steps x 5 repeats
    .venv/bin/python benchmarks/bench_simulate.py --quick

Cases, all on the human hand's URDF (20 joints, 26 links), PyBullet DIRECT, dt = 1 ms:
  (a) raw: the very world handpipe's simulation builds for this experiment (same PyBullet
      settings: gravity, solver iterations, deterministic pairs, motors off), stepSimulation only,
      no Python work per step (the baseline: "the stepping itself")
  (a1) raw: plain loadURDF, gravity off, joints mid-range, so no joint-limit constraint is ever
      active (the cheapest possible step, for scale)
  (a2) as (a1) with gravity on (the upright fingers stay mostly off their limits)
  Note: (a) starts, like the experiment, at the reference posture q = 0, where the PIP and DIP
  joints sit on their lower limits: Bullet then solves limit constraints on every step, which is
  what makes a step of this world cost about 100 us instead of 20-50 us.
  (b) raw + Python PD: getJointStates, one numpy PD, setJointMotorControlArray(TORQUE_CONTROL)
  (c) handpipe, tendon drive: its 25 tendons pull (FDPs of all fingers pulled in), tensions,
      R(q)^T f, implicit springs/damping via Pinocchio CRBA + RNEA, TORQUE_CONTROL, recording at 100 Hz
  (d) as (c) with physics.substeps = 8: the tendons and the controller run at 1 kHz, PyBullet
      integrates at 8 kHz with the torques held (control decimation); counted in physics steps
  (a8) raw stepping of handpipe's world with the same 8 substeps (the baseline of (d))
  (c0) as (c) without the physics health (simulate(health=False)): what the health costs
  (e) the shipped power grasp (gripper, a can on a table, contacts from 0.14 s on), its first
      2 s, with the physics health; (e0) the same without it
Health cost = 1 - (c)/(c0) and 1 - (e)/(e0): the share of the step rate the health takes (target <= 10 %).
  (m-raw) MuJoCo: mj_step only, on the very model handpipe's MuJoCo world builds for (c) (the
      exported MJCF with handpipe's changes: passive forces off, stiff couplings and limits)
  (m) handpipe tendon drive as (c), in MuJoCo (physics.engine: mujoco); ratio vs (m-raw)
  (me-raw), (me) the same for the power grasp's first 2 s (contacts)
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

    from handpipe.compile.build import build
    from handpipe.model.resolve import load_hand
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

    def raw_world(e=exp, substeps: int = 1) -> float:  # type: ignore[no-untyped-def]
        from handpipe.simulate.pybullet_world import PybulletWorld

        world = PybulletWorld(e, urdf)
        t0 = C.now_ns()
        for _ in range(a.steps // substeps):
            world.p.stepSimulation(physicsClientId=world.cid)
        dt = (C.now_ns() - t0) / 1e9
        world.close()
        return (a.steps // substeps) * substeps / dt

    def ours(e=exp, substeps: int = 1, health: bool = True, model=urdf) -> float:  # type: ignore[no-untyped-def]
        res = simulate(e, model, health=health)
        return res.steps * substeps / res.wall_s

    import dataclasses

    grasp = load_experiment(C.ROOT / "configs" / "experiments" / "power_grasp.yaml")
    grasp = dataclasses.replace(grasp, duration=min(2.0, a.steps / 1000.0 * 2 / 3))
    grasp_urdf = build(grasp.hand, tmp / "grasp_build").urdf

    r_world, r_world8, r_raw, r_raw_g, r_pd, r_ours, r_ours8 = [], [], [], [], [], [], []
    r_ours0, r_grasp, r_grasp0 = [], [], []
    r_mraw, r_mj, r_meraw, r_me = [], [], [], []
    exp_mj = dataclasses.replace(exp, engine="mujoco")
    grasp_mj = dataclasses.replace(grasp, engine="mujoco")

    def raw_mujoco(e, model) -> float:  # type: ignore[no-untyped-def]
        from handpipe.compile.build import MJCF_NAME
        from handpipe.simulate.mujoco_world import MujocoWorld

        world = MujocoWorld(e, Path(model).parent / MJCF_NAME)
        import mujoco

        n = int(round(e.duration / e.dt))
        t0 = C.now_ns()
        for _ in range(n):
            mujoco.mj_step(world.m, world.d)
        dt = (C.now_ns() - t0) / 1e9
        world.close()
        return n / dt
    for _ in range(a.repeats):  # interleaved, so machine noise hits all cases alike
        r_world.append(raw_world())
        r_world8.append(raw_world(exp8, 8))
        r_raw.append(raw(False, gravity=False))
        r_raw_g.append(raw(False))
        r_pd.append(raw(True))
        r_ours.append(ours())
        r_ours8.append(ours(exp8, 8))
        r_ours0.append(ours(health=False))
        r_grasp.append(ours(grasp, model=grasp_urdf))
        r_grasp0.append(ours(grasp, model=grasp_urdf, health=False))
        r_mraw.append(raw_mujoco(exp_mj, urdf))
        r_mj.append(ours(exp_mj))
        r_meraw.append(raw_mujoco(grasp_mj, grasp_urdf))
        r_me.append(ours(grasp_mj, model=grasp_urdf))
    base = C.median(r_world)
    base8 = C.median(r_world8)
    rows = [
        ["(a) raw stepping of handpipe's own world for this experiment", base, 1.0],
        ["(a1) raw loadURDF, gravity off, no limit active (for scale)", C.median(r_raw), C.median(r_raw) / base],
        ["(a2) raw loadURDF, gravity on, joints start mid-range", C.median(r_raw_g), C.median(r_raw_g) / base],
        ["(b) raw + Python PD (states, numpy, TORQUE_CONTROL)", C.median(r_pd), C.median(r_pd) / base],
        ["(c) handpipe tendon drive, 25 tendons, recording", C.median(r_ours), C.median(r_ours) / base],
        ["(a8) raw stepping of handpipe's world, 8 substeps per step", base8, 1.0],
        ["(d) handpipe tendon drive, control 1 kHz, physics 8 kHz", C.median(r_ours8), C.median(r_ours8) / base8],
        ["(c0) as (c) without the physics health", C.median(r_ours0), C.median(r_ours0) / base],
        ["(e0) power grasp (contacts), without the physics health", C.median(r_grasp0), 1.0],
        ["(e) power grasp (contacts), with the physics health", C.median(r_grasp), C.median(r_grasp) / C.median(r_grasp0)],
        ["(m-raw) MuJoCo: mj_step of handpipe's model for (c)", C.median(r_mraw), 1.0],
        ["(m) handpipe tendon drive as (c), in MuJoCo", C.median(r_mj), C.median(r_mj) / C.median(r_mraw)],
        ["(me-raw) MuJoCo: mj_step of the power grasp's model", C.median(r_meraw), 1.0],
        ["(me) power grasp in MuJoCo", C.median(r_me), C.median(r_me) / C.median(r_meraw)],
    ]
    env = C.environment()
    print(C.format_environment(env))
    print(f"{a.steps} steps x {a.repeats} repeats (interleaved); medians of steps/s\n")
    print(C.table(["case", "physics steps/s", "ratio vs raw"], [[r[0], f"{r[1]:.0f}", f"{r[2]:.2f}"] for r in rows], align="lrr"))
    cost_c = 1 - C.median(r_ours) / C.median(r_ours0)
    cost_e = 1 - C.median(r_grasp) / C.median(r_grasp0)
    print(f"\nphysics health cost: {100 * cost_c:.1f} % of the step rate on (c), {100 * cost_e:.1f} % on the power grasp (e)")
    C.write_json(a.json, {"environment": env, "rows": [dict(zip(["case", "steps_per_s", "ratio"], r)) for r in rows]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
