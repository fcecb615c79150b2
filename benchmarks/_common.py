"""Shared helpers for the benchmarks: environment info, timing, tables, JSON output."""

from __future__ import annotations

import datetime
import gc
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Sequence

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs" / "hands"

# The benchmarks write experiments into temporary folders that name the shipped hands by
# absolute path: allow configs/ as a config root, as a user would with --config-root.
os.environ.setdefault("HANDPIPE_CONFIG_ROOT", str(ROOT / "configs"))


def environment() -> dict[str, Any]:
    """Date, CPU count, versions and the git state of the checkout being measured."""
    import numpy
    import pinocchio
    import trimesh

    def git(*args: str) -> str:
        try:
            return subprocess.run(
                ["git", *args], cwd=ROOT, capture_output=True, text=True, check=True
            ).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return "?"

    dirty = git("status", "--porcelain", "--untracked-files=no")
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "nproc": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "cpu": _cpu_model(),
        "python": platform.python_version(),
        "pinocchio": pinocchio.__version__,
        "numpy": numpy.__version__,
        "trimesh": trimesh.__version__,
        "git": git("rev-parse", "--short", "HEAD") + (" (tracked files modified)" if dirty and dirty != "?" else ""),
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


def format_environment(env: dict[str, Any]) -> str:
    return (
        f"date {env['date']}  nproc {env['nproc']}  cpu {env['cpu']}\n"
        f"python {env['python']}  pinocchio {env['pinocchio']}  numpy {env['numpy']}  "
        f"trimesh {env['trimesh']}  handpipe git {env['git']}"
    )


@contextmanager
def no_gc() -> Iterator[None]:
    """Keep the cyclic garbage collector out of a timed section (as timeit does)."""
    was = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def now_ns() -> int:
    return time.perf_counter_ns()


def per_call_us(fn, args_list, repeats: int, star: bool = False) -> list[float]:  # type: ignore[no-untyped-def]
    """Per-call times [us] of ``fn(a)`` (``fn(*a)`` with ``star``) over ``args_list``, one
    value per repeat, garbage collection off while timing."""
    out = []
    for _ in range(repeats):
        with no_gc():
            t0 = now_ns()
            for a in args_list:
                if star:
                    fn(*a)
                else:
                    fn(a)
            out.append((now_ns() - t0) / 1e3 / len(args_list))
    return out


def median(xs: Sequence[float]) -> float:
    return float(statistics.median(xs))


def spread(xs: Sequence[float]) -> str:
    """min-max of the repeats, for the table."""
    return f"{min(xs):.4g}-{max(xs):.4g}" if len(xs) > 1 else "-"


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]], align: str | None = None) -> str:
    """A plain-text table; ``align`` is one char per column, 'l' or 'r' (default: first l, rest r)."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    align = align or "l" + "r" * (len(headers) - 1)

    def line(r: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in zip(r, widths, align)).rstrip()

    sep = "  ".join("-" * w for w in widths)
    return "\n".join([line(cells[0]), sep] + [line(r) for r in cells[1:]])


def write_json(path: str | None, payload: dict[str, Any]) -> None:
    if not path:
        return
    text = json.dumps(payload, indent=2) + "\n"
    if path == "-":
        sys.stdout.write(text)
    else:
        Path(path).write_text(text)
