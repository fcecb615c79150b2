"""Baseline files: the metrics (and keyframe samples of the trajectory) of a reference run.

FORMAT (JSON, keys sorted, two-space indent, one trailing newline; the same
run gives the same bytes, so a baseline can be committed and diffed)::

    {
      "experiment": "power_grasp",            # the experiment's name; a check of another experiment is refused
      "format": 1,                            # version of this layout
      "hand": "gripper3",
      "handpipe_version": "0.1.0",            # the handpipe that wrote it (a different one is noted, not refused)
      "metrics": {                            # every numeric and true/false leaf of metrics.json, SI,
        "objects.can.lift_m": 0.0623,         #   by dotted path; list items as [i]; null where metrics.json
        "success.passed": true, ...           #   has null (a NaN); strings (names, notes) are left out
      },
      "tolerances": {},                       # optional: the fields of an experiment's 'regression:' section;
                                              #   they take precedence over the experiment's (edit by hand)
      "trajectory": {                         # optional (handpipe baseline --no-trajectory leaves it out)
        "times_s": [0.0, 1.5, 2.0, 3.5],      #   the keyframe times of the experiment [s]
        "columns": {"q/left_j1": [...], ...}  #   every q/, u/, tension/, object/ column at those times, SI
      }
    }

Rewriting a baseline over an older one of the same experiment keeps the older
one's ``tolerances``: they are the user's, the rest is the run's.
"""

from __future__ import annotations

import json
import math
import typing
from pathlib import Path
from typing import Any, Literal, Mapping, Optional, Union

from pydantic import StrictBool, StrictFloat, StrictInt, field_validator, model_validator

import handpipe
from handpipe import atomic
from handpipe.config.base import Model, Name
from handpipe.config.experiment import Regression, TrajectoryGroup
from handpipe.config.load import Marks, parse_yaml, validate
from handpipe.errors import ConfigError, Issue
from handpipe.regression.run import TRAJECTORY, experiment_path, find_sim_dir, read_json, read_metrics

FORMAT = 1

#: A metric's value: a number, true/false, or None where metrics.json has null (NaN).
Value = Union[StrictBool, StrictInt, StrictFloat, None]

#: Parts of metrics.json a baseline never holds, and why.
EXCLUDED: Mapping[str, str] = {
    # These measure the machine, not the hand: wall-clock time changes from run to run
    # and from machine to machine with nothing changed in the hand or the experiment.
    "wall_s": "wall-clock time of the run (the machine, not the hand)",
    "steps_per_s": "simulation speed (the machine, not the hand)",
    "real_time_factor": "simulation speed (the machine, not the hand)",
    # A list of contact points in the engine's order: any change to the grasp renumbers
    # it, so item-by-item comparison would only report noise. Its sums are compared:
    # contacts.final_points, contacts.final_count, contacts.final_normal_force_n.
    "contacts.points": "unordered contact points; compared through contacts.final_* instead",
    # Every run checks its physics health against its own thresholds (a run beyond one fails
    # with exit 3); what a healthy run measures there is the engine's numerical noise (an
    # energy gain of 1e-72 J, an overshoot of 4e-7 rad), which any change of the hand moves:
    # a baseline keeps only the verdicts (success.criteria.physics_*.passed).
    "physics": "the physics health: checked against its thresholds in every run; its verdicts are kept",
    "success.criteria.physics_*.value": "a physics check's value (numerical noise in a healthy run); its verdict is kept",
    "success.criteria.physics_*.threshold": "a physics check's threshold (the experiment's physics_checks)",
}


def _excluded(path: str) -> bool:
    """Whether a metrics.json path lies in a part :data:`EXCLUDED` names (a key, its subtree, or a pattern)."""
    import fnmatch

    return any(path == k or path.startswith(k + ".") or ("*" in k and fnmatch.fnmatchcase(path, k)) for k in EXCLUDED)

#: Column groups sampled at the keyframes (the config's TrajectoryGroup): the hand's joints, actuators and tendon
#: tensions, and what it does to the objects. Velocities, torques and contact forces are
#: left out: they jump at contact events, so a value at an instant says little (the metrics
#: hold their peaks and means), and fingertips follow from q.
TRAJECTORY_GROUPS: tuple[str, ...] = typing.get_args(TrajectoryGroup)


class TrajectorySamples(Model):
    """Trajectory columns at the keyframe times."""

    times_s: tuple[float, ...]
    """Sample times [s], strictly increasing."""
    columns: dict[str, tuple[float, ...]]
    """Column name (group/name[/field]) -> its value at each time, SI."""

    @field_validator("times_s")
    @classmethod
    def _increasing(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not v:
            raise ValueError("expected at least one time")
        for a, b in zip(v[:-1], v[1:]):
            if b <= a:
                raise ValueError(f"times must increase: {b} follows {a}")
        return v

    @model_validator(mode="after")
    def _shape(self) -> "TrajectorySamples":
        for name, values in self.columns.items():
            if name.split("/")[0] not in TRAJECTORY_GROUPS or name.count("/") < 1:
                raise ValueError(f"column {name!r} is not under one of the groups {', '.join(TRAJECTORY_GROUPS)}")
            if len(values) != len(self.times_s):
                raise ValueError(f"column {name!r} has {len(values)} values for {len(self.times_s)} times")
        return self


class BaselineFile(Model):
    """A baseline file as read (see the module docstring for its layout)."""

    format: Literal[1]
    experiment: Name
    hand: str = ""
    handpipe_version: str
    metrics: dict[str, Value]
    tolerances: Regression = Regression()
    trajectory: Optional[TrajectorySamples] = None


# ------------------------------------------------------------------------ metrics


def flatten_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """metrics.json -> ``{dotted path: value}`` of its numeric and true/false leaves (SI).

    Paths join mapping keys with ``.`` and list items with ``[i]``
    (``objects.can.final_xyz_m[2]``); the parts in :data:`EXCLUDED` and
    string leaves (names, notes) are left out; null stays None (a NaN).
    """
    out: dict[str, Any] = {}

    def walk(x: Any, path: str) -> None:
        if _excluded(path):
            return
        if isinstance(x, Mapping):
            for k, v in x.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(x, (list, tuple)):
            for i, v in enumerate(x):
                walk(v, f"{path}[{i}]")
        elif x is None or isinstance(x, (bool, int, float)):
            out[path] = x

    walk(metrics, "")
    return out


# --------------------------------------------------------------------- trajectory


def keyframe_times(sim_dir: Path) -> list[float]:
    """The keyframe times [s] of the experiment as run in ``sim_dir`` (distinct, increasing)."""
    from handpipe.simulate.experiment import load_recorded_experiment

    spec = load_recorded_experiment(experiment_path(sim_dir))
    return sorted({float(t) for t in spec.keyframe_times})


def sample_columns(sim_dir: Path, times: list[float]) -> dict[str, list[float]]:
    """The run's q/, u/, tension/ and object/ columns at ``times`` [s], linearly interpolated, SI."""
    from handpipe.trajectory import read_parquet

    traj = read_parquet(sim_dir / TRAJECTORY).sample(times)
    return {k: [float(x) for x in v] for k, v in traj.columns.items() if k.split("/")[0] in TRAJECTORY_GROUPS}


# --------------------------------------------------------------------- the file


def read_baseline(path: Path) -> BaselineFile:
    """Read and validate a baseline file.

    Raises:
        ConfigError: the file is missing, not JSON, or not a baseline (naming file, line and field).
    """
    path = Path(path)
    what = "a handpipe baseline (JSON, written by 'handpipe baseline')"
    data = read_json(path, what)
    if not isinstance(data, dict) or "metrics" not in data or "experiment" not in data:
        raise ConfigError([Issue((), f"is not {what}: expected a JSON object with 'experiment' and 'metrics'", file=path)])
    return validate(BaselineFile, data, _marks(path))


def _marks(path: Path) -> Marks:
    """Line positions of the file's keys, for error messages.

    JSON is YAML, so the YAML composer finds them; its values are not used (YAML 1.1
    reads 1e-05 as a string). A file YAML does not take gets no positions.
    """
    marks = Marks(path)
    try:
        parse_yaml(path.read_text(encoding="utf-8"), marks)
    except (ConfigError, OSError, UnicodeDecodeError):
        return Marks(path)
    return marks


def _kept_tolerances(out: Path, experiment: str) -> dict[str, Any]:
    """The hand-written tolerances of the baseline ``out`` is about to replace, if any."""
    if not out.exists():
        return {}
    old = read_baseline(out)  # not a baseline: refuse to overwrite it (ConfigError)
    if old.experiment != experiment:
        raise ConfigError([Issue(("experiment",), f"is the baseline of experiment {old.experiment!r}; "
                                 f"refusing to overwrite it with one of {experiment!r} (choose another file)", file=out)])
    return old.tolerances.model_dump(mode="json", exclude_unset=True)


def baseline_text(run_dir: Path, *, trajectory: bool = True, tolerances: Optional[Mapping[str, Any]] = None) -> str:
    """The baseline of the run in ``run_dir`` as JSON text (see the module docstring)."""
    sim = find_sim_dir(run_dir)
    metrics = read_metrics(sim)
    doc: dict[str, Any] = {
        "format": FORMAT,
        "experiment": metrics["experiment"],
        "hand": str(metrics.get("hand", "")),
        "handpipe_version": handpipe.__version__,
        "metrics": flatten_metrics(metrics),
        "tolerances": dict(tolerances or {}),
    }
    if trajectory:
        times = keyframe_times(sim)
        doc["trajectory"] = {"times_s": times, "columns": sample_columns(sim, times)}
    _check_finite(doc, sim)
    return json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"


def _check_finite(doc: dict[str, Any], sim: Path) -> None:
    # metrics.json holds null for NaN and the trajectory rules forbid NaN in these groups;
    # an infinity would still make json.dumps fail with a bare ValueError.
    bad = [k for k, v in doc["metrics"].items() if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        raise ConfigError([Issue((), f"metrics are not finite: {', '.join(bad)}", file=sim / "metrics.json")])


def write_baseline(run_dir: Path, out: Path, *, trajectory: bool = True) -> Path:
    """Write the baseline of the run in ``run_dir`` (a run or simulate folder) to ``out``, atomically.

    ``trajectory`` adds the q/, u/, tension/, object/ columns at the keyframe
    times. An existing baseline of the same experiment at ``out`` keeps its
    ``tolerances``; any other existing file there is refused. Returns ``out``.

    Raises:
        ConfigError: ``run_dir`` is not a finished run, or ``out`` holds something else.
    """
    out = Path(out)
    sim = find_sim_dir(run_dir)
    kept = _kept_tolerances(out, read_metrics(sim)["experiment"])
    atomic.write_text(out, baseline_text(sim, trajectory=trajectory, tolerances=kept))
    return out
