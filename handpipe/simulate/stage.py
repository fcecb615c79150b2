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
from handpipe.compile.build import URDF_NAME, build
from handpipe.simulate.engine import SimResult, simulate
from handpipe.simulate.experiment import ExperimentSpec
from handpipe.simulate.metrics import compute_metrics
from handpipe.trajectory import write_parquet

TRAJECTORY = "trajectory.parquet"
EXPERIMENT = "experiment.yaml"
METRICS = "metrics.json"
BUILD_DIR = "build"


def run_experiment_yaml(exp: ExperimentSpec) -> str:
    """The experiment as run, self-contained: its hand is the run folder's own build/resolved.yaml."""
    import yaml

    from handpipe.model.resolve import config_to_plain

    doc = config_to_plain(exp.config)
    doc["hand"] = f"{BUILD_DIR}/resolved.yaml"
    base = exp.source.parent if exp.source else Path.cwd()
    for o in doc.get("scene", {}).get("objects", []):
        if o.get("stl"):
            o["stl"] = str((base / o["stl"]).resolve())
    if doc.get("hil"):
        doc["hil"]["hardware"] = str((base / doc["hil"]["hardware"]).resolve())
    if doc.get("drive", {}).get("file"):
        doc["drive"]["file"] = str((base / doc["drive"]["file"]).resolve())
    return "# The experiment as run (written by handpipe simulate); its hand is build/resolved.yaml.\n" + yaml.safe_dump(
        doc, sort_keys=False, width=120
    )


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
    exp: ExperimentSpec, out_dir: Path, progress: Optional[Callable[[int, int], None]] = None,
    build_dir: Optional[Path] = None,
) -> SimulationArtifacts:
    """Build the hand, simulate ``exp`` and write the run folder ``out_dir`` atomically.

    ``build_dir``: a finished build of ``exp.hand`` to use instead of building
    (hard-linked into ``out_dir/build``, so the run folder stays self-contained).
    """
    out_dir = Path(out_dir)
    with atomic.staged_dir(out_dir, METRICS) as tmp:
        if build_dir is not None:
            atomic.link_tree(Path(build_dir), tmp / BUILD_DIR)
            urdf = tmp / BUILD_DIR / URDF_NAME
        else:
            urdf = build(exp.hand, tmp / BUILD_DIR).urdf
        atomic.write_text(tmp / EXPERIMENT, run_experiment_yaml(exp))
        result = simulate(exp, urdf, progress=progress)
        write_parquet(result.trajectory, tmp / TRAJECTORY)
        metrics = compute_metrics(exp, result)
        atomic.write_text(tmp / METRICS, json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    return SimulationArtifacts(
        out_dir=out_dir, trajectory=out_dir / TRAJECTORY, metrics_path=out_dir / METRICS,
        build_dir=out_dir / BUILD_DIR, metrics=metrics, result=result,
    )
