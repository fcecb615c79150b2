"""What ``handpipe hil HARDWARE TARGET`` replays: run folders, simulate folders and trajectory files; a run of
another hand is refused; ``--clamp`` reports every sample it changed (hil.json and the terminal).

Real parts only: runs made by ``handpipe run`` (the pipeline), python-can's virtual bus with simulated CiA 402
drives answering on it (the CLI hosts them), the bus log read back with python-can.
"""

from __future__ import annotations

import json
from pathlib import Path

import can
import numpy as np
import pytest

from handpipe.cli import main
from handpipe.config.hardware import load_hardware
from handpipe.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
HW = ROOT / "configs" / "hardware"
HANDS = ROOT / "configs" / "hands"
EXPERIMENTS = ROOT / "configs" / "experiments"
GRIPPER_HW = HW / "sim_gripper.yaml"

#: Configs written into tmp folders reference the shipped hands by absolute path (see conftest).
pytestmark = pytest.mark.usefixtures("shipped_configs_root")


#: The shipped experiments, shortened (a hold window inside the shorter run).
SHORT = {
    "power_grasp": {"experiment.physics.duration": 1.0, "experiment.metrics.hold_window": [0.8, 1.0]},
    "friction_hysteresis": {"experiment.physics.duration": 0.5},
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory, shipped_configs_root):
    """Pipeline run folders (``handpipe run --stages simulate``, shortened): the gripper's power grasp (1 s:
    the pull ramps from 0 to 12 mm at 12 mm/s) and the friction finger's hysteresis (another hand, whose
    one actuator is called ``close`` too). -> {experiment name: run folder}."""
    from handpipe.pipeline.run import run_pipeline

    out = tmp_path_factory.mktemp("runs")
    folders = {}
    for name, overrides in SHORT.items():
        run_dir = out / name / "default"
        run_pipeline(EXPERIMENTS / f"{name}.yaml", run_dir, stages=("simulate",), overrides=overrides)
        assert (run_dir / "sim" / "trajectory.parquet").is_file() and (run_dir / "build" / "build.json").is_file()
        folders[name] = run_dir
    return folders


def _gripper(folder: Path, name: str = "hw.yaml", **replace: str) -> Path:
    """The shipped gripper rig (hand path made absolute) with ``old=new`` text replacements."""
    text = GRIPPER_HW.read_text().replace("hand: ../hands/", f"hand: {HANDS}/")
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    path = folder / name
    path.write_text(text)
    return path


def _build_sha(run_dir: Path) -> str:
    return json.loads((run_dir / "build" / "build.json").read_text())["input_sha256"]


# --------------------------------------------------------------------------- what TARGET may be
@pytest.mark.parametrize("kind", ["run", "simulate", "file"])
def test_hil_replays_a_run_folder_a_sim_folder_or_a_trajectory_file(runs, tmp_path, capsys, kind):
    from handpipe.trajectory import read_parquet

    run_dir = runs["power_grasp"]
    target = {"run": run_dir, "simulate": run_dir / "sim", "file": run_dir / "sim" / "trajectory.parquet"}[kind]
    traj_file = run_dir / "sim" / "trajectory.parquet"
    assert main(["hil", str(GRIPPER_HW), str(target), "-o", str(tmp_path / "out")]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert f"replaying {traj_file}" in out and "a run of hand 'gripper3'" in out and "hil completed" in out
    info = json.loads((tmp_path / "out" / "hil.json").read_text())
    assert info["reason"] == "completed" and info["all_disabled"]
    assert info["target"] == {
        "given": str(target), "kind": kind, "trajectory": str(traj_file), "hand": "gripper3",
        "build_sha256": _build_sha(run_dir), "identity_from": str(run_dir / "sim" / "build" / "build.json"),
        "hardware_hand": "gripper3", "hand_checked": True, "build_pinned": None,
    }
    # What went out is the simulation's pull-in, cycle by cycle (the drive rests on the first sample).
    assert info["start"]["cycles_added"] == 0
    sim = read_parquet(traj_file)
    u_ref = np.asarray(read_parquet(tmp_path / "out" / "feedback.parquet").columns["u_ref/close"])
    n = min(len(u_ref), len(sim.time))
    assert n >= 100
    np.testing.assert_allclose(u_ref[:n], np.asarray(sim.columns["u/close"])[:n], atol=1e-9)


def _corrupt_parquet(folder: Path) -> Path:
    (folder / "t.parquet").write_bytes(b"PAR1 not really")
    return folder / "t.parquet"


def _run_without_sim(folder: Path) -> Path:
    (folder / "run" / "build").mkdir(parents=True)
    (folder / "run" / "manifest.json").write_text("{}")
    return folder / "run"


def _text_file(folder: Path) -> Path:
    (folder / "notes.txt").write_text("time,u/close\n0,0\n")
    return folder / "notes.txt"


def _csv_without_time(folder: Path) -> Path:
    (folder / "t.csv").write_text("a,b\n1,2\n")
    return folder / "t.csv"


@pytest.mark.parametrize("make,words", [
    (lambda d: d / "missing", ["no such file or folder", "a run folder of handpipe run", "(.parquet, .csv)"]),
    (lambda d: d, ["holds no trajectory", "looked for", "sim/trajectory.parquet", "a folder of handpipe simulate"]),
    (_run_without_sim, ["holds no trajectory", "without a finished simulation", "looked for", "sim/trajectory.parquet"]),
    (_text_file, ["is a .txt file", "(.parquet, .csv)"]),
    (_corrupt_parquet, ["not a readable Parquet file"]),
    (_csv_without_time, ["no 'time' column"]),
])
def test_an_unusable_target_is_one_error_with_exit_2_naming_what_was_looked_for(tmp_path, capsys, make, words):
    (tmp_path / "in").mkdir()
    target = make(tmp_path / "in")
    assert main(["hil", str(GRIPPER_HW), str(target), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: {target}") and "TARGET" in lines[0], err
    for w in words:
        assert w in err, (w, err)
    assert "<document>" not in err and "<config>" not in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_whole_file_problems_of_the_hardware_config_name_a_field_too(tmp_path, runs, capsys):
    (tmp_path / "empty.yaml").write_text("")
    assert main(["hil", str(tmp_path / "empty.yaml"), str(runs["power_grasp"])]) == 2
    err = capsys.readouterr().err
    assert "HARDWARE" in err and "empty" in err and "<document>" not in err


# --------------------------------------------------------------------------- the hand the drives are for
def test_the_gripper_s_hardware_is_refused_on_a_run_of_another_hand(runs, tmp_path, capsys):
    """The friction finger's actuator is called ``close`` like the gripper's: the hands differ, the run is refused."""
    from handpipe.pipeline.run import run_pipeline

    run_dir = runs["friction_hysteresis"]
    for target in (run_dir / "sim", run_dir / "sim" / "trajectory.parquet", run_dir):
        assert main(["hil", str(GRIPPER_HW), str(target), "-o", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert "a run of hand 'friction_finger'" in err and "is for hand 'gripper3'" in err and "nothing was sent" in err, err
        assert f"{run_dir / 'sim' / 'build' / 'build.json'}: hand:" in err and "<document>" not in err
        assert not (tmp_path / "out").exists()
    # The same refusal as the pipeline's hil stage, before any folder of it is made.
    with pytest.raises(ConfigError, match="a run of hand 'friction_finger'"):
        run_pipeline(EXPERIMENTS / "friction_hysteresis.yaml", run_dir, stages=("simulate", "hil"), hardware=GRIPPER_HW,
                     overrides=SHORT["friction_hysteresis"])
    assert not (run_dir / "hil").exists()


def test_a_trajectory_file_of_another_hand_is_refused_by_its_metadata(tmp_path, capsys):
    from handpipe.trajectory import build_trajectory, write_csv

    t = np.linspace(0, 0.5, 51)
    write_csv(build_trajectory(t, {"u": {"close": 0.001 * t}}, {"hand": "friction_finger"}), tmp_path / "other.csv")
    assert main(["hil", str(GRIPPER_HW), str(tmp_path / "other.csv"), "--dry-run", "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'other.csv'}: metadata.hand:" in err and "'friction_finger'" in err and "'gripper3'" in err
    # A hand-made file naming no hand is replayed, and says it was not checked.
    write_csv(build_trajectory(t, {"u": {"close": 0.001 * t}}, {}), tmp_path / "plain.csv")
    assert main(["hil", str(GRIPPER_HW), str(tmp_path / "plain.csv"), "--dry-run", "-o", str(tmp_path / "out")]) == 0
    assert "names no hand" in capsys.readouterr().out
    assert json.loads((tmp_path / "out" / "hil.json").read_text())["target"]["hand_checked"] is False


def test_hand_name_must_be_the_hand_config_s_name(tmp_path):
    path = _gripper(tmp_path, **{"hand_name: gripper3": "hand_name: paper_hand"})
    with pytest.raises(ConfigError) as e:
        load_hardware(path)
    (issue,) = e.value.issues
    assert issue.dotted_path == "hand_name" and issue.line == 5 and "is hand 'gripper3', not 'paper_hand'" in issue.message
    # Left out, it is the hand config's name.
    text = "\n".join(line for line in path.read_text().splitlines() if not line.startswith("hand_name"))
    (tmp_path / "no_name.yaml").write_text(text + "\n")
    hw = load_hardware(tmp_path / "no_name.yaml")
    assert hw.config.hand_name is None and hw.hand.name == "gripper3"


def test_a_pinned_build_refuses_another_build_of_the_same_hand(runs, tmp_path, capsys):
    run_dir = runs["power_grasp"]
    sha = _build_sha(run_dir)
    pinned = _gripper(tmp_path, "pinned.yaml", **{"hand_name: gripper3": f"hand_name: gripper3\nbuild_sha256: {sha}"})
    assert main(["hil", str(pinned), str(run_dir), "--dry-run", "-o", str(tmp_path / "a")]) == 0, capsys.readouterr().err
    assert "(the pinned build)" in capsys.readouterr().out
    other = _gripper(tmp_path, "other.yaml", **{"hand_name: gripper3": f"hand_name: gripper3\nbuild_sha256: {'ab' * 32}"})
    assert main(["hil", str(other), str(run_dir), "--dry-run", "-o", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert f"{run_dir / 'sim' / 'build' / 'build.json'}: input_sha256:" in err and f"build {sha[:12]}" in err
    assert "pins build_sha256 abababababab" in err and not (tmp_path / "b").exists()
    # A pin cannot be checked against a file that names no build: refused.
    from handpipe.trajectory import build_trajectory, write_csv

    t = np.linspace(0, 0.5, 51)
    write_csv(build_trajectory(t, {"u": {"close": 0.001 * t}}, {"hand": "gripper3"}), tmp_path / "t.csv")
    assert main(["hil", str(pinned), str(tmp_path / "t.csv"), "--dry-run", "-o", str(tmp_path / "c")]) == 2
    assert "names no build" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="build_sha256"):  # not a SHA-256
        load_hardware(_gripper(tmp_path, "bad.yaml", **{"hand_name: gripper3": "hand_name: gripper3\nbuild_sha256: abc"}))


# --------------------------------------------------------------------------- --clamp reports every change
def test_clamp_reports_every_changed_sample_as_an_independent_recomputation_finds_them(runs, tmp_path, capsys):
    """Drives limited to 8 mm and 10 mm/s replay the power grasp's pull (12 mm/s up to 12 mm) with --clamp.

    Recomputed here from the trajectory file, the limits and what was sent (feedback.parquet's commanded
    setpoints, checked against the bus log's RPDOs): which cycles changed, by how much, and the worst.
    """
    from handpipe.trajectory import read_parquet

    run_dir = runs["power_grasp"]
    hw_path = _gripper(tmp_path, **{"max: 0.030 ": "max: 0.008 ", "max_velocity: 0.06 ": "max_velocity: 0.01 "})
    out = tmp_path / "out"
    assert main(["hil", str(hw_path), str(run_dir / "sim"), "--clamp", "-o", str(out)]) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    info = json.loads((out / "hil.json").read_text())
    assert info["reason"] == "completed" and info["start"]["cycles_added"] == 0
    rep = info["clamp"]
    d = load_hardware(hw_path).config.actuators[0]
    rate, tol = 100.0, 1e-5  # loop.rate_hz, loop.limit_tolerance (default)
    dt = 1.0 / rate

    # The trajectory resampled at the loop's rate; targets within the tolerance of a limit sit on it.
    traj = read_parquet(run_dir / "sim" / "trajectory.parquet")
    t, u = np.asarray(traj.time), np.asarray(traj.columns["u/close"])
    n = int(np.ceil((t[-1] - t[0]) * rate - 1e-9)) + 1
    grid = t[0] + np.arange(n) * dt
    original = np.interp(grid, t, u)
    original = np.where((original > d.max) & (original <= d.max + tol), d.max, original)
    # What was sent: the commanded setpoints, which are the bus log's RPDO targets to the count.
    sent = np.asarray(read_parquet(out / "feedback.parquet").columns["u_ref/close"])
    rpdo = [int.from_bytes(m.data[2:6], "little", signed=True) for m in can.BLFReader(str(out / "bus.blf"))
            if m.arbitration_id == 0x200 + d.node_id and len(m.data) == 6]
    counts = np.round(sent / d.units_per_count).astype(int).tolist()
    assert any(rpdo[i:i + len(counts)] == counts for i in range(len(rpdo) - len(counts) + 1))
    assert rep["cycles"] == n and len(sent) == n + rep["cycles_added_after_end"]

    changed = np.flatnonzero(np.abs(sent[:n] - original) > 1e-12)
    r = rep["drives"]["close"]
    assert rep["changed"] == r["changed"] == len(changed) > 0 and r["samples_not_listed"] == 0 and r["unit"] == "m"
    assert [s["index"] for s in r["samples"]] == changed.tolist()
    for s in r["samples"]:
        k = s["index"]
        assert s["time_s"] == pytest.approx(grid[k], abs=1e-9)
        assert s["original"] == pytest.approx(original[k], abs=1e-12) and s["clamped"] == pytest.approx(sent[k], abs=1e-12)
    worst = int(changed[np.argmax(np.abs(sent[changed] - original[changed]))])
    w = r["worst"]
    assert abs(w["change"]) == pytest.approx(abs(sent[worst] - original[worst]), abs=1e-12)
    assert w["original"] == pytest.approx(original[worst], abs=1e-12) and w["clamped"] == pytest.approx(sent[worst], abs=1e-12)
    assert w["time_s"] == pytest.approx(grid[w["index"]], abs=1e-9)
    assert sum(r["by_limit"].values()) == len(changed)
    assert sum(n_ for _, _, n_ in r["intervals"]) == len(changed)

    # From the limits alone: every sample beyond max changed (onto max at most), every step faster than
    # max_velocity changed at one of its ends, and what was sent obeys every limit.
    above = np.flatnonzero(original > d.max)
    assert len(above) > 0 and set(above) <= set(changed) and r["by_limit"]["position"] >= 1
    assert np.all(sent <= d.max + 1e-12)
    fast = np.flatnonzero(np.abs(np.diff(original)) / dt > d.max_velocity * (1 + 1e-9)) + 1
    assert len(fast) > 0 and all(k in set(changed) or k - 1 in set(changed) for k in fast)
    v = np.diff(np.concatenate([[sent[0]], sent])) / dt
    assert np.abs(v).max() <= d.max_velocity * (1 + 1e-9)
    assert np.abs(np.diff(v)).max() / dt <= d.max_acceleration * (1 + 1e-9)

    # The terminal: the count, then the drive's count and worst change in the config's unit (m).
    assert f"clamp: {len(changed)} setpoint(s) of {n} cycles changed" in printed and "every one listed" in printed
    assert (f"close  {len(changed)} changed" in printed
            and f"worst {abs(w['change']):.6g} m at {w['time_s']:.3f} s: {w['original']:.6g} m -> {w['clamped']:.6g} m" in printed), printed
    # The pipeline's hil stage records the same count in the manifest.
    from handpipe.pipeline.hil_stage import replay_run

    assert replay_run(hw_path, run_dir / "sim", tmp_path / "stage", mode="clamp")["clamped_samples"] == len(changed)
    assert json.loads((tmp_path / "stage" / "hil.json").read_text())["clamp"]["changed"] == len(changed)


def test_the_clamp_report_lists_a_bounded_number_and_counts_the_rest():
    from handpipe.hil.safety import ActuatorLimits, clamp_report, clamp_summary_lines, preflight

    t = np.arange(0, 3.0, 0.01)
    x = 0.02 * np.sin(2 * np.pi * t) + 0.02  # above max = 0.03 in two bumps
    pre = preflight(t, {"close": x, "other": np.zeros_like(t)},
                    {"close": ActuatorLimits(0.0, 0.03, 1.0, 100.0), "other": ActuatorLimits(0.0, 0.03, 1.0, 100.0)},
                    100.0, mode="clamp")
    full = clamp_report(pre, {"close": "m", "other": "m"})
    r = clamp_report(pre, {"close": "m", "other": "m"}, max_listed=5)
    total = full["drives"]["close"]["changed"]
    assert total > 10 and r["drives"]["close"]["changed"] == total
    assert len(r["drives"]["close"]["samples"]) == 5 and r["drives"]["close"]["samples_not_listed"] == total - 5
    assert r["drives"]["close"]["samples"] == full["drives"]["close"]["samples"][:5]
    assert len(full["drives"]["close"]["intervals"]) == 3 and r["drives"]["other"]["changed"] == 0  # three bumps in 3 s
    assert r["drives"]["other"]["worst"] is None
    lines = clamp_summary_lines(r)
    assert "the first 5 per drive listed" in lines[0] and len(lines) == 2  # 'other' changed nothing: no line
