"""The render stage: pictures of a hand at its postures, or of a simulated run.

A hand (YAML or build folder): ``postures/<name>.png`` and ``contact_sheet.png``.
A run (a ``handpipe simulate`` folder): ``frames/[<camera>/]NNNNN.png`` at the
experiment's frame rate, ``video.mp4``, ``contact_sheet.png`` (the keyframes),
``run.rrd`` (rerun), ``plots/*.png`` and ``report.md``. Frames can be split
across worker processes (:class:`RenderPool`, started once for a batch of runs);
each opens its own OSMesa context, renders and PNG-encodes a few frames per task,
and the parent pipes them, in order, to one ffmpeg per video. Temporaries go
next to the output folder, dot-named with the owner's pid; ``handpipe render``
removes those of a killed render when it starts.
"""

from __future__ import annotations

import json
import math
import os
from collections import OrderedDict
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Optional, Sequence, Union

import numpy as np

from handpipe import atomic
from handpipe.render.images import (
    ARROW_MIN_PX, PRESETS, Bounds, Camera, Painter, arrow_scale_for, contact_sheet, draw_legend, png_bytes,
)
from handpipe.render.scene import draw_model, pose_frame
from handpipe.model.resolve import HandSpec

if TYPE_CHECKING:
    from handpipe.config.experiment import RenderConfig

MARKER = "render.json"


@dataclass(frozen=True)
class RenderArtifacts:
    """What a render wrote."""

    out_dir: Path
    files: tuple[Path, ...]
    frames: int
    seconds: float


def _bounds(painter: Painter, pose: Callable[[int], None], n: int) -> Bounds:
    """The box [m] around the hand (its drawn shapes and link origins), the objects and the tendon
    routes over all n poses: one camera framing for all of them, so pictures compare and nothing
    leaves the frame."""
    return _bounds_of(_bound_points(painter, pose, range(n)))


def _bound_points(painter: Painter, pose: Callable[[int], None], poses: Iterable[int]) -> list[np.ndarray]:
    """Each pose's points (N, 3) [m] that the framing must hold (:meth:`Painter.scene_bounds`)."""
    pts = []
    for k in poses:
        pose(k)
        pts.append(painter.scene_bounds().fit_points())
    return pts


def _bounds_of(points: Sequence[np.ndarray]) -> Bounds:
    """:func:`_bounds` of the poses' points, in pose order (the points of several processes joined)."""
    p = np.concatenate(points)
    return Bounds(p.min(axis=0), p.max(axis=0), p).reduced()


def render_postures(
    hand: HandSpec, urdf: Path, out_dir: Path, camera: Camera = Camera("iso"), width: int = 480, height: int = 400
) -> RenderArtifacts:
    """The hand at each of its named postures, and a labelled contact sheet (the paper's Figs. 6-8)."""
    import time

    t0 = time.perf_counter()
    postures = dict(hand.postures) or {"zero": np.clip(np.zeros(hand.n_joints), *hand.joint_limits.T)}
    dm = draw_model(hand, urdf, width=width, height=height)
    painter = Painter(dm, hand, width, height)
    palm = _pose7(hand.world_T_hand)
    files: dict[str, bytes] = {}
    try:
        qs = list(postures.values())
        # Floor, camera and shadows fitted to the whole hand in every posture (a thumb pointing down included).
        painter.fit(_bounds(painter, lambda k: pose_frame(dm, qs[k], palm), len(qs)), light_camera=camera)
        images = []
        for name, q in postures.items():
            pose_frame(dm, q, palm)
            img = painter.render(camera)
            images.append(img)
            files[f"postures/{name}.png"] = png_bytes(img)
    finally:
        painter.close()
    files["contact_sheet.png"] = png_bytes(contact_sheet(images, list(postures), columns=min(4, len(images)), title=hand.name))
    seconds = time.perf_counter() - t0
    files[MARKER] = json.dumps({"hand": hand.name, "postures": list(postures), "seconds": seconds}, indent=2).encode()
    return _write(out_dir, files, len(images), seconds)


#: Frames a worker renders and PNG-encodes per task: few enough that a run's last tasks spread
#: over the workers (none waits long for the other at the end), enough that a task's round trip
#: and pickled result (about 1 MB a 640 x 480 frame) stay small beside its rendering (~0.1 s a frame).
CHUNK_FRAMES = 6
#: Runs a worker keeps loaded (a batch's split runs interleave their tasks on every worker).
RUNS_AT_ONCE = 2


def gl_threads_for(workers: int) -> int:
    """llvmpipe rasterizer threads (``LP_NUM_THREADS``) for each of ``workers`` processes on this
    machine's cores: the cores shared out; 0 (rasterize in the calling thread: one thread per
    process) when there is one core or less each. By default llvmpipe starts a thread per core in
    every process: one process already keeps two cores ~80 % busy, two would contend."""
    per = default_jobs() // max(1, workers)
    return per if per > 1 else 0


class RenderPool:
    """Rendering worker processes, started once and given every run of a batch (``render_run(...,
    pool=)``). Each opens its own OSMesa context and keeps the last runs it drew loaded.

    ``gl_threads``: each worker's ``LP_NUM_THREADS`` (default :func:`gl_threads_for`; a value set
    in the environment wins). Use it as a context manager; leaving stops the workers.
    """

    def __init__(self, workers: int, gl_threads: Optional[int] = None):
        import multiprocessing as mp

        self.workers = max(1, int(workers))
        self.gl_threads = gl_threads_for(self.workers) if gl_threads is None else int(gl_threads)
        # "spawn" keeps the parent's libraries (and any GL context) out of the workers.
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"),
                                         initializer=_worker_start, initargs=(os.getpid(), self.gl_threads))
        # Start every worker now, from this thread: the pool starts one per task submitted while none
        # is idle, from the submitting thread, and a worker dies with the thread that started it
        # (PR_SET_PDEATHSIG follows threads). One from a run's thread in a batch was killed when the
        # thread ended, holding the task queue's lock, and the pool's shutdown then hung.
        for _ in range(self.workers):
            self._pool.submit(os.getpid)

    def submit(self, fn: Callable[..., Any], *args: Any) -> "Future[Any]":
        return self._pool.submit(fn, *args)

    def close(self, wait: bool = True) -> None:
        """Cancel the tasks not started and stop the workers (``wait``: until they have exited)."""
        self._pool.shutdown(wait=wait, cancel_futures=True)

    def __enter__(self) -> "RenderPool":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Inline:
    """One process: each task runs when it is submitted, here (no worker to start or feed)."""

    workers = 1

    def submit(self, fn: Callable[..., Any], *args: Any) -> "Future[Any]":
        f: Future[Any] = Future()
        try:
            f.set_result(fn(*args))
        except Exception as e:  # re-raised by result(), where the parent waits for it
            f.set_exception(e)
        return f


def _worker_start(parent_pid: int, gl_threads: int) -> None:
    import atexit

    from handpipe.lifetime import die_with_parent

    die_with_parent(parent_pid)
    # Read by llvmpipe when the first OSMesa context is made (in this process's first task).
    os.environ.setdefault("LP_NUM_THREADS", str(gl_threads))
    # The OSMesa contexts closed while the interpreter still runs (at its teardown mujoco's cannot).
    atexit.register(_release_all)


def render_run(
    run_dir: Path, out_dir: Path, jobs: int = 1, progress: Optional[Callable[[int], None]] = None,
    render: "Optional[RenderConfig]" = None, pool: Optional[RenderPool] = None,
) -> RenderArtifacts:
    """Frames, video, keyframe contact sheet, rerun log, plots and report of a simulated run.

    ``render`` replaces the run's own render section (the pipeline renders a cached
    simulation with the experiment's current cameras). ``jobs`` > 1: frames rendered and
    PNG-encoded by that many worker processes (started here; ``pool``: by those workers, for a
    batch), the rerun log and plots by one of them meanwhile, the video encoded by one ffmpeg as
    the frames come in order; the files are the same for any number of workers. The folder
    appears whole: everything, rerun log and report included, is written before it is swapped in;
    a failed render leaves no folder.
    """
    if pool is None and jobs > 1:
        with RenderPool(jobs) as own:
            return render_run(run_dir, out_dir, progress=progress, render=render, pool=own)
    import time
    import uuid
    from collections import deque
    from concurrent.futures import wait
    from contextlib import ExitStack

    from handpipe.render.report import write_report
    from handpipe.render.video import Mp4Stream
    from handpipe.simulate.experiment import load_recorded_experiment
    from handpipe.trajectory import read_parquet

    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    exp = load_recorded_experiment(run_dir / "experiment.yaml")
    traj = read_parquet(run_dir / "trajectory.parquet")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    rc = render if render is not None else exp.config.render
    ls = exp.length_scale
    cameras = [
        Camera(c.name, tuple(np.asarray(c.position) * ls) if c.position else None,
               tuple(np.asarray(c.look_at) * ls) if c.look_at else None, c.fov)
        for c in rc.cameras
    ]
    n_frames = max(1, int(math.floor(exp.duration * rc.fps + 1e-9)) + 1)
    times = np.minimum(np.arange(n_frames) / rc.fps, traj.time[-1])
    key_times = sorted({round(float(t), 9) for t in exp.keyframe_times if t <= traj.time[-1]} | {round(float(traj.time[-1]), 9)})
    labels = [f"t = {t:.2f} s" + _keyframe_label(exp, t) for t in key_times]
    subs = {c.name: "frames" if len(cameras) == 1 else f"frames/{c.name}" for c in cameras}
    videos = {c.name: "video.mp4" if len(cameras) == 1 else f"video_{c.name}.mp4" for c in cameras}
    ex: Union[RenderPool, _Inline] = pool if pool is not None else _Inline()
    key = _scene_key(run_dir, rc.width, rc.height)
    written: list[str] = []
    issued: list[Future] = []
    try:
        with atomic.staged_dir(Path(out_dir), MARKER) as tmp:
            try:
                # The framing over every sample of the run, its samples shared out among the workers.
                n = len(traj.time)
                parts = [range(n * k // ex.workers, n * (k + 1) // ex.workers) for k in range(ex.workers)]
                issued += [ex.submit(_task_points, key, p) for p in parts if len(p)]
                fit = _Fit(uuid.uuid4().hex, _bounds_of([p for f in issued for p in f.result()]), tuple(cameras),
                           rc.tendons, rc.contacts)
                # The rerun log and the plots need no picture: one worker writes them while the others render.
                extras = ex.submit(_task_extras, key, str(tmp))
                sheet = ex.submit(_task_frames, key, fit, key_times, False, True, 1)
                issued += [extras, sheet]
                for sub in set(subs.values()):
                    (tmp / sub).mkdir(parents=True, exist_ok=True)
                with ExitStack() as stack:
                    streams = {c.name: stack.enter_context(Mp4Stream(rc.width, rc.height, rc.fps, Path(out_dir).parent))
                               for c in cameras} if rc.video else {}
                    chunks = deque(range(a, min(a + CHUNK_FRAMES, n_frames)) for a in range(0, n_frames, CHUNK_FRAMES))
                    window: deque[tuple[range, Future]] = deque()
                    info: dict = {}
                    while chunks or window:
                        # Keep every worker fed (twice over) while the parent writes what came back, in order.
                        while chunks and len(window) < 2 * ex.workers + 2:
                            idx = chunks.popleft()
                            f = ex.submit(_task_frames, key, fit, [float(times[i]) for i in idx], True, rc.video, None)
                            issued.append(f)
                            window.append((idx, f))
                        idx, f = window.popleft()
                        pngs, raws, info = f.result()
                        for cam in cameras:
                            for i, data in zip(idx, pngs[cam.name]):
                                rel = f"{subs[cam.name]}/{i:05d}.png"
                                (tmp / rel).write_bytes(data)
                                written.append(rel)
                            for img in raws.get(cam.name, ()):
                                streams[cam.name].write(img)
                    for cam in cameras:
                        if progress is not None:
                            progress(n_frames)
                        if rc.video:
                            (tmp / videos[cam.name]).write_bytes(streams[cam.name].finish())
                            written.append(videos[cam.name])
                images = sheet.result()[1][cameras[0].name]
                (tmp / "contact_sheet.png").write_bytes(png_bytes(
                    contact_sheet(images, labels, columns=min(4, len(key_times)), title=f"{exp.name} ({exp.hand.name})")))
                written.append("contact_sheet.png")
                plots = [Path(p) for p in extras.result()]
                shown = {p.name: p for p in (tmp / "contact_sheet.png", tmp / "video.mp4") if p.exists()}
                write_report(tmp, metrics, shown, plots, info["legend"])
                seconds = time.perf_counter() - t0
                (tmp / MARKER).write_text(json.dumps(
                    {"experiment": exp.name, "frames": n_frames, "fps": rc.fps, "cameras": [c.name for c in cameras],
                     **info, "seconds": seconds}, indent=2))
                written.append(MARKER)
            except BaseException:
                # No worker may still write into the folder about to be removed.
                for f in issued:
                    f.cancel()
                wait(issued)
                raise
    finally:
        if pool is None:
            _release(key)
    return RenderArtifacts(Path(out_dir), tuple(sorted(Path(out_dir) / r for r in written)), n_frames, seconds)


def _keyframe_label(exp, t: float) -> str:
    for kf in exp.config.drive.keyframes:
        if abs(kf.t - t) < 1e-9 and kf.posture:
            return f"  {kf.posture}"
    return ""


@dataclass(frozen=True)
class _Fit:
    """What every picture of one render of a run is drawn with (sent with each task): the framing
    over the whole run, the cameras (the first aims the lights and is recorded), what is drawn."""

    token: str
    bounds: Bounds
    cameras: tuple[Camera, ...]
    tendons: bool
    contacts: bool


def _scene_key(run_dir: Path, width: int, height: int) -> tuple:
    """A loaded run's identity: its folder, its trajectory's version (a re-simulated run is new) and the picture size."""
    st = (Path(run_dir) / "trajectory.parquet").stat()
    return (str(Path(run_dir).resolve()), st.st_mtime_ns, st.st_size, int(width), int(height))


class _Scene:
    """A run loaded for drawing in one process: experiment, trajectory, draw model and painter
    (its OSMesa context made at the first picture), fitted once per render (:class:`_Fit`)."""

    def __init__(self, key: tuple):
        from handpipe.simulate.experiment import load_recorded_experiment
        from handpipe.trajectory import read_parquet

        run_dir, width, height = Path(key[0]), key[3], key[4]
        self.run_dir = run_dir
        self.exp = load_recorded_experiment(run_dir / "experiment.yaml")
        self.traj = read_parquet(run_dir / "trajectory.parquet")
        self.dm = draw_model(self.exp.hand, run_dir / "build" / "hand.urdf", table=self.exp.table,
                             objects=self.exp.objects, width=width, height=height)
        self.painter = Painter(self.dm, self.exp.hand, width, height)
        self.run = _RunPoses(self.traj, self.exp)
        self.fit_token: Optional[str] = None
        self.arrow_scale = 0.0
        self.legend: list[str] = []
        self.info: dict = {}

    def pose(self, k: int) -> None:
        self.run.pose(self.dm, k)

    def fit(self, fit: _Fit) -> None:
        """Frame, light and scale the pictures for ``fit`` (nothing to do when already fitted to it).

        The framing, the iso camera's side, the lights and the arrow scale depend on the whole run,
        never on the frames a process draws: every process draws the same picture of a frame."""
        if self.fit_token == fit.token:
            return
        traj, painter = self.traj, self.painter
        n = len(traj.time)
        picks = sorted({int(k) for k in np.linspace(0, n - 1, 5).round()})
        painter.fit(fit.bounds, poses=[partial(self.pose, k) for k in picks], light_camera=fit.cameras[0])
        assert painter.bounds is not None
        self.fmax = float(traj.matrix("tension").max()) if traj.tendon_names() else 1.0
        forces = [traj.columns[f"contact/{link}/force"] for link in traj.contact_links()]
        force_max = float(np.nanmax(np.concatenate(forces))) if forces else 0.0
        self.arrow_scale = arrow_scale_for(force_max, painter.bounds)
        legend = []
        if fit.tendons and traj.tendon_names():
            legend.append(f"tendon tension: blue 0 N to red {self.fmax:.3g} N" if self.fmax > 0 else "tendon tension: 0 N (all slack)")
        if fit.contacts and force_max > 0:
            legend.append(f"contact force: arrow {self.arrow_scale * 1e3:g} mm per N, at least {ARROW_MIN_PX:g} px")
        first = fit.cameras[0]
        view = {"camera": first.name, "azimuth": round(painter.view_azimuth(first), 6)}
        if first.position is None:
            view["elevation"] = PRESETS[first.name][1]
        view["pinhole"] = painter.camera_record(first)
        self.legend = legend
        self.info = {"view": view, "arrow_m_per_n": self.arrow_scale, "legend": legend,
                     "iso_object_share": {f"{az:g}": round(v, 4) for az, v in painter.iso_shares.items()}}
        self.fit_token = fit.token

    def frames(self, fit: _Fit, times: Sequence[float], cameras: Sequence[Camera]) -> dict[str, list[np.ndarray]]:
        """The run at ``times`` [s] from each of ``cameras``, legend drawn (RGB, H x W x 3 uint8)."""
        self.fit(fit)
        traj, exp, dm = self.traj, self.exp, self.dm
        out: dict[str, list[np.ndarray]] = {c.name: [] for c in cameras}
        at = traj.sample(np.asarray(times))
        poses = _RunPoses(at, exp)
        for k in range(len(times)):
            poses.pose(dm, k)
            f = at.matrix("tension")[k] if (fit.tendons and traj.tendon_names()) else None
            arrows = _arrows(at, k, exp) if fit.contacts else []
            for cam in cameras:
                img = self.painter.render(cam, tensions=f, tension_scale=max(self.fmax, 1e-6), contacts=arrows,
                                          arrow_scale=self.arrow_scale)
                out[cam.name].append(draw_legend(img, self.legend))
        return out

    def close(self) -> None:
        self.painter.close()


#: The runs this process has loaded, last used last (a worker keeps :data:`RUNS_AT_ONCE` of them).
_SCENES: "OrderedDict[tuple, _Scene]" = OrderedDict()


def _scene(key: tuple) -> _Scene:
    if key in _SCENES:
        _SCENES.move_to_end(key)
        return _SCENES[key]
    while len(_SCENES) >= RUNS_AT_ONCE:
        _SCENES.popitem(last=False)[1].close()
    _SCENES[key] = s = _Scene(key)
    return s


def _release(key: tuple) -> None:
    s = _SCENES.pop(key, None)
    if s is not None:
        s.close()


def _release_all() -> None:
    for key in list(_SCENES):
        _release(key)


def _task_points(key: tuple, samples: range) -> list[np.ndarray]:
    """Worker task: the points each of ``samples`` (trajectory rows) puts in the framing (:func:`_bounds`)."""
    s = _scene(key)
    return _bound_points(s.painter, s.pose, samples)


def _task_frames(key: tuple, fit: _Fit, times: list[float], png: bool, raw: bool,
                 cameras: Optional[int]) -> tuple[dict[str, list[bytes]], dict[str, list[np.ndarray]], dict]:
    """Worker task: the frames at ``times`` [s] from the first ``cameras`` of ``fit`` (None: all), as
    PNG bytes and/or pictures per camera, and what was chosen (view, arrow scale, legend, iso shares)."""
    s = _scene(key)
    cams = fit.cameras[:cameras] if cameras is not None else fit.cameras
    imgs = s.frames(fit, times, cams)
    pngs = {c: [png_bytes(i) for i in v] for c, v in imgs.items()} if png else {}
    return pngs, (imgs if raw else {}), s.info


def _task_extras(key: tuple, out_dir: str) -> list[str]:
    """Worker task: the rerun log and the plots of a run, written into ``out_dir`` (the staging
    folder); the plots' paths."""
    from handpipe.render.plots import run_plots
    from handpipe.render.rerun_log import write_rrd

    s, out = _scene(key), Path(out_dir)
    run, exp, traj = s.run_dir, s.exp, s.traj
    metrics = json.loads((run / "metrics.json").read_text())
    write_rrd(exp.hand, run / "build", traj, out / "run.rrd", objects=exp.objects)
    # The hysteresis plot's rows: each actuator with the tendons it pulls.
    tendons_of = {a.name: list(a.tendons) for a in exp.hand.tendon_set.actuators.values()}
    return [str(p) for p in run_plots(traj, metrics, out / "plots", tendons_of=tendons_of)]


class _RunPoses:
    """The hand's, the palm's and the objects' poses of every sample of a trajectory."""

    def __init__(self, traj, exp):
        cols = ["x", "y", "z", "qx", "qy", "qz", "qw"]
        self.q = traj.matrix("q")
        self.palm = traj.matrix("base/palm", cols) if "base/palm/x" in traj.columns else None
        self.objects = {o.name: traj.matrix(f"object/{o.name}", cols) for o in exp.objects}

    def pose(self, dm, k: int) -> None:
        pose_frame(dm, self.q[k], None if self.palm is None else self.palm[k], {n: p[k] for n, p in self.objects.items()})


def _pose_at(dm, traj, k: int, exp) -> None:
    palm = traj.matrix("base/palm", ["x", "y", "z", "qx", "qy", "qz", "qw"])[k] if "base/palm/x" in traj.columns else None
    objects = {o.name: traj.matrix(f"object/{o.name}", ["x", "y", "z", "qx", "qy", "qz", "qw"])[k] for o in exp.objects}
    pose_frame(dm, traj.matrix("q")[k], palm, objects)


def _arrows(traj, k: int, exp) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Per touching link: from its mean contact point toward the object's centre, scaled by the force."""
    out = []
    centres = [traj.matrix(f"object/{o.name}", ["x", "y", "z"])[k] for o in exp.objects]
    for link in traj.contact_links():
        force = traj.columns[f"contact/{link}/force"][k]
        if force > 0 and centres:
            p = np.array([traj.columns[f"contact/{link}/{a}"][k] for a in "xyz"])
            if np.all(np.isfinite(p)):
                centre = min(centres, key=lambda c: float(np.linalg.norm(c - p)))
                out.append((p, centre, float(force)))
    return out


def _pose7(T: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.r_[T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat()]


def _write(out_dir: Path, files: dict[str, bytes], frames: int, seconds: float,
           extras: Optional[Callable[[Path], None]] = None) -> RenderArtifacts:
    with atomic.staged_dir(Path(out_dir), MARKER) as tmp:
        for rel, data in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
        if extras is not None:
            extras(tmp)
    return RenderArtifacts(Path(out_dir), tuple(sorted(Path(out_dir) / r for r in files)), frames, seconds)


def default_jobs() -> int:
    """All cores."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def render_target(target: Path, out_dir: Path, jobs: int = 1, camera: str = "iso",
                  pool: Optional[RenderPool] = None) -> RenderArtifacts:
    """Render one target: a run folder (has trajectory.parquet), a build folder (has hand.urdf) or a
    hand YAML. ``pool``: the workers that render a run's frames (default: ``jobs`` started here)."""
    import tempfile

    from handpipe.compile.build import build
    from handpipe.model.resolve import load_hand, load_recorded_hand

    target = Path(target)
    # What a killed render left next to its output (staging folders, a video's temporary).
    atomic.remove_leftovers(Path(out_dir).parent, untagged=False)
    if (target / "trajectory.parquet").is_file():
        return render_run(target, out_dir, jobs=jobs, pool=pool)
    if (target / "hand.urdf").is_file():
        return render_postures(load_recorded_hand(target / "resolved.yaml"), target / "hand.urdf", out_dir, Camera(camera))
    hand = load_hand(target)
    with tempfile.TemporaryDirectory(prefix="handpipe-render-") as tmp:
        art = build(hand, Path(tmp) / "build")
        return render_postures(hand, art.urdf, out_dir, Camera(camera))


def render_targets(targets: Sequence[Path], out: Optional[Path], jobs: int = 1, camera: str = "iso", progress=None,
                   pool: Optional[RenderPool] = None):
    """Render several targets; with several jobs, on one set of ``jobs`` workers started for them all
    (``pool``: on those workers, whatever ``jobs`` says).

    Hands, builds and runs are each rendered whole by a worker (no run loaded twice), but for the
    runs left over when they do not share out evenly (the last of 3 runs on 2 workers): those are
    split over all the workers, so that none idles at the end of the batch.
    Yields (target, RenderArtifacts) as each completes. One target: ``out`` is its folder
    (default ``<target>/render`` for runs, ``outputs/<hand>/render`` otherwise); several:
    ``out/<target name>``.
    """
    from handpipe.errors import ConfigError, Issue

    if camera not in ("front", "side", "top", "iso"):
        raise ConfigError([Issue(("--camera",), f"unknown camera preset {camera!r}; valid: front, side, top, iso")])
    dests = []
    for t in targets:
        t = Path(t)
        if not t.exists():
            raise ConfigError([Issue((), "no such hand config, build or run folder", file=t)])
        if out is not None:
            dests.append(out if len(targets) == 1 else out / t.stem)
        elif (t / "trajectory.parquet").is_file():
            dests.append(t.parent / "render" if t.name == "sim" else t / "render")
        else:
            dests.append(Path("outputs") / t.stem / "render")
    if pool is None and (len(targets) == 1 or jobs == 1):
        for t, d in zip(targets, dests):
            yield t, render_target(Path(t), d, jobs=jobs, camera=camera)
        return
    from concurrent.futures import ThreadPoolExecutor, as_completed

    own = pool is None
    workers = pool if pool is not None else RenderPool(jobs)
    runs = [k for k, t in enumerate(targets) if (Path(t) / "trajectory.parquet").is_file()]
    split = set(runs[len(runs) - len(runs) % workers.workers:])
    # A split run's parent (loading, writing, feeding ffmpeg) is a thread here: it mostly waits on the workers.
    threads = ThreadPoolExecutor(max_workers=max(1, len(split)), thread_name_prefix="handpipe-render")
    try:
        futures: dict[Future, Path] = {}
        for k, (t, d) in enumerate(zip(targets, dests)):
            if k in split:  # submitted last: its tasks queue behind the whole targets'
                continue
            futures[workers.submit(render_target, Path(t), d, 1, camera)] = t
        for k in sorted(split):
            futures[threads.submit(render_target, Path(targets[k]), dests[k], 1, camera, workers)] = targets[k]
        bar = progress(len(futures), "render") if progress else None
        for fut in as_completed(futures):
            if bar is not None:
                bar.update(1)
            yield futures[fut], fut.result()
        if bar is not None:
            bar.close()
    finally:
        if own:  # cancel what has not started first: a run's thread waiting on a cancelled task then ends
            workers.close(wait=False)
        threads.shutdown(wait=True, cancel_futures=True)
        if own:
            workers.close()
