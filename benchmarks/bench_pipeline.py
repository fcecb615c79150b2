"""The pipeline's cache: a fully cached ``handpipe run`` against the work it saves.

    .venv/bin/python benchmarks/bench_pipeline.py            # power grasp, 5 cached reruns
    .venv/bin/python benchmarks/bench_pipeline.py --quick    # build + simulate only

In one process, for ``configs/experiments/power_grasp.yaml`` into a fresh run folder:

* full    = the first ``run_pipeline`` (build, simulate, render: every stage runs)
* cached  = ``run_pipeline`` again with nothing changed (median of ``--repeats``): loading
  and validating the configs, the cache keys, hashing every file of every stage folder,
  writing the manifest
* baseline = ``load_experiment`` of the same file (median), what any command pays to read
  and validate the configs before it can do anything
* hashing = ``tree_hashes`` of the three stage folders (median), the part of the cached
  rerun that grows with the run's outputs

Reported: the times, cached / baseline and full / cached.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

EXPERIMENT = C.ROOT / "configs" / "experiments" / "power_grasp.yaml"


def _timed(fn, repeats: int) -> list[float]:  # type: ignore[no-untyped-def]
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--quick", action="store_true", help="build + simulate only, 2 repeats")
    p.add_argument("--json", metavar="PATH")
    a = p.parse_args(argv)
    stages = ("build", "simulate") if a.quick else ("build", "simulate", "render")
    repeats = 2 if a.quick else a.repeats

    from handpipe.pipeline import run_pipeline
    from handpipe.pipeline.hashing import tree_hashes
    from handpipe.simulate.experiment import load_experiment

    run_dir = Path(tempfile.mkdtemp(prefix="handpipe-bench-pipeline-")) / "run"
    first = run_pipeline(EXPERIMENT, run_dir, stages=stages)
    assert set(first.stages.values()) == {"ran"}
    cached = _timed(lambda: run_pipeline(EXPERIMENT, run_dir, stages=stages), repeats)
    again = run_pipeline(EXPERIMENT, run_dir, stages=stages)
    assert set(again.stages.values()) == {"cached"}, again.stages  # the cached rerun really did no stage work
    baseline = _timed(lambda: load_experiment(EXPERIMENT), repeats)
    folders = [run_dir / s for s in ("build", "sim", "render") if (run_dir / s).is_dir()]
    hashing = _timed(lambda: [tree_hashes(f) for f in folders], repeats)
    n_files = sum(len(tree_hashes(f)) for f in folders)
    size = sum(q.stat().st_size for f in folders for q in f.rglob("*") if q.is_file())

    env = C.environment()
    print(C.format_environment(env))
    print(f"{EXPERIMENT.name}, stages {', '.join(stages)}: {n_files} files, {size / 1e6:.1f} MB in the stage folders\n")
    rows = [
        ["full run (every stage runs)", f"{first.seconds:.2f} s", ""],
        ["cached rerun", f"{C.median(cached) * 1e3:.0f} ms", C.spread([x * 1e3 for x in cached])],
        ["baseline: load_experiment", f"{C.median(baseline) * 1e3:.0f} ms", C.spread([x * 1e3 for x in baseline])],
        ["hashing the stage folders", f"{C.median(hashing) * 1e3:.0f} ms", C.spread([x * 1e3 for x in hashing])],
    ]
    print(C.table(["what", "time", "spread"], rows, align="lrl"))
    print(f"\ncached / baseline {C.median(cached) / C.median(baseline):.2f}x; full / cached {first.seconds / C.median(cached):.0f}x")
    C.write_json(a.json, {"environment": env, "full_s": first.seconds, "cached_s": cached, "baseline_s": baseline,
                          "hashing_s": hashing, "files": n_files, "bytes": size, "stages": list(stages)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
