"""The pipeline's stages: what each one's cache key is made of, and how it runs.

A key holds everything a stage's outputs depend on: the code version, the
part of the config the stage reads, and the digests of its upstream stages'
outputs. Hence build reruns on any change of the hand, simulate on a change
of the hand's build or of the experiment (but not of its render section),
render on a new simulation or new cameras, hil on a new trajectory or a new
hardware config.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

from handpipe.pipeline.hashing import code_version, digest, sha256_file

#: Stage order; each stage's folder in the run folder has its name.
ORDER = ("build", "sim", "render", "hil")
#: What users call the stages on the command line.
ALIASES = {"build": "build", "simulate": "sim", "sim": "sim", "render": "render", "hil": "hil"}
#: Experiment sections that do not change a simulation (render has its own stage).
NOT_SIMULATED = ("render", "regression", "compare", "sweep", "description", "hand", "hil")


@dataclass
class Context:
    """What the stages of one run share."""

    run_dir: Path
    exp: Any  # ExperimentSpec
    hardware: Optional[Path] = None
    clamp: bool = False
    move_to_start: bool = False
    jobs: int = 1
    progress: Optional[Callable[[int, int], None]] = None
    upstream: dict[str, str] = field(default_factory=dict)  # stage -> digest of its outputs

    def stage_dir(self, stage: str) -> Path:
        return self.run_dir / stage

    def hardware_file(self) -> Path:
        """The hardware config of the hil stage (run_pipeline refuses that stage without one)."""
        if self.hardware is None:
            raise ValueError("the hil stage needs a hardware config")
        return Path(self.hardware)


def key(stage: str, ctx: Context) -> dict[str, Any]:
    """The inputs that define ``stage``'s cache key (stored in the manifest as they are)."""
    from handpipe.model.resolve import config_to_plain

    code = code_version()["code_sha256"]
    exp = ctx.exp
    if stage == "build":
        from handpipe.compile.build import input_hash

        return {"code": code, "hand": input_hash(exp.hand)}
    if stage == "sim":
        doc = config_to_plain(exp.config)
        for section in NOT_SIMULATED:
            doc.pop(section, None)
        return {"code": code, "engine": exp.engine, "experiment": digest(doc), "files": _external_files(exp),
                "build": ctx.upstream["build"]}
    if stage == "render":
        return {"code": code, "render": digest(config_to_plain(exp.config.render)), "sim": ctx.upstream["sim"]}
    if stage == "hil":
        from handpipe.config.hardware import load_hardware

        hw_file = ctx.hardware_file()
        hw = load_hardware(hw_file)
        files = {str(ctx.hardware): sha256_file(hw_file)}
        if hw.dbc_path is not None:
            files[str(hw.dbc_path)] = sha256_file(hw.dbc_path)
        return {"code": code, "hardware": files, "clamp": ctx.clamp, "move_to_start": ctx.move_to_start, "trajectory": sha256_file(ctx.stage_dir("sim") / "trajectory.parquet")}
    raise ValueError(f"unknown stage {stage!r}")


def _external_files(exp: Any) -> dict[str, str]:
    """Hashes of files the experiment reads besides its hand: object meshes, a drive file."""
    out = {}
    for o in exp.objects:
        if o.stl is not None:
            out[str(o.stl)] = sha256_file(o.stl)
    drive_file = exp.config.drive.file
    if drive_file:
        base = exp.source.parent if exp.source else Path.cwd()
        out[drive_file] = sha256_file(base / drive_file)
    return out


def marker(stage: str) -> str:
    """The file that marks ``stage``'s folder as a handpipe output (what its :func:`handpipe.atomic.staged_dir` checks)."""
    if stage == "build":
        from handpipe.compile.build import BUILD_JSON

        return BUILD_JSON
    if stage == "sim":
        from handpipe.simulate.stage import METRICS

        return METRICS
    if stage == "render":
        from handpipe.render.stage import MARKER

        return MARKER
    if stage == "hil":
        from handpipe.hil.loop_common import HIL_JSON

        return HIL_JSON
    raise ValueError(f"unknown stage {stage!r}")


def run_stage(stage: str, ctx: Context, previous: Optional[Path]) -> dict[str, Any]:
    """Run ``stage`` into its folder (replaced atomically); a short record of what it did.

    ``previous``: the folder's earlier content, if any (build reuses its meshes).
    """
    out = ctx.stage_dir(stage)
    if stage == "build":
        from handpipe.compile.build import build

        built = build(ctx.exp.hand, out, reuse_meshes_from=previous)
        return {"meshes": "reused" if built.meshes_reused else "made"}
    if stage == "sim":
        from handpipe.simulate.stage import run_simulation

        simulated = run_simulation(ctx.exp, out, progress=ctx.progress, build_dir=ctx.stage_dir("build"))
        return {"passed": simulated.passed, "steps": simulated.metrics["steps"]}
    if stage == "render":
        from handpipe.render.stage import render_run

        rendered = render_run(ctx.stage_dir("sim"), out, jobs=ctx.jobs, render=ctx.exp.config.render)
        return {"frames": rendered.frames}
    if stage == "hil":
        from handpipe.pipeline.hil_stage import replay_run

        return replay_run(ctx.hardware_file(), ctx.stage_dir("sim"), out, mode="clamp" if ctx.clamp else "refuse",
                          move_to_start=ctx.move_to_start)
    raise ValueError(f"unknown stage {stage!r}")
