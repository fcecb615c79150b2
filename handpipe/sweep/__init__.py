"""Sweeps: one experiment at many points of its parameters, each point its own cached run.

``run_sweep(SWEEP.yaml, out_root)`` writes::

    <out_root>/<sweep name>/
        sweep.parquet          one row per point (sorted by point id): point, parameters, metrics, outcome, error
        sweep.json             the record: sweep config, executor, per point its run folder, stages ran/cached,
                               seconds, error and traceback; totals
        sweep.png              each metric vs the first parameter, one line per combination of the others
        points/<point id>/     the point's run folder (handpipe.pipeline: build/, sim/, [render/], manifest.json)

A point id is a hash of its parameters alone, so a point keeps its folder and
cache when the grid is reordered or extended; folders of points that left the
sweep are kept (not listed in the table). Points run in this process
(``jobs=1``), in a local process pool (``jobs>1``) or on a Dask cluster
(``scheduler="tcp://host:8786"``; the workers need handpipe installed, the
same paths (a shared file system); give them one thread each, ``dask worker
--nthreads 1``, the set-up the tests use: two points in threads of one process
would share PyBullet and MuJoCo, which are not known to be thread-safe). A point that raises is recorded with its error and
the others go on; in the pool, a point that kills its worker process too
(the points that were running are rerun alone, and ``worker_deaths`` in
sweep.json and the summary lines say which and how that went).
With ``jobs=1`` a point that crashes the interpreter ends the sweep.
"""

from __future__ import annotations

import hashlib
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

from handpipe.sweep.plan import Point, SweepPlan, default_metrics, load_sweep, point_id
from handpipe.sweep.worker import FAILED, Runner

__all__ = ["Point", "SweepPlan", "SweepResult", "default_metrics", "load_sweep", "point_id", "run_sweep"]

#: Sub-folder of a sweep's folder that holds one run folder per point.
POINTS_DIR = "points"


@dataclass(frozen=True)
class SweepResult:
    """What a sweep produced.

    Attributes:
        rows: per point, sorted by id: ``point``, ``params``, ``metrics``, ``outcome``
            ("passed", "criteria_failed", "failed"), ``error``, ``stages``, ``seconds`` [s], ``run_dir``,
            ``worker_deaths`` (times a pool worker died while the point ran, see :attr:`worker_deaths`).
        missing_metrics: metric paths found in no point's metrics.json (a typo, or a metric
            this experiment does not have); their columns are all null.
        seconds: wall time of the whole sweep [s].
    """

    name: str
    out_dir: Path
    table: Path
    record: Path
    plot: Path
    rows: tuple[dict[str, Any], ...]
    missing_metrics: tuple[str, ...]
    seconds: float

    @property
    def counts(self) -> dict[str, int]:
        """Points by outcome."""
        c = Counter(r["outcome"] for r in self.rows)
        return {k: c.get(k, 0) for k in ("passed", "criteria_failed", FAILED)}

    @property
    def worker_deaths(self) -> list[dict[str, Any]]:
        """Points that were running when a pool worker died: ``point``, ``params``, ``deaths`` and the
        ``outcome`` of their rerun alone ("failed" when the worker died again)."""
        return [{"point": r["point"], "params": r["params"], "deaths": r["worker_deaths"], "outcome": r["outcome"]}
                for r in self.rows if r.get("worker_deaths")]

    @property
    def exit_code(self) -> int:
        """1 when any point failed with an error, else 0 (a missed success criterion is a result, not an error)."""
        from handpipe.errors import EXIT_STAGE_ERROR

        return EXIT_STAGE_ERROR if self.counts[FAILED] else 0

    def summary_lines(self) -> list[str]:
        """A few lines for a terminal: counts, cache use, failures, where the outputs are."""
        c = self.counts
        ran = sum(1 for r in self.rows if "ran" in r["stages"].values())
        lines = [
            f"sweep {self.name!r}: {len(self.rows)} points in {self.seconds:.1f} s: {c['passed']} passed, "
            f"{c['criteria_failed']} missed a success criterion, {c[FAILED]} failed; "
            f"{ran} ran, {len(self.rows) - ran - c[FAILED]} fully cached",
        ]
        for r in self.rows:
            if r["outcome"] == FAILED:
                lines.append(f"  FAILED {r['point']} ({_params(r['params'])}): {r['error']}".splitlines()[0])
        deaths = self.worker_deaths
        if deaths:
            lines.append(f"  a worker process died while {len(deaths)} point(s) ran (a crash or a kill); "
                         "each was rerun alone:")
            for d in deaths:
                verdict = "died again: FAILED" if d["outcome"] == FAILED else f"recovered: {d['outcome']}"
                lines.append(f"    {d['point']} ({_params(d['params'])}): {verdict}")
        if self.missing_metrics:
            lines.append(f"  no point has the metric(s) {', '.join(self.missing_metrics)}; their columns are empty")
        lines += [f"  table  {self.table}", f"  plot   {self.plot}", f"  record {self.record}",
                  f"  runs   {self.out_dir / POINTS_DIR}/<point id>/"]
        return lines


def run_sweep(
    sweep_path: Path,
    out_root: Path,
    *,
    jobs: int = 1,
    scheduler: Optional[str] = None,
    force: bool = False,
    progress: Optional[bool] = None,
    render: Optional[bool] = None,
    runner: Optional[Runner] = None,
) -> SweepResult:
    """Validate every point of a sweep, run each as its own cached run, and write the table and plot.

    Args:
        sweep_path: the SWEEP.yaml.
        out_root: the sweep's folder is ``out_root / <sweep name>``.
        jobs: local worker processes (spawned); 1 runs every point in this process.
        scheduler: address of a Dask scheduler (``tcp://host:8786``); then ``jobs`` is ignored.
        force: rerun every stage of every point, cached or not.
        progress: a progress bar on stderr; None: only when stderr is a terminal.
        render: also render every point; None: as the sweep file says.
        runner: the pipeline function (default :func:`handpipe.pipeline.run_pipeline`), a
            module-level function with its signature.

    Raises:
        ConfigError: a problem in the sweep or in any point (nothing ran), or an
            unreachable scheduler.
    """
    from handpipe.sweep import report
    from handpipe.sweep.execute import execute
    from handpipe.sweep.worker import make_task

    t0 = time.perf_counter()
    plan = load_sweep(Path(sweep_path), render=render)
    out_dir = Path(out_root) / plan.name
    points_dir = out_dir / POINTS_DIR
    tasks = [make_task(p.id, p.params, plan.experiment, points_dir / p.id, plan.stages, force, plan.metrics,
                       plan.root.folders)
             for p in plan.points]
    records = {r["point"]: r for r in execute(tasks, jobs=jobs, scheduler=scheduler, runner=runner,
                                               progress=progress, label=plan.name)}
    rows = []
    for p in sorted(plan.points, key=lambda p: p.id):
        rec = records[p.id]
        rows.append({
            "point": p.id, "params": dict(p.params), "metrics": rec["metrics"], "outcome": rec["outcome"],
            "error": report.error_text(rec, out_dir), "stages": rec["stages"], "seconds": rec["seconds"],
            "run_dir": f"{POINTS_DIR}/{p.id}", "worker_deaths": rec.get("worker_deaths", 0),
            "traceback": rec.get("traceback"),
        })
    ok = [records[p.id] for p in plan.points if records[p.id]["outcome"] != FAILED]
    missing = tuple(m for m in plan.metrics if ok and all(m in r.get("absent", ()) for r in ok))
    # As written in the sweep file (the file itself for an experiment's own sweep): no absolute path in the table.
    experiment_ref = getattr(plan.config, "experiment", plan.source.name)
    meta = {"sweep": plan.name, "experiment": experiment_ref, "params": list(plan.params),
            "metrics": list(plan.metrics)}
    report.write_table(out_dir / report.TABLE, rows, plan.params, plan.metrics, meta)
    report.write_plot(out_dir / report.PLOT, rows, plan.params, plan.metrics,
                      f"sweep {plan.name}: {Path(experiment_ref).name}, {len(rows)} points")
    seconds = time.perf_counter() - t0
    result = SweepResult(plan.name, out_dir, out_dir / report.TABLE, out_dir / report.RECORD, out_dir / report.PLOT,
                         tuple({k: v for k, v in r.items() if k != "traceback"} for r in rows), missing, seconds)
    report.write_record(out_dir / report.RECORD, {
        "sweep": plan.name,
        "source": str(plan.source.resolve()),
        "source_sha256": hashlib.sha256(plan.source.read_bytes()).hexdigest(),
        "experiment": str(plan.experiment),
        "config": plan.config.model_dump(mode="json"),
        "stages": list(plan.stages),
        "executor": {"scheduler": scheduler} if scheduler else {"jobs": max(1, jobs)},
        "force": force,
        "counts": result.counts,
        "missing_metrics": list(missing),
        "worker_deaths": result.worker_deaths,
        "seconds": seconds,
        "points": rows,
    })
    return result


def _params(params: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in params.items())
