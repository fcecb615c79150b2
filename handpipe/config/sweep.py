"""Sweep config (SWEEP.yaml): one experiment run at many points of its parameters.

Parameters are dotted override paths (:mod:`handpipe.overrides`) into the
experiment (``experiment.<path>``) or its hand (``hand.<path>``); values are in
those files' own units. Example::

    name: power_grasp_friction
    experiment: ../experiments/power_grasp.yaml
    grid:
      experiment.scene.objects.can.friction: [0.3, 0.6, 1.0]
      hand.tendons.left_flexor.stiffness: [1000, 2000]
    points:
      - {experiment.scene.objects.can.mass: 0.10}
      - {experiment.scene.objects.can.mass: 0.20}
    metrics: [success.passed, objects.can.lift_m]

The points are the cartesian product of the grid, times the list of
``points`` (each merged into every grid combination): a grid alone, a list
alone, or both.
"""

from __future__ import annotations

from typing import Annotated, Any, Optional

from pydantic import Field, model_validator

from handpipe.config.base import Model, Name

#: A parameter: ``experiment.`` or ``hand.``, then keys, item names or indices, dot-separated
#: (checked against the experiment's models by :func:`handpipe.overrides.check_paths`).
ParamPath = str
#: A metric: a dotted path into metrics.json, e.g. ``objects.can.lift_m``.
MetricPath = str


class SweepSection(Model):
    """The parameter points to run an experiment at, and the metrics to tabulate.

    Written as a sweep file's body (:class:`SweepConfig`) or as an experiment's
    own ``sweep:`` section (then ``handpipe sweep EXPERIMENT.yaml``).
    """

    name: Optional[Name] = None
    """Sweep name; its output folder is <out>/<name>. Default: the file's name without .yaml."""
    description: str = ""
    grid: dict[ParamPath, Annotated[tuple[Any, ...], Field(min_length=1)]] = {}
    """Parameter -> list of values; every combination is a point (cartesian product)."""
    points: tuple[dict[ParamPath, Any], ...] = ()
    """Points as a list of {parameter: value}; with a grid, each is combined with every grid point."""
    metrics: Optional[Annotated[tuple[MetricPath, ...], Field(min_length=1)]] = None
    """Dotted paths into each run's metrics.json, one column each in sweep.parquet.
    Default: success.passed, contact and tendon summaries, the tracking error, and per object
    its lift, slip and grasp quality. Wall-clock metrics (wall_s, steps_per_s, real_time_factor)
    would make the table differ from run to run; sweep.json has each point's time instead."""
    render: bool = False
    """Also render every point (frames, video); off by default: a sweep is about numbers."""

    @model_validator(mode="after")
    def _something_to_sweep(self) -> "SweepSection":
        if not self.grid and not self.points:
            raise ValueError("a sweep needs 'grid' (parameter -> values) and/or 'points' (a list of {parameter: value})")
        return self


class SweepConfig(SweepSection):
    """A sweep file: an experiment, the parameter points to run it at, and the metrics to tabulate."""

    experiment: str
    """Experiment file, relative to this file."""
