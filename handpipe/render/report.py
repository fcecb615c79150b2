"""``report.md``: a Markdown summary of one simulated run, next to its plots and images.

:func:`write_report` writes ``<run_dir>/report.md`` atomically. It holds:

* a summary table: experiment, hand, drive mode, simulated duration (dt, steps),
  wall time, steps/s, real-time factor and the overall verdict;
* a warning at the top when a physics check failed (the run broke its own model),
  and a *Physics health* table: every check's worst value, threshold, time and place;
* the success criteria of ``metrics["success"]["criteria"]`` as a table, one row
  per criterion in their metrics order: value, threshold, ``PASS`` or ``FAIL``
  (the criterion's own ``passed``);
* key metrics: tracking (joint RMS / max and per joint, or the actuator error of a
  tendon run), tendon tensions (peak and mean per tendon, limit hits), contacts
  (links touching at the end, forces) and objects (lift, slip over the hold
  window, grasp quality);
* links to the plots and images passed in, relative to ``run_dir`` (URL-quoted);
  PNG/JPEG/GIF/SVG/WebP files are embedded as images, anything else (a video)
  is a plain link. A plot with an entry in :data:`PLOT_NOTES` (the friction
  hysteresis plot) gets its one-line explanation under it;
* for a hand with tendon friction (``metrics["tendons"]["friction"]``), the energy
  friction dissipated and the peak insertion tension per tendon in the tendon table.

Paths are taken as given (absolute, or relative to the working directory) and
must exist: a missing plot or image raises ``FileNotFoundError`` naming each one
and nothing is written, so every link of a report points to a file. The text
depends only on the arguments (the same metrics give the same bytes).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence
from urllib.parse import quote

from handpipe import atomic

REPORT = "report.md"
#: File suffixes embedded as images (``![...](...)``); any other file is linked.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".gif", ".svg", ".webp")
#: A line of explanation under a plot, by file name.
PLOT_NOTES = {
    "hysteresis.png": "Tendon friction: joint angles and motor (solid) / insertion (dashed) tensions against the "
    "actuator's pull-in, red while it pulls in, blue while it pays out; the gap between the branches is the "
    "hysteresis friction causes.",
}


# ------------------------------------------------------------------ formatting
def _cell(text: Any) -> str:
    """Text safe inside a Markdown table cell."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _num(x: Any, digits: int = 4) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            return "n/a"
        return f"{x:.{digits}g}"
    if isinstance(x, (list, tuple)):
        return ", ".join(_num(v, digits) for v in x) if x else "none"
    return str(x)


def _scaled(x: Any, scale: float, unit: str, digits: int = 4) -> str:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        return _num(x)
    return f"{x * scale:.{digits}g} {unit}"


def _quantity(name: str, x: Any) -> str:
    """A criterion value or threshold, with the unit its name ends in (``_m``, ``_rad``)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return _num(x)
    if name.endswith("_m"):
        return f"{_num(x)} m ({_scaled(x, 1e3, 'mm')})"
    if name.endswith("_rad"):
        return f"{_num(x)} rad ({_scaled(x, 180.0 / math.pi, 'deg')})"
    return _num(x)


def _xyz_mm(v: Any) -> str:
    if not isinstance(v, (list, tuple)) or len(v) != 3 or not all(isinstance(c, (int, float)) for c in v):
        return _num(v)
    return "(" + ", ".join(f"{1e3 * c:.1f}" for c in v) + ") mm"


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return out


def _link_target(path: Path, run_dir: Path) -> str:
    rel = os.path.relpath(Path(path).resolve(), Path(run_dir).resolve())
    return quote(Path(rel).as_posix(), safe="/-_.~")


def _link(label: str, path: Path, run_dir: Path) -> str:
    label = label.replace("[", "(").replace("]", ")")
    target = _link_target(path, run_dir)
    if Path(path).suffix.lower() in IMAGE_SUFFIXES:
        return f"![{label}]({target})"
    return f"[{label}]({target})"


# --------------------------------------------------------------------- sections
def _summary(m: Mapping[str, Any]) -> list[str]:
    crit = (m.get("success") or {}).get("criteria") or {}
    n_pass = sum(1 for c in crit.values() if c.get("passed"))
    passed = (m.get("success") or {}).get("passed")
    verdict = "no criteria stated" if not crit else f"**{'PASS' if passed else 'FAIL'}** ({n_pass} of {len(crit)} criteria passed)"
    dt = m.get("dt_s")
    duration = _scaled(m.get("duration_s"), 1.0, "s")
    detail = []
    if isinstance(dt, (int, float)):
        detail.append(f"dt {_scaled(dt, 1e3, 'ms')}")
    if m.get("steps") is not None:
        detail.append(f"{_num(m.get('steps'))} steps")
    if detail:
        duration += f" ({', '.join(detail)})"
    sps = m.get("steps_per_s")
    rows = [
        ["experiment", m.get("experiment", "n/a")],
        ["hand", m.get("hand", "n/a")],
        ["mode", f"{m.get('mode', 'n/a')} drive"],
        ["duration (simulated)", duration],
        ["wall time", _scaled(m.get("wall_s"), 1.0, "s", 3)],
        ["steps/s", f"{sps:.0f}" if isinstance(sps, (int, float)) else _num(sps)],
        ["real-time factor", _num(m.get("real_time_factor"), 3)],
        ["verdict", verdict],
    ]
    return _table(["run", ""], rows)


def _criteria(m: Mapping[str, Any]) -> list[str]:
    crit = (m.get("success") or {}).get("criteria") or {}
    out = ["## Success criteria", ""]
    if not crit:
        return out + ["The experiment states no success criteria.", ""]
    rows = [
        [name, _quantity(name, c.get("value")), _quantity(name, c.get("threshold")), "PASS" if c.get("passed") else "FAIL"]
        for name, c in crit.items()
    ]
    return out + _table(["criterion", "value", "threshold", "result"], rows) + [""]


def _physics_alarm(m: Mapping[str, Any]) -> list[str]:
    """A warning at the top when the run broke its own model: its numbers are not results."""
    ph = m.get("physics") or {}
    if not ph.get("failed"):
        return []
    names = ", ".join(f"`{n}`" for n in ph["failed"])
    return [f"> **The simulation broke its own model** ({names}): a joint past its limit, a coupling off, "
            "bodies overlapping or forces no physics explains. Its other numbers are not results; "
            "see *Physics health* below.", ""]


def _physics(m: Mapping[str, Any]) -> list[str]:
    """The physics health table: every check, its worst case, when and where it happened."""
    from handpipe.simulate.physics_checks import shown

    ph = m.get("physics") or {}
    if not ph.get("checks"):
        return []
    rows = []
    for name, c in ph["checks"].items():
        result = "off" if c.get("threshold") is None else ("PASS" if c.get("passed") else "FAIL")
        when = _scaled(c.get("time_s"), 1.0, "s") if c.get("time_s") is not None else "n/a"
        rows.append([c.get("what", name), shown(c["quantity"], c.get("value")), shown(c["quantity"], c.get("threshold")),
                     when, c.get("where") or "n/a", result])
    head = ["## Physics health", "", "Measured at every step (thresholds: `physics_checks` in the experiment).", ""]
    return head + _table(["check", "worst", "threshold", "at", "where", "result"], rows) + [""]


def _tracking(m: Mapping[str, Any]) -> list[str]:
    tr = m.get("tracking") or {}
    if not tr:
        return []
    out = ["## Tracking", ""]
    if tr.get("note"):
        out += [f"{tr['note']}.", ""]
    if "rms_rad" in tr or "max_rad" in tr:
        deg = 180.0 / math.pi
        out += [
            f"- joint error RMS: {_quantity('_rad', tr.get('rms_rad'))}",
            f"- joint error max: {_quantity('_rad', tr.get('max_rad'))}",
            "",
        ]
        per = tr.get("per_joint_rms_rad") or {}
        if per:
            out += _table(["joint", "RMS error [deg]"], [[j, _num(v * deg if isinstance(v, (int, float)) else v, 3)] for j, v in per.items()]) + [""]
    if "actuator_rms_m" in tr or "actuator_max_m" in tr:
        out += [
            f"- actuator pull-in error RMS: {_scaled(tr.get('actuator_rms_m'), 1e3, 'mm')}",
            f"- actuator pull-in error max: {_scaled(tr.get('actuator_max_m'), 1e3, 'mm')}",
            "",
        ]
    return out


def _tendons(m: Mapping[str, Any]) -> list[str]:
    t = m.get("tendons")
    if not t:
        return []
    peak, mean = t.get("peak_n") or {}, t.get("mean_n") or {}
    out = ["## Tendons", ""]
    out += [
        f"- lowest tension: {_scaled(t.get('min_n'), 1.0, 'N')}",
        f"- samples at a tension limit: {_num(t.get('limit_hit_samples'))}"
        + (" (a limit was hit)" if t.get("limit_hit") else ""),
        "",
    ]
    names = list(dict.fromkeys([*peak, *mean]))
    fr = t.get("friction")
    if names and isinstance(fr, Mapping):
        lost, ins = fr.get("dissipated_j") or {}, fr.get("peak_insertion_n") or {}
        total = sum(v for v in lost.values() if isinstance(v, (int, float)))
        out += [f"Tendon friction dissipated {_scaled(total, 1.0, 'J')} over the run.", ""]
        rows = [[n, _num(peak.get(n)), _num(mean.get(n)), _num(ins.get(n)), _num(lost.get(n))] for n in names]
        out += _table(["tendon", "peak [N]", "mean [N]", "peak at the insertion [N]", "friction dissipated [J]"], rows) + [""]
    elif names:
        out += _table(["tendon", "peak [N]", "mean [N]"], [[n, _num(peak.get(n)), _num(mean.get(n))] for n in names]) + [""]
    return out


def _contacts(m: Mapping[str, Any]) -> list[str]:
    c = m.get("contacts")
    if not c:
        return []
    links = c.get("final_links") or []
    out = ["## Contacts", ""]
    out += [
        f"- links touching at the end: {_num(c.get('final_count'))} ({', '.join(links) if links else 'none'})",
        f"- contact points at the end: {_num(c.get('final_points'))}",
        f"- normal force at the end: {_scaled(c.get('final_normal_force_n'), 1.0, 'N')}",
    ]
    if "max_total_normal_force_n" in c:
        out.append(f"- peak total normal force over the run: {_scaled(c.get('max_total_normal_force_n'), 1.0, 'N')}")
    out.append("")
    per_link: dict[str, list[float]] = {}
    for p in c.get("points") or []:
        if isinstance(p, Mapping) and isinstance(p.get("force_n"), (int, float)):
            per_link.setdefault(str(p.get("link")), []).append(float(p["force_n"]))
    if per_link:
        rows = [[link, len(f), _num(sum(f))] for link, f in sorted(per_link.items())]
        out += _table(["link", "points", "normal force at the end [N]"], rows) + [""]
    return out


def _objects(m: Mapping[str, Any]) -> list[str]:
    objs = m.get("objects") or {}
    if not objs:
        return []
    out = ["## Objects", ""]
    for name, o in objs.items():
        w = o.get("hold_window_s")
        rows = [
            ["initial position", _xyz_mm(o.get("initial_xyz_m"))],
            ["final position", _xyz_mm(o.get("final_xyz_m"))],
            ["lift (at the start of the hold window)", _scaled(o.get("lift_m"), 1e3, "mm")],
            ["hold window", f"{_num(w[0])} to {_num(w[1])} s" if isinstance(w, (list, tuple)) and len(w) == 2 else _num(w)],
            ["slip over the hold window", _scaled(o.get("slip_over_hold_m"), 1e3, "mm")],
        ]
        gq = o.get("grasp_quality")
        if gq:
            rows += [
                ["grasp quality epsilon (Ferrari-Canny)", _num(gq.get("epsilon"))],
                ["grasp wrench space volume", _num(gq.get("volume"))],
                ["force closure", _num(gq.get("force_closure"))],
                ["grasp contacts", _num(gq.get("contacts"))],
                ["torque scale", _scaled(gq.get("torque_scale_m"), 1e3, "mm")],
            ]
        else:
            rows.append(["grasp quality", "n/a (fewer than 2 contact points at the end)"])
        out += [f"### {name}", ""] + _table(["", ""], rows) + [""]
    return out


def _files(title: str, entries: Sequence[tuple[str, Path]], run_dir: Path) -> list[str]:
    if not entries:
        return []
    out = [f"## {title}", ""]
    for label, path in entries:
        out += [_link(label, path, run_dir), ""]
        note = PLOT_NOTES.get(Path(path).name) if title == "Plots" else None
        if note:
            out += [note, ""]
    return out


# ----------------------------------------------------------------------- public
def report_markdown(run_dir: Path, metrics: Mapping[str, Any], images: Optional[Mapping[str, Path]] = None, plots: Sequence[Path] = (),
                    legend: Sequence[str] = ()) -> str:
    """The text of ``report.md`` (see the module docstring); links are relative to ``run_dir``;
    ``legend``: what the pictures' colours and arrows mean (a line under the images)."""
    run_dir = Path(run_dir)
    images = dict(images or {})
    missing = [str(p) for p in [*plots, *images.values()] if not Path(p).is_file()]
    if missing:
        raise FileNotFoundError(f"report.md would link files that do not exist: {', '.join(missing)}")
    m = metrics
    lines = [f"# Run report: {m.get('experiment', 'run')} (hand {m.get('hand', 'n/a')})", ""]
    lines += _physics_alarm(m)
    lines += _summary(m) + [""]
    lines += _criteria(m)
    lines += _physics(m)
    lines += _tracking(m) + _tendons(m) + _contacts(m) + _objects(m)
    lines += _files("Plots", [(Path(p).stem, Path(p)) for p in plots], run_dir)
    lines += _files("Images and video", [(str(k), Path(p)) for k, p in images.items()], run_dir)
    if legend:
        lines += ["In the pictures: " + "; ".join(legend) + ".", ""]
    while lines and lines[-1] == "":
        lines.pop()
    return "\n".join(lines) + "\n"


def write_report(run_dir: Path, metrics: Mapping[str, Any], images: Mapping[str, Path], plots: Sequence[Path],
                 legend: Sequence[str] = ()) -> Path:
    """Write ``<run_dir>/report.md`` atomically and return its path.

    ``images`` maps a label to a file (e.g. ``{"contact sheet": run_dir / "contact_sheet.png",
    "video": run_dir / "video.mp4"}``), ``plots`` lists the PNGs of
    :func:`handpipe.render.plots.run_plots`; ``legend`` the scales the pictures are drawn at.
    Raises ``FileNotFoundError`` for a plot or image that does not exist (nothing is written then).
    """
    run_dir = Path(run_dir)
    text = report_markdown(run_dir, metrics, images, plots, legend)
    path = run_dir / REPORT
    atomic.write_text(path, text)
    return path
