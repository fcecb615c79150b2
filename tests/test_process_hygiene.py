"""Process hygiene and what a run folder may be made to do: run ids are names, locks never follow
symlinks, a user error leaves the manifest as it was, a failed last write leaves the last complete
manifest, sweep workers and ffmpeg die with handpipe, and leftovers of a killed process go at the next start.

Everything is real: subprocesses, signals (SIGKILL, SIGTERM), ffmpeg, process pools, a file size
limit of the kernel (RLIMIT_FSIZE) for a failing write. Waits are on conditions with generous deadlines.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest

from conftest import ROOT
from handpipe.errors import ConfigError
from handpipe.pipeline import run_pipeline
from handpipe.pipeline.hashing import tree_hashes
from handpipe.pipeline.run import check_run_id
from handpipe.sweep.execute import remove_dead_sweep_folders
from test_pipeline import EXPERIMENT as PIPELINE_EXPERIMENT

HANDPIPE = str(Path(sys.executable).parent / "handpipe")

def _tiny(text: str) -> str:
    """test_pipeline's experiment, shorter (about 2 s of build + simulate) and with a video long enough to see ffmpeg.

    40 solver iterations, not fewer: at 20 the squeeze on the can had not converged (57.9 can
    weights against 12 at 40), which the physics checks fail."""
    for old, new in (("name: short_grasp", "name: tiny"), ("dt: 0.001, duration: 0.8, solver_iterations: 40",
                      "dt: 0.002, duration: 0.3, solver_iterations: 40"), ("t: 0.6, pull: {close: 12}", "t: 0.3, pull: {close: 6}"),
                     ("width: 96", "width: 240"), ("height: 72", "height: 180"), ("fps: 10", "fps: 30")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    return text


EXPERIMENT = _tiny(PIPELINE_EXPERIMENT)

DEADLINE_S = 60.0


def _wait_for(condition, what: str, deadline: float = DEADLINE_S, period: float = 0.01):  # type: ignore[no-untyped-def]
    """Poll ``condition()`` until it is truthy (its value is returned); AssertionError after ``deadline`` [s]."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < deadline:
        value = condition()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f"not within {deadline} s: {what}")


def _encoding(p: "psutil.Process") -> bool:
    """``p`` is the ffmpeg that encodes the video (not the ``ffmpeg -version`` imageio-ffmpeg may run first)."""
    try:
        return "ffmpeg" in p.name() and "libx264" in p.cmdline()
    except psutil.NoSuchProcess:
        return False


def _wait_for_encoder(proc: subprocess.Popen, command: str) -> list:
    """The encoding ffmpeg children of ``proc`` (a running ``handpipe COMMAND``), once there is one."""
    def encoders():  # type: ignore[no-untyped-def]
        try:
            return [c for c in psutil.Process(proc.pid).children(recursive=True) if _encoding(c)]
        except psutil.NoSuchProcess:
            raise AssertionError(f"handpipe {command} ended before encoding: {proc.communicate()}") from None

    return _wait_for(encoders, f"an ffmpeg child of handpipe {command}", period=0.002)


def _gone(pid: int) -> bool:
    """The process no longer runs (a zombie waiting for a reaper counts as gone)."""
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


@pytest.fixture(scope="module")
def done_run(tmp_path_factory):
    """A workspace with tiny.yaml and a finished build + simulate run folder (copy it before changing it)."""
    ws = tmp_path_factory.mktemp("hygiene")
    shutil.copy(ROOT / "configs" / "hands" / "gripper3.yaml", ws / "hand.yaml")
    (ws / "tiny.yaml").write_text(EXPERIMENT)
    run_pipeline(ws / "tiny.yaml", ws / "done", stages=("simulate",))
    return ws


def _copy_run(done_run: Path, tmp_path: Path) -> Path:
    run_dir = tmp_path / "run"
    shutil.copytree(done_run / "done", run_dir, symlinks=True)
    return run_dir


# --- run ids are names --------------------------------------------------------------------------


def test_run_ids_are_names_not_paths():
    for ok in ("default", "20260101-000000", "v1.2", "A_b-3", "3f2a9c1b77e0", "x" * 64):
        check_run_id(ok)
    for bad in ("../../../../X", "..", ".", "a/b", "/abs", ".hidden", "-rf", "a..b", "", "x" * 65, "a b", "a\nb"):
        with pytest.raises(ConfigError, match="is not a name"):
            check_run_id(bad)


def test_cli_run_id_with_a_path_is_exit_2_and_writes_nothing(done_run, tmp_path):
    out = tmp_path / "deep" / "er" / "out"
    done = subprocess.run([HANDPIPE, "run", str(done_run / "tiny.yaml"), "-o", str(out), "--run-id", "../../../../X",
                           "--stages", "build"], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 2 and "is not a name" in done.stderr and "'..'" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
    assert list(tmp_path.rglob("*")) == []  # neither <out> nor anything above it
    # The library refuses a run folder called ".." too, before it makes anything.
    with pytest.raises(ConfigError, match="is not a name"):
        run_pipeline(done_run / "tiny.yaml", tmp_path / "a" / "..", stages=("build",))
    assert list(tmp_path.rglob("*")) == []


# --- locks and writes never follow symlinks -----------------------------------------------------


def test_a_lock_symlink_is_refused_and_its_target_never_made(done_run, tmp_path):
    run_dir = _copy_run(done_run, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (run_dir / ".lock").unlink()
    (run_dir / ".lock").symlink_to(elsewhere / "made.lock")  # a dangling link: O_CREAT would make its target
    before = (run_dir / "manifest.json").read_bytes()
    with pytest.raises(ConfigError, match="is a symlink"):
        run_pipeline(done_run / "tiny.yaml", run_dir, stages=("simulate",))
    assert list(elsewhere.iterdir()) == [] and (run_dir / "manifest.json").read_bytes() == before
    cli = tmp_path / "cli" / "tiny" / "run"
    shutil.copytree(run_dir, cli, symlinks=True)
    done = subprocess.run([HANDPIPE, "run", str(done_run / "tiny.yaml"), "-o", str(tmp_path / "cli"), "--run-id", "run",
                           "--stages", "simulate"], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 2 and "is a symlink" in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert list(elsewhere.iterdir()) == [] and (cli / "manifest.json").read_bytes() == before


def test_atomic_writes_replace_a_symlink_instead_of_following_it(done_run, tmp_path):
    """manifest.json and a stage's files as symlinks to a file outside: the run replaces the links, the file stays."""
    from handpipe import atomic

    run_dir = _copy_run(done_run, tmp_path)
    outside = tmp_path / "precious.txt"
    outside.write_text("mine\n")
    (run_dir / "manifest.json").unlink()
    (run_dir / "manifest.json").symlink_to(outside)
    res = run_pipeline(done_run / "tiny.yaml", run_dir, stages=("simulate",))
    assert res.stages == {"build": "ran", "sim": "ran"}  # no readable manifest: everything redone
    assert outside.read_text() == "mine\n"
    assert not (run_dir / "manifest.json").is_symlink() and json.loads((run_dir / "manifest.json").read_text())["outcome"] == "passed"
    link = tmp_path / "link.json"
    link.symlink_to(outside)
    atomic.write_text(link, "new\n")
    assert outside.read_text() == "mine\n" and not link.is_symlink() and link.read_text() == "new\n"
    # A leftover-looking symlink to a folder is removed as a link; the folder it points at stays.
    keep = tmp_path / "keep"
    keep.mkdir()
    (keep / "f").write_text("x")
    (run_dir / ".sim.123-abc.tmp").symlink_to(keep)
    run_pipeline(done_run / "tiny.yaml", run_dir, stages=("simulate",))
    assert not (run_dir / ".sim.123-abc.tmp").exists() and (keep / "f").read_text() == "x"


# --- the manifest: untouched by a user error, complete after a failed last write ---------------


def test_exit_2_on_a_foreign_stage_folder_leaves_the_manifest_byte_identical(done_run, tmp_path):
    out = tmp_path / "out"
    run_dir = out / "tiny" / "default"
    shutil.copytree(done_run / "done", run_dir, symlinks=True)
    shutil.rmtree(run_dir / "sim")
    (run_dir / "sim").mkdir()
    (run_dir / "sim" / "notes.txt").write_text("mine\n")
    before = (run_dir / "manifest.json").read_bytes()
    done = subprocess.run([HANDPIPE, "run", str(done_run / "tiny.yaml"), "-o", str(out), "--stages", "simulate"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and "is not an earlier handpipe output" in done.stderr, done.stderr
    assert (run_dir / "manifest.json").read_bytes() == before
    assert sorted(p.name for p in run_dir.iterdir()) == [".lock", "build", "manifest.json", "sim"]
    # A hardware config that does not validate: exit 2 as well, the manifest untouched too.
    bad_hw = tmp_path / "hw.yaml"
    bad_hw.write_text("name: nope\n")
    shutil.rmtree(run_dir / "sim")
    done = subprocess.run([HANDPIPE, "run", str(done_run / "tiny.yaml"), "-o", str(out), "--hardware", str(bad_hw)],
                          capture_output=True, text=True)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert (run_dir / "manifest.json").read_bytes() == before


#: Runs the pipeline with a file size limit of the kernel set once the last stage is done: the
#: final manifest write fails with EFBIG, as it would with ENOSPC on a full disk.
FULL_DISK = """\
import resource, signal, sys
from pathlib import Path
from handpipe.pipeline import run_pipeline

signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG instead of killing
def on_stage(stage, action, seconds):
    if stage == "sim":
        resource.setrlimit(resource.RLIMIT_FSIZE, (64, resource.RLIM_INFINITY))
try:
    run_pipeline(Path(sys.argv[1]), Path(sys.argv[2]), stages=("simulate",), on_stage=on_stage)
except OSError as e:
    print("write failed:", e.errno, e.strerror)
    sys.exit(1)
"""


def test_a_failed_last_manifest_write_leaves_the_last_complete_manifest(done_run, tmp_path):
    run_dir = _copy_run(done_run, tmp_path)
    before = json.loads((run_dir / "manifest.json").read_text())
    assert before["outcome"] == "passed" and "in_progress" not in before
    done = subprocess.run([sys.executable, "-c", FULL_DISK, str(done_run / "tiny.yaml"), str(run_dir)],
                          capture_output=True, text=True)
    assert done.returncode == 1 and "write failed: 27 File too large" in done.stdout, (done.stdout, done.stderr)
    doc = json.loads((run_dir / "manifest.json").read_text())  # complete JSON, not a torn write
    assert doc["outcome"] == "passed" and "running" not in json.dumps(doc)  # never an outcome of "running"
    assert [e["stage"] for e in doc["in_progress"]["events"]] == ["build", "sim"]  # a reader can tell: not finished
    assert len(doc["history"]) == len(before["history"])
    for stage, entry in doc["stages"].items():
        assert entry["outputs"] == tree_hashes(run_dir / stage)
    assert not [p for p in run_dir.iterdir() if p.name.endswith(".tmp")]  # the failed temporary went too
    res = run_pipeline(done_run / "tiny.yaml", run_dir, stages=("simulate",))
    assert res.stages == {"build": "cached", "sim": "cached"}
    doc = json.loads((run_dir / "manifest.json").read_text())
    assert "in_progress" not in doc and [h["outcome"] for h in doc["history"][-2:]] == ["unfinished", "passed"]


# --- sweeps: workers die with the sweep, leftovers go, worker deaths are reported --------------


def _sweep_file(tmp_path: Path, duration: float, seeds: int) -> Path:
    """A sweep over seeds of a short power grasp, the experiment and its hand copied beside it (the config root)."""
    for sub, name in (("experiments", "power_grasp.yaml"), ("hands", "gripper3.yaml")):
        (tmp_path / sub).mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / "configs" / sub / name, tmp_path / sub / name)
    f = tmp_path / "s.yaml"
    f.write_text(f"experiment: experiments/power_grasp.yaml\ngrid:\n  experiment.physics.duration: [{duration}]\n"
                 f"  experiment.metrics.hold_window: [[0.1, {duration}]]\n"
                 f"  experiment.physics.seed: {list(range(1, seeds + 1))}\nmetrics: [success.passed]\n")
    return f


def _marks_folders(pid: int) -> list[Path]:
    return sorted(Path(tempfile.gettempdir()).glob(f"handpipe-sweep-{pid}-*"))


def _start_sweep(tmp_path: Path) -> tuple[subprocess.Popen, list[psutil.Process]]:
    """``handpipe sweep -j 2`` on 4 long points, once both workers run a point: it and its children."""
    sweep = _sweep_file(tmp_path, 3.0, 4)
    proc = subprocess.Popen([HANDPIPE, "sweep", str(sweep), "-o", str(tmp_path / "out"), "-j", "2", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def running(condition):  # type: ignore[no-untyped-def]
        def check():  # type: ignore[no-untyped-def]
            if proc.poll() is not None:
                raise AssertionError(f"the sweep ended early: {proc.communicate()}")
            return condition()
        return check

    marks = _wait_for(running(lambda: _marks_folders(proc.pid)), "the sweep's marks folder")[0]
    _wait_for(running(lambda: len(list(marks.iterdir())) == 2), "both workers running a point")
    children = psutil.Process(proc.pid).children(recursive=True)
    # Two workers and the multiprocessing resource tracker.
    assert len(children) == 3, children
    return proc, children


def test_sigkill_of_the_sweep_takes_its_workers_and_the_resource_tracker_along(tmp_path):
    proc, children = _start_sweep(tmp_path)
    marks = _marks_folders(proc.pid)
    proc.send_signal(signal.SIGKILL)
    t0 = time.monotonic()
    _wait_for(lambda: all(_gone(c.pid) for c in children), "every child of the killed sweep gone")
    print(f"children gone {time.monotonic() - t0:.3f} s after the SIGKILL")
    proc.communicate(timeout=DEADLINE_S)  # EOF on its stdout and stderr: no orphan holds them
    # SIGKILL leaves the marks folder; what every pooled sweep calls at its start removes it (its owner is dead).
    assert marks and all(m.is_dir() for m in marks)
    assert set(map(str, marks)) <= set(remove_dead_sweep_folders()) and not any(m.exists() for m in marks)


def test_sigterm_of_the_sweep_is_a_clean_exit(tmp_path):
    proc, children = _start_sweep(tmp_path)
    marks = _marks_folders(proc.pid)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 128 + signal.SIGTERM and b"Traceback" not in err, err
    _wait_for(lambda: all(_gone(c.pid) for c in children), "every child of the terminated sweep gone")
    assert not any(m.exists() for m in marks)  # cleaned on the way out


def dies_once_runner(experiment, run_dir, *, overrides, stages, force, config_root=None):  # type: ignore[no-untyped-def]
    """A pipeline whose worker dies (as in a segfault) on seed 2 the first time, and on seed 1 always,
    but only after seed 2 died (so that which points were running when a worker died is known)."""
    seed = overrides.get("experiment.physics.seed")
    flag = Path(run_dir).parent.parent / "seed2-died"
    if seed == 2 and not flag.exists():
        flag.parent.mkdir(parents=True, exist_ok=True)
        flag.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    if seed == 1:
        _wait_for(flag.exists, "seed 2's death")
        os.kill(os.getpid(), signal.SIGKILL)
    return run_pipeline(experiment, run_dir, overrides=overrides, stages=stages, force=force)


def test_a_recovered_worker_death_is_reported_in_stdout_and_sweep_json(tmp_path):
    from handpipe.sweep import run_sweep

    # A marks folder that a killed sweep left (its owner's pid is gone): this sweep's start removes it.
    dead = _dead_pid()
    left = Path(tempfile.gettempdir()) / f"handpipe-sweep-{dead}-leftover"
    left.mkdir()
    res = run_sweep(_sweep_file(tmp_path, 0.2, 2), tmp_path / "out", jobs=2, runner=dies_once_runner, progress=False)
    assert not left.exists()
    one, two = (next(r for r in res.rows if r["params"]["experiment.physics.seed"] == s) for s in (1, 2))
    record = json.loads(res.record.read_text())
    assert record["worker_deaths"] == [
        {"point": r["point"], "params": r["params"], "deaths": n, "outcome": o}
        for r, n, o in sorted([(one, 2, "failed"), (two, 1, "criteria_failed")], key=lambda x: x[0]["point"])
    ]
    assert {p["point"]: p["worker_deaths"] for p in record["points"]} == {one["point"]: 2, two["point"]: 1}
    text = "\n".join(res.summary_lines())
    assert "a worker process died while 2 point(s) ran" in text, text
    assert f"{two['point']} (" in text and "recovered: criteria_failed" in text and "died again: FAILED" in text


def _dead_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


# --- video encoding: ffmpeg dies with handpipe, its temporary is next to the output -------------


def test_sigkill_mid_encode_leaves_no_ffmpeg_and_the_next_render_cleans_up(done_run, tmp_path):
    run_dir = _copy_run(done_run, tmp_path)
    cmd = [HANDPIPE, "render", str(run_dir / "sim")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        encoders = _wait_for_encoder(proc, "render")
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    _wait_for(lambda: all(_gone(e.pid) for e in encoders), "ffmpeg gone after its parent's SIGKILL")
    temps = [p for p in run_dir.iterdir() if p.name.startswith(".video.mp4.")]
    assert temps and all(p.name.endswith(".tmp") for p in temps)  # next to the output, not in /tmp
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert not [p for p in run_dir.iterdir() if p.name.startswith(".") and p.name != ".lock"]
    import imageio.v3 as iio

    video = iio.imread(run_dir / "render" / "video.mp4", plugin="FFMPEG", index=None)  # it plays back every frame
    assert video.shape == (json.loads((run_dir / "render" / "render.json").read_text())["frames"], 180, 240, 3)


def test_sigterm_mid_encode_removes_ffmpeg_and_the_temporary_at_once(done_run, tmp_path):
    """SIGTERM (a CI job cancelled, a batch scheduler's kill) is a clean exit: exit 143, no traceback, the ffmpeg
    child stopped and the temporary gone before handpipe ends, not only at the next start; no output looks complete."""
    run_dir = _copy_run(done_run, tmp_path)
    proc = subprocess.Popen([HANDPIPE, "render", str(run_dir / "sim")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    try:
        encoders = _wait_for_encoder(proc, "render")
        proc.send_signal(signal.SIGTERM)
        err = proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143 and "terminated (SIGTERM)" in err and "Traceback" not in err, err
    assert all(_gone(e.pid) for e in encoders)  # stopped by handpipe itself, already when it exited
    assert not [p for p in run_dir.iterdir() if p.name.startswith(".video.mp4.")]
    assert not (run_dir / "render").exists()  # the stage folder appears only complete


def test_sigterm_of_handpipe_run_mid_render_records_interrupted(done_run, tmp_path):
    """SIGTERM to `handpipe run` while its render stage encodes: exit 143, the manifest says interrupted (not
    failed, never in progress), build and sim stay done, render is not recorded, nothing of it left behind."""
    run_dir = tmp_path / "out" / "tiny" / "default"
    run_dir.parent.mkdir(parents=True)
    shutil.copytree(done_run / "done", run_dir, symlinks=True)
    proc = subprocess.Popen([HANDPIPE, "run", str(done_run / "tiny.yaml"), "-o", str(tmp_path / "out")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        encoders = _wait_for_encoder(proc, "run")
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143 and "terminated (SIGTERM)" in err and "Traceback" not in err, (out, err)
    assert "cached" in out  # build and sim were up to date: the signal came in the render stage
    assert all(_gone(e.pid) for e in encoders)
    doc = json.loads((run_dir / "manifest.json").read_text())
    assert doc["outcome"] == "interrupted" and doc["history"][-1]["outcome"] == "interrupted" and "in_progress" not in doc
    assert set(doc["stages"]) == {"build", "sim"} and not (run_dir / "render").exists()
    assert not [p for p in run_dir.iterdir() if p.name.startswith(".") and p.name != ".lock"]
