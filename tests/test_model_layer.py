"""The model layer stands on its own: no model module imports a stage, tendon kinematics and
statics come from the hand's own tree, and a simulation given a finished build meshes nothing."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from conftest import HANDS_DIR, ROOT
from handpipe.compile.build import build
from handpipe.model.resolve import load_hand

MODEL = ROOT / "handpipe" / "model"


def imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_no_model_module_imports_a_stage_or_the_build():
    stages = ("handpipe.compile.build", "handpipe.simulate", "handpipe.render", "handpipe.hil", "handpipe.pipeline", "handpipe.sweep")
    for path in sorted(MODEL.glob("*.py")):
        bad = [m for m in imports(path) if m.startswith(stages)]
        assert not bad, f"{path.name} imports {bad}"


def test_simulation_from_a_finished_build_meshes_nothing(tmp_path, monkeypatch):
    """The engine's Pinocchio model comes from the build's URDF (the artifact PyBullet loads)."""
    import handpipe.model.geometry as geometry
    from handpipe.simulate.experiment import load_experiment
    from handpipe.simulate.stage import run_simulation

    exp = load_experiment(ROOT / "configs" / "experiments" / "power_grasp.yaml")
    done = build(exp.hand, tmp_path / "build")

    def no_meshing(*args, **kwargs):
        raise AssertionError("a phalanx or palm mesh was made during the simulation")

    monkeypatch.setattr(geometry, "link_mesh", no_meshing)
    monkeypatch.setattr(geometry, "palm_mesh", no_meshing)
    art = run_simulation(exp, tmp_path / "run", build_dir=done.out_dir)
    assert art.passed


@pytest.mark.parametrize("hand", ["human_hand", "aero_hand"])
def test_hand_kinematics_is_its_tree(hand):
    """hand.kinematics() (Pinocchio on the tree's URDF text) and hand.fk (the tree in numpy for an
    imported hand, DH for a template hand) give the same frames."""
    spec = load_hand(HANDS_DIR / f"{hand}.yaml")
    pin = spec.kinematics()
    lim = spec.joint_limits
    for q in np.random.default_rng(0).uniform(lim[:, 0], lim[:, 1], size=(10, spec.n_joints)):
        a, b = pin.fk(q), spec.fk(q)
        for name in spec.frame_names:
            np.testing.assert_allclose(a[name], b[name], atol=1e-12)
    assert spec.kinematics() is pin  # made once per hand
