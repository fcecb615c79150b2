"""Tendon kinematics and forward statics, each against a baseline timed in the same run.

    .venv/bin/python benchmarks/bench_tendons.py            # 500 postures x 7 repeats, 7 solves
    .venv/bin/python benchmarks/bench_tendons.py --quick    # smoke run

Cases:
  (a) lengths + moment arms of all 25 tendons of the human hand (pulley routing), per posture
  (b) lengths + moment arms of the gripper's 3 via-point tendons (Pinocchio Jacobians), per posture
  (b0) baseline for (b): raw pin.forwardKinematics + computeJointJacobians + updateFramePlacements
       on the same model, the Pinocchio work any Jacobian-based method needs
  (c) one forward-statics solve: gripper, motor "close" pulls 15 mm (via points, 6 joints)
  (d) one forward-statics solve: human hand, index FDP pulls 20 mm, other tendons slack (20 joints)
  (c0)/(d0) baseline: one evaluation of the same energy and gradient (what the optimiser calls);
       the ratio is the solve's cost in energy evaluations
  (e) lengths + moment arms of the friction finger's 2 tendons (via points and 3 cylinder wraps), per posture
  (e0) baseline for (e): MuJoCo's mj_kinematics + mj_comPos + mj_tendon on the exported MJCF of the
       same hand (lengths and the tendon Jacobian, the same quantities)
  (f) (e) plus the friction along the routes (contact angles, R_eff), per posture
  (g) (e) for all postures in one call, TendonKinematics.evaluate_batch (issue 18), per posture
  (h) (b) for all postures in one call, evaluate_batch, per posture
  (h0) baseline for (h): MuJoCo's mj_kinematics + mj_comPos + mj_tendon on the gripper's exported MJCF
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--postures", type=int, default=500)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--solves", type=int, default=7)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", metavar="PATH")
    a = p.parse_args(argv)
    if a.quick:
        a.postures, a.repeats, a.solves = 50, 2, 2

    import pinocchio as pin

    from handpipe.model.resolve import load_hand
    from handpipe.model.statics import Statics
    from handpipe.model.tendons import TendonKinematics

    human = TendonKinematics(load_hand(C.CONFIGS / "human_hand.yaml"))
    grip = TendonKinematics(load_hand(C.CONFIGS / "gripper3.yaml"))
    rng = np.random.default_rng(0)

    def postures(kin):  # type: ignore[no-untyped-def]
        lim = kin.hand.joint_limits
        return list(rng.uniform(lim[:, 0], lim[:, 1], size=(a.postures, len(lim))))

    Qh, Qg = postures(human), postures(grip)
    model, data = grip.pin.model, grip.pin.data
    Qg_pin = [grip.pin.to_pinocchio_q(q) for q in Qg]

    def raw(qp):  # type: ignore[no-untyped-def]
        pin.forwardKinematics(model, data, qp)
        pin.computeJointJacobians(model, data, qp)
        pin.updateFramePlacements(model, data)

    t_a = C.per_call_us(human.evaluate, Qh, a.repeats)
    t_b = C.per_call_us(grip.evaluate, Qg, a.repeats)
    t_b0 = C.per_call_us(raw, Qg_pin, a.repeats)

    sg, sh = Statics(grip), Statics(human)
    slack = [t for t in human.hand.tendon_names if t != "index_fdp"]

    def solve_grip(_):  # type: ignore[no-untyped-def]
        return sg.forward({"close": 0.015})

    def solve_human(_):  # type: ignore[no-untyped-def]
        return sh.forward({"index_fdp": 0.02}, slack=slack)

    def energy_eval(kin, st):  # type: ignore[no-untyped-def]
        def f(q):  # type: ignore[no-untyped-def]
            L, R = kin.evaluate(q)
            return 0.5 * float(st.k @ q**2), st.k * q - R.T @ np.zeros(len(L))
        return f

    t_c = C.per_call_us(solve_grip, range(a.solves), 1)
    t_d = C.per_call_us(solve_human, range(a.solves), 1)
    t_c0 = C.per_call_us(energy_eval(grip, sg), Qg, a.repeats)
    t_d0 = C.per_call_us(energy_eval(human, sh), Qh, a.repeats)
    res_c, res_d = solve_grip(None), solve_human(None)

    fing = TendonKinematics(load_hand(C.CONFIGS / "friction_finger.yaml"))
    Qf = postures(fing)
    mj_tendons, Qf_mj = _mujoco_tendons(fing, Qf)
    mj_grip, Qg_mj = _mujoco_tendons(grip, Qg)

    sigma = np.ones(len(fing.hand.tendons))
    t_e = C.per_call_us(fing.evaluate, Qf, a.repeats)
    t_e0 = C.per_call_us(mj_tendons, Qf_mj, a.repeats)
    t_f = C.per_call_us(lambda q: fing.friction(q, sigma), Qf, a.repeats)
    Qf_all, Qg_all = np.array(Qf), np.array(Qg)
    t_g = [t / len(Qf) for t in C.per_call_us(fing.evaluate_batch, [Qf_all], a.repeats)]
    t_h = [t / len(Qg) for t in C.per_call_us(grip.evaluate_batch, [Qg_all], a.repeats)]
    t_h0 = C.per_call_us(mj_grip, Qg_mj, a.repeats)
    err = _max_error(fing, Qf_all[:50], Qf_mj[:50], mj_tendons)
    err_g = _max_error(grip, Qg_all[:50], Qg_mj[:50], mj_grip)

    rows = [
        ["(a) human hand: 25 pulley tendons, l + R", C.median(t_a), "us/posture", None, ""],
        ["(b) gripper: 3 via-point tendons, l + R", C.median(t_b), "us/posture", C.median(t_b) / C.median(t_b0), "vs (b0)"],
        ["(b0) raw pin FK + joint Jacobians + frames", C.median(t_b0), "us/posture", 1.0, ""],
        ["(c) forward statics, gripper close 15 mm", C.median(t_c) / 1e3, "ms/solve", C.median(t_c) / C.median(t_c0), f"vs (c0); {'converged' if res_c.converged else 'NOT converged'}"],
        ["(c0) one energy + gradient evaluation, gripper", C.median(t_c0), "us", 1.0, ""],
        ["(d) forward statics, human index_fdp 20 mm", C.median(t_d) / 1e3, "ms/solve", C.median(t_d) / C.median(t_d0), f"vs (d0); {'converged' if res_d.converged else 'NOT converged'}"],
        ["(d0) one energy + gradient evaluation, human", C.median(t_d0), "us", 1.0, ""],
        ["(e) friction finger: 2 tendons, 3 cylinder wraps, l + R", C.median(t_e), "us/posture", C.median(t_e) / C.median(t_e0), f"vs (e0); max |l - ten_length| {err:.1e} m"],
        ["(e0) MuJoCo mj_kinematics + mj_comPos + mj_tendon", C.median(t_e0), "us/posture", 1.0, ""],
        ["(f) (e) + friction along the routes (R_eff)", C.median(t_f), "us/posture", C.median(t_f) / C.median(t_e0), "vs (e0)"],
        ["(g) (e), all postures in one evaluate_batch", C.median(t_g), "us/posture", C.median(t_g) / C.median(t_e0), f"vs (e0); max |l - ten_length|, |R + ten_J| {err:.1e} m"],
        ["(h) (b), all postures in one evaluate_batch", C.median(t_h), "us/posture", C.median(t_h) / C.median(t_h0), f"vs (h0); max |l - ten_length|, |R + ten_J| {err_g:.1e} m"],
        ["(h0) MuJoCo tendons of the gripper's MJCF", C.median(t_h0), "us/posture", 1.0, ""],
    ]
    env = C.environment()
    print(C.format_environment(env))
    print(f"{a.postures} seeded postures x {a.repeats} repeats; {a.solves} solves each; medians\n")
    print(C.table(
        ["case", "median", "unit", "ratio", "note"],
        [[r[0], f"{r[1]:.3f}", r[2], f"{r[3]:.1f}x" if r[3] is not None else "", r[4]] for r in rows],
        align="lrlrl",
    ))
    C.write_json(a.json, {"environment": env, "rows": [dict(zip(["case", "value", "unit", "ratio", "note"], r)) for r in rows]})
    return 0


def _mujoco_tendons(kin, Q):  # type: ignore[no-untyped-def]
    """MuJoCo's mj_kinematics + mj_comPos + mj_tendon on the hand's exported MJCF, and each
    posture as its qpos: what (e0) and (h0) time."""
    import tempfile

    import mujoco

    from handpipe.compile.build import build

    with tempfile.TemporaryDirectory() as tmp:
        art = build(kin.hand, Path(tmp) / "build")
        model = mujoco.MjModel.from_xml_path(str(art.out_dir / "hand.mjcf.xml"))
    data = mujoco.MjData(model)
    adr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in kin.hand.joint_names]
    dof = [model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in kin.hand.joint_names]
    rows = []
    for q in Q:
        qpos = np.zeros(model.nq)
        qpos[adr] = q
        rows.append(qpos)

    def run(qpos):  # type: ignore[no-untyped-def]
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_tendon(model, data)

    run.model, run.data, run.dof = model, data, dof  # type: ignore[attr-defined]
    return run, rows


def _dense_ten_J(model, data) -> np.ndarray:  # type: ignore[no-untyped-def]
    """MuJoCo's tendon Jacobian dl/dq (ntendon, nv), dense (MuJoCo 3 may keep it sparse)."""
    import mujoco

    if data.ten_J.size == model.ntendon * model.nv:
        return data.ten_J.reshape(model.ntendon, model.nv)
    J = np.zeros((model.ntendon, model.nv))
    mujoco.mju_sparse2dense(J, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr, model.ten_J_colind)
    return J


def _max_error(kin, Q, Q_mj, mj) -> float:  # type: ignore[no-untyped-def]
    """Largest difference of evaluate_batch's lengths and moment arms from MuJoCo's (ten_length,
    -ten_J) over the postures [m]: the batched numbers checked before they are timed."""
    L, R = kin.evaluate_batch(Q)
    err = 0.0
    for k, qpos in enumerate(Q_mj):
        mj(qpos)
        J = _dense_ten_J(mj.model, mj.data)[:, mj.dof]
        err = max(err, float(np.abs(mj.data.ten_length - L[k]).max()), float(np.abs(-J - R[k]).max()))
    return err


if __name__ == "__main__":
    sys.exit(main())
