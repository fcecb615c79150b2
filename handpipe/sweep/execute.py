"""Where a sweep's points run: in this process, a local process pool, or a Dask cluster.

All three call :func:`handpipe.sweep.worker.run_point` on the same plain-dict
tasks, so they give the same records. The pool uses the spawn start method: a
forked child would inherit PyBullet/MuJoCo/OpenGL state of the parent.
Results come back in completion order; the caller sorts them. Pool workers
die with the sweep process (see :mod:`handpipe.lifetime`).
"""

from __future__ import annotations

import os
import re
import signal
import sys
import threading
import uuid
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Optional, Sequence

from handpipe.errors import ConfigError, Issue
from handpipe.sweep.worker import FAILED, Runner, run_point

#: Seconds to wait for a Dask scheduler to answer before giving up.
CONNECT_TIMEOUT_S = 20.0

Record = dict[str, Any]


class WorkerDied(Exception):
    """A worker process died while it ran a point (a crash in a backend, an out-of-memory kill)."""


def execute(
    tasks: Sequence[dict[str, Any]],
    *,
    jobs: int = 1,
    scheduler: Optional[str] = None,
    runner: Optional[Runner] = None,
    progress: Optional[bool] = None,
    label: str = "sweep",
) -> list[Record]:
    """Run every task and return one record each (completion order).

    Args:
        jobs: worker processes of the local pool; 1 runs the points in this process.
        scheduler: a Dask scheduler address (``tcp://host:8786``); overrides ``jobs``.
        runner: the pipeline function, see :func:`handpipe.sweep.worker.run_point`;
            it must be importable by name in the workers (a module-level function).
        progress: a tqdm bar on stderr; None: only when stderr is a terminal.
    """
    bar = _bar(len(tasks), label, progress)
    done: list[Record] = []

    def finish(rec: Record) -> None:
        done.append(rec)
        if bar is not None:
            failed = sum(r["outcome"] == FAILED for r in done)
            bar.set_postfix_str(f"{failed} failed" if failed else "", refresh=False)
            bar.update(1)

    try:
        if scheduler is not None:
            _on_dask(tasks, scheduler, runner, finish, label)
        elif jobs > 1 and len(tasks) > 1:
            _on_pool(tasks, jobs, runner, finish)
        else:
            for t in tasks:
                finish(run_point(t, runner))
    finally:
        if bar is not None:
            bar.close()
    return done


def lost(task: dict[str, Any], e: BaseException, where: Optional[str]) -> Record:
    """The record of a point whose worker never returned (it died, or the cluster lost it)."""
    return {
        "point": task["point"], "outcome": FAILED, "metrics": {m: None for m in task["metrics"]},
        "error_type": type(e).__name__, "error": f"{where}: {e}" if where else str(e), "traceback": None, "stages": {},
        "seconds": 0.0, "absent": [],
    }


def _on_pool(tasks: Sequence[dict[str, Any]], jobs: int, runner: Optional[Runner], finish: Callable[[Record], None]) -> None:
    """Run the tasks on spawned worker processes; a point that kills its worker fails alone.

    A worker that dies (a segfault in a backend, an OOM kill) breaks the whole
    concurrent.futures pool, and every unfinished future fails with it. So the
    unfinished points go to a fresh pool, except those that were running at the
    time (each worker marks the point it runs): they are retried one by one, each
    in a pool of its own, and one that kills its worker again is recorded as failed.
    Every point that was running when a worker died gets ``worker_deaths`` in its
    record (0 for the others), recovered or not.

    The workers die with this process (even on SIGKILL), a SIGTERM is a clean
    exit (the workers stopped, the marks folder removed), and a marks folder
    that a killed sweep left is removed by the next one.
    """
    import tempfile
    from pathlib import Path

    remove_dead_sweep_folders()
    deaths: dict[str, int] = {}

    def noted(rec: Record) -> None:
        rec["worker_deaths"] = deaths.get(rec["point"], 0)
        finish(rec)

    with _sigterm_exits(), tempfile.TemporaryDirectory(prefix=f"{SWEEP_TMP_PREFIX}{os.getpid()}-") as marks:
        pending = list(tasks)
        while pending:
            broken = _pool_round(pending, jobs, runner, noted, Path(marks))
            suspects = [t for t in broken if (Path(marks) / t["point"]).exists()] or broken
            pending = [t for t in broken if t not in suspects]
            for t in suspects:
                deaths[t["point"]] = deaths.get(t["point"], 0) + 1
                (Path(marks) / t["point"]).unlink(missing_ok=True)
                if _pool_round([t], 1, runner, noted, Path(marks)):
                    deaths[t["point"]] += 1
                    noted(lost(t, WorkerDied("a worker process died running this point, twice (a crash in a backend"
                                             " such as a segfault, or an out-of-memory kill)"), None))


#: Name prefix of a pooled sweep's marks folder in the system temp folder; the owner's pid follows.
SWEEP_TMP_PREFIX = "handpipe-sweep-"
_SWEEP_TMP = re.compile(rf"^{SWEEP_TMP_PREFIX}(\d+)-")


def remove_dead_sweep_folders() -> list[str]:
    """Remove the marks folders of sweeps whose process is gone (a SIGKILL leaves them); their paths."""
    import shutil
    import tempfile

    from handpipe.lifetime import pid_alive

    removed = []
    root = tempfile.gettempdir()
    for name in os.listdir(root):
        m = _SWEEP_TMP.match(name)
        path = os.path.join(root, name)
        if m and not pid_alive(int(m[1])) and os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


@contextmanager
def _sigterm_exits() -> Iterator[None]:
    """While the block runs, SIGTERM raises SystemExit(143) so that clean-up runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _pool_round(tasks: Sequence[dict[str, Any]], jobs: int, runner: Optional[Runner], finish: Callable[[Record], None],
                marks: Any) -> list[dict[str, Any]]:
    """One process pool over ``tasks``; returns the tasks it could not finish because a worker died."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    from handpipe.lifetime import die_with_parent

    ctx = multiprocessing.get_context("spawn")
    broken = []
    # Workers die with this process, whatever kills it: no orphan keeps running points (or our stdout).
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=ctx, initializer=die_with_parent,
                             initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(_run_marked, t, runner, str(marks)): t for t in tasks}
        try:
            for fut in as_completed(futures):
                try:
                    finish(fut.result())
                except BrokenProcessPool:
                    broken.append(futures[fut])
                except Exception as e:  # noqa: BLE001 - e.g. a result that cannot be unpickled
                    finish(lost(futures[fut], e, "the worker process failed"))
        except BaseException:
            # Ctrl-C, SIGTERM: stop now rather than wait for the running points (a run killed
            # mid-stage is redone by the next sweep, see handpipe.pipeline); drop the others.
            for proc in list(getattr(pool, "_processes", {}).values()):  # no public handle on the workers
                proc.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    return sorted(broken, key=lambda t: t["point"])


def _run_marked(task: dict[str, Any], runner: Optional[Runner], marks: str) -> Record:
    """:func:`run_point`, leaving a file named after the point while it runs (to find it if the process dies)."""
    from pathlib import Path

    mark = Path(marks) / task["point"]
    mark.touch()
    try:
        return run_point(task, runner)
    finally:
        mark.unlink(missing_ok=True)


def _on_dask(tasks: Sequence[dict[str, Any]], scheduler: str, runner: Optional[Runner],
             finish: Callable[[Record], None], label: str) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError as e:  # pragma: no cover - a dependency of handpipe
        raise ConfigError([Issue(("scheduler",), f"a Dask scheduler needs dask.distributed: {e}")]) from None
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as e:
        raise ConfigError(
            [Issue(("scheduler",), f"cannot connect to the Dask scheduler at {scheduler!r}: {e}; "
                   "expected an address such as tcp://host:8786 of a running scheduler")]
        ) from None
    try:
        # Unique keys: a cluster shared by two sweeps must not mix up their points.
        run = uuid.uuid4().hex[:8]
        keys = [f"handpipe-{label}-{t['point']}-{run}" for t in tasks]
        futures = client.map(run_point, list(tasks), runner=runner, key=keys, pure=False)
        by_key = {f.key: t for f, t in zip(futures, tasks)}
        for fut in as_completed(futures):
            try:
                finish(fut.result())
            except Exception as e:  # noqa: BLE001 - KilledWorker, a lost connection...
                finish(lost(by_key[fut.key], e, "the Dask worker did not return"))
            fut.release()
    finally:
        client.close()


def _bar(total: int, label: str, progress: Optional[bool]):
    show = sys.stderr.isatty() if progress is None else progress
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit="point", file=sys.stderr)
