"""Comparing a run with a baseline: one row per metric (and per trajectory sample), a verdict.

A value passes when |run - baseline| <= abs + rel |baseline| (SI, the value's own
unit). True/false values must match exactly, and so must null (NaN) ones. A
metric of the baseline that the run lacks is a regression (``missing``); a
metric only the run has is reported (``new``) but does not fail the check.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal, Optional

import handpipe
from handpipe.config.experiment import ExperimentConfig, Regression, Tolerance
from handpipe.config.load import load_model
from handpipe.errors import ConfigError, Issue
from handpipe.regression.baseline import (
    BaselineFile,
    flatten_metrics,
    read_baseline,
    sample_columns,
)
from handpipe.regression.run import experiment_path, find_sim_dir, read_metrics

Status = Literal["ok", "moved", "regression", "missing", "new"]
#: Statuses that fail a check.
FAILING: tuple[Status, ...] = ("regression", "missing")


@dataclass(frozen=True)
class Row:
    """One compared value.

    Attributes:
        name: metric path (``objects.can.lift_m``) or trajectory sample (``q/left_j1 @ 1.5 s``).
        baseline: its value in the baseline; None when the baseline lacks it (``new``).
        run: its value in the run; None when the run lacks it (``missing``). NaN stands for null.
        diff: run - baseline [SI unit of the value]; None for true/false and absent values.
        tolerance: the largest |diff| that passes (abs + rel |baseline|); None where only equality passes.
        status: ok (equal), moved (within tolerance), regression, missing or new.
        rule: where the tolerance came from, e.g. ``config metrics['objects.*.lift_m']``.
    """

    name: str
    baseline: Any
    run: Any
    diff: Optional[float]
    tolerance: Optional[float]
    status: Status
    rule: str = ""

    @property
    def failed(self) -> bool:
        return self.status in FAILING


@dataclass(frozen=True)
class CheckReport:
    """The outcome of :func:`check_run`."""

    experiment: str
    run_dir: Path
    baseline: Path
    rows: tuple[Row, ...]
    ignored: tuple[str, ...] = ()
    """Metrics left out by 'ignore' patterns."""
    notes: tuple[str, ...] = ()
    """Things worth knowing that do not fail the check (another handpipe version, another hand)."""

    @property
    def passed(self) -> bool:
        """No regression and no missing metric."""
        return not any(r.failed for r in self.rows)

    @property
    def failures(self) -> tuple[Row, ...]:
        return tuple(r for r in self.rows if r.failed)

    def count(self, status: Status) -> int:
        return sum(r.status == status for r in self.rows)


# --------------------------------------------------------------------- tolerances


@lru_cache(maxsize=1024)
def _pattern(p: str) -> re.Pattern[str]:
    # Shell-style, but only * and ? are special: metric names hold [i], which fnmatch
    # would read as a character class.
    return re.compile("".join(".*" if c == "*" else "." if c == "?" else re.escape(c) for c in p))


def matches(pattern: str, name: str) -> bool:
    """Whether a metric name matches a pattern (``*`` any text, dots included; ``?`` one character)."""
    return _pattern(pattern).fullmatch(name) is not None


@dataclass(frozen=True)
class Tolerances:
    """The tolerances in force: the baseline file's, then the experiment config's."""

    layers: tuple[tuple[str, Regression], ...]
    """(label, section), most important first."""

    @classmethod
    def merge(cls, baseline: Regression, config: Regression) -> "Tolerances":
        return cls((("baseline", baseline), ("config", config)))

    def default(self) -> tuple[Tolerance, str]:
        # The baseline's default counts only where it was written: the model fills in one anyway.
        for label, reg in self.layers:
            if "default" in reg.model_fields_set or label == self.layers[-1][0]:
                return reg.default, f"{label} default"
        raise AssertionError("no layers")

    def for_metric(self, name: str) -> tuple[Tolerance, str]:
        """The tolerance of a metric and where it came from."""
        for label, reg in self.layers:
            if name in reg.metrics:
                return reg.metrics[name], f"{label} metrics[{name!r}]"
            for pattern, tol in reg.metrics.items():
                if matches(pattern, name):
                    return tol, f"{label} metrics[{pattern!r}]"
        return self.default()

    def for_column(self, column: str) -> tuple[Tolerance, str]:
        """The tolerance of a trajectory column, by its group."""
        group = column.split("/")[0]
        for label, reg in self.layers:
            if group in reg.trajectory:
                return reg.trajectory[group], f"{label} trajectory[{group!r}]"
        return self.default()

    def ignored(self, name: str) -> bool:
        return any(matches(p, name) for _, reg in self.layers for p in reg.ignore)


# --------------------------------------------------------------------- comparing


def _as_number(v: Any) -> Any:
    """null in metrics.json is a NaN."""
    return math.nan if v is None else v


def compare(name: str, base: Any, run: Any, tol: Tolerance, rule: str) -> Row:
    """One row: ``base`` and ``run`` are numbers, true/false, or NaN."""
    if isinstance(base, bool) or isinstance(run, bool):
        same = isinstance(base, bool) and isinstance(run, bool) and base == run
        return Row(name, base, run, None, None, "ok" if same else "regression", "exact")
    b, r = float(base), float(run)
    if math.isnan(b) or math.isnan(r):
        same = math.isnan(b) and math.isnan(r)
        return Row(name, base, run, None, None, "ok" if same else "regression", "exact")
    diff = r - b
    allowed = tol.abs + tol.rel * abs(b)
    status: Status = "ok" if diff == 0 else "moved" if abs(diff) <= allowed else "regression"
    return Row(name, base, run, diff, allowed, status, rule)


def metric_rows(base: dict[str, Any], run: dict[str, Any], tols: Tolerances) -> tuple[list[Row], list[str]]:
    """Rows of every metric in either, sorted by name, and the names ignored."""
    rows, ignored = [], []
    for name in sorted(set(base) | set(run)):
        if tols.ignored(name):
            ignored.append(name)
        elif name not in run:
            rows.append(Row(name, _as_number(base[name]), None, None, None, "missing"))
        elif name not in base:
            rows.append(Row(name, None, _as_number(run[name]), None, None, "new"))
        else:
            rows.append(compare(name, _as_number(base[name]), _as_number(run[name]), *tols.for_metric(name)))
    return rows, ignored


def trajectory_rows(baseline: BaselineFile, sim_dir: Path, tols: Tolerances) -> list[Row]:
    """Rows of the run's trajectory at the baseline's keyframe times, column by column."""
    if baseline.trajectory is None:
        return []
    times = list(baseline.trajectory.times_s)
    base = baseline.trajectory.columns
    run = sample_columns(sim_dir, times)
    rows = []
    for col in sorted(set(base) | set(run)):
        tol, rule = tols.for_column(col)
        for i, t in enumerate(times):
            name = f"{col} @ {t:g} s"
            if col not in run:
                rows.append(Row(name, base[col][i], None, None, None, "missing"))
            elif col not in base:
                rows.append(Row(name, None, run[col][i], None, None, "new"))
            else:
                rows.append(compare(name, base[col][i], run[col][i], tol, rule))
    return rows


def check_run(run_dir: Path, baseline: Path) -> CheckReport:
    """Compare the run in ``run_dir`` (a run or simulate folder) with the baseline file ``baseline``.

    Tolerances: the baseline's ``tolerances`` first, then the ``regression:``
    section of the experiment as run (``experiment.yaml`` of the run), then the
    defaults; SI. Trajectory samples are compared when the baseline has them.

    Raises:
        ConfigError: no such folder, not a finished run, a corrupt baseline, or a
            baseline of another experiment.
    """
    baseline = Path(baseline)
    base = read_baseline(baseline)
    sim = find_sim_dir(run_dir)
    metrics = read_metrics(sim)
    if metrics["experiment"] != base.experiment:
        raise ConfigError([Issue(("experiment",), f"is the baseline of experiment {base.experiment!r}, but the run in "
                                 f"{sim} is of experiment {metrics['experiment']!r}", file=baseline)])
    cfg, _ = load_model(ExperimentConfig, experiment_path(sim))
    tols = Tolerances.merge(base.tolerances, cfg.regression)
    rows, ignored = metric_rows(base.metrics, flatten_metrics(metrics), tols)
    rows += trajectory_rows(base, sim, tols)
    return CheckReport(base.experiment, Path(run_dir), baseline, tuple(rows), tuple(ignored), _notes(base, metrics))


def _notes(base: BaselineFile, metrics: dict[str, Any]) -> tuple[str, ...]:
    notes = []
    if base.handpipe_version != handpipe.__version__:
        notes.append(f"the baseline was written by handpipe {base.handpipe_version}, this is {handpipe.__version__}")
    hand = str(metrics.get("hand", ""))
    if base.hand and hand != base.hand:
        notes.append(f"the baseline's hand is {base.hand!r}, the run's is {hand!r}")
    return tuple(notes)
