"""A check report as a plain-text table, for a terminal or a CI log (no colour, no box drawing)."""

from __future__ import annotations

import math
from typing import Any

from handpipe.regression.check import CheckReport, Row, Status

#: Rows are listed worst first.
_ORDER: dict[Status, int] = {"regression": 0, "missing": 1, "moved": 2, "new": 3, "ok": 4}
_HEADER = ("STATUS", "NAME", "BASELINE", "RUN", "DIFF", "TOLERANCE")


def _value(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    return "null" if math.isnan(v) else f"{v:.6g}"


def _diff(r: Row) -> str:
    if r.diff is None:
        return "changed" if r.status == "regression" else "-"
    if r.diff == 0:
        return "0"
    text = f"{r.diff:+.3g}"
    base = float(r.baseline)
    if base != 0:
        text += f" ({r.diff / abs(base):+.1%})"
    return text


def _tolerance(r: Row) -> str:
    if r.status in ("missing", "new"):
        return "-"
    return "exact" if r.tolerance is None else f"±{r.tolerance:.3g}"


def _cells(r: Row) -> tuple[str, ...]:
    return (r.status, r.name, _value(r.baseline), _value(r.run), _diff(r), _tolerance(r))


def summary(report: CheckReport) -> str:
    """One line: the verdict and how many rows of each status."""
    verdict = "passed" if report.passed else "FAILED"
    counts = ", ".join(f"{report.count(s)} {s}" for s in _ORDER)
    extra = f", {len(report.ignored)} ignored" if report.ignored else ""
    return f"{report.experiment}: check against {report.baseline} {verdict}: {counts}{extra}"


def format_table(report: CheckReport, only_moved: bool = True) -> str:
    """The report as aligned columns, worst rows first, then notes and a summary line.

    ``only_moved`` leaves out the rows whose value is unchanged (status ok).
    Values are SI; DIFF is run - baseline (and relative to |baseline|);
    TOLERANCE the largest |diff| that passes.
    """
    rows = [r for r in report.rows if not (only_moved and r.status == "ok")]
    rows.sort(key=lambda r: _ORDER[r.status])  # stable: by name within a status
    lines = []
    if rows:
        table = [_HEADER, *(_cells(r) for r in rows)]
        widths = [max(len(c[i]) for c in table) for i in range(len(_HEADER))]
        for cells in table:
            lines.append("  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip())
    else:
        lines.append("nothing moved: every value equals the baseline's")
    lines += [f"note: {n}" for n in report.notes]
    lines.append(summary(report))
    return "\n".join(lines) + "\n"
