"""What a run says about itself, in words a user reads: every success criterion with its value
and threshold in the experiment file's units (3 significant digits), and where the pictures,
the video, the rerun log and the report are.

The metrics are SI (``metrics.json``); a criterion's unit is named by its suffix (``_m``
lengths, ``_rad`` angles), which is converted to the file's ``units`` and ``angles``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from handpipe.model.templates import ANGLE_SCALE, LENGTH_SCALE


def _quantity(name: str, value: Any, units: str, angles: str) -> str:
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, (list, tuple)):
        return ", ".join(str(v) for v in value) or "(none)"
    if isinstance(value, str):
        return value
    v = float(value)
    if name.endswith("_m"):
        return f"{v / LENGTH_SCALE[units]:.3g} {units}"
    if name.endswith("_rad"):
        return f"{v / ANGLE_SCALE[angles]:.3g} {angles}"
    return f"{v:.3g}"


def criterion_line(name: str, criterion: Mapping[str, Any], units: str, angles: str) -> str:
    """``PASS  can_lift_m: 60.3 mm (threshold 40 mm)``: one criterion of ``metrics["success"]``."""
    verdict = "PASS" if criterion["passed"] else "FAIL"
    value = _quantity(name, criterion["value"], units, angles)
    threshold = criterion.get("threshold")
    if threshold == "any":
        return f"{verdict}  {name}: {value} (any link of it)"
    return f"{verdict}  {name}: {value} (threshold {_quantity(name, threshold, units, angles)})"


def criteria_lines(metrics: Mapping[str, Any], units: str, angles: str, *, failed_only: bool = False) -> list[str]:
    """Every success criterion but the physics checks (listed with their own units elsewhere)."""
    out = []
    for name, c in metrics["success"]["criteria"].items():
        if name.startswith("physics_") or (failed_only and c["passed"]):
            continue
        out.append(criterion_line(name, c, units, angles))
    return out


def artifact_lines(run_dir: Path) -> list[str]:
    """Where a pipeline run's report, contact sheet, videos and rerun log are (those that exist)."""
    render = run_dir / "render"
    found = [("report", render / "report.md"), ("sheet", render / "contact_sheet.png")]
    found += [("video", p) for p in sorted(render.glob("video*.mp4"))]
    found += [("rerun", render / "run.rrd"), ("metrics", run_dir / "sim" / "metrics.json"),
              ("manifest", run_dir / "manifest.json")]
    return [f"{label:<9} {path}" for label, path in found if path.is_file()]
