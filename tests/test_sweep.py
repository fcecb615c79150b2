"""Sweeps: SWEEP.yaml validation, grid expansion and ids, and the same table from a process pool and a Dask cluster."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from handpipe.errors import ConfigError
from handpipe.sweep import load_sweep, point_id, run_sweep

ROOT = Path(__file__).resolve().parent.parent
POWER = ROOT / "configs" / "experiments" / "power_grasp.yaml"
SWEEPS = sorted((ROOT / "configs" / "sweeps").glob("*.yaml"))

#: Configs written into tmp_path reference the shipped ones by absolute path (see conftest).
pytestmark = pytest.mark.usefixtures("shipped_configs_root")


#: 0.3 s of the power grasp (about 0.2 s of work a point): the fingers just reach the can.
SHORT = """\
experiment: {exp}
grid:
  experiment.physics.duration: [0.3]
  experiment.metrics.hold_window: [[0.2, 0.3]]
"""


def _sweep(tmp_path: Path, body: str, name: str = "s.yaml") -> Path:
    f = tmp_path / name
    f.write_text(SHORT.format(exp=POWER) + body)
    return f


# --- the file and its points ------------------------------------------------------------------


def test_grid_times_points_and_stable_ids(tmp_path):
    a = _sweep(tmp_path, (
        "  experiment.scene.objects.can.friction: [0.5, 1.0]\n"
        "  hand.tendons.left_flexor.stiffness: [1000, 1500, 2000]\n"
        "points:\n"
        "  - {hand.fingers.left.lengths.1: 40}\n"
        "  - {hand.fingers.left.lengths.1: 50, experiment.scene.objects.can.mass: 0.2}\n"
    ), "a.yaml")
    plan = load_sweep(a)
    assert plan.name == "a" and len(plan.points) == 1 * 1 * 2 * 3 * 2
    assert plan.params == ("experiment.physics.duration", "experiment.metrics.hold_window",
                           "experiment.scene.objects.can.friction", "hand.tendons.left_flexor.stiffness",
                           "hand.fingers.left.lengths.1", "experiment.scene.objects.can.mass")
    assert plan.stages == ("build", "simulate")
    first = plan.points[0].params
    assert first["experiment.scene.objects.can.friction"] == 0.5 and first["hand.fingers.left.lengths.1"] == 40
    assert "experiment.scene.objects.can.mass" not in first
    assert len({p.id for p in plan.points}) == len(plan.points)
    assert all(p.id == point_id(p.params) and len(p.id) == 12 for p in plan.points)
    # Reordered grid, reordered values, another name: the same points keep the same ids.
    b = tmp_path / "b.yaml"
    b.write_text(
        f"name: renamed\nexperiment: {POWER}\n"
        "points:\n"
        "  - {experiment.scene.objects.can.mass: 0.2, hand.fingers.left.lengths.1: 50}\n"
        "  - {hand.fingers.left.lengths.1: 40}\n"
        "grid:\n"
        "  hand.tendons.left_flexor.stiffness: [2000, 1000, 1500]\n"
        "  experiment.scene.objects.can.friction: [1.0, 0.5]\n"
        "  experiment.metrics.hold_window: [[0.2, 0.3]]\n"
        "  experiment.physics.duration: [0.3]\n"
    )
    other = load_sweep(b, render=True)
    assert other.name == "renamed" and other.stages == ("build", "simulate", "render")
    assert {p.id: dict(p.params) for p in other.points} == {p.id: dict(p.params) for p in plan.points}
    assert point_id({"x": 1, "y": 2}) == point_id({"y": 2, "x": 1}) != point_id({"x": 1, "y": 3})


def test_default_metrics_follow_the_experiment(tmp_path):
    plan = load_sweep(_sweep(tmp_path, "  experiment.scene.objects.can.friction: [0.5, 1.0]\n"))
    assert plan.metrics[0] == "success.passed"
    assert {"objects.can.lift_m", "objects.can.slip_over_hold_m", "tendons.limit_hit_samples",
            "tracking.actuator_rms_m", "contacts.final_count"} <= set(plan.metrics)


@pytest.mark.parametrize("sweep", SWEEPS, ids=[p.stem for p in SWEEPS])
def test_shipped_sweeps_validate(sweep):
    plan = load_sweep(sweep)
    assert len(plan.points) >= 8 and plan.name == sweep.stem


@pytest.mark.parametrize(
    "body, line, expected",
    [
        # An unknown path: at its key, with the valid keys where it failed.
        ("  experiment.scene.objects.can.frictoin: [0.5]\n", 5,
         "unknown override path 'experiment.scene.objects.can.frictoin': experiment.scene.objects.can has no field "
         "'frictoin' (did you mean 'friction'?); valid keys there: name, shape, size, radius, height, stl, scale, mass, friction"),
        ("points:\n  - {hand.tendons.index_fdp.stiffness: 10}\n", 6,
         "hand.tendons has no item 'index_fdp'; valid there: indices 0-2, or by name: left_flexor, right_flexor, opposed_flexor"),
        # A bad value: at that value, with the model's message.
        ("  hand.tendons.left_flexor.stiffness: [1000, -1, 2000]\n", 5, "must be greater than 0, got -1"),
        ("  experiment.physics.duration2: [1]\n", 5, "did you mean 'duration'?"),
        ("points:\n  - {experiment.physics.seed: 1}\n  - {experiment.physics.seed: 1}\n", 7, "repeats point 1"),
        ("points:\n  - {experiment.physics.duration: 1}\n", 6, "this point sets experiment.physics.duration, which the grid sweeps too"),
        ("metric: [success.passed]\n", 5, "unknown key 'metric' (did you mean 'metrics'?)"),
        ("  physics.duration: [1]\n", 5, "starts with experiment. or hand."),
    ],
)
def test_mistakes_point_at_the_sweep_file(tmp_path, body, line, expected):
    f = _sweep(tmp_path, body)
    with pytest.raises(ConfigError) as e:
        load_sweep(f)
    issue = e.value.issues[0]
    assert issue.file == f and issue.line == line, str(e.value)
    assert expected in issue.message, str(e.value)


def test_a_problem_every_point_has_is_told_once(tmp_path):
    f = tmp_path / "long.yaml"  # 0.3 s leaves the file's hold window [3.8, 5.0] behind
    f.write_text(f"experiment: {POWER}\ngrid:\n  experiment.physics.duration: [0.3]\n"
                 "  experiment.scene.objects.can.friction: [0.3, 0.6, 1.0]\n")
    with pytest.raises(ConfigError) as e:
        load_sweep(f)
    (issue,) = e.value.issues
    assert issue.file == POWER and issue.dotted_path == "metrics.hold_window"
    assert "experiment.physics.duration = 0.3 from long.yaml:3" in issue.message
    assert issue.message.endswith("[and 2 more point(s)]")


def test_a_sweep_needs_something_to_sweep(tmp_path):
    f = tmp_path / "empty.yaml"
    f.write_text(f"experiment: {POWER}\n")
    with pytest.raises(ConfigError, match="a sweep needs 'grid'"):
        load_sweep(f)
    f.write_text("experiment: nowhere.yaml\ngrid: {experiment.physics.seed: [1]}\n")
    with pytest.raises(ConfigError, match="experiment file not found"):
        load_sweep(f)


def test_import_is_light():
    code = ("import sys, handpipe.sweep; heavy = [m for m in ('pybullet', 'pinocchio', 'mujoco', 'trimesh', 'dask', "
            "'distributed', 'pyarrow', 'matplotlib') if m in sys.modules]; print(heavy); sys.exit(bool(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr


# --- running ----------------------------------------------------------------------------------

GRID_8 = (
    "  experiment.scene.objects.can.friction: [0.3, 1.0]\n"
    "  hand.tendons.left_flexor.stiffness: [1000, 2000]\n"
    "points:\n"
    "  - {experiment.scene.objects.can.mass: 0.12}\n"
    "  - {experiment.scene.objects.can.mass: 0.3}\n"
    "metrics: [success.passed, objects.can.lift_m, contacts.final_normal_force_n, tendons.peak_n.left_flexor,\n"
    "          objects.can.grasp_quality.epsilon, contacts.final_links, no.such.metric]\n"
)


@pytest.fixture(scope="module")
def eight(tmp_path_factory):
    """The 8-point sweep and the id of the point made to fail (its run folder is taken by a file)."""
    tmp = tmp_path_factory.mktemp("sweep8")
    f = _sweep(tmp, GRID_8, "eight.yaml")
    bad = sorted(p.id for p in load_sweep(f).points)[3]
    for root in ("pool", "dask"):
        (tmp / root / "eight" / "points").mkdir(parents=True)
        (tmp / root / "eight" / "points" / bad).write_text("not a run folder\n")
    return tmp, f, bad


@pytest.fixture(scope="module")
def pooled(eight):
    tmp, f, _ = eight
    return run_sweep(f, tmp / "pool", jobs=2, progress=False)


def _check_eight(res, bad):
    import pyarrow.parquet as pq

    t = pq.read_table(res.table)
    assert t.num_rows == 8 and t.column("point").to_pylist() == sorted(t.column("point").to_pylist())
    assert t.column_names == ["point", "experiment.physics.duration", "experiment.metrics.hold_window",
                              "experiment.scene.objects.can.friction", "hand.tendons.left_flexor.stiffness",
                              "experiment.scene.objects.can.mass", "success.passed", "objects.can.lift_m",
                              "contacts.final_normal_force_n", "tendons.peak_n.left_flexor",
                              "objects.can.grasp_quality.epsilon", "contacts.final_links", "no.such.metric",
                              "outcome", "error"]
    rows = {r["point"]: r for r in t.to_pylist()}
    failed = rows.pop(bad)
    assert failed["outcome"] == "failed" and failed["objects.can.lift_m"] is None
    assert failed["error"] == f"FileExistsError: [Errno 17] File exists: 'points/{bad}'"
    assert all(r["outcome"] == "criteria_failed" and r["error"] is None for r in rows.values())  # 0.3 s: nothing lifted
    assert all(r["tendons.peak_n.left_flexor"] > 0 and r["no.such.metric"] is None for r in rows.values())
    assert all(set(r["contacts.final_links"]) <= {"left_l1", "left_l2", "right_l1", "right_l2", "opposed_l1", "opposed_l2"}
               for r in rows.values())
    assert res.counts == {"passed": 0, "criteria_failed": 7, "failed": 1} and res.exit_code == 1
    assert res.missing_metrics == ("no.such.metric",)
    rec = json.loads(res.record.read_text())
    assert rec["counts"] == res.counts and len(rec["points"]) == 8
    assert res.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return rows


def test_process_pool_sweep(eight, pooled):
    tmp, _, bad = eight
    rows = _check_eight(pooled, bad)
    # The parameters reach the simulation: a stiffer tendon pulls harder at the same pull-in.
    for r in rows.values():
        if r["hand.tendons.left_flexor.stiffness"] == 1000:
            twin = next(q for q in rows.values() if q["hand.tendons.left_flexor.stiffness"] == 2000 and all(
                q[k] == r[k] for k in ("experiment.scene.objects.can.friction", "experiment.scene.objects.can.mass")))
            assert twin["tendons.peak_n.left_flexor"] > r["tendons.peak_n.left_flexor"]
    assert all(r["stages"] == {"build": "ran", "sim": "ran"} for r in pooled.rows if r["point"] != bad)
    for r in pooled.rows:
        if r["point"] != bad:
            assert (tmp / "pool" / "eight" / r["run_dir"] / "sim" / "metrics.json").is_file()


def test_dask_cluster_gives_the_same_table(eight, pooled):
    """The issue's requirement: >= 8 points on a real LocalCluster with 2 worker processes, byte-identical sweep.parquet."""
    from distributed import LocalCluster

    tmp, f, bad = eight
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        res = run_sweep(f, tmp / "dask", scheduler=cluster.scheduler_address, progress=False)
    _check_eight(res, bad)
    assert res.table.read_bytes() == pooled.table.read_bytes()
    assert res.plot.read_bytes() == pooled.plot.read_bytes()
    assert json.loads(res.record.read_text())["executor"] == {"scheduler": cluster.scheduler_address}


def test_cached_rerun_in_process(eight, pooled, capsys):
    tmp, f, bad = eight
    again = run_sweep(f, tmp / "pool", jobs=1, progress=True)
    assert again.table.read_bytes() == pooled.table.read_bytes()
    assert all(r["stages"] == {"build": "cached", "sim": "cached"} for r in again.rows if r["point"] != bad), [(r["stages"], r["error"]) for r in again.rows]
    assert "8/8" in capsys.readouterr().err  # the progress bar, asked for
    assert "7 fully cached" in again.summary_lines()[0]


def test_unreachable_scheduler_is_a_clear_error(tmp_path, monkeypatch):
    from handpipe.sweep import execute

    monkeypatch.setattr(execute, "CONNECT_TIMEOUT_S", 2.0)  # nothing listens there: no need to wait 20 s
    f = _sweep(tmp_path, "  experiment.physics.seed: [1, 2]\n")
    with pytest.raises(ConfigError, match="cannot connect to the Dask scheduler at 'tcp://127.0.0.1:9'"):
        run_sweep(f, tmp_path / "out", scheduler="tcp://127.0.0.1:9")


def crashing_runner(experiment, run_dir, *, overrides, stages, force, config_root=None):  # type: ignore[no-untyped-def]
    """A pipeline whose worker dies (as a backend's segfault would) on the point with seed 2."""
    from handpipe.pipeline import run_pipeline

    if overrides.get("experiment.physics.seed") == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    return run_pipeline(experiment, run_dir, overrides=overrides, stages=stages, force=force)


def test_a_point_that_kills_its_worker_fails_alone(tmp_path):
    f = _sweep(tmp_path, "  experiment.physics.seed: [1, 2, 3]\nmetrics: [success.passed]\n")
    res = run_sweep(f, tmp_path / "out", jobs=2, runner=crashing_runner, progress=False)
    by_seed = {r["params"]["experiment.physics.seed"]: r for r in res.rows}
    assert by_seed[2]["outcome"] == "failed" and by_seed[2]["error"].startswith("WorkerDied: a worker process died")
    assert by_seed[1]["outcome"] == by_seed[3]["outcome"] == "criteria_failed"


def test_cli_sweep_writes_the_table_and_says_what_ran(tmp_path):
    """``handpipe sweep`` in a subprocess: exit 0, the table read back with pyarrow; a bad path is exit 2, no traceback."""
    import pyarrow.parquet as pq

    handpipe = str(Path(sys.executable).parent / "handpipe")
    sweep = _sweep(tmp_path, "  experiment.scene.objects.can.mass: [0.1, 0.3]\n")
    cmd = [handpipe, "sweep", str(sweep), "-o", str(tmp_path / "out"), "--no-progress"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "2 points" in done.stdout and "2 ran" in done.stdout
    table = pq.read_table(tmp_path / "out" / "s" / "sweep.parquet").to_pydict()
    assert sorted(table["experiment.scene.objects.can.mass"]) == [0.1, 0.3]
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert "2 fully cached" in again.stdout, again.stdout
    bad = _sweep(tmp_path, "  experiment.scene.objects.can.mas: [0.1]\n", "bad.yaml")
    wrong = subprocess.run([handpipe, "sweep", str(bad), "-o", str(tmp_path / "out")], capture_output=True, text=True)
    assert wrong.returncode == 2 and "bad.yaml:5" in wrong.stderr and "Traceback" not in wrong.stderr, wrong.stderr


def test_an_experiment_may_declare_its_own_sweep(tmp_path):
    """``sweep:`` in the experiment: the same points and table as a sweep file; its mistakes at the experiment's lines."""
    import pyarrow.parquet as pq
    import yaml

    from handpipe.pipeline import run_pipeline

    doc = yaml.safe_load(POWER.read_text())
    doc["hand"] = str((POWER.parent / doc["hand"]).resolve())
    doc["physics"]["duration"] = 0.3
    doc["metrics"]["hold_window"] = [0.2, 0.3]
    exp = tmp_path / "exp.yaml"
    exp.write_text(yaml.safe_dump(doc, sort_keys=False))
    base = run_pipeline(exp, tmp_path / "base", stages=("simulate",))
    grid = {"experiment.scene.objects.can.mass": [0.1, 0.3]}
    (tmp_path / "own.yaml").write_text(yaml.safe_dump({**doc, "sweep": {"grid": grid}}, sort_keys=False))
    (tmp_path / "file.yaml").write_text(yaml.safe_dump({"experiment": "exp.yaml", "grid": grid}, sort_keys=False))
    own = run_sweep(tmp_path / "own.yaml", tmp_path / "out", progress=False)
    separate = run_sweep(tmp_path / "file.yaml", tmp_path / "out", progress=False)
    assert own.name == "power_grasp_sweep" and len(own.rows) == 2
    assert pq.read_table(own.table).to_pydict() == pq.read_table(separate.table).to_pydict()
    # The sweep section does not change the simulation: the same run folder stays cached.
    assert run_pipeline(tmp_path / "own.yaml", tmp_path / "base", stages=("simulate",)).stages == {"build": "cached", "sim": "cached"}
    assert base.metrics["success"] == run_pipeline(tmp_path / "own.yaml", tmp_path / "base", stages=("simulate",)).metrics["success"]
    (tmp_path / "typo.yaml").write_text(yaml.safe_dump({**doc, "sweep": {"grid": {"experiment.physics.dtt": [0.001]}}}, sort_keys=False))
    with pytest.raises(ConfigError) as err:
        load_sweep(tmp_path / "typo.yaml")
    issue = err.value.issues[0]
    assert issue.file == tmp_path / "typo.yaml" and issue.path[:2] == ("sweep", "grid") and "did you mean 'dt'" in issue.message
    assert (tmp_path / "typo.yaml").read_text().splitlines()[issue.line - 1].strip().startswith("experiment.physics.dtt")
    with pytest.raises(ConfigError, match="declares no sweep"):
        load_sweep(exp)


def test_points_run_against_the_sweep_files_config_root(tmp_path):
    """The sweep file's root (the parent of its folder) is wider than its experiment's: a point's hand
    that only the sweep's root holds passes validation and runs in the worker too (checked against the same root)."""
    import shutil

    work = tmp_path / "work"
    (work / "configs" / "experiments").mkdir(parents=True)
    (work / "configs" / "hands").mkdir()
    (work / "other_hands").mkdir()
    shutil.copy(POWER, work / "configs" / "experiments" / "exp.yaml")
    shutil.copy(ROOT / "configs" / "hands" / "gripper3.yaml", work / "configs" / "hands" / "gripper3.yaml")
    shutil.copy(ROOT / "configs" / "hands" / "gripper3.yaml", work / "other_hands" / "g.yaml")
    sweep = work / "s.yaml"
    sweep.write_text(SHORT.format(exp="configs/experiments/exp.yaml")
                     + "points:\n  - {experiment.hand: ../../other_hands/g.yaml}\n")
    # Outside the experiment file's own root (work/configs), inside the sweep file's (tmp_path).
    with pytest.raises(ConfigError, match="outside the config root"):
        from handpipe.overrides import load_experiment_with

        load_experiment_with(work / "configs" / "experiments" / "exp.yaml", {"experiment.hand": "../../other_hands/g.yaml"})
    res = run_sweep(sweep, tmp_path / "out", jobs=1, progress=False)
    assert res.exit_code == 0, res.summary_lines()
    manifest = json.loads(next((tmp_path / "out").rglob("manifest.json")).read_text())
    assert manifest["inputs"]["hand_file"] == str((work / "other_hands" / "g.yaml").resolve())
