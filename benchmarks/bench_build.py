"""Benchmark: building a hand (YAML -> URDF + meshes) against just loading the model.

For each config (default: the shipped ``human_hand.yaml`` and ``paper_hand.yaml``)
and each repeat, in one process:

* load  = ``handpipe.model.resolve.load_hand(path)``  (read + validate + resolve)
* build = ``handpipe.compile.build.build(spec, out_dir)`` into a fresh folder of a temp dir
* baseline = ``yaml.safe_load(path.read_text())`` + ``pinocchio.buildModelFromUrdf(<the produced URDF>)``,
  i.e. what a user pays anyway to read the config and load the model.

Reported: medians over ``--repeats`` runs after ``--warmup`` discarded runs (the
first run of a process pays lazy imports and STL reads; it is shown separately),
and the ratios (load + build) / baseline and build / baseline of the medians.
The garbage collector stays on (a build is a realistic workload, not a micro-benchmark).

With ``--cold-repeats K`` (default 3, 0 with ``--quick``) each config is also
built K times in a fresh interpreter, once each, timing the imports and the
very first load / build / baseline of that process.

Run from the repository root::

    .venv/bin/python benchmarks/bench_build.py            # 5 repeats
    .venv/bin/python benchmarks/bench_build.py --quick    # smoke run, a few seconds
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

DEFAULT_CONFIGS = (C.CONFIGS / "human_hand.yaml", C.CONFIGS / "paper_hand.yaml")


def one_run(cfg: Path, out_dir: Path) -> dict[str, Any]:
    """Times [s] of one load, build and baseline of ``cfg``; the build goes to ``out_dir``."""
    import pinocchio as pin
    import yaml

    from handpipe.compile.build import build
    from handpipe.model.resolve import load_hand

    t0 = time.perf_counter_ns()
    spec = load_hand(cfg)
    t1 = time.perf_counter_ns()
    art = build(spec, out_dir)
    t2 = time.perf_counter_ns()
    yaml.safe_load(cfg.read_text())
    t3 = time.perf_counter_ns()
    model = pin.buildModelFromUrdf(str(art.urdf))
    t4 = time.perf_counter_ns()
    return {
        "load": (t1 - t0) * 1e-9,
        "build": (t2 - t1) * 1e-9,
        "yaml": (t3 - t2) * 1e-9,
        "pin": (t4 - t3) * 1e-9,
        "joints": spec.n_joints,
        "pin_nq": int(model.nq),
        "pin_frames": int(model.nframes),
        "files": len(art.meshes),
    }


def measure(cfg: Path, repeats: int, warmup: int) -> dict[str, Any]:
    """All runs of one config in this process; the first ``warmup`` are not in the medians."""
    runs = []
    with tempfile.TemporaryDirectory(prefix="handpipe-bench-build-") as tmp:
        for i in range(warmup + repeats):
            runs.append(one_run(cfg, Path(tmp) / f"run{i}"))
    first, timed = runs[0], runs[warmup:]
    keys = ("load", "build", "yaml", "pin")
    samples = {k: [r[k] for r in timed] for k in keys}
    samples["total"] = [r["load"] + r["build"] for r in timed]
    samples["baseline"] = [r["yaml"] + r["pin"] for r in timed]
    med = {k: C.median(v) for k, v in samples.items()}
    return {
        "config": str(cfg.relative_to(C.ROOT)) if cfg.is_relative_to(C.ROOT) else str(cfg),
        "repeats": repeats,
        "warmup": warmup,
        "joints": first["joints"],
        "meshes": first["files"],
        "pin_frames": first["pin_frames"],
        "samples_s": samples,
        "median_s": med,
        "ratio_total_over_baseline": med["total"] / med["baseline"],
        "ratio_build_over_baseline": med["build"] / med["baseline"],
        "first_run_s": {k: first[k] for k in keys} | {
            "total": first["load"] + first["build"],
            "baseline": first["yaml"] + first["pin"],
        },
    }


# ---------------------------------------------------------------- cold process


def cold_child(cfg: Path) -> None:
    """Run in a fresh interpreter: time the imports, then one load / build / baseline; print JSON."""
    t0 = time.perf_counter_ns()
    import pinocchio  # noqa: F401
    import yaml  # noqa: F401

    t1 = time.perf_counter_ns()
    import handpipe.compile.build  # noqa: F401
    import handpipe.model.resolve  # noqa: F401

    t2 = time.perf_counter_ns()
    with tempfile.TemporaryDirectory(prefix="handpipe-bench-cold-") as tmp:
        run = one_run(cfg, Path(tmp) / "out")
    run["import_baseline"] = (t1 - t0) * 1e-9  # yaml + pinocchio (+ numpy)
    run["import_handpipe"] = (t2 - t1) * 1e-9  # what handpipe adds on top (trimesh loads lazily, in build)
    print(json.dumps(run))


def measure_cold(cfg: Path, repeats: int) -> dict[str, Any] | None:
    if repeats <= 0:
        return None
    runs = []
    for _ in range(repeats):
        out = subprocess.run(
            [sys.executable, str(Path(__file__).resolve()), "--cold-child", str(cfg)],
            capture_output=True, text=True, check=True, cwd=C.ROOT,
        )
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    keys = ("import_baseline", "import_handpipe", "load", "build", "yaml", "pin")
    samples = {k: [r[k] for r in runs] for k in keys}
    samples["total"] = [r["load"] + r["build"] for r in runs]
    samples["baseline"] = [r["yaml"] + r["pin"] for r in runs]
    med = {k: C.median(v) for k, v in samples.items()}
    return {
        "repeats": repeats,
        "samples_s": samples,
        "median_s": med,
        "ratio_total_over_baseline": med["total"] / med["baseline"],
    }


# ---------------------------------------------------------------- report


def ms(x: float) -> str:
    return f"{x * 1e3:.2f}"


def rows_for(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Flat rows for the combined table of run_all.py."""
    out = []
    for r in results:
        name = Path(r["config"]).stem
        m = r["median_s"]
        out.append({
            "bench": "build", "case": f"{name}: load+resolve", "value": m["load"] * 1e3, "unit": "ms",
            "ratio": None, "note": "",
        })
        out.append({
            "bench": "build", "case": f"{name}: build()", "value": m["build"] * 1e3, "unit": "ms",
            "ratio": r["ratio_build_over_baseline"], "note": "vs baseline",
        })
        out.append({
            "bench": "build", "case": f"{name}: load+resolve+build", "value": m["total"] * 1e3, "unit": "ms",
            "ratio": r["ratio_total_over_baseline"], "note": "vs baseline",
        })
        out.append({
            "bench": "build", "case": f"{name}: baseline yaml.safe_load + pin.buildModelFromUrdf",
            "value": m["baseline"] * 1e3, "unit": "ms", "ratio": 1.0,
            "note": f"yaml {ms(m['yaml'])} + pin {ms(m['pin'])} ms",
        })
        cold = r.get("cold")
        if cold:
            cm = cold["median_s"]
            out.append({
                "bench": "build", "case": f"{name}: fresh process, first load+resolve+build",
                "value": cm["total"] * 1e3, "unit": "ms", "ratio": cold["ratio_total_over_baseline"],
                "note": f"vs first baseline {ms(cm['baseline'])} ms; imports: yaml+pin {ms(cm['import_baseline'])}, "
                        f"+handpipe {ms(cm['import_handpipe'])} ms",
            })
    return out


def report(results: list[dict[str, Any]], env: dict[str, Any]) -> str:
    lines = [C.format_environment(env), ""]
    r0 = results[0]
    lines.append(
        f"Build benchmark: medians of {r0['repeats']} runs after {r0['warmup']} warm-up run(s), ms "
        "(min-max in brackets)"
    )
    rows = []
    for r in results:
        s, m = r["samples_s"], r["median_s"]

        def cell(k: str) -> str:
            return f"{ms(m[k])} [{ms(min(s[k]))}-{ms(max(s[k]))}]" if len(s[k]) > 1 else ms(m[k])

        rows.append([
            Path(r["config"]).stem, r["joints"], r["meshes"], cell("load"), cell("build"), cell("total"),
            cell("yaml"), cell("pin"), cell("baseline"),
            f"{r['ratio_total_over_baseline']:.0f}x", f"{r['ratio_build_over_baseline']:.0f}x",
            ms(r["first_run_s"]["total"]),
        ])
    lines.append(C.table(
        ["hand", "joints", "STL files", "load+resolve", "build()", "total", "yaml.safe_load",
         "pin.buildModelFromUrdf", "baseline", "total/base", "build/base", "1st run total"],
        rows,
    ))
    colds = [r for r in results if r.get("cold")]
    if colds:
        lines += ["", f"Fresh interpreter, first call of the process: medians of {colds[0]['cold']['repeats']} processes, ms"]
        crow = []
        for r in colds:
            cm = r["cold"]["median_s"]
            crow.append([
                Path(r["config"]).stem, ms(cm["import_baseline"]), ms(cm["import_handpipe"]), ms(cm["load"]),
                ms(cm["build"]), ms(cm["baseline"]), f"{r['cold']['ratio_total_over_baseline']:.0f}x",
            ])
        lines.append(C.table(
            ["hand", "import yaml+pinocchio", "+import handpipe", "1st load+resolve", "1st build()",
             "1st baseline", "total/base"],
            crow,
        ))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5, help="timed runs per config (default 5)")
    p.add_argument("--warmup", type=int, default=1, help="discarded runs before the timed ones (default 1)")
    p.add_argument("--cold-repeats", type=int, default=3, help="fresh-interpreter runs per config (default 3)")
    p.add_argument("--config", action="append", type=Path, help="hand config (repeatable); default: human and paper hand")
    p.add_argument("--quick", action="store_true", help="smoke run: 1 repeat, no warm-up, no fresh-process runs")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON ('-' = stdout, no table)")
    p.add_argument("--cold-child", type=Path, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.cold_child:
        cold_child(a.cold_child)
        return 0
    if a.quick:
        a.repeats, a.warmup, a.cold_repeats = 1, 0, 0
    if a.repeats < 1 or a.warmup < 0:
        p.error("--repeats must be >= 1 and --warmup >= 0")
    configs = [c.resolve() for c in (a.config or DEFAULT_CONFIGS)]
    results = []
    for cfg in configs:
        r = measure(cfg, a.repeats, a.warmup)
        r["cold"] = measure_cold(cfg, a.cold_repeats)
        results.append(r)
    env = C.environment()
    if a.json != "-":
        print(report(results, env))
    C.write_json(a.json, {"benchmark": "build", "environment": env, "results": results, "rows": rows_for(results)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
