"""Numeric ranges: values a later stage cannot handle are refused at their line, in the file's units.

Each case edits a copy of a shipped config (kept in a configs/ tree of its own,
so that references stay inside the config root) and runs the CLI in-process.
Numbers are written as YAML floats (``5.0e-324``: YAML 1.1 needs the dot and the
exponent's sign; ``5e-324`` is a string, refused as such).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from handpipe.cli import main

ROOT = Path(__file__).resolve().parent.parent


def _tree(tmp_path: Path) -> Path:
    """tmp/configs/{hands,experiments} with gripper3 and power_grasp; returns tmp/configs."""
    cfg = tmp_path / "configs"
    (cfg / "hands").mkdir(parents=True)
    (cfg / "experiments").mkdir()
    shutil.copy(ROOT / "configs" / "hands" / "gripper3.yaml", cfg / "hands" / "gripper3.yaml")
    shutil.copy(ROOT / "configs" / "experiments" / "power_grasp.yaml", cfg / "experiments" / "power_grasp.yaml")
    return cfg


def _edit(path: Path, old: str, new: str) -> int:
    """Replace the first ``old`` by ``new``; return the 1-based line of the edit."""
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))
    return text[: text.index(old)].count("\n") + 1


def _run(capsys, *argv) -> tuple[int, str]:
    """Exit code and everything printed (stderr then stdout)."""
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.err + out.out


def test_tiny_length_is_refused_at_its_line_in_mm(tmp_path, capsys):
    """The issue's `lengths: [60, 5e-324]`: validate passed and build died in pydantic; now exit 2 at the line."""
    hand = _tree(tmp_path) / "hands" / "gripper3.yaml"
    line = _edit(hand, "lengths: [60, 45]", "lengths: [60, 5.0e-324]")
    for command in ("validate", "build"):
        code, err = _run(capsys, command, hand)
        assert code == 2, err
        assert f"gripper3.yaml:{line}:" in err and "fingers[0].lengths[1]" in err
        assert "5e-324 is outside [0.1, 10000] mm" in err
        assert "Traceback" not in err


def test_range_is_stated_in_the_files_unit(tmp_path, capsys):
    """The same SI bound, in a file written in cm: [0.01, 1000] cm."""
    hand = _tree(tmp_path) / "hands" / "gripper3.yaml"
    _edit(hand, "units: mm", "units: cm")
    line = _edit(hand, "lengths: [60, 45]", "lengths: [6, 1.0e+308]")
    code, err = _run(capsys, "build", hand, "-o", tmp_path / "out")
    assert code == 2, err
    assert f"gripper3.yaml:{line}:" in err
    assert "1e+308 is outside [0.01, 1000] cm" in err
    assert not (tmp_path / "out").exists()


def test_angles_and_density_bounds(tmp_path, capsys):
    hand = _tree(tmp_path) / "hands" / "gripper3.yaml"
    rpy_line = _edit(hand, "rpy: [90, 0, 0]", "rpy: [900, 0, 0]")
    density_line = _edit(hand, "density: 1250", "density: 1.0e+9")
    code, err = _run(capsys, "validate", hand)
    assert code == 2
    assert f"gripper3.yaml:{rpy_line}:" in err and "palm.rpy[0]: 900 is outside [-360, 360] deg" in err
    assert f"gripper3.yaml:{density_line}:" in err and "1e+09 is outside [1, 100000] kg/m^3" in err


def test_largest_sizes_still_validate(tmp_path, capsys):
    """The bounds are inclusive: 10 m phalanges are a valid (if silly) hand."""
    hand = _tree(tmp_path) / "hands" / "gripper3.yaml"
    hand.write_text(hand.read_text().replace("lengths: [60, 45]", "lengths: [10000, 10000]"))
    code, err = _run(capsys, "validate", hand)
    assert code == 0, err


def test_phalanx_too_light_for_the_engines(tmp_path, capsys):
    """0.1 mm phalanges are each within bounds, but MuJoCo would refuse their inertia: exit 2 naming the size to use."""
    hand = _tree(tmp_path) / "hands" / "gripper3.yaml"
    line = _edit(hand, "lengths: [60, 45]", "lengths: [0.1, 0.1]")
    code, err = _run(capsys, "build", hand, "-o", tmp_path / "out")
    assert code == 2, err
    assert f"gripper3.yaml:{line}:" in err
    assert "below the 1e-14 the physics engines accept" in err and "at least 0.626 mm" in err


def test_dt_longer_than_duration_is_refused(tmp_path, capsys):
    """The issue's `dt: 1e6` ran 0 steps and passed every criterion with exit 0."""
    exp = _tree(tmp_path) / "experiments" / "power_grasp.yaml"
    line = _edit(exp, "dt: 0.001", "dt: 1.0e+6")
    code, err = _run(capsys, "simulate", exp, "-o", tmp_path / "sim")
    assert code == 2, err
    assert f"power_grasp.yaml:{line}:" in err and "physics.dt: 1e+06 is outside [1e-06, 1] s" in err
    assert not (tmp_path / "sim").exists()


def test_dt_within_range_but_not_shorter_than_the_duration(tmp_path, capsys):
    exp = _tree(tmp_path) / "experiments" / "power_grasp.yaml"
    line = _edit(exp, "dt: 0.001, duration: 5.0", "dt: 0.5, duration: 0.4")
    code, err = _run(capsys, "validate", exp)
    assert code == 2
    assert f"power_grasp.yaml:{line}:" in err
    assert "time step 0.5 s is not shorter than the duration 0.4 s" in err


def test_step_count_is_bounded(tmp_path, capsys):
    """A run that would take days by accident (3e9 steps) is refused before anything runs."""
    exp = _tree(tmp_path) / "experiments" / "power_grasp.yaml"
    _edit(exp, "dt: 0.001, duration: 5.0", "dt: 1.0e-6, duration: 3000")
    code, err = _run(capsys, "validate", exp)
    assert code == 2
    assert "3e+09 engine steps, more than the 1e+07 a run may take" in err


def test_gravity_is_bounded(tmp_path, capsys):
    """The issue's `gravity: [0, -1e308, 0]` gave a TrajectoryError traceback in simulate."""
    exp = _tree(tmp_path) / "experiments" / "power_grasp.yaml"
    line = _edit(exp, "gravity: [0, 0, -9.81]", "gravity: [0, -1.0e+308, 0]")
    code, err = _run(capsys, "simulate", exp, "-o", tmp_path / "sim")
    assert code == 2, err
    assert f"power_grasp.yaml:{line}:" in err and "|gravity| = 1e+308 m/s^2 is above 1000 m/s^2" in err


@pytest.mark.parametrize(
    "old, new, expected",
    [
        ("mass: 0.12", "mass: 1.0e+6", "scene.objects[0].mass: 1e+06 is outside [1e-06, 1000] kg"),
        ("radius: 25", "radius: 1.0e-9", "scene.objects[0].radius: 1e-09 is outside [0.1, 10000] mm"),
        ("friction: 1.0, pose", "friction: 1.0e+9, pose", "scene.objects[0].friction: 1e+09 is outside [0, 10]"),
        ("rate: 100", "rate: 1.0e+300", "outputs.rate: 1e+300 is outside [0.01, 1e+06] 1/s"),
        # 1 sample/s left one sample in the 1.2 s hold window: the CLI crashed on the undefined slip.
        ("rate: 100", "rate: 1", "outputs.rate: 1 samples/s records every 1 s, fewer than two samples in the hold window [3.8, 5] s"),
        ("{t: 3.5,", "{t: 1.0e+300,", "drive.keyframes[3].t: 1e+300 is outside [0, 3600] s"),
        ("hand_xyz: [0, 0, 186]", "hand_xyz: [0, 0, 1.0e+12]", "drive.keyframes[3].hand_xyz[2]: 1e+12 is outside [-100000, 100000] mm"),
    ],
)
def test_experiment_bounds_at_their_line(tmp_path, capsys, old, new, expected):
    exp = _tree(tmp_path) / "experiments" / "power_grasp.yaml"
    line = _edit(exp, old, new)
    code, err = _run(capsys, "validate", exp)
    assert code == 2, err
    assert f"power_grasp.yaml:{line}:" in err and expected in err, err


def test_sweep_points_are_counted_before_the_grid_expands(tmp_path, capsys):
    """101 x 100 grid values: 10,100 points, refused before any is expanded or validated."""
    cfg = _tree(tmp_path)
    (cfg / "sweeps").mkdir()
    sweep = cfg / "sweeps" / "big.yaml"
    seeds = ", ".join(str(k) for k in range(101))
    frictions = ", ".join(f"{0.01 * k:.2f}" for k in range(1, 101))
    sweep.write_text(f"experiment: ../experiments/power_grasp.yaml\ngrid:\n  experiment.physics.seed: [{seeds}]\n"
                     f"  experiment.scene.objects.can.friction: [{frictions}]\n")
    code, err = _run(capsys, "validate", sweep)
    assert code == 2
    assert "big.yaml:2:1: grid: this sweep has 101 x 100 = 10100 points, more than the 10000 one sweep may run" in err


def test_a_flat_palm_is_refused_at_validate_not_at_build(tmp_path, capsys):
    """gripper3 without its plate turn: its finger bases lie on one line of the unturned plate and palm.length
    is 0, so the palm has no hull. validate passed and build failed (exit 1, inside trimesh); now exit 2 at `palm`."""
    hand = _tree(tmp_path) / "hands" / "gripper3.yaml"
    _edit(hand, "  rpy: [90, 0, 0]\n", "")
    line = (hand.read_text().split("\n").index("palm:")) + 1
    for command in ("validate", "build"):
        code, err = _run(capsys, command, hand)
        assert code == 2, err
        assert f"gripper3.yaml:{line}:" in err and "palm: the palm's outline" in err and "is flat (0 mm^2" in err, err
        assert "Traceback" not in err and "networkx" not in err
    # The same hand with a palm length below the bases has an outline again, and builds.
    _edit(hand, "  length: 0\n", "  length: 30\n")
    code, err = _run(capsys, "build", hand, "-o", tmp_path / "out")
    assert code == 0, err
