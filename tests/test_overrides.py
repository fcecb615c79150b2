"""Dotted-path overrides: every kind of path, unknown paths and bad values at the override's line, real effects."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from handpipe.config.load import read_yaml
from handpipe.errors import ConfigError
from handpipe.overrides import Site, check_paths, load_experiment_with
from handpipe.simulate.experiment import load_experiment

ROOT = Path(__file__).resolve().parent.parent
POWER = ROOT / "configs" / "experiments" / "power_grasp.yaml"  # gripper3: fingers left/right/opposed, tendons *_flexor

#: Configs written into tmp_path reference the shipped ones by absolute path (see conftest).
pytestmark = pytest.mark.usefixtures("shipped_configs_root")


def _from_file(tmp_path: Path, text: str) -> tuple[dict, dict, Path]:
    """Overrides written in a YAML file (as a sweep would), with their sites."""
    f = tmp_path / "overrides.yaml"
    f.write_text(text)
    data, marks = read_yaml(f)
    return data, {k: Site(marks, (k,), (k,)) for k in data}, f


def test_no_overrides_is_the_file():
    assert load_experiment_with(POWER, {}).config == load_experiment(POWER).config


def test_each_kind_of_path():
    exp = load_experiment_with(POWER, {
        "experiment.physics.duration": 0.5,                       # mapping keys
        "experiment.metrics.hold_window": [0.3, 0.5],             # a whole list
        "experiment.scene.objects.can.friction": 0.4,             # a list item by name
        "experiment.scene.objects.0.mass": 0.2,                   # ... and by index
        "experiment.drive.keyframes.1.pull.close": 12,            # index, then a dict key
        "experiment.scene.table.xy.1": 5.0,                       # an element of a fixed-size tuple
        "experiment.physics.substeps": 2,                         # a field the file leaves out
        "experiment.drive.gains.bandwidth": 30.0,                 # a section the file leaves out
        "experiment.render.cameras.0.fov": 60.0,                  # into a default list of models
        "hand.tendons.left_flexor.stiffness": 1500,               # the hand: tendon by name
        "hand.fingers.right.lengths": [55, 40],                   # a finger's whole list
        "hand.fingers.2.lengths.1": 50,                           # one phalanx by finger index
        "hand.joints.left_j1.rest": 5.0,                          # a dict entry's missing field
        "hand.joints.right_j2.damping": 0.01,                     # a dict entry the file has
        "hand.actuators.close.max_pull": 25,
    })
    cfg, hand = exp.config, exp.hand
    assert exp.duration == 0.5 and exp.hold_window == (0.3, 0.5)
    assert exp.objects[0].friction == 0.4 and exp.objects[0].mass == 0.2
    assert cfg.drive.keyframes[1].pull == {"close": 12} and cfg.drive.keyframes[2].pull == {"close": 18}
    assert exp.table.xy == (0.0, 0.005)  # mm in the file -> m
    assert exp.substeps == 2 and exp.bandwidth == 30.0
    assert cfg.render.cameras[0].fov == 60.0 and cfg.render.cameras[0].name == "iso"  # the default's other fields kept
    assert hand.tendons[0].stiffness == 1500 and hand.tendons[1].stiffness == 2000
    assert hand.finger("right").lengths == pytest.approx((0.055, 0.040))
    assert hand.finger("opposed").lengths == pytest.approx((0.060, 0.050))
    assert hand.finger("left").lengths == pytest.approx((0.060, 0.045))
    assert hand.config.joints["left_j1"].rest == 5.0 and hand.config.joints["left_j1"].stiffness == 0.12
    assert hand.config.joints["right_j2"].damping == 0.01
    assert hand.tendon_set.actuators["close"].max_pull == pytest.approx(0.025)


def test_an_override_of_the_hand_file_follows_it(tmp_path, monkeypatch):
    hand = (ROOT / "configs" / "hands" / "gripper3.yaml").read_text().replace("name: gripper3", "name: other_gripper")
    (tmp_path / "other.yaml").write_text(hand)
    overrides = {"experiment.hand": str(tmp_path / "other.yaml"), "hand.fingers.left.width": 10}
    # The overridden hand is checked against the experiment's config root like the one it replaces.
    with pytest.raises(ConfigError, match="outside the config root"):
        load_experiment_with(POWER, overrides)
    monkeypatch.setenv("HANDPIPE_CONFIG_ROOT", os.pathsep.join([str(ROOT / "configs"), str(tmp_path)]))
    exp = load_experiment_with(POWER, overrides)
    assert exp.hand.name == "other_gripper" and exp.hand.finger("left").width == pytest.approx(0.010)


@pytest.mark.parametrize(
    "key, expected",
    [
        ("experiment.physics.duraton", "experiment.physics has no field 'duraton' (did you mean 'duration'?); valid keys there: dt, duration, gravity"),
        ("experiment.scene.objects.cup.friction", "experiment.scene.objects has no item 'cup'; valid there: indices 0-0, or by name: can"),
        ("hand.fingers.thumb.lengths", "hand.fingers has no item 'thumb'; valid there: indices 0-2, or by name: left, right, opposed"),
        ("hand.fingers.left.lengths.4", "hand.fingers.left.lengths has 2 item(s) (indices 0-1), no item 4"),
        ("hand.tendons.left_flexor.stiffness.x", "hand.tendons.left_flexor.stiffness is a single value (a number); it has no 'x' inside"),
        ("hand.tendon.left_flexor.stiffness", "hand has no field 'tendon' (did you mean 'tendons'?); valid keys there: name, units, angles"),
        ("physics.duration", "an override is a dotted path that starts with experiment. or hand."),
    ],
)
def test_unknown_path_lists_the_valid_keys_at_the_line(tmp_path, key, expected):
    overrides, sites, f = _from_file(tmp_path, f"# a comment\n{key}: 1\n")
    for call in (lambda: load_experiment_with(POWER, overrides, source=f, sites=sites),
                 lambda: check_paths(POWER, overrides, source=f, sites=sites)):
        with pytest.raises(ConfigError) as e:
            call()
        (issue,) = e.value.issues
        assert issue.file == f and issue.line == 2, str(e.value)
        assert expected in issue.message


def test_unknown_path_without_a_file_names_the_path():
    with pytest.raises(ConfigError) as e:
        load_experiment_with(POWER, {"experiment.physics.step": 0.001, "hand.palm.margn": 1})
    assert [i.dotted_path for i in e.value.issues] == ["experiment.physics.step"]  # hand paths wait for a valid experiment
    with pytest.raises(ConfigError) as e:
        check_paths(POWER, ["experiment.physics.step", "hand.palm.margn", "hand.palm.margin"])
    assert [i.dotted_path for i in e.value.issues] == ["experiment.physics.step", "hand.palm.margn"]
    assert "did you mean 'margin'?" in e.value.issues[1].message


def test_bad_value_gets_the_models_message_at_the_value(tmp_path):
    overrides, sites, f = _from_file(tmp_path, (
        "experiment.physics.duration: 0.5\n"
        "experiment.metrics.hold_window: [0.3, 0.5]\n"
        "hand.tendons.right_flexor.stiffness: -5\n"
        "experiment.scene.objects.can.shape: pyramid\n"
    ))
    with pytest.raises(ConfigError) as e:
        load_experiment_with(POWER, overrides, source=f, sites=sites)
    (issue,) = e.value.issues  # the experiment fails first; the hand is not read
    assert (issue.file, issue.line) == (f, 4)
    assert "must be 'box', 'sphere', 'cylinder' or 'mesh'" in issue.message
    assert "sets scene.objects[0].shape of power_grasp.yaml" in issue.message
    del overrides["experiment.scene.objects.can.shape"]
    with pytest.raises(ConfigError) as e:
        load_experiment_with(POWER, overrides, source=f, sites=sites)
    (issue,) = e.value.issues
    assert (issue.file, issue.line) == (f, 3)
    assert issue.message.startswith("must be greater than 0, got -5")
    assert "tendons[1].stiffness of gripper3.yaml" in issue.message


def test_cross_field_and_resolve_errors_name_the_override():
    with pytest.raises(ConfigError) as e:  # the file's hold window [3.8, 5.0] no longer fits
        load_experiment_with(POWER, {"experiment.physics.duration": 0.5})
    (issue,) = e.value.issues
    assert issue.file == POWER and issue.dotted_path == "metrics.hold_window"
    assert "(with override experiment.physics.duration = 0.5)" in issue.message
    with pytest.raises(ConfigError) as e:  # a joint the hand does not have
        load_experiment_with(POWER, {"hand.joints.left_j7.stiffness": 0.1})
    assert "unknown joint 'left_j7'" in str(e.value) and "hand.joints.left_j7.stiffness = 0.1" in str(e.value)


def test_overrides_change_the_simulated_result_the_expected_way(tmp_path):
    """Lift at 2.6 s (the hand rises from 2.0 s): a heavy can slides out, a slippery one lags behind."""
    from handpipe.simulate.stage import run_simulation

    short = {"experiment.physics.duration": 2.6, "experiment.metrics.hold_window": [2.5, 2.6]}
    lift = {}
    # 3 kg: its 29 N weight exceeds what the grip's friction holds (a 20-27 N squeeze at friction
    # 1.0); a 1.5 kg can is held (17 mm at 2.6 s). Friction 0.02: the squeeze (about 40 N) holds
    # less than the can's 1.2 N weight and it slips out; at 0.05 it would still be held.
    for name, extra in {"base": {}, "heavy": {"experiment.scene.objects.can.mass": 3.0},
                        "slippery": {"experiment.scene.objects.can.friction": 0.02}}.items():
        exp = load_experiment_with(POWER, {**short, **extra})
        lift[name] = run_simulation(exp, tmp_path / name).metrics["objects"]["can"]["lift_m"]
    # The hand rose 24 mm by 2.6 s; the can, in compliant contacts and series-elastic tendons,
    # follows 18 mm behind the start of the lift (it ends 1.5 mm below the hand's 60 mm rise).
    assert lift["base"] > 0.015
    assert lift["heavy"] < 0.005 < lift["base"]
    assert lift["slippery"] < lift["base"] - 0.002
