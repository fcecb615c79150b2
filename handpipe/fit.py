"""`handpipe fit`: the parameters of a hand that meet static targets best (weighted least squares).

A fit file names a hand, the parameters to vary (dotted ``hand.`` paths, as sweeps use them, with
bounds in the hand file's units) and targets (moment arms, excursions, joint angles and their
ratios under one actuator's pull: :class:`handpipe.config.fit.Target`). Each evaluation applies
the parameters to the hand file, resolves it and measures the targets; the residual of a target
is ``weight * (achieved - value) / tolerance``. SciPy's ``least_squares`` (trust region
reflective within the bounds, finite-difference Jacobian) minimises their squares.

Writes, into the output folder (replaced whole): ``fit.json`` (every target before and after,
residuals, parameter values with the bounds they sit on, evaluations, the solver's status),
``<hand>.fitted.yaml`` (the hand file with only the fitted numbers changed, comments kept),
``plots/targets.png`` (target vs achieved before and after) and ``report.md``.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from handpipe.config.fit import FitConfig, Target
from handpipe.errors import ConfigError, Issue
from handpipe.model.resolve import HandSpec
from handpipe.model.templates import ANGLE_SCALE, LENGTH_SCALE


@dataclass(frozen=True)
class FitResult:
    """Where a fit wrote, and what it found."""

    out_dir: Path
    parameters: dict[str, float]
    before: list[float]
    after: list[float]
    met: bool
    evaluations: int


def measure(hand: HandSpec, t: Target) -> float:
    """What target ``t`` measures on ``hand``, in the hand file's units."""
    from handpipe.model.statics import Statics
    from handpipe.model.tendons import TendonKinematics

    ls, ang = LENGTH_SCALE[hand.config.units], ANGLE_SCALE[hand.config.angles]
    kin = TendonKinematics(hand)
    q = hand.postures[t.posture] if t.posture else hand.tendon_set.reference
    if t.kind == "moment_arm":
        _, R = kin.evaluate(q)
        assert R is not None
        return float(R[hand.tendon_names.index(str(t.tendon)), hand.joint_names.index(str(t.joint))]) / ls
    if t.kind == "excursion":
        return float(Statics(kin).excursions({"p": q})["p"][hand.tendon_names.index(str(t.tendon))]) / ls
    assert t.actuator is not None and t.pull is not None
    slack = [x.name for x in hand.tendons if x.actuator != t.actuator and not hand.tendon_set.actuators[x.actuator].passive]
    res = Statics(kin).forward({t.actuator: t.pull * ls}, slack=slack)
    angle = float(res.q[hand.joint_names.index(str(t.joint))]) / ang
    if t.kind == "angle":
        return angle
    over = float(res.q[hand.joint_names.index(str(t.over))]) / ang
    return angle / over if over != 0 else float("inf")


def _check_names(hand: HandSpec, cfg: FitConfig, source: Path) -> None:
    issues = []
    for i, t in enumerate(cfg.targets):
        for field, valid in (("tendon", hand.tendon_names), ("joint", hand.joint_names), ("over", hand.joint_names),
                             ("posture", tuple(hand.postures)), ("actuator", hand.actuator_names)):
            v = getattr(t, field)
            if v is not None and v not in valid:
                issues.append(Issue(("targets", i, field), f"unknown {field} {v!r}; valid: {', '.join(valid) or '(none)'}", file=source))
    if issues:
        raise ConfigError(issues)


def run_fit(path: Path, out_dir: Path) -> FitResult:
    """Fit the hand of fit file ``path``; write the folder ``out_dir`` (see the module docstring)."""
    from scipy.optimize import least_squares

    from handpipe import atomic
    from handpipe.config.load import load_model
    from handpipe.config.paths import config_root, resolve_reference
    from handpipe.overrides import load_hand_with

    path = Path(path)
    cfg, marks = load_model(FitConfig, path)
    hand_path = resolve_reference(path.parent, cfg.hand, marks, ("hand",), kind="hand config", root=config_root(path))
    names = list(cfg.parameters)
    lo = np.array([cfg.parameters[n].min for n in names])
    hi = np.array([cfg.parameters[n].max for n in names])
    start_hand = load_hand_with(hand_path, {})
    _check_names(start_hand, cfg, path)
    x0 = np.array([_current(start_hand, n) for n in names], dtype=float)
    outside = [n for n, v, a, b in zip(names, x0, lo, hi) if not a <= v <= b]
    if outside:
        raise ConfigError([Issue(("parameters", n), f"its value in the hand file, {v:g}, is outside the bounds [{a:g}, {b:g}]", file=path)
                           for n, v, a, b in zip(names, x0, lo, hi) if n in outside])
    weights = np.array([t.weight for t in cfg.targets])
    tol = np.array([t.tolerance for t in cfg.targets])
    values = np.array([t.value for t in cfg.targets])
    evaluations = 0

    def achieved(x: np.ndarray) -> np.ndarray:
        nonlocal evaluations
        evaluations += 1
        hand = load_hand_with(hand_path, dict(zip(names, (float(v) for v in x))))
        return np.array([measure(hand, t) for t in cfg.targets])

    def residuals(x: np.ndarray) -> np.ndarray:
        return weights * (achieved(x) - values) / tol

    before = achieved(x0)
    res = least_squares(residuals, x0, bounds=(lo, hi), x_scale=np.maximum(hi - lo, 1e-12), max_nfev=cfg.max_evaluations,
                        diff_step=np.full(len(x0), 1e-6))
    after = achieved(res.x)
    met = bool(np.all(np.abs(after - values) <= tol))
    span = hi - lo
    on_bound = {n: ("min" if abs(v - a) <= 1e-9 * s else "max" if abs(v - b) <= 1e-9 * s else None)
                for n, v, a, b, s in zip(names, res.x, lo, hi, span)}
    doc: dict[str, Any] = {
        "fit": cfg.name, "hand": str(hand_path), "met": met, "evaluations": evaluations,
        "solver": {"method": "least_squares (trf)", "status": int(res.status), "message": str(res.message),
                   "cost_before": float(0.5 * np.sum(((before - values) * weights / tol) ** 2)), "cost_after": float(res.cost)},
        "parameters": {n: {"start": float(a), "fitted": float(v), "min": float(b.min), "max": float(b.max), "on_bound": on_bound[n]}
                       for n, a, v, b in zip(names, x0, res.x, (cfg.parameters[n] for n in names))},
        "targets": [{**t.model_dump(exclude_none=True), "before": float(b), "after": float(a),
                     "residual_after": float(w * (a - t.value) / t.tolerance), "met": bool(abs(a - t.value) <= t.tolerance)}
                    for t, b, a, w in zip(cfg.targets, before, after, weights)],
    }
    fitted_yaml = _fitted_text(hand_path, dict(zip(names, (float(v) for v in res.x))))
    files = {
        "fit.json": (json.dumps(doc, indent=2) + "\n").encode(),
        f"{hand_path.stem}.fitted.yaml": fitted_yaml.encode(),
        "plots/targets.png": _plot(cfg, before, after),
        "report.md": _report(doc).encode(),
    }
    with atomic.staged_dir(Path(out_dir), "fit.json") as tmp:
        for rel, data in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
    return FitResult(Path(out_dir), dict(zip(names, (float(v) for v in res.x))), before.tolist(), after.tolist(), met, evaluations)


def _current(hand: HandSpec, key: str) -> float:
    """The value a ``hand.`` path has in the hand file (as validated)."""
    node: Any = hand.config
    for part in key.split(".")[1:]:
        if isinstance(node, (list, tuple)):
            node = node[int(part)] if part.isdigit() else next(x for x in node if getattr(x, "name", None) == part)
        elif isinstance(node, dict):
            node = node[part]
        else:
            node = getattr(node, part)
    return float(node)


def _fitted_text(hand_path: Path, fitted: dict[str, float]) -> str:
    """The hand file's text with each fitted number replaced where it is written (comments and
    layout kept); a parameter the file does not spell out is listed in a comment at the top."""
    from handpipe.config.load import read_yaml
    from handpipe.overrides import _split, _walk  # the sweeps' path walk: the same locations
    from handpipe.config.hand import HandConfig

    text = hand_path.read_text()
    lines = text.splitlines(keepends=True)
    data, marks = read_yaml(hand_path)
    edits: list[tuple[int, int, str]] = []
    missing = []
    for key, (parts, _) in _split({k: v for k, v in fitted.items()}, None, None)["hand"].items():
        loc = _walk(data, HandConfig, key, parts, None)
        pos = marks.values.get(tuple(loc))
        if pos is None:
            missing.append(key)
            continue
        edits.append((pos[0], pos[1], f"{fitted[key]:.6g}"))
    for line, col, new in sorted(edits, reverse=True):
        row = lines[line - 1]
        m = re.match(r"[-+0-9.eE]+", row[col - 1:])
        if m is None:
            missing.append(f"line {line}")
            continue
        lines[line - 1] = row[: col - 1] + new + row[col - 1 + m.end():]
    head = "".join(f"# fitted: {k} = {fitted[k]:.6g} (not written in the file: add it)\n" for k in missing if k in fitted)
    return head + "".join(lines)


def _plot(cfg: FitConfig, before: np.ndarray, after: np.ndarray) -> bytes:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(cfg.targets)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * n + 2), 3.8))
    x = np.arange(n)
    ax.bar(x - 0.25, [t.value for t in cfg.targets], 0.25, label="target", color="0.6",
           yerr=[t.tolerance for t in cfg.targets], capsize=3)
    ax.bar(x, before, 0.25, label="before", color="tab:orange")
    ax.bar(x + 0.25, after, 0.25, label="after", color="tab:blue")
    ax.set_xticks(x, [f"{t.kind}\n{t.tendon or t.joint}@{t.joint or t.posture or ''}" for t in cfg.targets], fontsize=7)
    ax.set_title(f"{cfg.name}: targets (tolerance bars), before and after the fit", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def _report(doc: dict[str, Any]) -> str:
    out = [f"# Fit `{doc['fit']}`", "", f"Hand `{doc['hand']}`; {doc['evaluations']} evaluations; "
           f"{'every target met' if doc['met'] else 'NOT every target met'} ({doc['solver']['message']}).", "",
           "| parameter | start | fitted | bounds | on a bound |", "|---|---|---|---|---|"]
    for n, p in doc["parameters"].items():
        out.append(f"| `{n}` | {p['start']:.6g} | {p['fitted']:.6g} | [{p['min']:g}, {p['max']:g}] | {p['on_bound'] or ''} |")
    out += ["", "| target | value | tolerance | before | after | met |", "|---|---|---|---|---|---|"]
    for t in doc["targets"]:
        what = " ".join(f"{k}={t[k]}" for k in ("tendon", "joint", "over", "posture", "actuator", "pull") if k in t)
        out.append(f"| {t['kind']} {what} | {t['value']:g} | {t['tolerance']:g} | {t['before']:.4g} | {t['after']:.4g} | "
                   f"{'yes' if t['met'] else 'NO'} |")
    out += ["", "![targets](plots/targets.png)", ""]
    return "\n".join(out)
