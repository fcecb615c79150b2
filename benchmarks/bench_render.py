"""Rendering speed at 640x480 for the five-finger hand, under OSMesa (llvmpipe), in one run.

    .venv/bin/python benchmarks/bench_render.py            # a 301-frame run, a batch of 3 runs of 61 frames
    .venv/bin/python benchmarks/bench_render.py --parts    # and where one process's time goes
    .venv/bin/python benchmarks/bench_render.py --quick

Cases (every ratio against a baseline measured in the same run):
  (a) raw: mujoco.Renderer.update_scene + render of the same draw model, no tendons
  (b) handpipe Painter: the same plus 25 tendon routes coloured by tension
  (c) render_run, -j 1: one process, llvmpipe's own rasterizer threads (one per core)
  (d) render_run on 1 worker process with one GL thread (LP_NUM_THREADS=0): one core's rendering
  (e) render_run on 2 workers, one GL thread each (what -j 2 starts); ratio (e)/(d), and (e)/(c)
  (f) a batch of runs through render_targets: -j 1, 1 worker, 2 workers (started once for the batch)
Every render_run writes everything: PNGs, video, contact sheet, rerun log, plots, report. Worker
start-up is inside the timings. Printed per case: the cores this benchmark kept busy, the cores
the machine left idle and the load average: ours + idle below the core count means another job ran.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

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


def _load() -> float:
    return os.getloadavg()[0]


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended (pool workers, ffmpeg)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _idle_s() -> float:
    """Idle CPU seconds of the whole machine since boot, all cores (/proc/stat: idle + iowait)."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    return (int(fields[3]) + int(fields[4])) / os.sysconf("SC_CLK_TCK")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds of the long run (30 frames/s)")
    p.add_argument("--batch", type=int, default=3, help="runs in the batch")
    p.add_argument("--batch-duration", type=float, default=2.0, help="simulated seconds of each batch run")
    p.add_argument("--parts", action="store_true", help="also time the parts of render_run in one process")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", metavar="PATH")
    a = p.parse_args(argv)
    if a.quick:
        a.duration, a.batch, a.batch_duration = 0.5, 2, 0.3

    import handpipe  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
    from handpipe.render.images import Camera, Painter
    from handpipe.render.scene import draw_model, pose_frame
    from handpipe.render.stage import RenderPool, render_run, render_targets
    from handpipe.simulate.experiment import load_experiment
    from handpipe.simulate.stage import run_simulation
    from handpipe.trajectory import read_parquet

    tmp = Path(tempfile.mkdtemp(prefix="handpipe-bench-render-"))

    def simulate(name: str, duration: float) -> Path:
        (tmp / f"{name}.yaml").write_text(
            EXPERIMENT.format(k=name, hand=C.CONFIGS / "human_hand.yaml", duration=duration, half=duration / 2))
        return run_simulation(load_experiment(tmp / f"{name}.yaml"), tmp / name / "sim").out_dir

    long_run = simulate("long", a.duration)
    runs = [simulate(f"b{k}", a.batch_duration) for k in range(a.batch)]
    exp = load_experiment(long_run / "experiment.yaml")
    traj = read_parquet(long_run / "trajectory.parquet")
    hand = exp.hand
    n = int(round(a.duration * 30)) + 1
    at = traj.sample(np.linspace(0, traj.time[-1], n))
    dm = draw_model(hand, long_run / "build" / "hand.urdf", width=640, height=480)
    painter = Painter(dm, hand, 640, 480)
    palm = at.matrix("base/palm", ["x", "y", "z", "qx", "qy", "qz", "qw"])
    pose_frame(dm, at.matrix("q")[0], palm[0])
    framing = painter.framing()
    loads: list[str] = []

    def timed(label: str, fn: Callable[[], Any]) -> float:
        """Wall seconds of fn(); noted with them: the cores this benchmark kept busy (its CPU
        seconds, workers and ffmpeg included, per second) and the cores the machine left idle
        (below the available cores minus ours: another job ran)."""
        before, cpu, idle = _load(), _cpu_s(), _idle_s()
        t0 = C.now_ns()
        fn()
        s = (C.now_ns() - t0) / 1e9
        loads.append(f"{label}: {s:.1f} s, ours {(_cpu_s() - cpu) / s:.2f} cores, idle {(_idle_s() - idle) / s:.2f} cores, "
                     f"load {before:.1f} -> {_load():.1f}")
        return s

    def raw() -> None:
        from handpipe.render.images import _free_camera

        cam = _free_camera(Camera("iso"), *framing)  # the very camera (b) uses: same pixels to fill
        for k in range(n):
            pose_frame(dm, at.matrix("q")[k], palm[k])
            painter.renderer.update_scene(dm.data, camera=cam)
            painter.renderer.render()

    def ours() -> None:
        f = at.matrix("tension") if at.tendon_names() else None
        for k in range(n):
            pose_frame(dm, at.matrix("q")[k], palm[k])
            painter.render(Camera("iso"), tensions=None if f is None else f[k], tension_scale=1.0, framing=framing)

    r_raw = n / timed("(a)", raw)
    r_ours = n / timed("(b)", ours)
    painter.close()

    def one(out: str, workers: int, gl_threads: int | None = None) -> Callable[[], None]:
        def go() -> None:
            if workers == 0:
                render_run(long_run, tmp / out, jobs=1)
                return
            with RenderPool(workers, gl_threads) as pool:
                render_run(long_run, tmp / out, pool=pool)
        return go

    def batch(out: str, workers: int, gl_threads: int | None = None) -> Callable[[], None]:
        def go() -> None:
            if workers == 0:
                list(render_targets(runs, tmp / out, jobs=1))
                return
            with RenderPool(workers, gl_threads) as pool:
                list(render_targets(runs, tmp / out, pool=pool))
        return go

    s_j1 = timed("(c)", one("run_j1", 0))
    s_w1 = timed("(d)", one("run_w1", 1, 0))
    s_w2 = timed("(e)", one("run_w2", 2))
    b_j1 = timed("(f) -j 1", batch("batch_j1", 0))
    b_w1 = timed("(f) 1 worker", batch("batch_w1", 1, 0))
    b_w2 = timed("(f) 2 workers", batch("batch_w2", 2))
    nb = len(runs)
    rows = [
        ["(a) raw MuJoCo render, 640x480", r_raw, "frames/s", "1", ""],
        ["(b) handpipe Painter (+25 tendon routes)", r_ours, "frames/s", f"{r_ours / r_raw:.2f}", "vs (a)"],
        ["(c) render_run -j 1: 1 process, llvmpipe's threads (PNG, video, sheet, rrd, plots, report)", n / s_j1,
         "frames/s", f"{s_j1 / s_j1:.2f}", ""],
        ["(d) render_run, 1 worker, 1 GL thread", n / s_w1, "frames/s", f"{s_j1 / s_w1:.2f}", "vs (c)"],
        ["(e) render_run, 2 workers, 1 GL thread each", n / s_w2, "frames/s", f"{s_w1 / s_w2:.2f}",
         f"vs (d); {s_j1 / s_w2:.2f} vs (c)"],
        [f"(f) batch of {nb} runs, -j 1 (1 process, llvmpipe's threads)", b_j1 / nb, "s/run", "1", ""],
        [f"(f) batch of {nb} runs, 1 worker, 1 GL thread", b_w1 / nb, "s/run", f"{b_j1 / b_w1:.2f}", "vs -j 1"],
        [f"(f) batch of {nb} runs, 2 workers, 1 GL thread each", b_w2 / nb, "s/run", f"{b_w1 / b_w2:.2f}",
         f"vs 1 worker; {b_j1 / b_w2:.2f} vs -j 1"],
    ]
    env = C.environment()
    print(C.format_environment(env))
    print(f"LP_NUM_THREADS {os.environ.get('LP_NUM_THREADS', 'unset (llvmpipe: a rasterizer thread per core)')}")
    print(f"long run: {n} frames (30 frames/s of {a.duration:g} s); batch: {nb} runs of "
          f"{int(round(a.batch_duration * 30)) + 1} frames; human hand. Ratios are speed-ups.\n")
    print(C.table(["case", "value", "unit", "ratio", "of"], [[r[0], f"{r[1]:.2f}", r[2], r[3], r[4]] for r in rows],
                  align="lrlrl"))
    print("\nper case: wall time, cores kept busy by this benchmark, cores idle, 1-minute load average")
    print("\n".join(loads))
    payload: dict[str, Any] = {"environment": env, "loads": loads,
                               "rows": [dict(zip(["case", "value", "unit", "ratio", "of"], r)) for r in rows]}
    if a.parts:
        parts = _parts(long_run, tmp / "parts")
        print(f"\nwhere one process's time goes (LP_NUM_THREADS=0: one GL thread), {n} frames:\n")
        print(C.table(["part", "wall s", "cpu s"], [[r[0], f"{r[1]:.2f}", f"{r[2]:.2f}"] for r in parts]))
        payload["parts"] = parts
    C.write_json(a.json, payload)
    return 0


def _parts(run: Path, out: Path) -> list[list[Any]]:
    """Wall and CPU seconds of each part of render_run, each run alone in one worker process."""
    with __import__("handpipe.render.stage", fromlist=["RenderPool"]).RenderPool(1, 0) as pool:
        t0 = time.perf_counter()
        pool.submit(int).result()
        start = time.perf_counter() - t0
        rows = pool.submit(_parts_in_worker, str(run), str(out)).result()
    return [["worker start (spawn, import of handpipe.render.stage)", start, float("nan")], *rows]


def _parts_in_worker(run_dir: str, out_dir: str) -> list[list[Any]]:
    from handpipe.render import stage as S
    from handpipe.render.images import contact_sheet, png_bytes
    from handpipe.render.report import write_report
    from handpipe.render.video import Mp4Stream

    run, out = Path(run_dir), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[list[Any]] = []

    def timed(name: str, fn: Callable[..., Any], *args: Any) -> Any:
        w, c = time.perf_counter(), time.process_time()
        r = fn(*args)
        rows.append([name, time.perf_counter() - w, time.process_time() - c])
        return r

    from handpipe.simulate.experiment import load_recorded_experiment

    exp = load_recorded_experiment(run / "experiment.yaml")
    rc = exp.config.render
    key = S._scene_key(run, rc.width, rc.height)
    s = timed("load the run (experiment, trajectory, draw model)", S._scene, key)
    ns = len(s.traj.time)
    b = S._bounds_of(timed(f"framing: bounds over {ns} trajectory samples", S._task_points, key, range(ns)))
    cams = tuple(S.Camera(c.name) for c in rc.cameras)
    fit = S._Fit("parts", b, cams, rc.tendons, rc.contacts)
    nf = int(round(exp.duration * rc.fps)) + 1
    times = list(np.minimum(np.arange(nf) / rc.fps, s.traj.time[-1]))
    timed("first picture (OSMesa context, shadow map)", s.frames, fit, times[:1], cams)
    imgs = timed(f"render {nf} frames (Painter, legend)", s.frames, fit, times, cams)[cams[0].name]
    timed(f"PNG-encode {nf} frames", lambda: [png_bytes(i) for i in imgs])

    def video() -> bytes:
        with Mp4Stream(rc.width, rc.height, rc.fps, out) as st:
            for img in imgs:
                st.write(img)
            return st.finish()

    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    timed(f"H.264: pipe {nf} frames to ffmpeg and wait", video)
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    rows.append(["  ffmpeg's own CPU (another process)", float("nan"),
                 c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime])
    keys = [0.0, exp.duration / 2, exp.duration]
    sheet = timed("contact sheet: 3 keyframes rendered", s.frames, fit, keys, cams[:1])[cams[0].name]
    timed("contact sheet: composed, PNG", lambda: png_bytes(contact_sheet(sheet, ["a", "b", "c"], columns=3)))
    import json

    from handpipe.render.plots import run_plots
    from handpipe.render.rerun_log import write_rrd

    metrics = json.loads((run / "metrics.json").read_text())
    timed("rerun log", write_rrd, exp.hand, run / "build", s.traj, out / "run.rrd", exp.objects)
    tendons_of = {a.name: list(a.tendons) for a in exp.hand.tendon_set.actuators.values()}
    plots = timed("plots", lambda: run_plots(s.traj, metrics, out / "plots", tendons_of=tendons_of))
    timed("report", write_report, out, metrics, {}, plots, [])
    return rows


if __name__ == "__main__":
    sys.exit(main())
