"""The experiment's ``compare:`` section: tolerances of ``handpipe compare`` (two runs of one experiment).

Unlike ``regression:`` (SI), the time-series tolerances are in the experiment
file's units: ``q`` in its ``angles``, ``tip`` and ``object`` in its
``units``, ``tension`` and ``contact`` in N. Metric tolerances are absolute
and SI (the unit of the metric, as its name's suffix says: ``_m``, ``_n``,
``_rad``), as metrics.json is::

    compare:
      q: {rms: 0.5, max: 2}          # deg, in an experiment with angles: deg
      tip: {max: 3}                  # mm, in an experiment with units: mm
      tension: {rms: 0.2}            # N
      metrics: {"objects.*.lift_m": 0.002, "tendons.peak_n.*": 0.5}

A group without a tolerance is only reported. See :mod:`handpipe.compare`.
"""

from __future__ import annotations

from typing import Annotated, Optional

from pydantic import Field, field_validator

from handpipe.config.base import Model

NonNeg = Annotated[float, Field(ge=0)]


class GroupTolerance(Model):
    """Largest RMS and largest absolute difference over time of a column group (B - A, over all its columns)."""

    rms: Optional[NonNeg] = None
    """Largest RMS difference over time and columns [the group's unit in this file]; unset: not checked."""
    max: Optional[NonNeg] = None
    """Largest absolute difference at any sample of any column [the group's unit in this file]; unset: not checked."""


class CompareSection(Model):
    """Tolerances of ``handpipe compare`` (RUN_B against RUN_A); the command line's ``--tol`` overrides them."""

    q: Optional[GroupTolerance] = None
    """Joint angles q/<joint> [angle unit of this file]."""
    tip: Optional[GroupTolerance] = None
    """Fingertip positions tip/<finger>/{x,y,z} [length unit of this file]."""
    object: Optional[GroupTolerance] = None
    """Object positions object/<name>/{x,y,z} [length unit of this file]."""
    tension: Optional[GroupTolerance] = None
    """Tendon tensions tension/<tendon> [N]."""
    contact: Optional[GroupTolerance] = None
    """Total normal contact force per link contact/<link>/force [N]."""
    metrics: dict[str, NonNeg] = {}
    """Largest absolute difference of metrics.json values by dotted name or pattern (``*`` any text,
    ``?`` one character), SI; an exact name wins over patterns, then the first pattern that matches
    in the order written. Metrics no entry matches are only reported."""

    @field_validator("metrics")
    @classmethod
    def _patterns(cls, v: dict[str, float]) -> dict[str, float]:
        for p in v:
            if not p.strip() or p != p.strip():
                raise ValueError(f"metric name or pattern {p!r} is empty or has surrounding spaces")
        return v
