"""Sweeps: 16 points on 1 vs 2 workers (parallel efficiency), and a fully cached rerun.

    .venv/bin/python benchmarks/bench_sweep.py             # 16 points of 2 s of the power grasp, 3 repeats, ~3 min
    .venv/bin/python benchmarks/bench_sweep.py --quick     # 4 points of 0.3 s (smoke run, numbers not meaningful)

The sweep: ``configs/experiments/power_grasp.yaml`` cut to ``--duration`` seconds of simulated
time (hold window: its last 0.2 s), a 4 x 4 grid over the can's friction and the left flexor's
stiffness; stages build + simulate. Each case runs the whole sweep (``run_sweep``: validation of
every point, the runs, sweep.parquet, sweep.json, sweep.png) into a fresh folder, so no point is cached:

  (a) jobs=1: every point in this process, one after the other (the baseline). A warm-up point
      first, so that this process has paid its imports (PyBullet, Pinocchio, trimesh) before timing.
  (b) jobs=2: a process pool of 2 spawned workers; their start and imports (~2 s each) are in the time.
  (c) a Dask LocalCluster of 2 worker processes (1 thread each), started before timing, as a running
      cluster would be; its workers' first imports are in the time.
  speedup = t(a) / t(case); parallel efficiency = t(a) / (2 t(case)).
  The three fresh cases are repeated (``--fresh-repeats``, interleaved) into new folders each time.
  (d) fully cached rerun of (a)'s folder in this process: every point's stages come from the cache.
  (e) fully cached rerun of (a)'s folder with jobs=2 (pays the pool's start again).
  (v) baseline of (d) and (e): ``load_sweep`` alone, the validation of every point that any sweep pays
      before it runs.
The three fresh sweeps must write byte-identical sweep.parquet files; the script checks it.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

EXPERIMENT = C.ROOT / "configs" / "experiments" / "power_grasp.yaml"
FRICTIONS = (0.3, 0.5, 0.7, 1.0)
STIFFNESSES = (1000, 1500, 2000, 2500)  # N/m


def sweep_text(duration: float, n: int) -> str:
    """A sweep of the shortened power grasp: the first ``n`` values of each grid axis."""
    return (
        f"name: bench\nexperiment: {EXPERIMENT}\n"
        "grid:\n"
        f"  experiment.physics.duration: [{duration}]\n"
        f"  experiment.metrics.hold_window: [[{max(0.0, duration - 0.2):g}, {duration}]]\n"
        f"  experiment.scene.objects.can.friction: {list(FRICTIONS[:n])}\n"
        f"  hand.tendons.left_flexor.stiffness: {list(STIFFNESSES[:n])}\n"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=2.0, help="simulated time of each point [s]")
    p.add_argument("--fresh-repeats", type=int, default=3, help="repeats of the fresh sweeps (a), (b), (c)")
    p.add_argument("--repeats", type=int, default=3, help="repeats of the cached reruns and the validation")
    p.add_argument("--quick", action="store_true", help="4 points of 0.3 s, 1 repeat")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON ('-' = stdout, no table)")
    a = p.parse_args(argv)
    n_axis = 2 if a.quick else 4
    duration = 0.3 if a.quick else a.duration
    repeats = 1 if a.quick else a.repeats
    fresh_repeats = 1 if a.quick else a.fresh_repeats

    from distributed import LocalCluster

    from handpipe.sweep import load_sweep, run_sweep

    tmp = Path(tempfile.mkdtemp(prefix="handpipe-bench-sweep-"))
    f = tmp / "bench.yaml"
    f.write_text(sweep_text(duration, n_axis))
    warm = tmp / "warm.yaml"
    warm.write_text(sweep_text(0.05, 1).replace("name: bench", "name: warm").replace("[[0, 0.05]]", "[[0.0, 0.05]]"))
    run_sweep(warm, tmp / "warm", progress=False)

    def timed(**kw):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        res = run_sweep(f, progress=False, **kw)
        return time.perf_counter() - t, res

    load_before = os.getloadavg()
    fresh: dict[str, list[float]] = {"a": [], "b": [], "c": []}
    tables, fresh_ok, point_s = set(), True, []
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        for k in range(fresh_repeats):  # interleaved, so that load from elsewhere hits every case alike
            for case, kw in (("a", {"jobs": 1}), ("b", {"jobs": 2}), ("c", {"scheduler": cluster.scheduler_address})):
                t, res = timed(out_root=tmp / f"{case}{k}", **kw)
                fresh[case].append(t)
                tables.add(res.table.read_bytes())
                fresh_ok &= all(set(r["stages"].values()) == {"ran"} for r in res.rows)
                if case == "a":
                    point_s.append(C.median([r["seconds"] for r in res.rows]))
    n = len(res.rows)
    same = len(tables) == 1
    cached_d, cached_e, ok_cached = [], [], True
    for _ in range(repeats):
        for jobs, into in ((1, cached_d), (2, cached_e)):
            t, res = timed(out_root=tmp / "a0", jobs=jobs)
            into.append(t)
            ok_cached &= all(set(r["stages"].values()) == {"cached"} for r in res.rows)
    validate = []
    for _ in range(repeats):
        t = time.perf_counter()
        load_sweep(f)
        validate.append(time.perf_counter() - t)
    load_after = os.getloadavg()
    t_a, t_b, t_c = (C.median(fresh[c]) for c in "abc")
    t_d, t_e, t_v = C.median(cached_d), C.median(cached_e), C.median(validate)
    eff_b = [a_ / (2 * b_) for a_, b_ in zip(fresh["a"], fresh["b"])]
    eff_c = [a_ / (2 * c_) for a_, c_ in zip(fresh["a"], fresh["c"])]

    rows = [
        {"bench": "sweep", "case": f"(a) {n} points, jobs=1 (in-process, baseline)", "value": t_a, "unit": "s",
         "ratio": 1.0, "note": f"range {C.spread(fresh['a'])} s; a point {C.median(point_s):.2f} s (median)"},
        {"bench": "sweep", "case": f"(b) {n} points, jobs=2 (process pool)", "value": t_b, "unit": "s",
         "ratio": t_a / t_b, "note": f"speedup vs (a); parallel efficiency {t_a / (2 * t_b):.2f} (per repeat {C.spread(eff_b)})"},
        {"bench": "sweep", "case": f"(c) {n} points, Dask LocalCluster 2 workers", "value": t_c, "unit": "s",
         "ratio": t_a / t_c, "note": f"speedup vs (a); parallel efficiency {t_a / (2 * t_c):.2f} (per repeat {C.spread(eff_c)})"},
        {"bench": "sweep", "case": "(d) fully cached rerun, jobs=1", "value": t_d, "unit": "s",
         "ratio": t_d / t_v, "note": f"vs (v); {t_d / n * 1e3:.0f} ms/point; (a) / (d) = {t_a / t_d:.0f}x"},
        {"bench": "sweep", "case": "(e) fully cached rerun, jobs=2", "value": t_e, "unit": "s",
         "ratio": t_e / t_v, "note": f"vs (v); (a) / (e) = {t_a / t_e:.0f}x"},
        {"bench": "sweep", "case": f"(v) load_sweep: validate {n} points", "value": t_v, "unit": "s",
         "ratio": 1.0, "note": f"{t_v / n * 1e3:.1f} ms/point"},
    ]
    env = C.environment()
    payload = {"benchmark": "sweep", "environment": env, "rows": rows,
               "results": [{"points": n, "duration_s": duration, "repeats": repeats, "fresh_repeats": fresh_repeats,
                            "tables_identical": same, "fresh_all_ran": fresh_ok, "reruns_all_cached": ok_cached,
                            "fresh_s": fresh, "cached_jobs1_s": cached_d, "cached_jobs2_s": cached_e,
                            "validate_s": validate, "loadavg_before": load_before, "loadavg_after": load_after}]}
    if a.json != "-":
        print(C.format_environment(env))
        print(f"power_grasp cut to {duration:g} s, {n} points (friction x left_flexor stiffness), stages build + simulate; "
              f"fresh sweeps: median of {fresh_repeats} (interleaved), cached reruns and validation: median of {repeats}; "
              f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f}\n")
        print(C.table(["case", "time", "ratio", "note"],
                      [[r["case"], f"{r['value']:.2f} s", f"{r['ratio']:.2f}x", r["note"]] for r in rows], align="lrrl"))
        print(f"\nsweep.parquet identical on (a), (b), (c): {same}; fresh runs all ran: {fresh_ok}; "
              f"reruns all cached: {ok_cached}")
    C.write_json(a.json, payload)
    return 0 if same and fresh_ok and ok_cached else 1


if __name__ == "__main__":
    sys.exit(main())
