"""The ``handpipe`` command line: parse, call one stage, print where the output went.

Exit codes: 0 success, 1 a stage failed on valid input, 2 bad input (config
or arguments), 3 a run finished but missed a success criterion it states. Heavy libraries are imported inside the commands so that
``handpipe --help`` starts fast.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import List, Optional

import typer

from handpipe.errors import EXIT_CRITERIA, EXIT_STAGE_ERROR, EXIT_USER_ERROR, ConfigError, HandpipeError, HardwareError, Issue, Terminated

app = typer.Typer(
    name="handpipe",
    help="Tendon-driven robot hands: YAML configs -> URDF, kinematics, dynamics, pictures, CAN.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
list_app = typer.Typer(help="List the registries: finger types, phalanx styles, shipped hands.", no_args_is_help=True)
app.add_typer(list_app, name="list")

SHIPPED_HANDS = Path(__file__).resolve().parent.parent / "configs" / "hands"


def _echo(msg: str) -> None:
    typer.echo(msg)


#: The physics engines (``physics.engine``, ``--engine``).
ENGINES = ("pybullet", "mujoco")


def _engine(name: str) -> str:
    """An ``--engine`` value, checked (a bad one is a user error naming the valid ones)."""
    if name not in ENGINES:
        raise ConfigError([Issue(("--engine",), f"unknown engine {name!r}; engines: {', '.join(ENGINES)}")])
    return name


@app.callback()
def _global_options(
    config_root: Optional[Path] = typer.Option(
        None, "--config-root", exists=True, file_okay=False, dir_okay=True,
        help="Let config file references point into this folder too (besides the parent of the named file's "
             "folder); sets HANDPIPE_CONFIG_ROOT, which sweep workers inherit.",
    ),
) -> None:
    """Options of every command."""
    if config_root is not None:
        import os

        from handpipe.config.paths import ROOT_ENV

        # Through the environment, so that processes handpipe starts (sweep workers) apply the same root.
        earlier = os.environ.get(ROOT_ENV, "")
        os.environ[ROOT_ENV] = os.pathsep.join(p for p in (earlier, str(config_root.resolve())) if p)


@app.command()
def build(
    hand: Path = typer.Argument(..., help="Hand config (YAML)."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output folder. Default: outputs/<hand>/build."),
) -> None:
    """Compile a hand into hand.urdf, meshes/, resolved.yaml and build.json."""
    from handpipe.compile.build import build as build_stage
    from handpipe.model.resolve import load_hand

    spec = load_hand(hand)
    out_dir = out if out is not None else Path("outputs") / spec.name / "build"
    art = build_stage(spec, out_dir)
    c = art.summary["counts"]
    _echo(f"built hand {spec.name!r}: {c['fingers']} fingers, {c['joints']} joints, {c['links']} links, "
          f"{art.summary['mass_kg']['total'] * 1e3:.1f} g")
    for f in spec.dh_fingers:
        _echo(f"  {f.name:<10} {f.type:<8} {f.n_joints} joints  length {f.size[0] * 1e3:.1f} mm  style {f.style}")
    if spec.imported is not None:
        for cf in spec.imported.fingers:
            _echo(f"  {cf.name:<10} {cf.n_joints} joints {', '.join(cf.joint_names)}  tip {cf.tip_name}")
        notes = spec.imported.notes
        _echo(f"  imported from {spec.imported.model.source} ({spec.imported.model.format}); {len(notes)} notes "
              "on what was changed or left out (build.json 'import'):")
        for n in notes:
            _echo(f"    {n}")
    for st in art.summary["tendons"]["structure"]:
        if not st["tendons"]:
            continue
        verdict = "fully controllable" if st["controllable"] else "not fully controllable"
        line = f"  {st['finger']:<10} tendons {len(st['tendons'])} on {len(st['joints'])} joints, rank {st['rank']}, {verdict}"
        if st["returned_by"]:
            line += "; returned only by " + ", ".join(f"{j}: {w}" for j, w in st["returned_by"].items())
        _echo(line)
    for w in art.summary["routing_warnings"]:  # routes that are valid but probably not what was meant
        _echo(f"  WARNING   {w['message']}")
    _echo(f"  urdf      {art.urdf}")
    _echo(f"  meshes    {art.mesh_dir}/ ({c['meshes']} files)")
    _echo(f"  tendons   {art.out_dir / 'tendons.csv'}, tendons.json")
    _echo(f"  resolved  {art.resolved}")
    _echo(f"  summary   {art.build_json}")


@app.command()
def simulate(
    experiment: Path = typer.Argument(..., help="Experiment config (YAML)."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output folder. Default: outputs/<experiment>/sim."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar on long runs (terminals only)."),
    engine: Optional[str] = typer.Option(None, "--engine", help="pybullet or mujoco (default: the experiment's physics.engine)."),
) -> None:
    """Run an experiment in PyBullet or MuJoCo; write build/, trajectory.parquet and metrics.json.

    Exit code 3 when a success criterion or a physics check of the experiment fails.
    """
    from handpipe.simulate.experiment import load_experiment
    from handpipe.simulate.stage import run_simulation

    if engine is not None:
        from handpipe.overrides import load_experiment_with

        exp = load_experiment_with(experiment, {"experiment.physics.engine": _engine(engine)})
    else:
        exp = load_experiment(experiment)
    out_dir = out if out is not None else Path("outputs") / exp.name / "sim"
    bar = _progress_bar(exp.n_steps, f"simulate {exp.name}") if progress else None
    try:
        art = run_simulation(exp, out_dir, progress=(lambda k, n: bar.update(k - bar.n)) if bar else None)
    finally:
        if bar is not None:
            bar.close()
    from handpipe.simulate.physics_checks import check_lines

    m = art.metrics
    _echo(f"simulated {exp.name!r} in {exp.engine} ({exp.mode} drive, hand {exp.hand.name!r}): {exp.duration:g} s in {m['wall_s']:.2f} s, "
          f"{m['steps']} steps, {m['steps_per_s']:.0f} steps/s, real-time factor {m['real_time_factor']:.2f}")
    if "rms_rad" in m["tracking"]:
        _echo(f"  tracking  rms {m['tracking']['rms_rad']:.4f} rad, max {m['tracking']['max_rad']:.4f} rad")
    if "tendons" in m:
        peak = max(m["tendons"]["peak_n"].values())
        _echo(f"  tendons   peak {peak:.2f} N, limit hit in {m['tendons']['limit_hit_samples']} samples")
    c = m["contacts"]
    if exp.objects:
        _echo(f"  contacts  {c['final_count']} links, {c['final_normal_force_n']:.2f} N at the end")
    for name, o in m["objects"].items():
        gq = o.get("grasp_quality")
        extra = f", epsilon {gq['epsilon']:.3g}" if gq else ""
        _echo(f"  {name:<9} lifted {o['lift_m'] * 1e3:.1f} mm, slip over hold {o['slip_over_hold_m'] * 1e3:.2f} mm{extra}")
    from handpipe.simulate.verdict import criteria_lines

    for line in criteria_lines(m, exp.config.units, exp.config.angles):  # the physics checks: below
        _echo(f"  {line}")
    _echo("  physics checks (every step):")
    for line in check_lines(m["physics"]):
        _echo(f"    {line}")
    if m["physics"]["failed"]:
        _echo(f"  FAIL  the run broke its own model: {', '.join(m['physics']['failed'])} (thresholds: physics_checks)")
    _echo(f"  trajectory {art.trajectory}")
    _echo(f"  metrics    {art.metrics_path}")
    if not art.passed:
        raise typer.Exit(EXIT_CRITERIA)


class _LazyBar:
    """A progress callback (step, steps) that opens a :func:`_progress_bar` on its first call."""

    def __init__(self, desc: str):
        self.desc, self.bar, self.opened = desc, None, False

    def update(self, k: int, n: int) -> None:
        if not self.opened:
            self.opened, self.bar = True, _progress_bar(n, self.desc)
        if self.bar is not None:
            self.bar.update(k - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _progress_bar(total: int, desc: str):
    """A tqdm bar on stderr when it is a terminal (none in CI logs)."""
    if not sys.stderr.isatty() or total < 5000:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="step", file=sys.stderr)


@app.command()
def render(
    targets: List[Path] = typer.Argument(..., help="Hand configs, build folders or simulate run folders."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output folder (one target) or parent folder (several)."),
    jobs: int = typer.Option(1, "-j", "--jobs", min=1, help="Processes: runs in parallel, frames of one run split."),
    camera: str = typer.Option("iso", "--camera", help="Camera preset for hands: front, side, top, iso."),
) -> None:
    """Pictures: a hand at its named postures, or a run's frames, video, contact sheet, rerun log, plots, report."""
    from handpipe.render.stage import render_targets

    for target, art in render_targets(targets, out, jobs=jobs, camera=camera, progress=_progress_bar):
        _echo(f"rendered {target} -> {art.out_dir} ({art.frames} frames in {art.seconds:.1f} s)")


@app.command()
def hil(
    hardware: Path = typer.Argument(..., help="Hardware config (YAML)."),
    target: Path = typer.Argument(..., help="What to replay: a run folder of handpipe run (<run>/sim/trajectory.parquet), "
                                  "a folder of handpipe simulate (trajectory.parquet in it) or a trajectory file (.parquet, .csv)."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output folder. Default: outputs/hil/<hardware>."),
    clamp: bool = typer.Option(False, "--clamp", help="Clamp setpoints to the limits (with a report) instead of refusing."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Encode every frame into the bus log without opening the bus."),
    log: str = typer.Option("bus.blf", "--log", help="Bus log file name; the suffix picks the format (.blf, .asc, .log, .csv)."),
    move_to_start: bool = typer.Option(False, "--move-to-start", help="Move each drive from where it is to the trajectory's "
                                       "first sample at its limits first, instead of refusing beyond loop.start_tolerance."),
    realtime_priority: Optional[int] = typer.Option(None, "--realtime-priority", min=1, max=99,
                                                    help="Run the loop under SCHED_FIFO at this priority, 1..99 (Linux, root "
                                                    "or CAP_SYS_NICE); overrides the config's loop.realtime_priority."),
) -> None:
    """Replay a trajectory on the hand's drives over CAN (CiA 402), safely; a virtual bus gets simulated drives.

    A run of another hand than the hardware config's (hand_name) is refused, as is a build other than a pinned one.
    """
    import logging
    import signal
    import threading

    # canopen warns that modes of operation are not in the PDOs: handpipe sets CSP once by SDO, on purpose.
    logging.getLogger("canopen").setLevel(logging.ERROR)
    from handpipe.config.hardware import load_hardware
    from handpipe.hil.replay import check_log_name
    from handpipe.hil.target import describe_check, name_whole_file_issues, replay_inputs
    from handpipe.pipeline.hil_stage import replay_with_simulated_drives

    check_log_name(log, "--log")  # before anything is read or created
    try:
        hw = load_hardware(hardware)
    except ConfigError as e:
        raise name_whole_file_issues(e, "HARDWARE") from None
    times, targets, record = replay_inputs(hw, target)  # refuses a run of another hand
    out_dir = out if out is not None else Path("outputs") / "hil" / hardware.stem
    stop = threading.Event()

    def on_sigint(*_: object) -> None:
        # The first Ctrl-C asks for the stop ramp (the drives brake within their limits, then
        # disable); a second one, while the ramp runs, raises into the loop: the drives' own quick stop.
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        typer.echo("stopping: braking the drives to rest within their limits (Ctrl-C again: quick stop)", err=True)

    previous = signal.signal(signal.SIGINT, on_sigint)
    if hw.config.bus.interface == "virtual" and not dry_run:
        kind = "a simulated DBC device for" if all(d.protocol == "dbc" for d in hw.config.actuators) else "simulated CiA 402 drives on nodes"
        _echo(f"virtual bus {hw.config.bus.channel!r}: {kind} " + ", ".join(str(d.node_id) for d in hw.config.actuators))
    _echo(describe_check(record))
    try:
        res = replay_with_simulated_drives(hw, times, targets, out_dir, mode="clamp" if clamp else "refuse",
                                           dry_run=dry_run, log_name=log, stop=stop, move_to_start=move_to_start,
                                           record={"target": record}, realtime_priority=realtime_priority,
                                           on_start=lambda n: _echo(f"drives ready: replaying {n} cycles at {hw.config.loop.rate_hz:g} Hz "
                                                                    "(Ctrl-C: stop ramp; twice: quick stop)"))
    except HardwareError:
        if clamp:  # a run that ended early still says what clamping changed
            _echo_clamp(out_dir / "hil.json")
        raise
    finally:
        signal.signal(signal.SIGINT, previous)
    s = res.summary
    if clamp:
        _echo_clamp(out_dir / "hil.json", s.get("clamp"))
    if res.reason == "dry_run":
        _echo(f"dry run: {s['frames']} frames over {s['cycles']} cycles written to {out_dir / log} "
              "(assuming every drive rests on the first sample: a dry run reads no drive)")
        return
    c = s["cycle"]
    _echo(f"hil {res.reason}: {s['cycles_sent']} cycles in {s['ended_after_s']:.2f} s, period mean {c['mean_period_s'] * 1e3:.2f} ms, "
          f"p99 {c['p99_period_s'] * 1e3:.2f} ms, missed {c['missed_cycles']}; drives: {', '.join(set(s['final_states'].values()))}")
    rt = s.get("realtime")
    if rt:
        _echo(f"  scheduler: {rt['policy']} priority {rt['priority']}" if "policy" in rt else
              f"  scheduler: SCHED_FIFO priority {rt['priority']} refused ({rt['error']}): ran under the ordinary scheduler")
    for name, tr in s["tracking"].items():
        _echo(f"  {name:<10} tracking rms {tr['rms']:.3g}, max {tr['max']:.3g}")
    _echo(f"  log {out_dir / log}, {out_dir / 'feedback.parquet'}, {out_dir / 'hil.json'}")
    if res.reason != "completed":
        raise HardwareError(f"the run ended early: {res.reason} ({s['detail']})")


def _echo_clamp(hil_json: Path, report: Optional[dict] = None) -> None:
    """``handpipe hil --clamp``: what clamping changed (``report``, else hil.json's "clamp" if it has one)."""
    import json

    from handpipe.hil.safety import clamp_summary_lines

    if report is None:
        try:
            report = json.loads(hil_json.read_text()).get("clamp")
        except (OSError, ValueError):
            return
    if report:
        for line in clamp_summary_lines(report, str(hil_json)):
            _echo(line)


@app.command("run")
def run_cmd(
    experiments: List[Path] = typer.Argument(..., help="Experiment configs (YAML)."),
    run_id: str = typer.Option("default", "--run-id", help="Run folder name: <out>/<experiment>/<run-id>."),
    out: Path = typer.Option(Path("outputs"), "-o", "--out", help="Parent of the experiments' folders."),
    stages: Optional[str] = typer.Option(None, "--stages", help="Stages to bring up to date: build, simulate, render, hil. "
                                         "Default: build, simulate, render, and hil with a hardware config."),
    hardware: Optional[Path] = typer.Option(None, "--hardware", help="Hardware config: adds the hil stage."),
    force: bool = typer.Option(False, "--force", help="Rerun every stage, cached or not."),
    jobs: int = typer.Option(1, "-j", "--jobs", min=1, help="Processes for rendering frames."),
    move_to_start: bool = typer.Option(False, "--move-to-start", help="hil stage: move drives not at the first sample "
                                       "there at their limits first (default: refuse such a run)."),
    engine: Optional[str] = typer.Option(None, "--engine", help="pybullet or mujoco (default: the experiment's "
                                         "physics.engine); part of the simulate stage's cache key."),
) -> None:
    """The pipeline: build -> simulate -> render (-> hil) into outputs/<experiment>/<run-id>/, redoing only what changed.

    Exit code 3 when a simulation missed a success criterion (after every stage ran).
    """
    from handpipe.pipeline import run_pipeline
    from handpipe.pipeline.run import check_run_id
    from handpipe.simulate.experiment import load_experiment

    check_run_id(run_id)  # a name, not a path: <out>/<experiment>/../../X would write outside <out>
    wanted = [s.strip() for s in stages.split(",") if s.strip()] if stages is not None else None
    overrides = {"experiment.physics.engine": _engine(engine)} if engine is not None else None
    failed = False
    for experiment in experiments:
        exp_cfg = load_experiment(experiment).config  # its name, units and angles: read once
        run_dir = out / exp_cfg.name / run_id
        _echo(f"run {experiment} -> {run_dir}")
        bar = _LazyBar(f"simulate {run_dir.parent.name}")

        def on_stage(st: str, action: str, sec: float) -> None:
            bar.close()
            _echo(f"  {st:<7} {action:<6} {sec:6.2f} s")

        try:
            res = run_pipeline(experiment, run_dir, stages=wanted, force=force, hardware=hardware, jobs=jobs,
                               move_to_start=move_to_start, overrides=overrides, on_stage=on_stage,
                               progress=bar.update)
        finally:
            bar.close()
        from handpipe.simulate.physics_checks import check_lines
        from handpipe.simulate.verdict import artifact_lines, criteria_lines

        if res.metrics:
            # Every criterion and every failed physics check by name, in the file's units.
            for line in criteria_lines(res.metrics, exp_cfg.units, exp_cfg.angles):
                _echo(f"  {line}")
            for line in check_lines(res.metrics["physics"]):
                if line.startswith("FAIL"):
                    _echo(f"  {line}")
        verdict = "PASS" if res.outcome == "passed" else "FAIL"
        if res.outcome != "passed" and res.metrics:
            missed = [n for n, c in res.metrics["success"]["criteria"].items() if not c["passed"]]
            verdict = f"FAIL: {', '.join(missed)}"
        _echo(f"  {verdict} ({res.seconds:.2f} s)")
        for line in artifact_lines(run_dir):
            _echo(f"  {line}")
        failed |= res.outcome != "passed"
    if failed:
        raise typer.Exit(EXIT_CRITERIA)


@app.command()
def sweep(
    sweep_file: Path = typer.Argument(..., help="Sweep config (YAML: an experiment, a grid and/or points over dotted paths), "
                                      "or an experiment with a 'sweep:' section."),
    out: Path = typer.Option(Path("outputs"), "-o", "--out", help="Parent of the sweep's folder (<out>/<sweep name>/)."),
    jobs: int = typer.Option(1, "-j", "--jobs", min=1, help="Local worker processes."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address (tcp://host:8786) instead of local processes."),
    force: bool = typer.Option(False, "--force", help="Rerun every stage of every point."),
    render: Optional[bool] = typer.Option(None, "--render/--no-render", help="Render every point (default: as the sweep file says)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar (terminals only)."),
) -> None:
    """Run every point of a sweep as its own cached run; write sweep.parquet, sweep.json and sweep.png.

    Exit code 1 when a point failed (the others still run and are in the table).
    """
    from handpipe.sweep import run_sweep

    res = run_sweep(sweep_file, out, jobs=jobs, scheduler=scheduler, force=force, render=render,
                    progress=None if progress else False)
    for line in res.summary_lines():
        _echo(line)
    if res.exit_code:
        raise typer.Exit(res.exit_code)


def _baseline_for(run_dir: Path, against: Path) -> Path:
    """The baseline file for a run: ``against`` itself, or ``against/<experiment>.json`` for a folder."""
    import json

    from handpipe.regression import find_sim_dir

    if against.suffix == ".json" and not against.is_dir():
        return against
    name = json.loads((find_sim_dir(run_dir) / "metrics.json").read_text())["experiment"]
    return against / f"{name}.json"


@app.command()
def check(
    runs: List[Path] = typer.Argument(..., help="Run folders (handpipe run or simulate outputs)."),
    against: Path = typer.Option(..., "--against", help="Baseline file, or a folder of <experiment>.json baselines."),
    all_rows: bool = typer.Option(False, "--all", help="Show every compared value, not only what moved."),
) -> None:
    """Compare runs' metrics (and keyframe samples) with baselines; exit 3 on a regression."""
    from handpipe.regression import check_run, format_table

    failed = False
    for run_dir in runs:
        report = check_run(run_dir, _baseline_for(run_dir, against))
        _echo(format_table(report, only_moved=not all_rows))
        failed |= not report.passed
    if failed:
        raise typer.Exit(EXIT_CRITERIA)


@app.command()
def baseline(
    runs: List[Path] = typer.Argument(..., help="Run folders to record."),
    out: Path = typer.Option(..., "-o", "--out", help="Baseline file (one run), or a folder: <experiment>.json each."),
    trajectory: bool = typer.Option(True, "--trajectory/--no-trajectory", help="Also record samples at the keyframes."),
) -> None:
    """Write baselines of runs (hand-written tolerances in an existing baseline are kept)."""
    from handpipe.regression import write_baseline

    if len(runs) > 1 and out.suffix == ".json":
        raise ConfigError([Issue(("--out",), "several runs need a folder, not a .json file")])
    for run_dir in runs:
        path = write_baseline(run_dir, _baseline_for(run_dir, out), trajectory=trajectory)
        _echo(f"baseline {run_dir} -> {path}")


@app.command()
def compare(
    run_a: Path = typer.Argument(..., help="The reference run (a handpipe run or simulate folder)."),
    run_b: Path = typer.Argument(..., help="The run compared with it, of the same experiment."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output folder. Default: <RUN_A>/compare_<name of RUN_B's folder>."),
    tol: List[str] = typer.Option([], "--tol", help="A tolerance, overriding the experiment's compare: section: GROUP.rms=V or "
                                  "GROUP.max=V (q, tip, object, tension, contact; in the experiment's units), metrics.PATTERN=V (SI)."),
) -> None:
    """Compare two runs of one experiment (B - A): q, tips, objects, tensions, contacts, metrics; exit 3 past a tolerance."""
    from handpipe.compare import compare_runs, default_out_dir, parse_tolerances, summary_lines, write_outputs

    from handpipe.atomic import check_replaceable

    overrides = parse_tolerances(tol)  # before anything is read
    out_dir = out if out is not None else default_out_dir(run_a, run_b)
    check_replaceable(out_dir, "compare.json")  # a folder of something else: refused before the work
    comparison = compare_runs(run_a, run_b, overrides)
    files = write_outputs(comparison, out_dir)
    for line in summary_lines(comparison):
        _echo(line)
    _echo(f"  compare.json, report.md, {sum(f.suffix == '.png' for f in files)} plots in {out_dir}")
    _echo("PASS: every stated tolerance holds" if comparison.passed and comparison.stated else
          "FAIL: a tolerance is exceeded" if not comparison.passed else "no tolerance stated: report only")
    if not comparison.passed:
        raise typer.Exit(EXIT_CRITERIA)


@app.command("hil-sim")
def hil_sim(hardware: Path = typer.Argument(..., help="Hardware config whose drives to simulate.")) -> None:
    """Run simulated CiA 402 drives for a hardware config on its bus until Ctrl-C (to test a setup)."""
    import time

    from handpipe.config.hardware import load_hardware
    from handpipe.hil.bus import NoEcho, open_bus
    from handpipe.hil.simdrive import run_drives

    hw = load_hardware(hardware)

    opened = open_bus(hw.config.bus)
    bus = opened.bus if isinstance(opened, NoEcho) else opened  # the python-can bus itself (NoEcho wraps one)
    host = run_drives(bus, [d.node_id for d in hw.config.actuators], heartbeat_ms=hw.config.loop.heartbeat_ms)
    _echo(f"simulated drives on {hw.config.bus.interface}:{hw.config.bus.channel}, nodes "
          + ", ".join(str(d.node_id) for d in hw.config.actuators) + " (Ctrl-C stops)")
    try:
        while True:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        host.close()
        bus.shutdown()


@app.command()
def tendons(
    hand: Path = typer.Argument(..., help="Hand config (YAML)."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output folder. Default: outputs/<hand>/tendons."),
    steps: int = typer.Option(21, "--steps", min=2, help="Pull-in steps per actuator sweep."),
) -> None:
    """Tendon table, excursion map, structure report and plots (moment arms, pull-in sweeps)."""
    from handpipe.model.resolve import load_hand
    from handpipe.tendon_report import write_report

    spec = load_hand(hand)
    if not spec.tendons:
        raise ConfigError([Issue(("tendons",), "this hand has no tendons to analyse", file=spec.source)])
    out_dir = out if out is not None else Path("outputs") / spec.name / "tendons"
    report = write_report(spec, out_dir, steps=steps)
    _echo(f"tendons of {spec.name!r}: {len(spec.tendons)} tendons, {len(spec.actuator_names)} actuators")
    for st in report.structure:
        if st.tendons:
            verdict = "fully controllable" if st.controllable else "not fully controllable"
            _echo(f"  {st.finger:<10} {len(st.tendons)} tendons on {len(st.joints)} joints, rank {st.rank}, {verdict}")
    friction = ", friction.csv, friction.json, hysteresis.csv" if any(t.has_friction for t in spec.tendons) else ""
    _echo(f"  tables    {out_dir}/tendons.csv, tendons.json, excursions.csv, sweeps.csv, routing.json{friction}")
    _echo(f"  plots     {out_dir}/plots/ ({sum(1 for p in report.files if p.suffix == '.png')} PNG)")
    for w in report.routing:  # routes that are valid but probably not what was meant (routing.json)
        _echo(f"  {w.line}")
    for act, bad in report.untrusted.items():
        _echo(f"  WARNING   sweep of {act}: {bad} of {report.steps} steps did not converge or leave the posture "
              "undetermined (no spring, taut tendon or stop fixes some joint): see sweeps.csv 'converged', "
              "'undetermined' and the red bands of its plot")


@app.command()
def fit(
    fit_file: Path = typer.Argument(..., help="Fit config (YAML): a hand or an experiment, parameters with bounds, targets."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output folder. Default: outputs/<fit>/."),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, max=64, help="Processes evaluating at once (default: the file's solver.workers)."),
) -> None:
    """Vary a hand's parameters to meet targets (static: least squares; simulation metrics:
    differential evolution); write fit.json, the fitted hand YAML, a plot and report.md.
    Exit 3 when a target is not met."""
    from handpipe.config.fit import FitConfig
    from handpipe.config.load import load_model
    from handpipe.fit import run_fit

    cfg, _ = load_model(FitConfig, fit_file)
    out_dir = out if out is not None else Path("outputs") / cfg.name
    res = run_fit(fit_file, out_dir, workers=workers)
    doc = json.loads((out_dir / "fit.json").read_text())
    _echo(f"fit {cfg.name!r}: {doc['solver']['method']}, {res.evaluations} evaluations with {doc['workers']} worker(s) "
          f"in {doc['seconds']:.1f} s, {'every target met' if res.met else 'NOT every target met'}")
    for name, p in doc["parameters"].items():
        _echo(f"  {name} = {p['fitted']:.6g}" + (f"  (on its {p['on_bound']} bound)" if p["on_bound"] else ""))
    for t in doc["targets"]:  # the file's targets and the tables' rows, judged once (fit.json's "met")
        seen = " -> ".join("n/a" if v is None else f"{v:.4g}" for v in (t["before"], t["after"]))
        _echo(f"  {'PASS' if t['met'] else 'FAIL'}  {t['description']}: {seen} (target {t['value']:g} +- {t['tolerance']:g})")
    _echo(f"  report    {out_dir / 'report.md'}")
    _echo(f"  fitted    {next(out_dir.glob('*.fitted.yaml'))}")
    if doc["runs"]:
        _echo(f"  runs      {doc['runs']}/")
    if not res.met:
        raise typer.Exit(EXIT_CRITERIA)


@app.command()
def describe(
    hand: Path = typer.Argument(..., help="Hand config (YAML)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Also write a picture of every link's distal and palmar axis (PNG)."),
    as_json: bool = typer.Option(False, "--json", help="Print the table as JSON."),
) -> None:
    """Each finger link's frame in anatomical words: which axis is distal, palmar, across."""
    import json

    from handpipe.describe import describe as rows
    from handpipe.describe import lines, write_picture
    from handpipe.model.resolve import load_hand

    spec = load_hand(hand)
    if as_json:
        _echo(json.dumps(rows(spec), indent=1))
    else:
        for line in lines(spec):
            _echo(line)
    if plot is not None:
        _echo(f"  picture   {write_picture(spec, plot)}")


@app.command()
def fk(
    hand: Path = typer.Argument(..., help="Hand config (YAML)."),
    posture: List[str] = typer.Option([], "-p", "--posture", help="Named posture(s); default: all of them."),
    all_frames: bool = typer.Option(False, "--all", help="Every link frame, not only the tips."),
    as_json: bool = typer.Option(False, "--json", help="Print 4x4 frames [m] as JSON."),
) -> None:
    """Forward kinematics (standard DH) of a hand at its named postures."""
    import json

    import numpy as np

    from handpipe.model.resolve import load_hand

    spec = load_hand(hand)
    names = list(posture) or list(spec.postures) or []
    unknown = [n for n in names if n not in spec.postures]
    if unknown:
        raise typer.BadParameter(
            f"unknown posture(s) {', '.join(unknown)}; postures of {spec.name}: {', '.join(spec.postures) or '(none)'}"
        )
    if not names:
        names = ["zero"]
    frames = spec.frame_names if all_frames else tuple(f.tip_name for f in spec.fingers)
    result = {}
    for n in names:
        q = spec.postures[n] if n in spec.postures else np.clip(np.zeros(spec.n_joints), *spec.joint_limits.T)
        T = spec.fk(q)
        result[n] = {f: T[f] for f in frames}
    if as_json:
        _echo(json.dumps({n: {f: T.tolist() for f, T in fr.items()} for n, fr in result.items()}, indent=1))
        return
    for n, fr in result.items():
        _echo(f"{n}:")
        for f, pose in fr.items():
            x, y, z = pose[:3, 3] * 1e3
            _echo(f"  {f:<14} x {x:8.2f}  y {y:8.2f}  z {z:8.2f}  mm")


@app.command()
def validate(files: List[Path] = typer.Argument(..., help="Hand, experiment, hardware, sweep or fit configs to check.")) -> None:
    """Check hand, experiment, hardware, sweep and fit configs; print every problem with file:line and field path."""
    issues: list[Issue] = []
    more = 0
    for path in files:
        try:
            _echo(f"ok: {path} ({_validate_one(path)})")
        except ConfigError as e:
            issues.extend(e.issues)
            more += e.more
    if issues:
        raise ConfigError(issues, more)


def _validate_one(path: Path) -> str:
    """Validate one file as the kind its top-level keys say (experiment: 'drive', hardware: 'bus',
    sweep: 'grid' or 'points', fit: 'targets' or 'target_tables'; else a hand); describe it."""
    from handpipe.config.load import read_yaml

    data, _ = read_yaml(path)
    if isinstance(data, dict) and ("targets" in data or "target_tables" in data):
        from handpipe.fit import load_fit

        fit = load_fit(path)
        return (f"fit {fit.cfg.name!r}: {len(fit.names)} parameters of {fit.hand_path.name}, {len(fit.cfg.targets)} targets, "
                f"{fit.cfg.method}")
    if isinstance(data, dict) and ("grid" in data or "points" in data):
        from handpipe.sweep import load_sweep

        plan = load_sweep(path)
        return f"sweep {plan.name!r}: {len(plan.points)} points over {', '.join(plan.params)}"
    if isinstance(data, dict) and "bus" in data:
        from handpipe.config.hardware import load_hardware

        hw = load_hardware(path)
        return f"hardware: {len(hw.config.actuators)} drives on {hw.config.bus.interface}:{hw.config.bus.channel}"
    if isinstance(data, dict) and "drive" in data:
        from handpipe.simulate.experiment import load_experiment

        exp = load_experiment(path)
        text = f"experiment {exp.name!r}: {exp.mode} drive of hand {exp.hand.name!r}, {exp.duration:g} s"
        if exp.config.sweep is not None:
            from handpipe.sweep import load_sweep

            text += f"; sweep of {len(load_sweep(path).points)} points"
        return text
    from handpipe.model.resolve import load_hand

    spec = load_hand(path)
    return f"hand {spec.name!r}: {len(spec.fingers)} fingers, {spec.n_joints} joints, {len(spec.tendons)} tendons"


@app.command()
def schema(kind: str = typer.Argument("hand", help="Which config: hand, experiment, hardware, sweep or fit.")) -> None:
    """Print the JSON Schema of a config file, for editor completion."""
    import json

    from pydantic import BaseModel

    from handpipe.config.experiment import ExperimentConfig
    from handpipe.config.fit import FitConfig
    from handpipe.config.hand import HandConfig
    from handpipe.config.hardware import HardwareConfig
    from handpipe.config.sweep import SweepConfig

    schemas: dict[str, type[BaseModel]] = {"hand": HandConfig, "experiment": ExperimentConfig, "hardware": HardwareConfig,
                                           "sweep": SweepConfig, "fit": FitConfig}
    if kind not in schemas:
        raise typer.BadParameter(f"unknown config kind {kind!r}; valid: {', '.join(schemas)}")
    _echo(json.dumps(schemas[kind].model_json_schema(), indent=2))


@list_app.command("finger-types")
def list_finger_types() -> None:
    """Built-in finger types (the paper's Table I)."""
    from handpipe.model.templates import builtin_finger_types

    for name, t in builtin_finger_types().items():
        _echo(f"{name:<8} {t.description}")


@list_app.command("styles")
def list_styles() -> None:
    """Phalanx styles: procedural and shipped STL styles."""
    from handpipe.model.templates import BUILTIN_STYLES, shipped_styles

    for name in BUILTIN_STYLES:
        _echo(f"{name:<10} procedural (trimesh)")
    for name, entry in shipped_styles().items():
        _echo(f"{name:<10} STL: {', '.join(sorted(p.name for p in entry.files.values()))}")


@list_app.command("hands")
def list_hands() -> None:
    """Hand configs shipped in configs/hands/: how each is made, its fingers, joints and tendons."""
    from handpipe.model.resolve import load_hand

    for path in sorted(SHIPPED_HANDS.glob("*.yaml")):
        spec = load_hand(path)
        if spec.imported is not None:
            m = spec.imported.model
            made = f"{m.format.upper()} import of {m.source.relative_to(SHIPPED_HANDS) if m.source.is_relative_to(SHIPPED_HANDS) else m.source}"
        else:
            made = "DH fingers"
        _echo(f"{spec.name:<16} {made}: {len(spec.fingers)} fingers, {spec.n_joints} joints, {len(spec.tendons)} tendons, "
              f"{len(spec.tendon_set.couplings)} couplings  ({path})")


#: Exit code after SIGTERM (128 + 15, as a shell reports a process it terminated).
EXIT_TERMINATED = 143


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated()


def main(argv: Optional[list[str]] = None) -> int:
    """Run the CLI in-process and return its exit code (testable entry point)."""
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():  # handlers can only be set there
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return _main(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(argv: Optional[list[str]]) -> int:
    try:
        # Standalone mode: usage errors print and raise SystemExit(2); our errors propagate.
        app(args=argv, prog_name="handpipe")
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_USER_ERROR)
    except Terminated:
        typer.echo("terminated (SIGTERM)", err=True)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        return 130
    except ConfigError as e:
        from handpipe.errors import issue_lines

        for line in issue_lines(e.issues, e.more):  # a broken 4 MB file has thousands of problems: the first few help
            typer.echo(f"error: {line}", err=True)
        return EXIT_USER_ERROR
    except HandpipeError as e:
        typer.echo(f"error: {e}", err=True)
        return EXIT_STAGE_ERROR
    except FileExistsError as e:  # an output folder that handpipe did not make: the user's to move
        typer.echo(f"error: {e}", err=True)
        return EXIT_USER_ERROR
    except OSError as e:  # a disk full, a folder without write permission: no traceback for those
        typer.echo(f"error: {e.strerror or e}: {e.filename or ''}".rstrip(": "), err=True)
        return EXIT_STAGE_ERROR
    return 0


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())
