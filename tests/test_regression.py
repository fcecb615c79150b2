"""Regression checks (handpipe.regression): baselines of real runs, checks of real reruns and changes.

The experiment is the shipped tendon sweep, cut to 1 s (the flexors pull 20 mm
in 0.8 s), with a box resting on a table so that the object/ columns are
sampled too. The change is a tendon stiffness of the gripper (left_flexor,
2000 -> 1500 N/m), in a copy of the shipped hand.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from conftest import HANDS_DIR, ROOT
from handpipe.errors import ConfigError
from handpipe.regression import (
    EXCLUDED,
    check_run,
    exit_code,
    flatten_metrics,
    format_table,
    matches,
    write_baseline,
)
from handpipe.regression.baseline import baseline_text
from handpipe.simulate.experiment import load_experiment
from handpipe.simulate.stage import run_simulation
from handpipe.trajectory import read_parquet

#: Configs written into tmp folders reference the shipped ones by absolute path (see conftest).
pytestmark = pytest.mark.usefixtures("shipped_configs_root")

#: The loose tolerances of the 'loose' run's regression section.
LOOSE = {
    "metrics": {"tendons.*.left_flexor": {"rel": 0.05}, "fingertips_at_keyframes_m.*": {"abs": 0.005}},
    # 1 uN absolute: at t = 0 the left flexor, just taut, carries k times a rounding-level
    # stretch (6e-35 N), which scales with the stiffness changed here.
    "trajectory": {"q": {"abs": 0.05}, "tension": {"abs": 1e-6, "rel": 0.05}},
}


def _experiment(tmp: Path, name: str, hand: Path, regression: dict | None = None) -> Path:
    doc = yaml.safe_load((ROOT / "configs" / "experiments" / "tendon_sweep.yaml").read_text())
    doc["hand"] = str(hand)
    doc["physics"]["duration"] = 1.0
    doc["drive"]["keyframes"] = [{"t": 0.0, "pull": {"close": 0}}, {"t": 0.8, "pull": {"close": 20}}]
    doc["scene"]["table"] = {"height": 0}
    doc["scene"]["objects"] = [{"name": "block", "shape": "box", "size": [20, 20, 20], "pose": {"xyz": [200, 0, 10]}}]
    if regression is not None:
        doc["regression"] = regression
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _soft_hand(tmp: Path) -> Path:
    """gripper3 with the left flexor's stiffness 2000 -> 1500 N/m."""
    text = (HANDS_DIR / "gripper3.yaml").read_text()
    changed = text.replace("stiffness: 2000        #", "stiffness: 1500        #", 1)
    assert changed != text
    path = tmp / "gripper3_soft.yaml"
    path.write_text(changed)
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """name -> simulate folder: base, rerun (same config), soft (stiffness change), loose (soft + loose tolerances)."""
    tmp = tmp_path_factory.mktemp("regression")
    shipped, soft = HANDS_DIR / "gripper3.yaml", _soft_hand(tmp)
    configs = {
        "base": _experiment(tmp, "base", shipped),
        "rerun": _experiment(tmp, "rerun", shipped),
        "soft": _experiment(tmp, "soft", soft),
        "loose": _experiment(tmp, "loose", soft, LOOSE),
    }
    return {k: run_simulation(load_experiment(p), tmp / k).out_dir for k, p in configs.items()}


@pytest.fixture(scope="module")
def baseline(runs, tmp_path_factory):
    """The baseline of the base run, with trajectory samples."""
    return write_baseline(runs["base"], tmp_path_factory.mktemp("baseline") / "tendon_sweep.json")


def _metrics(run: Path) -> dict:
    return json.loads((run / "metrics.json").read_text())


def _row(report, name):
    (row,) = [r for r in report.rows if r.name == name]
    return row


def _edit(path: Path, change) -> Path:
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc, indent=2))
    return path


# -------------------------------------------------------------------- baselines


def test_baseline_holds_the_metrics_and_keyframe_samples(runs, baseline):
    doc = json.loads(baseline.read_text())
    metrics = _metrics(runs["base"])
    assert doc["experiment"] == "tendon_sweep" and doc["hand"] == "gripper3" and doc["format"] == 1
    assert doc["metrics"]["tendons.peak_n.left_flexor"] == metrics["tendons"]["peak_n"]["left_flexor"]
    assert doc["metrics"]["objects.block.final_xyz_m[2]"] == metrics["objects"]["block"]["final_xyz_m"][2]
    assert doc["metrics"]["success.passed"] is True
    # The machine's speed is not the hand's: never in a baseline.
    assert not any(k.split(".")[0] in EXCLUDED or k.startswith("contacts.points") for k in doc["metrics"])
    assert metrics["wall_s"] > 0 and "wall_s" not in doc["metrics"]
    # Keyframe samples, linearly interpolated from the trajectory (0.8 s is a sample time).
    traj = read_parquet(runs["base"] / "trajectory.parquet")
    samples = doc["trajectory"]
    assert samples["times_s"] == [0.0, 0.8]
    assert {c.split("/")[0] for c in samples["columns"]} == {"q", "u", "tension", "object"}
    assert samples["columns"]["q/left_j2"] == [traj.at(0.0)["q/left_j2"], traj.at(0.8)["q/left_j2"]]
    assert samples["columns"]["object/block/z"][1] == traj.at(0.8)["object/block/z"]
    assert samples["columns"]["q/left_j2"][1] > 0.5  # the fingers did curl
    # Deterministic, sorted text: the same run gives the same bytes.
    assert baseline.read_text() == json.dumps(doc, indent=2, sort_keys=True) + "\n"


def test_check_of_the_same_run_passes_with_every_row_ok(runs, baseline):
    report = check_run(runs["base"], baseline)
    assert report.passed and exit_code(report) == 0
    assert {r.status for r in report.rows} == {"ok"}
    doc = json.loads(baseline.read_text())
    n_traj = len(doc["trajectory"]["columns"]) * 2
    assert len(report.rows) == len(doc["metrics"]) + n_traj
    assert format_table(report).splitlines()[0] == "nothing moved: every value equals the baseline's"
    assert f"passed: 0 regression, 0 missing, 0 moved, 0 new, {len(report.rows)} ok" in format_table(report)


def test_rerun_passes_and_gives_the_same_baseline(runs, baseline, tmp_path):
    report = check_run(runs["rerun"], baseline)
    assert report.passed and {r.status for r in report.rows} == {"ok"}
    again = write_baseline(runs["rerun"], tmp_path / "again.json")
    assert again.read_bytes() == baseline.read_bytes()
    # The run took its own wall time: that is what EXCLUDED keeps out.
    assert _metrics(runs["rerun"])["wall_s"] != _metrics(runs["base"])["wall_s"]


def test_a_run_folder_with_sim_inside_is_accepted(runs, baseline, tmp_path):
    run_dir = tmp_path / "outputs" / "tendon_sweep" / "20260101-000000"
    shutil.copytree(runs["base"], run_dir / "sim")
    (run_dir / "manifest.json").write_text("{}\n")
    assert check_run(run_dir, baseline).passed
    assert baseline_text(run_dir) == baseline.read_text()


# ------------------------------------------------------------------ regressions


def test_stiffness_change_fails_and_names_the_metric(runs, baseline):
    report = check_run(runs["soft"], baseline)
    assert not report.passed and exit_code(report) == 3
    failed = {r.name for r in report.failures}
    assert {"tendons.peak_n.left_flexor", "tendons.mean_n.left_flexor"} <= failed
    base, soft = _metrics(runs["base"]), _metrics(runs["soft"])
    row = _row(report, "tendons.peak_n.left_flexor")
    b, s = base["tendons"]["peak_n"]["left_flexor"], soft["tendons"]["peak_n"]["left_flexor"]
    assert (row.baseline, row.run, row.diff) == (b, s, s - b)
    assert row.diff < -0.05  # a softer series spring: less tension for the same pull (N)
    assert row.tolerance == pytest.approx(1e-9 + 1e-6 * b) and row.rule == "config default"
    # Only the left finger changed; the others' rows stay equal.
    assert _row(report, "tendons.peak_n.right_flexor").status == "ok"
    table = format_table(report)
    lines = table.splitlines()
    assert lines[0].split() == ["STATUS", "NAME", "BASELINE", "RUN", "DIFF", "TOLERANCE"]
    assert len(lines) == 1 + sum(r.status != "ok" for r in report.rows) + 1  # header, what moved, summary
    peak = next(l for l in lines if "tendons.peak_n.left_flexor" in l)
    assert peak.split()[0] == "regression" and f"{s - b:+.3g}" in peak
    assert "FAILED" in lines[-1]
    assert len(format_table(report, only_moved=False).splitlines()) == len(report.rows) + 2


def test_loose_config_tolerance_passes_the_same_change(runs, baseline):
    report = check_run(runs["loose"], baseline)
    assert report.passed, format_table(report)
    row = _row(report, "tendons.peak_n.left_flexor")
    assert row.status == "moved" and row.rule == "config metrics['tendons.*.left_flexor']"
    assert row.tolerance == pytest.approx(0.05 * row.baseline)
    assert row.diff == _row(check_run(runs["soft"], baseline), "tendons.peak_n.left_flexor").diff  # same physics
    q = _row(report, "q/left_j2 @ 0.8 s")
    assert q.status == "moved" and q.tolerance == 0.05 and q.rule == "config trajectory['q']"
    assert "moved" in format_table(report) and "passed" in format_table(report).splitlines()[-1]


def test_baseline_tolerances_take_precedence_over_the_config(runs, baseline, tmp_path):
    tight = _edit(shutil.copy(baseline, tmp_path / "tight.json"),
                  lambda d: d["tolerances"].update(metrics={"tendons.peak_n.left_flexor": {"rel": 0.001}}))
    report = check_run(runs["loose"], tight)
    assert [r.name for r in report.failures] == ["tendons.peak_n.left_flexor"]
    row = report.failures[0]
    assert row.rule == "baseline metrics['tendons.peak_n.left_flexor']" and row.tolerance == pytest.approx(0.001 * row.baseline)
    # The config's pattern still covers the mean, which the baseline does not name.
    assert _row(report, "tendons.mean_n.left_flexor").rule == "config metrics['tendons.*.left_flexor']"


def test_trajectory_samples_catch_a_change_the_metrics_miss(runs, baseline, tmp_path):
    # Ignore every metric: what fails must be the samples at the keyframes.
    blind = _edit(shutil.copy(baseline, tmp_path / "blind.json"), lambda d: d["tolerances"].update(ignore=["*"]))
    report = check_run(runs["soft"], blind)
    assert not report.passed and len(report.ignored) == len(json.loads(baseline.read_text())["metrics"])
    failed = {r.name for r in report.failures}
    assert {"q/left_j1 @ 0.8 s", "q/left_j2 @ 0.8 s", "tension/left_flexor @ 0.8 s"} <= failed
    assert "q/right_j2 @ 0.8 s" not in failed and "q/left_j2 @ 0 s" not in failed  # same start
    a = read_parquet(runs["base"] / "trajectory.parquet").at(0.8)["q/left_j2"]
    b = read_parquet(runs["soft"] / "trajectory.parquet").at(0.8)["q/left_j2"]
    assert _row(report, "q/left_j2 @ 0.8 s").diff == b - a and b < a  # a softer tendon curls the finger less
    # Without the samples the same check sees nothing.
    flat = write_baseline(runs["base"], tmp_path / "flat.json", trajectory=False)
    assert "trajectory" not in json.loads(flat.read_text())
    _edit(flat, lambda d: d["tolerances"].update(ignore=["*"]))
    assert check_run(runs["soft"], flat).passed


def test_missing_metric_fails_and_new_metric_is_reported(runs, baseline, tmp_path):
    run = Path(shutil.copytree(runs["base"], tmp_path / "run"))
    metrics = _metrics(run)
    peak = metrics["tendons"]["peak_n"].pop("left_flexor")
    metrics["tendons"]["p95_n"] = {"left_flexor": 3.9}  # a metric a newer handpipe might add
    (run / "metrics.json").write_text(json.dumps(metrics))
    report = check_run(run, baseline)
    assert not report.passed
    assert [(r.name, r.status) for r in report.failures] == [("tendons.peak_n.left_flexor", "missing")]
    missing = report.failures[0]
    assert (missing.baseline, missing.run) == (peak, None)
    new = _row(report, "tendons.p95_n.left_flexor")
    assert (new.status, new.baseline, new.run, new.failed) == ("new", None, 3.9, False)
    table = format_table(report)
    assert table.index("tendons.peak_n.left_flexor") < table.index("tendons.p95_n.left_flexor")  # worst first
    # A new metric alone does not fail the check.
    metrics["tendons"]["peak_n"]["left_flexor"] = peak
    (run / "metrics.json").write_text(json.dumps(metrics))
    assert check_run(run, baseline).passed


def test_true_false_must_match_whatever_the_tolerance(runs, baseline, tmp_path):
    flipped = _edit(shutil.copy(baseline, tmp_path / "flipped.json"), lambda d: (
        d["metrics"].update({"success.passed": False}), d["tolerances"].update(default={"abs": 100.0})))
    report = check_run(runs["soft"], flipped)
    assert [r.name for r in report.failures] == ["success.passed"]
    row = report.failures[0]
    assert (row.baseline, row.run, row.diff, row.tolerance) == (False, True, None, None)
    assert _row(report, "tendons.peak_n.left_flexor").status == "moved"  # within the baseline's abs 100


def test_rebaseline_keeps_hand_written_tolerances(runs, baseline, tmp_path):
    out = _edit(shutil.copy(baseline, tmp_path / "b.json"), lambda d: d["tolerances"].update(ignore=["steps"]))
    write_baseline(runs["soft"], out)
    doc = json.loads(out.read_text())
    assert doc["tolerances"] == {"ignore": ["steps"]}
    assert doc["metrics"]["tendons.peak_n.left_flexor"] == _metrics(runs["soft"])["tendons"]["peak_n"]["left_flexor"]
    assert check_run(runs["soft"], out).passed


def test_patterns_are_globs_with_literal_brackets():
    assert matches("objects.*.lift_m", "objects.can.lift_m")
    assert matches("objects.*", "objects.can.final_xyz_m[2]")
    assert matches("objects.can.final_xyz_m[2]", "objects.can.final_xyz_m[2]")
    assert not matches("objects.can.final_xyz_m[2]", "objects.can.final_xyz_m2")
    assert matches("tendons.peak_n.?ight_flexor", "tendons.peak_n.right_flexor")
    assert not matches("objects.*.lift_m", "objects.can.lift_m_max")
    assert flatten_metrics({"a": {"b": [1.0, True]}, "wall_s": 3.0, "note": "x", "n": None}) == {
        "a.b[0]": 1.0, "a.b[1]": True, "n": None}


# ------------------------------------------------------------------- bad input


def _message(exc: pytest.ExceptionInfo) -> str:
    return str(exc.value)


def test_bad_run_folders(baseline, tmp_path):
    with pytest.raises(ConfigError) as e:
        check_run(tmp_path / "nope", baseline)
    assert f"{tmp_path / 'nope'}: <document>: no such folder" in _message(e)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError) as e:
        check_run(tmp_path / "empty", baseline)
    assert "is not a finished run: expected metrics.json" in _message(e) and "sim/metrics.json" in _message(e)
    with pytest.raises(ConfigError) as e:
        write_baseline(tmp_path / "empty", tmp_path / "b.json")
    assert str(tmp_path / "empty") in _message(e) and not (tmp_path / "b.json").exists()


def test_corrupt_baselines_name_the_file(runs, baseline, tmp_path):
    cut = tmp_path / "cut.json"
    cut.write_text(baseline.read_text()[:200])
    with pytest.raises(ConfigError) as e:
        check_run(runs["base"], cut)
    (issue,) = e.value.issues
    assert issue.file == cut and issue.line is not None and "is not valid JSON" in issue.message
    assert "expected a handpipe baseline" in issue.message

    other = tmp_path / "other.json"
    other.write_text('{"hello": 1}\n')
    with pytest.raises(ConfigError, match="expected a JSON object with 'experiment' and 'metrics'"):
        check_run(runs["base"], other)

    negative = _edit(shutil.copy(baseline, tmp_path / "negative.json"),
                     lambda d: d["tolerances"].update(metrics={"steps": {"abs": -1}}))
    with pytest.raises(ConfigError) as e:
        check_run(runs["base"], negative)
    (issue,) = e.value.issues
    assert issue.file == negative and issue.dotted_path == "tolerances.metrics.steps.abs" and issue.line is not None
    assert "greater than or equal to 0" in issue.message

    with pytest.raises(ConfigError, match="no such file"):
        check_run(runs["base"], tmp_path / "absent.json")

    # Refused, not overwritten: 'handpipe baseline -o' pointed at a file that is not a baseline.
    with pytest.raises(ConfigError, match="expected a JSON object"):
        write_baseline(runs["base"], other)
    assert other.read_text() == '{"hello": 1}\n'


def test_baseline_of_another_experiment_is_refused(runs, baseline, tmp_path):
    renamed = _edit(shutil.copy(baseline, tmp_path / "pinch.json"), lambda d: d.update(experiment="pinch"))
    with pytest.raises(ConfigError) as e:
        check_run(runs["base"], renamed)
    assert "is the baseline of experiment 'pinch', but the run in" in _message(e)
    assert "is of experiment 'tendon_sweep'" in _message(e) and str(renamed) in _message(e)
    with pytest.raises(ConfigError, match="refusing to overwrite it"):
        write_baseline(runs["base"], renamed)


@pytest.mark.parametrize(
    "section, path, words",
    [
        ({"defualt": {"abs": 1}}, "regression.defualt", "did you mean 'default'"),
        ({"trajectory": {"qd": {"abs": 1}}}, "regression.trajectory.qd", "'q', 'u', 'tension' or 'object'"),
        ({"metrics": {"steps": {"rel": -0.1}}}, "regression.metrics.steps.rel", "greater than or equal to 0"),
        ({"ignore": [" steps"]}, "regression.ignore", "surrounding spaces"),
    ],
)
def test_bad_regression_section(tmp_path, section, path, words):
    exp = _experiment(tmp_path, "bad", HANDS_DIR / "gripper3.yaml", section)
    with pytest.raises(ConfigError) as e:
        load_experiment(exp)
    (issue,) = e.value.issues
    assert issue.file == exp and issue.line is not None and issue.dotted_path.startswith(path), str(issue)
    assert words in issue.message, str(issue)


def test_cli_baseline_and_check_exit_codes(runs, tmp_path, capsys):
    """``handpipe baseline`` into a folder, ``handpipe check`` against it: 0 on the rerun, 3 naming the metric on the soft hand."""
    from handpipe.cli import main

    assert main(["baseline", str(runs["base"]), "-o", str(tmp_path / "baselines")]) == 0
    written = json.loads((tmp_path / "baselines" / f"{_metrics(runs['base'])['experiment']}.json").read_text())
    assert written["metrics"]["tendons.peak_n.left_flexor"] == _metrics(runs["base"])["tendons"]["peak_n"]["left_flexor"]
    capsys.readouterr()
    assert main(["check", str(runs["rerun"]), "--against", str(tmp_path / "baselines")]) == 0
    assert "passed" in capsys.readouterr().out
    assert main(["check", str(runs["soft"]), "--against", str(tmp_path / "baselines")]) == 3
    out = capsys.readouterr().out
    assert "tendons.peak_n.left_flexor" in out and "FAILED" in out
    assert main(["check", str(tmp_path / "nowhere"), "--against", str(tmp_path / "baselines")]) == 2
