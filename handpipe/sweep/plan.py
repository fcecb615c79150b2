"""SWEEP.yaml -> a validated plan: every point with its parameters and a stable id.

A point's id is a short hash of its parameters alone (sorted by path), so
reordering the grid, adding values to it or renaming the sweep keeps the ids,
and with them the run folders and their caches, of the points that stay.
Every point is validated (paths, then values through the config models and the
resolvers) before any runs: a mistake in point 37 is found before point 1 starts.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional

from handpipe.config.load import Marks, read_yaml, validate
from handpipe.config.paths import ConfigRoot, config_root, resolve_reference
from handpipe.config.sweep import SweepConfig, SweepSection
from handpipe.errors import ConfigError, Issue
from handpipe.overrides import Site, check_paths, load_experiment_with

#: Most points of one sweep: at 10-30 ms to validate each and seconds to run, 10,000 is a day of computing.
MAX_POINTS = 10_000
#: Hex digits of a point id (48 bits: a collision within a sweep is out of reach).
ID_LENGTH = 12


@dataclass(frozen=True)
class Point:
    """One point of a sweep: its id and parameters (dotted path -> value, in the files' units)."""

    id: str
    params: Mapping[str, Any]
    sites: Mapping[str, Site]


@dataclass(frozen=True)
class SweepPlan:
    """A validated sweep.

    Attributes:
        source: the SWEEP.yaml file.
        experiment: the experiment file (absolute).
        params: every parameter path, in the order the file gives them.
        points: in expansion order (grid in file order, last parameter fastest, then points).
        metrics: dotted paths into metrics.json, one column each.
        stages: the pipeline stages each point runs.
        root: the config root the points were validated against (the sweep file's);
            every point runs against the same one.
    """

    name: str
    source: Path
    experiment: Path
    config: SweepSection
    params: tuple[str, ...]
    points: tuple[Point, ...]
    metrics: tuple[str, ...]
    stages: tuple[str, ...]
    root: ConfigRoot


def point_id(params: Mapping[str, Any]) -> str:
    """A stable id from the parameters alone: the first hex digits of SHA-256 of their canonical JSON."""
    text = json.dumps(dict(params), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:ID_LENGTH]


def load_sweep(path: Path, *, render: Optional[bool] = None, check_values: bool = True) -> SweepPlan:
    """Read a SWEEP.yaml, expand its points and validate every one of them; nothing runs.

    Args:
        render: also render each point; None: as the file says (default no).
        check_values: validate every point's values (load and resolve its
            experiment), not only the paths. About 10-30 ms a point.

    Raises:
        ConfigError: every problem, at the sweep file's line (or the experiment's).
    """
    path = Path(path)
    root = config_root(path)  # the sweep file is the one named on the command line
    data, marks = read_yaml(path)
    if isinstance(data, dict) and "drive" in data:  # an experiment that declares its own sweep
        cfg, experiment, default_name = _own_sweep(path, data, marks)
        marks = _Within(marks, ("sweep",))  # the section's problems at the experiment file's lines
    else:
        cfg = validate(SweepConfig, data, marks)
        experiment = resolve_reference(path.parent, cfg.experiment, marks, ("experiment",), kind="experiment file", root=root)
        default_name = path.stem
    name = cfg.name or default_name
    if cfg.name is None and not _is_name(name):
        raise ConfigError([Issue(("name",), f"the file name {path.stem!r} is not a valid sweep name ([a-z][a-z0-9_]*); set 'name'", file=path, line=1)])

    _check_points_keys(cfg, marks)
    _check_point_count(cfg, marks)
    grid_sites = {k: [Site(marks, ("grid", k), ("grid", k, i)) for i in range(len(v))] for k, v in cfg.grid.items()}
    combos = list(itertools.product(*[list(enumerate(v)) for v in cfg.grid.values()])) if cfg.grid else [()]
    extra: list[tuple[Optional[int], dict[str, Any]]] = list(enumerate(cfg.points)) or [(None, {})]
    points: list[Point] = []
    first: dict[str, int] = {}
    issues: list[Issue] = []
    for combo in combos:
        for k, pt in extra:
            params: dict[str, Any] = {}
            sites: dict[str, Site] = {}
            for key, (i, value) in zip(cfg.grid, combo):
                params[key], sites[key] = value, grid_sites[key][i]
            if k is not None:  # an explicit point (the grid alone has no point of its own, k None)
                for key, value in pt.items():
                    params[key], sites[key] = value, Site(marks, ("points", k, key), ("points", k, key))
            try:
                pid = point_id(params)
            except ValueError:
                issues.append(marks.issue(("points", k) if k is not None else ("grid",), "values must be finite numbers, strings, lists or mappings"))
                continue
            if pid in first:
                if k is not None:
                    issues.append(marks.issue(("points", k), f"this point repeats point {first[pid] + 1} of the sweep (same parameters: {_show(params)})"))
                continue
            first[pid] = len(points)
            points.append(Point(pid, params, sites))
    if issues:
        raise ConfigError(issues)

    params_order = list(cfg.grid) + [k for _, p in extra for k in p if k not in cfg.grid]
    params_order = list(dict.fromkeys(params_order))
    # One site per parameter for path errors: where it is first written.
    key_sites: dict[str, Site] = {}
    for p in points:
        for key, s in p.sites.items():
            key_sites.setdefault(key, s)
    # With the hand itself swept, hand paths are checked per point, against each point's hand.
    upfront = [k for k in params_order if "experiment.hand" not in params_order or not k.startswith("hand.")]
    check_paths(experiment, upfront, source=path, sites=key_sites, root=root)
    metrics = cfg.metrics
    if check_values:
        specs = _check_points(experiment, points, path, root)
        metrics = metrics or default_metrics(specs[0])
    elif metrics is None:
        metrics = default_metrics(load_experiment_with(experiment, points[0].params, source=path, sites=points[0].sites, root=root))
    _check_metric_syntax(metrics, marks)
    do_render = cfg.render if render is None else render
    stages = ("build", "simulate", "render") if do_render else ("build", "simulate")
    return SweepPlan(name, path, experiment, cfg, tuple(params_order), tuple(points), tuple(metrics), stages, root)


def _own_sweep(path: Path, data: Any, marks: Marks) -> tuple[SweepSection, Path, str]:
    """The ``sweep:`` section of an experiment file, the file itself, and the default sweep name."""
    from handpipe.config.experiment import ExperimentConfig

    exp = validate(ExperimentConfig, data, marks)
    if exp.sweep is None:
        raise ConfigError([Issue((), "this experiment declares no sweep: add a 'sweep:' section "
                                     "(grid and/or points) or give a sweep file", file=path, line=1)])
    return exp.sweep, path.resolve(), f"{exp.name}_sweep"


class _Within(Marks):
    """The marks of a document, seen from one of its sections: locations are relative to it."""

    def __init__(self, marks: Marks, prefix: tuple):
        self.__dict__.update(marks.__dict__)
        self._marks, self._prefix = marks, tuple(prefix)

    def issue(self, loc, message: str, *, at_key: bool = False) -> Issue:
        return self._marks.issue(self._prefix + tuple(loc), message, at_key=at_key)


def default_metrics(exp: Any) -> tuple[str, ...]:
    """The columns of a sweep that names none: the verdict, contacts, tendons, tracking and each object's lift, slip and grasp quality."""
    out = ["success.passed", "contacts.final_count", "contacts.final_normal_force_n"]
    if exp.hand.tendons:
        out.append("tendons.limit_hit_samples")
    out.append("tracking.actuator_rms_m" if exp.mode == "tendon" else "tracking.rms_rad")
    for o in exp.objects:
        out += [f"objects.{o.name}.lift_m", f"objects.{o.name}.slip_over_hold_m", f"objects.{o.name}.grasp_quality.epsilon"]
    return tuple(out)


def _check_points(experiment: Path, points: list[Point], source: Path, root: ConfigRoot) -> list[Any]:
    """Load and resolve every point's experiment; every point's problems at once (repeats merged)."""
    specs: list[Any] = []
    issues: dict[tuple, tuple[Issue, int]] = {}
    for p in points:
        try:
            specs.append(load_experiment_with(experiment, p.params, source=source, sites=p.sites, root=root))
        except ConfigError as e:
            for i in e.issues:
                # The same problem in many points (a cross-field check every point trips) is told once.
                where = (str(i.file), i.line, i.column, i.path)
                first, n = issues.get(where, (i, 0))
                issues[where] = (first, n + 1)
    if issues:
        out = []
        for i, n in issues.values():
            more = f" [and {n - 1} more point(s)]" if n > 1 else ""
            out.append(Issue(i.path, i.message + more, i.file, i.line, i.column))
        raise ConfigError(sorted(out, key=lambda i: (str(i.file), i.line or 0, i.column or 0)))
    return specs


def _check_points_keys(cfg: SweepSection, marks: Marks) -> None:
    """Each point sets something, and nothing the grid sweeps."""
    issues = []
    for k, p in enumerate(cfg.points):
        if not p:
            issues.append(marks.issue(("points", k), "an empty point; a point sets at least one parameter"))
        for key in p:
            if key in cfg.grid:
                issues.append(marks.issue(("points", k, key), f"this point sets {key}, which the grid sweeps too; "
                                          "give each parameter in one place", at_key=True))
    if issues:
        raise ConfigError(issues)


def _check_point_count(cfg: SweepSection, marks: Marks) -> None:
    """At most MAX_POINTS points, counted before the grid is expanded (a 1000^3 grid must not fill memory)."""
    n = max(len(cfg.points), 1)
    for values in cfg.grid.values():
        n *= len(values)
    if n > MAX_POINTS:
        sizes = " x ".join(str(len(v)) for v in cfg.grid.values()) + (f" x {len(cfg.points)} points" if cfg.points else "")
        raise ConfigError([marks.issue(("grid",) if cfg.grid else ("points",), f"this sweep has {sizes} = {n} points, more than "
                                       f"the {MAX_POINTS} one sweep may run; split it into several sweeps")])


def _check_metric_syntax(metrics: tuple[str, ...], marks: Marks) -> None:
    bad = [(k, m) for k, m in enumerate(metrics) if not all(part.strip() == part and part for part in m.split("."))]
    if bad:
        raise ConfigError([marks.issue(("metrics", k), f"a metric is a dotted path into metrics.json such as objects.can.lift_m; got {m!r}") for k, m in bad])


def _is_name(s: str) -> bool:
    import re

    from handpipe.config.base import NAME_PATTERN

    return re.match(NAME_PATTERN, s) is not None


def _show(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in params.items())
