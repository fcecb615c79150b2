"""``handpipe run``: build -> simulate -> render (-> hil) into one cached, crash-safe run folder.

Layout: ``<run_dir>/build/``, ``sim/``, ``render/``, ``hil/`` and
``manifest.json``. Each stage is skipped when its key (see
:mod:`handpipe.pipeline.stages`) equals the manifest's and its files still
match the recorded hashes. Only one process works on a run folder at a time
(an flock, released by the kernel even on SIGKILL); leftovers of a killed
run (dot-named temporaries) are removed when the next one starts.
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Mapping, Optional, Sequence

from handpipe import atomic
from handpipe.atomic import check_replaceable
from handpipe.errors import ConfigError, HandpipeError, HardwareError, Issue, Terminated
from handpipe.pipeline import manifest as mf
from handpipe.pipeline.hashing import code_version, digest, library_versions, sha256_file, tree_hashes
from handpipe.pipeline.stages import ALIASES, ORDER, Context, key, marker, run_stage

if TYPE_CHECKING:  # pragma: no cover
    from handpipe.config.paths import ConfigRoot

LOCK = ".lock"
DEFAULT_STAGES = ("build", "simulate", "render")

#: A run id names one folder: wider than the config name rule (timestamps such as
#: ``20260101-000000``, ``v1.2`` are common run ids) but never a path.
RUN_ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
RUN_ID_RULE = "1 to 64 of A-Z a-z 0-9 _ . -, starting with a letter or digit, without '..' or '/'"


def check_run_id(run_id: str, field: str = "--run-id") -> None:
    """ConfigError unless ``run_id`` is a name by :data:`RUN_ID_RULE` (a path would write outside the output folder)."""
    if not RUN_ID_PATTERN.fullmatch(run_id) or ".." in run_id:
        raise ConfigError([Issue((field,), f"run id {run_id!r} is not a name: {RUN_ID_RULE}")])


@dataclass(frozen=True)
class RunResult:
    """How a pipeline run went.

    Attributes:
        outcome: "passed" or "criteria_failed" (the simulation missed a success criterion).
        metrics: the sim stage's metrics.json ({} when simulate was not asked for).
        stages: stage -> "ran" or "cached", in order.
        seconds: wall time of this invocation [s].
    """

    run_dir: Path
    outcome: str
    metrics: dict
    stages: dict[str, str]
    seconds: float


def run_pipeline(
    experiment: Path,
    run_dir: Path,
    *,
    overrides: Optional[Mapping[str, Any]] = None,
    stages: Optional[Sequence[str]] = None,
    force: bool = False,
    hardware: Optional[Path] = None,
    jobs: int = 1,
    move_to_start: bool = False,
    config_root: Optional[ConfigRoot] = None,
    on_stage: Optional[Callable[[str, str, float], None]] = None,
    progress: Optional[Callable[[int, int], None]] = None,
) -> RunResult:
    """Run ``experiment`` (with dotted-path ``overrides``) into ``run_dir``, redoing only what changed.

    ``stages``: which stages to bring up to date (upstream ones are included);
    None: build, simulate, render, and hil when ``hardware`` is given or the
    experiment's ``hil:`` section names one. "hil" needs a hardware config. ``force`` reruns them all. ``on_stage(stage,
    action, seconds)`` is told of each stage as it finishes; ``progress(step,
    steps)`` of the simulation's progress. ``move_to_start`` (or the ``hil:``
    section's): the hil stage moves drives that are not at the first sample there
    first, at their limits, instead of refusing the run. ``config_root``: the
    folders the experiment's file references must stay in (default: the
    experiment file's own root, :func:`handpipe.config.paths.config_root`).

    ``run_dir``'s last part is the run id: a name by :data:`RUN_ID_RULE`.

    Raises:
        ConfigError: bad experiment, hand, hardware config, overrides, stage names
            or run id, or a symlink as the lock (nothing run, the manifest untouched).
        FileExistsError: a stage's folder that handpipe did not make (nothing run, the manifest untouched).
        BuildError, SimulationError, RenderError, HardwareError: a stage failed;
            the manifest records the error and the stages done before it.
    """
    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    check_run_id(run_dir.name, "run_dir")
    exp = _load(Path(experiment), overrides, config_root)
    clamp = False
    if exp.config.hil is not None:  # the experiment asks for the hil stage
        clamp = exp.config.hil.clamp
        move_to_start = move_to_start or exp.config.hil.move_to_start
        if hardware is None:
            from handpipe.config.paths import locate

            hardware = locate(Path(experiment).parent, exp.config.hil.hardware)  # checked against the root at load
    if stages is None:
        stages = DEFAULT_STAGES + (("hil",) if hardware is not None else ())
    wanted = _wanted(stages, hardware)
    if "hil" in wanted and hardware is not None:  # _wanted refuses hil without a hardware config
        from handpipe.config.hardware import load_hardware

        load_hardware(Path(hardware))  # a bad hardware config is a ConfigError now, before the manifest is touched
    run_dir.mkdir(parents=True, exist_ok=True)
    with _locked(run_dir):
        _remove_leftovers(run_dir)
        # A user's own folder where a stage's output goes is refused before the manifest is written:
        # a user error leaves the run folder as it was.
        for stage in wanted:
            check_replaceable(run_dir / stage, marker(stage))
        doc = mf.load(run_dir)
        mf.close_unfinished(doc)
        doc.update(_header(Path(experiment), exp, overrides, hardware))
        invocation = mf.start(doc, wanted)
        mf.save(run_dir, doc)
        ctx = Context(run_dir, exp, hardware=hardware, clamp=clamp, move_to_start=move_to_start, jobs=jobs,
                      progress=progress)
        done: dict[str, str] = {}
        stage = ""
        try:
            for stage in wanted:
                action, seconds = _bring_up_to_date(stage, ctx, doc, force)
                done[stage] = action
                invocation["events"].append({"stage": stage, "action": action, "seconds": seconds})
                mf.save(run_dir, doc)
                if on_stage is not None:
                    on_stage(stage, action, seconds)
        except BaseException as e:
            error = f"{type(e).__name__}: {e}"
            invocation["events"].append({"stage": stage, "action": "failed", "error": error})
            interrupted = isinstance(e, (KeyboardInterrupt, Terminated))
            mf.finish(doc, "interrupted" if interrupted else "failed", time.perf_counter() - t0, error)
            try:
                mf.save(run_dir, doc)
            except OSError:  # a full disk: the manifest on disk stays the last complete one, marked in progress
                pass
            raise
        metrics = _metrics(run_dir) if "sim" in wanted else {}
        outcome = "passed" if not metrics or metrics["success"]["passed"] else "criteria_failed"
        mf.finish(doc, outcome, time.perf_counter() - t0)
        mf.save(run_dir, doc)
    return RunResult(run_dir, outcome, metrics, done, time.perf_counter() - t0)


def _wanted(stages: Sequence[str], hardware: Optional[Path]) -> list[str]:
    """Stage folder names to bring up to date, upstream ones included, in order."""
    from handpipe.errors import ConfigError, Issue

    names = []
    for s in stages:
        if s not in ALIASES:
            valid = ", ".join(sorted(set(ALIASES) - {"sim"}))
            raise ConfigError([Issue(("--stages",), f"unknown stage {s!r}; valid: {valid}")])
        names.append(ALIASES[s])
    if "hil" in names and hardware is None:
        raise ConfigError([Issue(("--stages",), "the hil stage needs a hardware config (--hardware HW.yaml)")])
    last = max(ORDER.index(n) for n in names)
    # render and hil both need only sim: asking for hil alone does not render.
    return [s for s in ORDER[: last + 1] if s in ("build", "sim") or s in names]


def _load(experiment: Path, overrides: Optional[Mapping[str, Any]], root: Optional[ConfigRoot]):
    if overrides:
        from handpipe.overrides import load_experiment_with

        return load_experiment_with(experiment, overrides, root=root)
    from handpipe.simulate.experiment import load_experiment

    return load_experiment(experiment, root=root)


def _header(experiment: Path, exp, overrides, hardware) -> dict[str, Any]:
    """The manifest's description of the run: configs as resolved, input hashes, versions."""
    from handpipe.model.resolve import config_to_plain, resolved_config

    hand = config_to_plain(resolved_config(exp.hand))
    experiment_doc = config_to_plain(exp.config)
    return {
        "experiment": exp.name,
        "engine": exp.engine,  # also in configs.experiment.physics and in the sim stage's key
        "inputs": {
            "experiment_file": str(experiment.resolve()),
            "experiment_file_sha256": sha256_file(experiment),
            "hand_file": str(exp.hand.source) if exp.hand.source else None,
            "hardware_file": str(Path(hardware).resolve()) if hardware else None,
            "overrides": dict(overrides or {}),
            "experiment_sha256": digest(experiment_doc),
            "hand_sha256": digest(hand),
        },
        "configs": {"experiment": experiment_doc, "hand": hand},
        "versions": {**code_version(), **library_versions()},
    }


def _bring_up_to_date(stage: str, ctx: Context, doc: dict[str, Any], force: bool) -> tuple[str, float]:
    """Skip ``stage`` if its entry is current, else run it; ("cached" | "ran", seconds)."""
    k = key(stage, ctx)
    k_digest = digest(k)
    folder = ctx.stage_dir(stage)
    entry = mf.stage_entry(doc, stage)
    if not force and entry is not None and entry.get("key_sha256") == k_digest and folder.is_dir():
        files = tree_hashes(folder)
        if files == entry.get("outputs"):
            ctx.upstream[stage] = digest(files)
            return "cached", 0.0
    # Drop this stage's entry and every later one before touching the folder: their
    # inputs are about to change, and a crash from here on must not leave an entry
    # that describes files which are gone or half-replaced.
    for later in ORDER[ORDER.index(stage):]:
        doc["stages"].pop(later, None)
    mf.save(ctx.run_dir, doc)
    t = time.perf_counter()
    info = run_stage(stage, ctx, folder if folder.is_dir() else None)
    seconds = time.perf_counter() - t
    if info.get("complete") is False:  # a hil run that ended early: kept for diagnosis, not as a result
        raise HardwareError(f"the {stage} stage ended early: {info.get('reason')} ({info.get('detail')})")
    files = tree_hashes(folder)
    doc["stages"][stage] = {
        "key": k, "key_sha256": k_digest, "outputs": files, "outputs_sha256": digest(files),
        "seconds": seconds, "finished": mf.now_iso(), "info": info,
    }
    ctx.upstream[stage] = digest(files)
    return "ran", seconds


def _metrics(run_dir: Path) -> dict:
    import json

    return json.loads((run_dir / "sim" / "metrics.json").read_text())


@contextmanager
def _locked(run_dir: Path) -> Iterator[None]:
    """Hold the run folder's lock; HandpipeError if another process holds it, ConfigError if it is a symlink."""
    try:
        # O_NOFOLLOW: a planted .lock symlink must not make handpipe create or lock a file elsewhere.
        fd = os.open(run_dir / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as e:
        if e.errno != errno.ELOOP:
            raise
        raise ConfigError([Issue((), f"{run_dir / LOCK} is a symlink; handpipe never follows a lock through a link: "
                                 "remove it")]) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise HandpipeError(f"{run_dir} is in use by another handpipe run; wait for it or pick another --run-id") from None
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _remove_leftovers(run_dir: Path) -> None:
    """Delete the temporaries a killed run left (``.<name>.<pid>-<random>.tmp`` / ``.old``; under the lock)."""
    atomic.remove_leftovers(run_dir, untagged=True)
