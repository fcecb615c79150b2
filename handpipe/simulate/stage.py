"""The simulate stage: experiment file -> a folder with build/, trajectory.parquet and metrics.json.

The folder is assembled under a temporary name and swapped in whole; its
``metrics.json`` is written last, so a folder without it is not a result.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from handpipe import atomic
from handpipe.build import build
from handpipe.simulate.engine import SimResult, simulate
from handpipe.simulate.experiment import ExperimentSpec
from handpipe.simulate.metrics import compute_metrics
from handpipe.trajectory import write_parquet

TRAJECTORY = "trajectory.parquet"
METRICS = "metrics.json"
BUILD_DIR = "build"


@dataclass(frozen=True)
class SimulationArtifacts:
    """Where a simulation put its files, and its metrics."""

    out_dir: Path
    trajectory: Path
    metrics_path: Path
    build_dir: Path
    metrics: dict
    result: SimResult

    @property
    def passed(self) -> bool:
        return bool(self.metrics["success"]["passed"])


def run_simulation(
    exp: ExperimentSpec, out_dir: Path, progress: Optional[Callable[[int, int], None]] = None
) -> SimulationArtifacts:
    """Build the hand, simulate ``exp`` and write the run folder ``out_dir`` atomically."""
    out_dir = Path(out_dir)
    with atomic.staged_dir(out_dir, METRICS) as tmp:
        art = build(exp.hand, tmp / BUILD_DIR)
        result = simulate(exp, art.urdf, progress=progress)
        write_parquet(result.trajectory, tmp / TRAJECTORY)
        metrics = compute_metrics(exp, result)
        atomic.write_text(tmp / METRICS, json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    return SimulationArtifacts(
        out_dir=out_dir, trajectory=out_dir / TRAJECTORY, metrics_path=out_dir / METRICS,
        build_dir=out_dir / BUILD_DIR, metrics=metrics, result=result,
    )
