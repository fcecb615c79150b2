"""Rendering speed at 640x480 for the five-finger hand, under OSMesa, in one run.

    .venv/bin/python benchmarks/bench_render.py            # 61 frames per case, batch of 3 runs
    .venv/bin/python benchmarks/bench_render.py --quick

Cases:
  (a) raw: mujoco.Renderer.update_scene + render of the same draw model, no tendons (the baseline)
  (b) handpipe Painter: the same plus 25 tendon routes coloured by tension
  (c) handpipe render_run, 1 process: frames + PNGs + video + contact sheet + rerun log + plots + report
  (d) the same with all cores (frames split across processes)
  (e) a batch of runs: render time per run, 1 process vs all cores (runs in parallel)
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
name: bench_render_{k}
hand: {hand}
units: mm
angles: deg
physics: {{dt: 0.001, duration: {duration}}}
drive:
  mode: joint
  keyframes:
    - {{t: 0, posture: open}}
    - {{t: {half}, posture: fist}}
    - {{t: {duration}, posture: spread}}
render: {{width: 640, height: 480, fps: 30}}
"""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run (30 frames/s)")
    p.add_argument("--batch", type=int, default=3)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", metavar="PATH")
    a = p.parse_args(argv)
    if a.quick:
        a.duration, a.batch = 0.3, 2

    import handpipe  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
    from handpipe.render.images import Camera, Painter
    from handpipe.render.scene import draw_model, pose_frame
    from handpipe.render.stage import default_jobs, render_run, render_targets
    from handpipe.simulate.experiment import load_experiment
    from handpipe.simulate.stage import run_simulation
    from handpipe.trajectory import read_parquet

    cores = default_jobs()
    tmp = Path(tempfile.mkdtemp(prefix="handpipe-bench-render-"))
    runs = []
    for k in range(a.batch):
        (tmp / f"e{k}.yaml").write_text(
            EXPERIMENT.format(k=k, hand=C.CONFIGS / "human_hand.yaml", duration=a.duration, half=a.duration / 2)
        )
        runs.append(run_simulation(load_experiment(tmp / f"e{k}.yaml"), tmp / f"run{k}" / "sim").out_dir)
    exp = load_experiment(runs[0] / "experiment.yaml")
    traj = read_parquet(runs[0] / "trajectory.parquet")
    hand = exp.hand
    n = int(a.duration * 30) + 1
    at = traj.sample(np.linspace(0, traj.time[-1], n))
    dm = draw_model(hand, runs[0] / "build" / "hand.urdf", width=640, height=480)
    painter = Painter(dm, hand, 640, 480)
    palm = at.matrix("base/palm", ["x", "y", "z", "qx", "qy", "qz", "qw"])
    pose_frame(dm, at.matrix("q")[0], palm[0])
    framing = painter.framing()

    def raw() -> float:
        from handpipe.render.images import _free_camera

        cam = _free_camera(Camera("iso"), *framing)  # the very camera (b) uses: same pixels to fill
        t0 = C.now_ns()
        for k in range(n):
            pose_frame(dm, at.matrix("q")[k], palm[k])
            painter.renderer.update_scene(dm.data, camera=cam)
            painter.renderer.render()
        return n / ((C.now_ns() - t0) / 1e9)

    def ours() -> float:
        f = at.matrix("tension") if at.tendon_names() else None
        t0 = C.now_ns()
        for k in range(n):
            pose_frame(dm, at.matrix("q")[k], palm[k])
            painter.render(Camera("iso"), tensions=None if f is None else f[k], tension_scale=1.0, framing=framing)
        return n / ((C.now_ns() - t0) / 1e9)

    r_raw, r_ours = raw(), ours()
    painter.close()

    def run_fps(jobs: int) -> float:
        t0 = C.now_ns()
        art = render_run(runs[0], tmp / f"render_j{jobs}", jobs=jobs)
        return art.frames / ((C.now_ns() - t0) / 1e9)

    fps1, fpsn = run_fps(1), run_fps(cores)

    def batch(jobs: int) -> float:
        t0 = C.now_ns()
        list(render_targets(runs, tmp / f"batch_j{jobs}", jobs=jobs))
        return (C.now_ns() - t0) / 1e9 / len(runs)

    b1, bn = batch(1), batch(cores)
    rows = [
        ["(a) raw MuJoCo render, 640x480", r_raw, "frames/s", 1.0],
        ["(b) handpipe Painter (+25 tendon routes)", r_ours, "frames/s", r_ours / r_raw],
        ["(c) render_run, 1 process (PNG, video, sheet, rrd, plots, report)", fps1, "frames/s", fps1 / r_raw],
        [f"(d) render_run, {cores} processes", fpsn, "frames/s", fpsn / r_raw],
        [f"(e) batch of {len(runs)} runs, 1 process", b1, "s/run", 1.0],
        [f"(e) batch of {len(runs)} runs, {cores} processes", bn, "s/run", b1 / bn],
    ]
    env = C.environment()
    print(C.format_environment(env))
    print(f"{n} frames per run (30 frames/s of {a.duration:g} s), human hand; ratios: (b-d) vs (a), (e) speed-up\n")
    print(C.table(["case", "value", "unit", "ratio"], [[r[0], f"{r[1]:.2f}", r[2], f"{r[3]:.2f}"] for r in rows], align="lrlr"))
    C.write_json(a.json, {"environment": env, "rows": [dict(zip(["case", "value", "unit", "ratio"], r)) for r in rows]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
