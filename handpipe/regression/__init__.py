"""Regression checks: a run against a baseline of its metrics and keyframe samples.

``write_baseline(run_dir, out)`` records a run; ``check_run(run_dir, baseline)``
compares another run with it and ``format_table(report)`` shows what moved.
A run folder is a ``handpipe simulate`` output (``metrics.json`` at its top) or
a ``handpipe run`` folder (the same under ``sim/``). Every value is SI, and so
are the tolerances (see :class:`handpipe.config.experiment.Regression`, the
experiment's ``regression:`` section, and :mod:`handpipe.regression.baseline`
for the file format).
"""

from __future__ import annotations

from handpipe.errors import EXIT_CRITERIA
from handpipe.regression.baseline import EXCLUDED, TRAJECTORY_GROUPS, BaselineFile, flatten_metrics, read_baseline, write_baseline
from handpipe.regression.check import CheckReport, Row, Tolerances, check_run, matches
from handpipe.regression.run import find_sim_dir
from handpipe.regression.table import format_table, summary

__all__ = [
    "EXCLUDED", "TRAJECTORY_GROUPS", "BaselineFile", "CheckReport", "Row", "Tolerances",
    "check_run", "exit_code", "find_sim_dir", "flatten_metrics", "format_table", "matches",
    "read_baseline", "summary", "write_baseline",
]


def exit_code(report: CheckReport) -> int:
    """The CLI's exit code for a finished check: 0 when it passed, else 3 (a criterion missed)."""
    return 0 if report.passed else EXIT_CRITERIA
