"""Two runs of one experiment side by side: ``handpipe compare RUN_A RUN_B`` (two engines, two hand versions, two commits).

A run is a ``handpipe simulate`` folder (trajectory.parquet, metrics.json,
experiment.yaml) or a ``handpipe run`` folder (the same under ``sim/``),
found as ``handpipe check`` finds it (:func:`handpipe.regression.find_sim_dir`).
Every difference is ``B - A``.

Groups (:data:`GROUPS`): time series ``q`` (q/<joint>, rad), ``tip``
(tip/<finger>/{x,y,z}, m), ``object`` (object/<name>/{x,y,z}, m),
``tension`` (tension/<tendon>, N), ``contact`` (contact/<link>/force, N), and
``metrics`` (every numeric leaf of metrics.json as ``handpipe check`` flattens
it, :func:`handpipe.regression.flatten_metrics`: wall times and the other
:data:`handpipe.regression.EXCLUDED` parts left out; true/false leaves are
listed as flags, not compared).

A time series group: B is sampled at A's sample times (linear
interpolation, :meth:`handpipe.trajectory.Trajectory.sample`) over the span
both runs cover; then the RMS and the largest absolute difference over every
sample of every column the two runs share, the column and time of that
largest one, the same per column, and the difference at each of the
experiment's drive keyframes. Each number is given in SI and in RUN_A's
experiment's units (``units`` for tip and object, ``angles`` for q; N for
tension and contact). Columns only one run has are listed, not compared.

Tolerances (:class:`handpipe.config.compare.CompareSection`, the ``compare:``
section of RUN_A's experiment as run, in its units; ``--tol GROUP.rms=V``,
``GROUP.max=V`` and ``metrics.PATTERN=V`` override it): a stated tolerance
exceeded fails the comparison (the CLI exits with 3); a group without one is
only reported.

Outputs (:func:`write_outputs`, the folder assembled under a temporary name
and swapped in whole; the same inputs give the same bytes): ``compare.json``
(every number), ``<group>.png`` for each time series group with shared
columns (both runs' curves of its worst column and their difference) and
``report.md`` (a table per group, the verdicts, the plots).
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from handpipe import atomic
from handpipe.config.compare import CompareSection
from handpipe.errors import ConfigError, Issue
from handpipe.regression.check import matches
from handpipe.regression.run import METRICS, RUN_SIM_DIR, TRAJECTORY, experiment_path, find_sim_dir, read_metrics

FORMAT = 1
#: Time series groups, in report order.
SERIES: tuple[str, ...] = ("q", "tip", "object", "tension", "contact")
#: Every group a tolerance can name.
GROUPS: tuple[str, ...] = (*SERIES, "metrics")
#: What each time series group holds, for messages and the report.
DESCRIPTION: Mapping[str, str] = {
    "q": "joint angles q/<joint>",
    "tip": "fingertip positions tip/<finger>/{x,y,z}",
    "object": "object positions object/<name>/{x,y,z}",
    "tension": "tendon tensions tension/<tendon>",
    "contact": "contact forces contact/<link>/force",
    "metrics": "metrics.json values (SI)",
}
#: The kind of quantity of each time series group: its SI unit follows, and the file unit it is shown in.
KIND: Mapping[str, str] = {"q": "angle", "tip": "length", "object": "length", "tension": "force", "contact": "force"}
SI_UNIT: Mapping[str, str] = {"angle": "rad", "length": "m", "force": "N"}
#: Name of the output file written last, by which an earlier output folder is recognised.
MARKER = "compare.json"
#: Plot resolution [dots per inch]; the size is fixed too, so the bytes depend only on the data.
DPI = 100


# ----------------------------------------------------------------------------- runs


@dataclass(frozen=True)
class Run:
    """One run as compared: its folders, name, metrics, trajectory and experiment."""

    path: Path
    """The folder named on the command line."""
    sim_dir: Path
    """The folder that holds metrics.json (``path`` or ``path/sim``)."""
    name: str
    """A short name for labels: the run folder's name (a ``handpipe run`` folder's, not ``sim``)."""
    metrics: dict[str, Any]
    trajectory: Any  # handpipe.trajectory.Trajectory
    spec: Any  # handpipe.simulate.experiment.ExperimentSpec

    @property
    def experiment(self) -> str:
        return str(self.metrics["experiment"])


def run_name(path: Path, sim_dir: Path) -> str:
    """The name of a run for labels: its folder's, or for a ``handpipe run`` folder's ``sim/`` its parent's."""
    path = Path(path).resolve()
    if path.is_file():
        path = path.parent
    if path.name == RUN_SIM_DIR and path == Path(sim_dir).resolve() and (path.parent / "manifest.json").exists():
        path = path.parent
    return path.name or str(path)


def read_run(path: Path) -> Run:
    """Read a run folder: metrics.json, trajectory.parquet and experiment.yaml (the experiment as run).

    Raises:
        ConfigError: no such folder, not a finished run, or a missing or corrupt file (named).
    """
    from handpipe.simulate.experiment import load_recorded_experiment
    from handpipe.trajectory import read_parquet

    path = Path(path)
    sim = find_sim_dir(path)
    metrics = read_metrics(sim)
    traj = read_parquet(sim / TRAJECTORY)
    spec = load_recorded_experiment(experiment_path(sim))
    return Run(path, sim, run_name(path, sim), metrics, traj, spec)


def default_out_dir(run_a: Path, run_b: Path) -> Path:
    """``<RUN_A>/compare_<name of RUN_B>`` (RUN_A as named: a ``handpipe run`` folder gets it beside sim/)."""
    run_a = Path(run_a)
    if run_a.is_file():
        run_a = run_a.parent
    return run_a / f"compare_{run_name(Path(run_b), find_sim_dir(run_b))}"


# ----------------------------------------------------------------------------- units


@dataclass(frozen=True)
class Units:
    """RUN_A's experiment units: SI per file unit, by kind of quantity."""

    length: str
    angle: str

    def name(self, kind: str) -> str:
        return {"length": self.length, "angle": self.angle, "force": "N"}[kind]

    def scale(self, kind: str) -> float:
        """SI per file unit (m per mm, rad per deg, 1 for N)."""
        from handpipe.model.templates import ANGLE_SCALE, LENGTH_SCALE

        return {"length": LENGTH_SCALE[self.length], "angle": ANGLE_SCALE[self.angle], "force": 1.0}[kind]

    def shown(self, kind: str, si: float) -> float:
        """An SI value in the file's unit."""
        return si / self.scale(kind)


# ----------------------------------------------------------------------------- tolerances


@dataclass(frozen=True)
class Limit:
    """A stated tolerance: its value in the file's unit, in SI, and where it was stated."""

    value: float
    si: float
    source: str


@dataclass(frozen=True)
class Overrides:
    """Tolerances from the command line (``--tol``), in RUN_A's experiment's units."""

    series: Mapping[tuple[str, str], float] = field(default_factory=dict)
    """(group, 'rms' | 'max') -> value [file unit]."""
    metrics: Mapping[str, float] = field(default_factory=dict)
    """metric name or pattern -> absolute tolerance [SI]."""


def tol_syntax() -> str:
    """The forms ``--tol`` takes, for messages."""
    return (f"expected GROUP.rms=VALUE or GROUP.max=VALUE (GROUP one of {', '.join(SERIES)}; in the experiment's "
            "units: q in its angle unit, tip and object in its length unit, tension and contact in N) or "
            "metrics.PATTERN=VALUE (a metric name or pattern, SI; metrics=VALUE for every metric)")


def parse_tolerances(items: Sequence[str]) -> Overrides:
    """``--tol`` arguments -> :class:`Overrides`; a later one for the same key wins.

    Raises:
        ConfigError: bad syntax, an unknown group or a value that is not a number >= 0 (one issue each).
    """
    series: dict[tuple[str, str], float] = {}
    metric: dict[str, float] = {}
    issues = []
    for item in items:
        def bad(message: str) -> None:
            issues.append(Issue(("--tol",), f"{item!r}: {message}"))

        key, eq, text = item.rpartition("=")
        key = key.strip()
        if not eq or not key:
            bad(tol_syntax())
            continue
        try:
            value = float(text)
        except ValueError:
            bad(f"{text.strip()!r} is not a number; {tol_syntax()}")
            continue
        if not math.isfinite(value) or value < 0:
            bad(f"a tolerance is a finite number >= 0, got {text.strip()}")
            continue
        group, dot, rest = key.partition(".")
        if group == "metrics":
            pattern = rest if dot else "*"
            if not pattern.strip() or pattern != pattern.strip():
                bad(f"metric name or pattern {pattern!r} is empty or has surrounding spaces")
                continue
            metric.pop(pattern, None)  # re-inserted last: the command line's order is its precedence
            metric[pattern] = value
        elif group not in SERIES:
            bad(f"unknown group {group!r}; valid groups: {', '.join(GROUPS)}")
        elif rest not in ("rms", "max"):
            bad(f"group {group!r} takes {group}.rms=VALUE or {group}.max=VALUE, not {key!r}")
        else:
            series[(group, rest)] = value
    if issues:
        raise ConfigError(issues)
    return Overrides(series, metric)


def series_limits(group: str, section: CompareSection, overrides: Overrides, units: Units) -> dict[str, Limit]:
    """The stated tolerances of a time series group: 'rms' and/or 'max' -> :class:`Limit`."""
    scale = units.scale(KIND[group])
    tol = getattr(section, group)
    out = {}
    for what in ("rms", "max"):
        if (group, what) in overrides.series:
            v, src = overrides.series[(group, what)], f"--tol {group}.{what}"
        elif tol is not None and getattr(tol, what) is not None:
            v, src = getattr(tol, what), f"compare.{group}.{what}"
        else:
            continue
        out[what] = Limit(float(v), float(v) * scale, src)
    return out


def metric_limit(name: str, section: CompareSection, overrides: Overrides) -> Optional[Limit]:
    """The tolerance of one metric [SI]: the command line's first (exact name, then patterns), then the experiment's."""
    for label, table in (("--tol metrics", overrides.metrics), ("compare.metrics", section.metrics)):
        if name in table:
            return Limit(float(table[name]), float(table[name]), f"{label}[{name!r}]")
        for pattern, v in table.items():
            if matches(pattern, name):
                return Limit(float(v), float(v), f"{label}[{pattern!r}]")
    return None


# ----------------------------------------------------------------------------- comparing


def series_columns(traj: Any, group: str) -> list[str]:
    """The columns of a time series group, in the trajectory's order."""
    out = []
    for c in traj.columns:
        parts = c.split("/")
        if parts[0] != group:
            continue
        if group in ("q", "tension") and len(parts) == 2:
            out.append(c)
        elif group in ("tip", "object") and len(parts) == 3 and parts[2] in ("x", "y", "z"):
            out.append(c)
        elif group == "contact" and len(parts) == 3 and parts[2] == "force":
            out.append(c)
    return out


def _pair(si: float, kind: str, units: Units) -> dict[str, Any]:
    """A value in SI and in the file's unit."""
    return {"si": _num(si), "unit": _num(units.shown(kind, si))}


def _num(x: Any) -> Any:
    """A JSON number: NaN as null, numpy scalars as Python floats."""
    if x is None:
        return None
    x = float(x)
    return None if math.isnan(x) else x


def _verdict(limits: Mapping[str, Limit], values: Mapping[str, float], kind: str, units: Units) -> tuple[str, list[dict[str, Any]]]:
    """'pass', 'fail' or 'none' (no tolerance), and each exceeded tolerance: what, value, limit, by how much."""
    if not limits:
        return "none", []
    exceeded = []
    for what, lim in limits.items():
        v = values[what]
        if v > lim.si:
            exceeded.append({"what": what, "value": _pair(v, kind, units), "tolerance": _pair(lim.si, kind, units),
                             "by": _pair(v - lim.si, kind, units), "source": lim.source})
    return ("fail" if exceeded else "pass"), exceeded


@dataclass(frozen=True)
class Aligned:
    """Both runs at A's sample times within the span both cover, and at the keyframes."""

    times: np.ndarray
    a: Any  # Trajectory: A at its own samples, so its values exactly
    b: Any  # Trajectory: B interpolated there
    keyframes: tuple[float, ...]
    ka: Any  # Trajectories at the keyframes, or None without any
    kb: Any

    @classmethod
    def of(cls, a: Run, b: Run, times: np.ndarray, keyframes: Sequence[float]) -> "Aligned":
        kf = tuple(keyframes)
        ka = a.trajectory.sample(kf) if kf else None
        kb = b.trajectory.sample(kf) if kf else None
        return cls(times, a.trajectory.sample(times), b.trajectory.sample(times), kf, ka, kb)


def compare_series(group: str, a: Run, b: Run, al: Aligned, units: Units,
                   limits: Mapping[str, Limit]) -> tuple[dict[str, Any], Optional[dict[str, Any]]]:
    """The comparison of one time series group (JSON-ready) and the data of its plot (None without shared columns)."""
    kind = KIND[group]
    cols_a, cols_b = series_columns(a.trajectory, group), series_columns(b.trajectory, group)
    shared = [c for c in cols_a if c in set(cols_b)]
    doc: dict[str, Any] = {
        "description": DESCRIPTION[group],
        "si_unit": SI_UNIT[kind],
        "unit": units.name(kind),
        "si_per_unit": units.scale(kind),
        "columns": shared,
        "only_in_a": [c for c in cols_a if c not in set(cols_b)],
        "only_in_b": [c for c in cols_b if c not in set(cols_a)],
        "tolerance": {w: {"value": lim.value, "si": lim.si, "source": lim.source} for w, lim in limits.items()},
    }
    if not shared:
        verdict = "none" if not limits else "fail"
        doc.update(rms=None, max=None, per_column={}, keyframes=[], verdict=verdict, plot=None,
                   exceeded=[{"what": w, "value": None, "tolerance": _pair(lim.si, kind, units), "by": None,
                              "source": lim.source, "note": "no column both runs have"} for w, lim in limits.items()])
        return doc, None
    times = al.times
    va = np.stack([al.a.columns[c] for c in shared], axis=1)
    vb = np.stack([al.b.columns[c] for c in shared], axis=1)
    d = vb - va
    ad = np.abs(d)
    rms = float(np.sqrt(np.mean(d * d)))
    k = int(np.argmax(ad))  # the first of equal ones, in time then column order
    i, j = divmod(k, ad.shape[1])
    per_column = {}
    for jj, c in enumerate(shared):
        ii = int(np.argmax(ad[:, jj]))
        per_column[c] = {"rms": _pair(float(np.sqrt(np.mean(d[:, jj] ** 2))), kind, units),
                         "max": _pair(float(ad[ii, jj]), kind, units), "time_s": float(times[ii]),
                         "diff_at_max": _pair(float(d[ii, jj]), kind, units)}
    kf_rows = []
    if al.keyframes:
        for n, t in enumerate(al.keyframes):
            diffs = {c: float(al.kb.columns[c][n] - al.ka.columns[c][n]) for c in shared}
            worst = max(shared, key=lambda c: abs(diffs[c]))  # the first of equal ones
            kf_rows.append({"time_s": float(t), "max": _pair(abs(diffs[worst]), kind, units), "column": worst,
                            "diff": {c: _pair(v, kind, units) for c, v in diffs.items()}})
    verdict, exceeded = _verdict(limits, {"rms": rms, "max": float(ad[i, j])}, kind, units)
    doc.update(
        rms=_pair(rms, kind, units),
        max={**_pair(float(ad[i, j]), kind, units), "column": shared[j], "time_s": float(times[i]),
             "diff": _pair(float(d[i, j]), kind, units)},
        per_column=per_column, keyframes=kf_rows, verdict=verdict, exceeded=exceeded, plot=f"{group}.png",
    )
    plot = {"column": shared[j], "times": times, "a": va[:, j], "b": vb[:, j], "time_max": float(times[i])}
    return doc, plot


def compare_metrics(a: Run, b: Run, section: CompareSection, overrides: Overrides) -> dict[str, Any]:
    """The comparison of metrics.json (SI), JSON-ready."""
    from handpipe.regression import flatten_metrics

    fa, fb = flatten_metrics(a.metrics), flatten_metrics(b.metrics)
    numeric_a = {k: v for k, v in fa.items() if not isinstance(v, bool)}
    numeric_b = {k: v for k, v in fb.items() if not isinstance(v, bool)}
    flags = {k: {"a": fa[k], "b": fb[k], "same": fa[k] == fb[k]}
             for k in sorted(set(fa) & set(fb)) if isinstance(fa[k], bool) or isinstance(fb[k], bool)}
    rows: dict[str, Any] = {}
    exceeded = []
    stated = 0
    worst_name, worst = None, -1.0
    for name in sorted(set(numeric_a) & set(numeric_b)):
        va, vb = numeric_a[name], numeric_b[name]
        if isinstance(va, bool) or isinstance(vb, bool):
            continue  # a flag in one run, a number in the other: listed with the flags
        lim = metric_limit(name, section, overrides)
        if va is None or vb is None:  # null: a NaN in metrics.json
            diff = None
            ok = va is None and vb is None
        else:
            diff = float(vb) - float(va)
            ok = True if lim is None else abs(diff) <= lim.si
            if abs(diff) > worst:
                worst_name, worst = name, abs(diff)
        row = {"a": _num(va), "b": _num(vb), "diff": diff}
        if lim is not None:
            stated += 1
            row["tolerance"] = {"si": lim.si, "source": lim.source}
            row["passed"] = ok
            if not ok:
                exceeded.append({"what": name, "value": None if diff is None else abs(diff), "tolerance": lim.si,
                                 "by": None if diff is None else abs(diff) - lim.si, "source": lim.source})
        rows[name] = row
    differing = sorted(n for n, r in rows.items() if (r["diff"] is not None and r["diff"] != 0) or (r["a"] is None) != (r["b"] is None))
    return {
        "description": DESCRIPTION["metrics"],
        "compared": len(rows),
        "differing": differing,
        "max": None if worst_name is None else {"si": worst, "metric": worst_name, "diff": rows[worst_name]["diff"]},
        "only_in_a": sorted(set(numeric_a) - set(numeric_b)),
        "only_in_b": sorted(set(numeric_b) - set(numeric_a)),
        "flags": flags,
        "values": rows,
        "tolerances_stated": stated,
        "tolerance": {"compare.metrics": dict(section.metrics), "--tol metrics": dict(overrides.metrics)},
        "verdict": "none" if not stated else "fail" if exceeded else "pass",
        "exceeded": exceeded,
    }


@dataclass(frozen=True)
class Comparison:
    """The outcome of :func:`compare_runs`: ``doc`` is compare.json's content, ``plots`` the data of each plot."""

    a: Run
    b: Run
    doc: dict[str, Any]
    plots: dict[str, dict[str, Any]]

    @property
    def passed(self) -> bool:
        """No stated tolerance exceeded."""
        return bool(self.doc["passed"])

    @property
    def stated(self) -> bool:
        """Whether any group has a stated tolerance."""
        return any(self.doc["groups"][g]["verdict"] != "none" for g in GROUPS)

    @property
    def failures(self) -> list[tuple[str, dict[str, Any]]]:
        """(group, exceeded tolerance) of every failure."""
        return [(g, e) for g in GROUPS for e in self.doc["groups"][g]["exceeded"]]


def compare_runs(run_a: Path, run_b: Path, overrides: Optional[Overrides] = None) -> Comparison:
    """Compare two runs of one experiment (B - A); tolerances: ``overrides``, then RUN_A's ``compare:`` section.

    Raises:
        ConfigError: a run folder is missing, not a run, or has a missing or corrupt file;
            the runs are of different experiments; they share no time span.
    """
    overrides = overrides or Overrides()
    a = read_run(run_a)
    b = read_run(run_b)
    if a.experiment != b.experiment:
        raise ConfigError([Issue(("experiment",), f"is {b.experiment!r}, but RUN_A ({a.sim_dir}) is a run of experiment "
                                 f"{a.experiment!r}: only runs of the same experiment can be compared", file=b.sim_dir / METRICS)])
    cfg = a.spec.config
    units = Units(cfg.units, cfg.angles)
    ta, tb = a.trajectory.time, b.trajectory.time
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    times = ta[(ta >= lo) & (ta <= hi)]
    if len(times) == 0:
        raise ConfigError([Issue((), f"covers {tb[0]:g}..{tb[-1]:g} s, RUN_A {ta[0]:g}..{ta[-1]:g} s: no sample of "
                                 "RUN_A lies in a time span both runs cover", file=b.sim_dir / TRAJECTORY)])
    all_kf = sorted({float(t) for t in a.spec.keyframe_times})
    keyframes = [t for t in all_kf if lo <= t <= hi]
    notes = _notes(a, b, all_kf, keyframes, times)
    groups: dict[str, Any] = {}
    plots = {}
    aligned = Aligned.of(a, b, times, keyframes)
    for g in SERIES:
        doc, plot = compare_series(g, a, b, aligned, units, series_limits(g, cfg.compare, overrides, units))
        groups[g] = doc
        if plot is not None:
            plots[g] = plot
    groups["metrics"] = compare_metrics(a, b, cfg.compare, overrides)
    passed = all(groups[g]["verdict"] != "fail" for g in GROUPS)
    doc = {
        "format": FORMAT,
        "experiment": a.experiment,
        "difference": "b - a",
        "runs": {k: _run_doc(r) for k, r in (("a", a), ("b", b))},
        "units": {"length": units.length, "angle": units.angle, "force": "N", "from": "RUN_A's experiment"},
        "times": {
            "a": _span(ta), "b": _span(tb), "compared": _span(times),
            "aligned": "B linearly interpolated at A's sample times within the span both cover",
        },
        "keyframe_times_s": keyframes,
        "groups": groups,
        "passed": passed,
        "notes": notes,
    }
    return Comparison(a, b, doc, plots)


def _span(t: np.ndarray) -> dict[str, Any]:
    return {"start_s": float(t[0]), "end_s": float(t[-1]), "samples": int(len(t))}


def _run_doc(r: Run) -> dict[str, Any]:
    return {
        "name": r.name,
        "path": str(r.path.resolve()),
        "sim_dir": str(r.sim_dir.resolve()),
        "hand": str(r.metrics.get("hand", "")),
        "engine": str(r.metrics.get("engine", "pybullet")),
        "handpipe_version": str(r.trajectory.meta.get("handpipe_version", "")),
    }


def _notes(a: Run, b: Run, all_kf: list[float], keyframes: list[float], times: np.ndarray) -> list[str]:
    notes = []
    if a.metrics.get("hand") != b.metrics.get("hand"):
        notes.append(f"the runs' hands differ: A {a.metrics.get('hand')!r}, B {b.metrics.get('hand')!r}")
    ea, eb = a.metrics.get("engine", "pybullet"), b.metrics.get("engine", "pybullet")
    if ea != eb:
        notes.append(f"the runs' engines differ: A {ea}, B {eb}")
    if not np.array_equal(a.trajectory.time, b.trajectory.time):
        notes.append(f"the runs' sample times differ (A {len(a.trajectory)} samples over {a.trajectory.time[0]:g}.."
                     f"{a.trajectory.time[-1]:g} s, B {len(b.trajectory)} over {b.trajectory.time[0]:g}.."
                     f"{b.trajectory.time[-1]:g} s): B is interpolated at A's {len(times)} samples in the span both cover")
    kb = sorted({float(t) for t in b.spec.keyframe_times})
    if kb != all_kf:
        notes.append(f"the runs' keyframe times differ (A {all_kf}, B {kb}): A's are used")
    if len(keyframes) < len(all_kf):
        notes.append(f"keyframes outside the span both runs cover are left out: {sorted(set(all_kf) - set(keyframes))}")
    if a.spec.config.compare != b.spec.config.compare:
        notes.append("the runs' experiments state different compare: tolerances; RUN_A's are used")
    if (a.spec.config.units, a.spec.config.angles) != (b.spec.config.units, b.spec.config.angles):
        notes.append(f"the runs' experiment files use different units; RUN_A's ({a.spec.config.units}, "
                     f"{a.spec.config.angles}) are used")
    return notes


# ----------------------------------------------------------------------------- text


def _g(x: Optional[float]) -> str:
    return "-" if x is None else f"{x:.4g}"


def _limits_text(g: dict[str, Any]) -> str:
    tol = g["tolerance"]
    if not tol:
        return "no tolerance"
    return ", ".join(f"{w} {t['value']:g} {g['unit']}" for w, t in tol.items())


def summary_lines(c: Comparison) -> list[str]:
    """What the CLI prints: the runs, one line per group (rms, max, where, tolerance, verdict), failures, notes."""
    doc = c.doc
    ra, rb = doc["runs"]["a"], doc["runs"]["b"]
    span = doc["times"]["compared"]
    lines = [f"compare {doc['experiment']!r}: A {ra['name']} ({c.a.path}), B {rb['name']} ({c.b.path}); B - A over "
             f"{span['samples']} samples, {span['start_s']:g}..{span['end_s']:g} s, {len(doc['keyframe_times_s'])} keyframes"]
    verdict_text = {"pass": "PASS", "fail": "FAIL", "none": "-"}
    for name in SERIES:
        g = doc["groups"][name]
        if g["rms"] is None:
            text = f"  {name:<8} no column both runs have"
        else:
            u = g["unit"]
            text = (f"  {name:<8} rms {_g(g['rms']['unit'])} {u}, max {_g(g['max']['unit'])} {u} at "
                    f"{g['max']['column']}, t {g['max']['time_s']:g} s")
        lines.append(f"{text}; {_limits_text(g)}; {verdict_text[g['verdict']]}")
    m = doc["groups"]["metrics"]
    where = f"max |diff| {_g(m['max']['si'])} at {m['max']['metric']}" if m["max"] else "nothing to compare"
    tol = f"{m['tolerances_stated']} with a tolerance" if m["tolerances_stated"] else "no tolerance"
    lines.append(f"  {'metrics':<8} {m['compared']} compared, {len(m['differing'])} differ, {where} (SI); {tol}; "
                 f"{verdict_text[m['verdict']]}")
    for name in GROUPS:
        g = doc["groups"][name]
        only = [f"only in A: {', '.join(g['only_in_a'])}"] if g["only_in_a"] else []
        only += [f"only in B: {', '.join(g['only_in_b'])}"] if g["only_in_b"] else []
        if only:
            lines.append(f"  {name}: not compared, {'; '.join(only)}")
    for group, e in c.failures:
        lines.append("  FAIL " + failure_text(group, e, doc["groups"][group]))
    lines += [f"  note: {n}" for n in doc["notes"]]
    return lines


def failure_text(group: str, e: dict[str, Any], g: dict[str, Any]) -> str:
    """One exceeded tolerance as text: which group, by how much."""
    if group == "metrics":
        if e["value"] is None:
            return f"metrics: {e['what']} is null in one run only (tolerance {e['tolerance']:g}, {e['source']})"
        return (f"metrics: {e['what']} differs by {e['value']:.4g}, tolerance {e['tolerance']:g} ({e['source']}): "
                f"{e['by']:.4g} over")
    u = g["unit"]
    if e["value"] is None:
        return f"{group}: {e['note']} (tolerance {e['what']} {e['tolerance']['unit']:g} {u}, {e['source']})"
    return (f"{group}: {e['what']} {e['value']['unit']:.4g} {u} exceeds {e['tolerance']['unit']:g} {u} "
            f"({e['source']}) by {e['by']['unit']:.4g} {u}")


def report_text(c: Comparison) -> str:
    """report.md: the runs, a table per group, the verdicts, links to the plots."""
    doc = c.doc
    ra, rb = doc["runs"]["a"], doc["runs"]["b"]
    span = doc["times"]["compared"]
    verdict = "PASS" if doc["passed"] else "FAIL"
    out = [f"# Compare: {doc['experiment']}", ""]
    stated = any(doc["groups"][g]["verdict"] != "none" for g in GROUPS)
    out.append(f"**{verdict}**" + ("" if stated else " (no tolerance stated: a report only)"))
    if c.failures:
        out += [""] + [f"- FAIL {failure_text(g, e, doc['groups'][g])}" for g, e in c.failures]
    out += ["", "| run | name | folder | hand | engine | handpipe |", "|---|---|---|---|---|---|",
            f"| A | {ra['name']} | `{ra['sim_dir']}` | {ra['hand']} | {ra['engine']} | {ra['handpipe_version']} |",
            f"| B | {rb['name']} | `{rb['sim_dir']}` | {rb['hand']} | {rb['engine']} | {rb['handpipe_version']} |", "",
            f"Differences are B - A, B interpolated at A's {span['samples']} samples over {span['start_s']:g}.."
            f"{span['end_s']:g} s; keyframes at {', '.join(f'{t:g}' for t in doc['keyframe_times_s']) or 'none'} s. "
            f"Units: {doc['units']['length']}, {doc['units']['angle']}, N (RUN_A's experiment); SI in compare.json too.", ""]
    out += [f"Note: {n}\n" for n in doc["notes"]]
    out += ["## Summary", "", "| group | rms | max | where | tolerance | verdict |", "|---|---|---|---|---|---|"]
    names = {"pass": "PASS", "fail": "FAIL", "none": "-"}
    for name in SERIES:
        g = doc["groups"][name]
        if g["rms"] is None:
            out.append(f"| [{name}](#{name}) | - | - | no shared column | {_limits_text(g)} | {names[g['verdict']]} |")
        else:
            u = g["unit"]
            out.append(f"| [{name}](#{name}) | {_g(g['rms']['unit'])} {u} | {_g(g['max']['unit'])} {u} | "
                       f"{g['max']['column']} at {g['max']['time_s']:g} s | {_limits_text(g)} | {names[g['verdict']]} |")
    m = doc["groups"]["metrics"]
    where = f"{m['max']['metric']}" if m["max"] else "-"
    out.append(f"| [metrics](#metrics) | - | {_g(m['max']['si']) if m['max'] else '-'} (SI) | {where} | "
               f"{m['tolerances_stated']} stated | {names[m['verdict']]} |")
    for name in SERIES:
        g = doc["groups"][name]
        out += ["", f"## {name}", "", f"{g['description']} [{g['unit']}]; {_limits_text(g)}: **{names[g['verdict']]}**.", ""]
        if g["only_in_a"] or g["only_in_b"]:
            out += [f"Not compared: only in A: {', '.join(g['only_in_a']) or 'none'}; only in B: "
                    f"{', '.join(g['only_in_b']) or 'none'}.", ""]
        if g["rms"] is None:
            continue
        kfs = g["keyframes"]
        head = "| column | rms | max | t of max [s] |" + "".join(f" at {k['time_s']:g} s |" for k in kfs)
        out += [head, "|---" * (4 + len(kfs)) + "|"]
        for col, pc in g["per_column"].items():
            out.append(f"| {col} | {_g(pc['rms']['unit'])} | {_g(pc['max']['unit'])} | {pc['time_s']:g} |"
                       + "".join(f" {_g(k['diff'][col]['unit'])} |" for k in kfs))
        out += ["", f"![{name}: {g['max']['column']}]({g['plot']})"]
    out += ["", "## metrics", "", f"{m['compared']} numeric values compared (SI), {len(m['differing'])} differ; "
            f"{m['tolerances_stated']} with a tolerance: **{names[m['verdict']]}**.", ""]
    shown = [n for n in m["values"] if n in set(m["differing"]) or "tolerance" in m["values"][n]]
    if shown:
        out += ["| metric | A | B | B - A | tolerance | verdict |", "|---|---|---|---|---|---|"]
        for n in shown:
            r = m["values"][n]
            tol = f"{r['tolerance']['si']:g}" if "tolerance" in r else "-"
            v = "-" if "passed" not in r else "PASS" if r["passed"] else "FAIL"
            out.append(f"| {n} | {_g(r['a'])} | {_g(r['b'])} | {_g(r['diff'])} | {tol} | {v} |")
    changed = [n for n, f in m["flags"].items() if not f["same"]]
    if changed:
        out += ["", "Flags that differ: " + ", ".join(f"{n} (A {m['flags'][n]['a']}, B {m['flags'][n]['b']})" for n in changed)]
    if m["only_in_a"] or m["only_in_b"]:
        out += ["", f"Not compared: only in A: {', '.join(m['only_in_a']) or 'none'}; only in B: {', '.join(m['only_in_b']) or 'none'}."]
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- files


def plot_png(c: Comparison, group: str) -> bytes:
    """The PNG of a time series group: A's and B's curves of its worst column, and B - A below (same bytes for same data)."""
    from matplotlib.figure import Figure

    p = c.plots[group]
    g = c.doc["groups"][group]
    kind = KIND[group]
    units = Units(c.doc["units"]["length"], c.doc["units"]["angle"])
    s = 1.0 / units.scale(kind)
    u = g["unit"]
    fig = Figure(figsize=(8.0, 5.5))
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    top.plot(p["times"], p["a"] * s, label=f"A: {c.a.name}", color="tab:blue", lw=1.6)
    top.plot(p["times"], p["b"] * s, label=f"B: {c.b.name}", color="tab:orange", lw=1.2, ls="--")
    top.set_ylabel(f"{p['column']} [{u}]")
    top.set_title(f"{c.doc['experiment']}: {group}, worst column {p['column']} "
                  f"(max |B - A| {g['max']['unit']:.4g} {u} at {g['max']['time_s']:g} s)", fontsize=10)
    top.legend(loc="best", fontsize=9)
    bottom.plot(p["times"], (p["b"] - p["a"]) * s, color="tab:red", lw=1.2)
    bottom.axhline(0.0, color="0.6", lw=0.8)
    if "max" in g["tolerance"]:
        lim = g["tolerance"]["max"]["value"]
        for y in (lim, -lim):
            bottom.axhline(y, color="0.3", lw=0.8, ls=":")
    for t in c.doc["keyframe_times_s"]:
        for ax in (top, bottom):
            ax.axvline(t, color="0.85", lw=0.8, zorder=0)
    bottom.set_ylabel(f"B - A [{u}]")
    bottom.set_xlabel("time [s]")
    for ax in (top, bottom):
        ax.grid(True, color="0.92")
    fig.subplots_adjust(left=0.1, right=0.97, top=0.93, bottom=0.1, hspace=0.12)  # fixed: tight_layout costs a draw
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})  # no timestamp or version: same data, same bytes
    return buf.getvalue()


def json_text(c: Comparison) -> str:
    """compare.json's text: keys sorted, two-space indent, one trailing newline."""
    return json.dumps(c.doc, indent=2, sort_keys=True, allow_nan=False) + "\n"


def write_outputs(c: Comparison, out_dir: Path) -> list[Path]:
    """Write compare.json, the plots and report.md into ``out_dir``, as a whole (assembled, then swapped in).

    An existing ``out_dir`` must be empty or an earlier comparison (it holds compare.json).
    Returns the files written, in ``out_dir``.

    Raises:
        FileExistsError: ``out_dir`` holds something else.
    """
    out_dir = Path(out_dir)
    names = []
    with atomic.staged_dir(out_dir, MARKER) as tmp:
        for group in SERIES:
            if group in c.plots:
                atomic.write_bytes(tmp / f"{group}.png", plot_png(c, group))
                names.append(f"{group}.png")
        atomic.write_text(tmp / "report.md", report_text(c))
        atomic.write_text(tmp / MARKER, json_text(c))
        names += ["report.md", MARKER]
    return [out_dir / n for n in names]
