"""What runs for one point, in whichever process or Dask worker gets it.

A task and its result are plain dicts (picklable, JSON-able), so the same
function serves the in-process loop, the process pool and a Dask cluster, and
gives the same result in each. Any exception of a point is caught and returned
as its error: one bad point never stops the others.
"""

from __future__ import annotations

import time
import traceback
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

#: A pipeline function with the signature of :func:`handpipe.pipeline.run_pipeline`.
Runner = Callable[..., Any]

#: Outcome of a point whose run raised.
FAILED = "failed"


def run_point(task: dict[str, Any], runner: Optional[Runner] = None) -> dict[str, Any]:
    """Run one point through the pipeline and return its record.

    Args:
        task: ``point`` (id), ``params``, ``experiment`` and ``run_dir`` (absolute
            paths), ``stages``, ``force``, ``metrics`` (dotted paths to pick),
            ``config_root`` (folders; empty: the experiment file's own root).
        runner: the pipeline function; default :func:`handpipe.pipeline.run_pipeline`.

    Returns:
        ``point``, ``outcome`` ("passed", "criteria_failed" or "failed"),
        ``metrics`` (path -> value, None when absent), ``error_type``,
        ``error``, ``traceback``, ``stages`` (stage -> "ran"/"cached"), ``seconds`` [s],
        ``absent`` (metric paths not in this run's metrics.json).
    """
    t0 = time.perf_counter()
    record: dict[str, Any] = {
        "point": task["point"], "outcome": FAILED, "metrics": {m: None for m in task["metrics"]},
        "error_type": None, "error": None, "traceback": None, "stages": {}, "seconds": 0.0, "absent": [],
    }
    try:
        if runner is None:
            from handpipe.pipeline import run_pipeline

            runner = run_pipeline
        from handpipe.config.paths import ConfigRoot

        folders = tuple(Path(f) for f in task.get("config_root", ()))
        res = runner(
            Path(task["experiment"]), Path(task["run_dir"]), overrides=task["params"],
            stages=tuple(task["stages"]), force=bool(task["force"]), config_root=ConfigRoot(folders) if folders else None,
        )
        record["outcome"] = res.outcome
        record["stages"] = dict(res.stages)
        record["metrics"] = {m: pick(res.metrics, m) for m in task["metrics"]}
        record["absent"] = [m for m in task["metrics"] if not has(res.metrics, m)]
    except Exception as e:  # noqa: BLE001 - a failed point is data, not a reason to stop the sweep
        record["error_type"] = type(e).__name__
        record["error"] = str(e)
        record["traceback"] = traceback.format_exc()
    record["seconds"] = time.perf_counter() - t0
    return record


_MISSING = object()


def pick(metrics: Any, path: str, default: Any = None) -> Any:
    """The value at a dotted path in metrics.json (mapping keys, list indices); ``default`` when absent."""
    node = metrics
    for part in path.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            return default
    return node


def has(metrics: Any, path: str) -> bool:
    """Whether ``path`` exists in ``metrics``."""
    return pick(metrics, path, _MISSING) is not _MISSING


def make_task(point: str, params: Mapping[str, Any], experiment: Path, run_dir: Path, stages: Sequence[str],
              force: bool, metrics: Sequence[str], root_folders: Sequence[Path] = ()) -> dict[str, Any]:
    """A task for :func:`run_point`, with absolute paths (a worker may run in another folder).

    ``root_folders``: the config root the sweep validated the point against; the
    worker checks the point's references against the same one (not the
    experiment file's own, which may be narrower).
    """
    return {
        "point": point, "params": dict(params), "experiment": str(Path(experiment).resolve()),
        "run_dir": str(Path(run_dir).resolve()), "stages": list(stages), "force": bool(force), "metrics": list(metrics),
        "config_root": [str(f) for f in root_folders],
    }
