"""A sweep's outputs: sweep.parquet (the table), sweep.json (the record) and sweep.png (the summary plot).

sweep.parquet holds one row per point, sorted by point id, with the columns
``point``, every parameter (its dotted path), every metric (its dotted path),
``outcome`` and ``error``. It holds nothing that depends on the clock, the
executor or where the sweep folder is (error texts name paths relative to it),
so the same sweep gives the same bytes on a pool, a cluster or in a rerun.
Timings, stages ran/cached and tracebacks go to sweep.json.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

from handpipe import atomic

TABLE = "sweep.parquet"
RECORD = "sweep.json"
PLOT = "sweep.png"
#: Dots per inch of the summary plot.
DPI = 110


def error_text(rec: Mapping[str, Any], out_dir: Path) -> Any:
    """``Type: message`` of a failed point, with the sweep folder's path cut from it; None if it did not fail."""
    if rec.get("error_type") is None:
        return None
    text = f"{rec['error_type']}: {rec['error']}"
    return text.replace(str(Path(out_dir).resolve()) + "/", "")


def write_table(path: Path, rows: Sequence[Mapping[str, Any]], params: Sequence[str], metrics: Sequence[str],
                meta: Mapping[str, Any]) -> None:
    """Write sweep.parquet atomically; ``rows`` have ``point``, ``params``, ``metrics``, ``outcome``, ``error``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = sorted(rows, key=lambda r: r["point"])
    cols: dict[str, Any] = {"point": pa.array([r["point"] for r in rows], pa.string())}
    for p in params:
        cols[p] = _column([r["params"].get(p) for r in rows])
    for m in metrics:
        cols[m] = _column([r["metrics"].get(m) for r in rows])
    cols["outcome"] = pa.array([r["outcome"] for r in rows], pa.string())
    cols["error"] = pa.array([r["error"] for r in rows], pa.string())
    table = pa.table(cols).replace_schema_metadata({"handpipe.sweep": json.dumps(dict(meta), sort_keys=True)})
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    atomic.write_bytes(path, buf.getvalue().to_pybytes())


def _column(values: list[Any]) -> Any:
    """An Arrow column of the values' own type; JSON text when they do not share one (e.g. numbers and strings)."""
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, ValueError):
        return pa.array([None if v is None else json.dumps(v, sort_keys=True) for v in values], pa.string())


def write_record(path: Path, record: Mapping[str, Any]) -> None:
    """Write sweep.json atomically."""
    atomic.write_text(path, json.dumps(record, indent=2, allow_nan=False, default=str) + "\n")


# --- the summary plot -----------------------------------------------------------------------


def write_plot(path: Path, rows: Sequence[Mapping[str, Any]], params: Sequence[str], metrics: Sequence[str], title: str) -> None:
    """Write sweep.png atomically: each numeric metric vs the first parameter, one line per
    combination of the other parameters; criteria misses hollow, failed points as red x at the bottom."""
    fig = summary_figure(rows, params, metrics, title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})  # no timestamp: same rows, same bytes
    atomic.write_bytes(path, buf.getvalue())


def summary_figure(rows: Sequence[Mapping[str, Any]], params: Sequence[str], metrics: Sequence[str], title: str):
    """The matplotlib Figure of :func:`write_plot` (pyplot-free: no global state)."""
    from matplotlib.figure import Figure

    rows = sorted(rows, key=lambda r: r["point"])
    numeric = [m for m in metrics if any(_number(r["metrics"].get(m)) is not None for r in rows)]
    # Parameters held at one value (a constant override such as a shorter duration) neither
    # make the x axis nor split the lines.
    varying = [p for p in params if len({_fmt(r["params"].get(p)) for r in rows}) > 1] or list(params[:1])
    x_param = varying[0] if varying else None
    xs, ticks = _x_positions([r["params"].get(x_param) for r in rows] if x_param else [0] * len(rows))
    short = _short_names(varying)
    keyed: dict[str, tuple[Any, list[int]]] = {}
    for i, r in enumerate(rows):
        label = ", ".join(f"{short[p]}={_fmt(r['params'].get(p))}" for p in varying[1:]) or "all points"
        order = tuple(_order(r["params"].get(p)) for p in varying[1:])
        keyed.setdefault(label, (order, []))[1].append(i)
    # Lines in the order of their parameter values, not of the (hashed) point ids.
    groups = {label: idx for label, (_, idx) in sorted(keyed.items(), key=lambda kv: kv[1][0])}
    shown = min(len(groups), 12)
    legend_rows = math.ceil((shown + 1) / 2) if len(groups) > 1 else 1
    ncols = 2 if len(numeric) > 1 else 1
    nrows = max(1, math.ceil(len(numeric) / ncols))
    fig = Figure(figsize=(5.2 * ncols, 2.8 * nrows + 0.7 + 0.2 * legend_rows), dpi=DPI)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    fig.suptitle(title, fontsize=10)
    colours = [f"C{k % 10}" for k in range(len(groups))]
    for n, ax in enumerate(axes.flat):
        if n >= len(numeric):
            ax.set_visible(n == 0)
            if n == 0:
                ax.text(0.5, 0.5, "no numeric metric to plot", ha="center", va="center", transform=ax.transAxes)
            continue
        m = numeric[n]
        for (label, idx), colour in zip(groups.items(), colours):
            pts = sorted((xs[i], _number(rows[i]["metrics"].get(m)), rows[i]["outcome"]) for i in idx)
            ok = [(x, y, o) for x, y, o in pts if y is not None]
            ax.plot([p[0] for p in ok], [p[1] for p in ok], "-", color=colour, lw=1.2, label=label if n == 0 else None)
            for filled in (True, False):
                sel = [(x, y) for x, y, o in ok if (o == "passed") == filled]
                if sel:
                    ax.plot([q[0] for q in sel], [q[1] for q in sel], "o", ls="none", color=colour,
                            mfc=colour if filled else "none", ms=5)
        failed = [xs[i] for i, r in enumerate(rows) if r["outcome"] == "failed"]
        if failed:
            ax.plot(failed, [0.03] * len(failed), "x", color="red", ms=7, mew=2, transform=ax.get_xaxis_transform(),
                    label="failed (error)" if n == 0 else None, clip_on=False)
        ax.set_title(m, fontsize=9)
        ax.set_xlabel(x_param or "", fontsize=8)
        ax.tick_params(labelsize=7)
        if ticks is not None:
            ax.set_xticks(range(len(ticks)), ticks)
        ax.grid(True, alpha=0.3)
    note = "filled: passed, hollow: missed a success criterion, red x: failed (error)"
    bottom = 0.03
    if numeric and (len(groups) > 1 or any(r["outcome"] == "failed" for r in rows)):
        handles, labels = axes.flat[0].get_legend_handles_labels()
        fig.legend(handles[: shown + 1], labels[: shown + 1], loc="lower center", ncol=2, fontsize=7, frameon=False,
                   bbox_to_anchor=(0.5, 0.025))
        bottom = (0.2 * legend_rows + 0.2) / fig.get_figheight()
    fig.text(0.01, 0.005, note, fontsize=7)
    # Fixed margins in inches rather than tight_layout, which measures every label (most of the plot's time).
    h, w = fig.get_figheight(), fig.get_figwidth()
    fig.subplots_adjust(left=0.75 / w, right=1 - 0.2 / w, top=1 - 0.75 / h, bottom=bottom + 0.45 / h,
                        wspace=0.22, hspace=0.45)
    return fig


def _number(v: Any) -> Optional[float]:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)) and math.isfinite(v):
        return float(v)
    return None


def _order(v: Any) -> tuple[int, Any]:
    """A sort key for parameter values of any type: numbers by value, then everything else by its text."""
    n = _number(v)
    return (0, n) if n is not None and not isinstance(v, bool) else (1, _fmt(v))


def _x_positions(values: list[Any]) -> tuple[list[float], Any]:
    """Numeric x when every value is a number; otherwise category positions and their tick labels."""
    nums = [n for n, v in zip(map(_number, values), values) if n is not None and not isinstance(v, bool)]
    if len(nums) == len(values):
        return nums, None
    cats = [_fmt(v) for v in sorted(values, key=_order)]
    cats = list(dict.fromkeys(cats))
    return [float(cats.index(_fmt(v))) for v in values], cats


def _short_names(params: Sequence[str]) -> dict[str, str]:
    """Each parameter's label: the shortest tail of its path, at least two parts, that no other parameter shares."""
    out = {}
    for p in params:
        parts = p.split(".")
        for n in range(min(2, len(parts)), len(parts) + 1):
            tail = ".".join(parts[-n:])
            if not any(q != p and (q == tail or q.endswith("." + tail)) for q in params):
                break
        out[p] = tail
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if v is None:
        return "(file)"
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)
