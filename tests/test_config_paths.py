"""File references: confined to the config root, regular files only, checked at validate, contents never quoted.

Every case writes a small config tree into tmp_path (tmp/configs/{hands,experiments,...})
and runs the CLI in-process; the root of a file in configs/<kind>/ is configs/.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from test_config_ranges import _edit, _run

ROOT = Path(__file__).resolve().parent.parent
BONE_STL = ROOT / "handpipe" / "data" / "styles" / "bone.stl"
OUTSIDE = "outside the config root"


@pytest.fixture(autouse=True)
def _no_extra_root(monkeypatch):
    """No root from the environment; set (not deleted) so that teardown undoes what --config-root adds."""
    monkeypatch.setenv("HANDPIPE_CONFIG_ROOT", "")


def _tree(tmp_path: Path) -> Path:
    cfg = tmp_path / "configs"
    for sub in ("hands", "experiments", "sweeps", "hardware"):
        (cfg / sub).mkdir(parents=True)
    shutil.copy(ROOT / "configs" / "hands" / "gripper3.yaml", cfg / "hands" / "gripper3.yaml")
    shutil.copy(ROOT / "configs" / "experiments" / "power_grasp.yaml", cfg / "experiments" / "power_grasp.yaml")
    return cfg


def test_shipped_layout_references_stay_valid(tmp_path, capsys):
    """configs/experiments/x.yaml -> ../hands/y.yaml is inside the root: the default layout needs no option."""
    exp = _tree(tmp_path) / "experiments" / "power_grasp.yaml"
    code, text = _run(capsys, "validate", exp)
    assert code == 0, text


def test_hand_outside_the_root_is_refused_without_reading_it(tmp_path, capsys):
    exp = _tree(tmp_path) / "experiments" / "power_grasp.yaml"
    line = _edit(exp, "hand: ../hands/gripper3.yaml", "hand: ../../../../../../../../etc/passwd")
    code, text = _run(capsys, "validate", exp)
    assert code == 2
    assert f"power_grasp.yaml:{line}:7: hand: ../../../../../../../../etc/passwd resolves to /etc/passwd, {OUTSIDE} {tmp_path / 'configs'}" in text
    assert "--config-root / HANDPIPE_CONFIG_ROOT" in text
    assert "root:" not in text  # /etc/passwd's first field: the file was not read


def test_drive_file_in_proc_is_refused_whatever_the_root(tmp_path, capsys, monkeypatch):
    """The issue's `drive: {mode: file, file: /proc/self/environ}` quoted the process environment."""
    monkeypatch.setenv("HANDPIPE_TEST_SECRET", "s3cr3t-value")
    exp = _tree(tmp_path) / "experiments" / "power_grasp.yaml"
    text = exp.read_text()
    start = text.index("\ndrive:") + 1
    end = text.index("outputs:")
    exp.write_text(text[:start] + "drive: {mode: file, file: /proc/self/environ}\n" + text[end:])
    line = exp.read_text()[:start].count("\n") + 1
    code, text = _run(capsys, "--config-root", "/", "validate", exp)
    assert code == 2
    assert f"power_grasp.yaml:{line}:" in text and "drive.file: /proc/self/environ resolves to /proc/" in text
    assert "a special file under /proc; a trajectory file must be a regular file" in text
    assert "s3cr3t-value" not in text


def test_style_stl_outside_then_allowed_then_checked_as_an_stl(tmp_path, capsys):
    """The issue's style `stl: /etc/passwd`: outside the root; allowed by --config-root, it must still mesh."""
    hand = _tree(tmp_path) / "hands" / "gripper3.yaml"
    hand.write_text(hand.read_text() + "styles:\n  printed: {stl: /etc/passwd}\n")
    line = len(hand.read_text().splitlines())
    code, text = _run(capsys, "validate", hand)
    assert code == 2 and f"gripper3.yaml:{line}:" in text and f"styles.printed.stl: /etc/passwd resolves to /etc/passwd, {OUTSIDE}" in text
    code, text = _run(capsys, "--config-root", "/etc", "validate", hand)
    assert code == 2 and "styles.printed.stl: /etc/passwd is not a usable STL mesh: it has no triangles" in text
    assert "root:" not in text


def test_style_stl_that_meshes_is_accepted_and_a_folder_is_not(tmp_path, capsys):
    cfg = _tree(tmp_path)
    shutil.copy(BONE_STL, cfg / "hands" / "bone.stl")
    (cfg / "hands" / "meshes").mkdir()
    hand = cfg / "hands" / "gripper3.yaml"
    base = hand.read_text()
    hand.write_text(base + "styles:\n  printed: {stl: bone.stl}\n")
    code, text = _run(capsys, "validate", hand)
    assert code == 0, text
    hand.write_text(base + "styles:\n  printed: {stl: meshes}\n")
    code, text = _run(capsys, "validate", hand)
    assert code == 2 and f"meshes resolves to {cfg / 'hands' / 'meshes'}, which is a folder, not a regular file (STL file expected)" in text


def test_object_stl_fifo_is_refused_without_blocking(tmp_path, capsys):
    """A FIFO inside the root: opening it would block; it is refused by its kind."""
    cfg = _tree(tmp_path)
    os.mkfifo(cfg / "experiments" / "pipe.stl")
    exp = cfg / "experiments" / "power_grasp.yaml"
    line = _edit(exp, "  objects:\n", "  objects:\n    - {name: thing, shape: mesh, stl: pipe.stl, scale: 0.001}\n") + 1
    code, text = _run(capsys, "validate", exp)
    assert code == 2
    assert f"power_grasp.yaml:{line}:" in text and "pipe.stl resolves to" in text and "which is a FIFO, not a regular file" in text


def test_symlink_out_of_the_root_is_refused_by_its_target(tmp_path, capsys):
    cfg = _tree(tmp_path / "project")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(cfg / "hands" / "gripper3.yaml", elsewhere / "gripper3.yaml")
    (cfg / "hands" / "link.yaml").symlink_to(elsewhere / "gripper3.yaml")
    exp = cfg / "experiments" / "power_grasp.yaml"
    _edit(exp, "hand: ../hands/gripper3.yaml", "hand: ../hands/link.yaml")
    code, text = _run(capsys, "validate", exp)
    assert code == 2 and f"hand: ../hands/link.yaml resolves to {elsewhere / 'gripper3.yaml'}, {OUTSIDE}" in text


def test_config_root_option_and_variable_widen_the_root(tmp_path, capsys, monkeypatch):
    """A hand kept in a shared folder outside the tree: refused, then allowed by --config-root or HANDPIPE_CONFIG_ROOT."""
    cfg = _tree(tmp_path / "project")
    shared = tmp_path / "shared"
    shared.mkdir()
    shutil.copy(cfg / "hands" / "gripper3.yaml", shared / "gripper3.yaml")
    exp = cfg / "experiments" / "power_grasp.yaml"
    _edit(exp, "hand: ../hands/gripper3.yaml", f"hand: {shared / 'gripper3.yaml'}")
    assert _run(capsys, "validate", exp)[0] == 2
    code, text = _run(capsys, "--config-root", shared, "validate", exp)
    assert code == 0, text
    monkeypatch.setenv("HANDPIPE_CONFIG_ROOT", str(shared))
    code, text = _run(capsys, "validate", exp)
    assert code == 0, text


def test_hil_hardware_and_sweep_experiment_references(tmp_path, capsys):
    cfg = _tree(tmp_path)
    exp = cfg / "experiments" / "power_grasp.yaml"
    line = _edit(exp, "outputs:", "hil: {hardware: /etc/hostname}\noutputs:")
    code, text = _run(capsys, "validate", exp)
    assert code == 2 and f"power_grasp.yaml:{line}:" in text and f"hil.hardware: /etc/hostname resolves to /etc/hostname, {OUTSIDE}" in text
    sweep = cfg / "sweeps" / "s.yaml"
    sweep.write_text("experiment: /etc/hostname\ngrid: {experiment.physics.seed: [1, 2]}\n")
    code, text = _run(capsys, "validate", sweep)
    assert code == 2 and "s.yaml:1:13: experiment: /etc/hostname resolves to /etc/hostname" in text and OUTSIDE in text


def test_hardware_hand_and_dbc_file_references(tmp_path, capsys):
    cfg = _tree(tmp_path)
    hw = cfg / "hardware" / "rig.yaml"
    shutil.copy(ROOT / "configs" / "hardware" / "sim_gripper.yaml", hw)
    assert _run(capsys, "validate", hw)[0] == 0
    line = _edit(hw, "hand: ../hands/gripper3.yaml", "hand: /etc/passwd")
    code, text = _run(capsys, "validate", hw)
    assert code == 2 and f"rig.yaml:{line}:7: hand: /etc/passwd resolves to /etc/passwd, {OUTSIDE}" in text
    _edit(hw, "hand: /etc/passwd", "hand: ../hands/gripper3.yaml\ndbc_file: ../../../../../../../etc/passwd")
    code, text = _run(capsys, "validate", hw)
    assert code == 2 and "dbc_file: ../../../../../../../etc/passwd resolves to /etc/passwd" in text and OUTSIDE in text


def test_drive_file_must_be_a_trajectory_that_reads(tmp_path, capsys):
    cfg = _tree(tmp_path)
    (cfg / "experiments" / "notes.txt").write_text("time,u/close\n0,0\n")
    (cfg / "experiments" / "broken.csv").write_text("time,u/close\n0,zero\n")
    exp = cfg / "experiments" / "power_grasp.yaml"
    text = exp.read_text()
    start, end = text.index("\ndrive:") + 1, text.index("outputs:")
    line = text[:start].count("\n") + 1
    exp.write_text(text[:start] + "drive: {mode: file, file: notes.txt}\n" + text[end:])
    code, out = _run(capsys, "validate", exp)
    assert code == 2 and f"power_grasp.yaml:{line}:" in out and "notes.txt is not a trajectory file: expected a .csv or .parquet file" in out
    exp.write_text(text[:start] + "drive: {mode: file, file: broken.csv}\n" + text[end:])
    code, out = _run(capsys, "validate", exp)
    assert code == 2 and f"power_grasp.yaml:{line}:" in out and "broken.csv does not read as a trajectory" in out
