"""`handpipe fit` (issue 17, first part): static targets met by weighted least squares, checked
against closed forms; the fitted hand keeps the file's comments; bounds reached are reported."""

from __future__ import annotations

import json

import pytest
import yaml

from handpipe.cli import main
from handpipe.model.resolve import load_hand

HAND = """# a two-joint finger whose flexor's pulley radii are to be found
name: fitme
units: mm
angles: deg
fingers:
  - {name: f, type: index2, lengths: [40, 30]}
joints:
  f_j1: {stiffness: 0.1}
  f_j2: {stiffness: 0.05}
tendons:
  - name: flexor
    stiffness: 20000     # N/m
    pulleys:
      - {joint: f_j1, radius: 6}   # MCP
      - {joint: f_j2, radius: 4}   # PIP
"""


def _fit(tmp_path, targets, bounds=(2, 20)):
    (tmp_path / "hand.yaml").write_text(HAND)
    doc = {
        "name": "radii", "hand": "hand.yaml",
        "parameters": {f"hand.tendons.flexor.pulleys.{k}.radius": {"min": bounds[0], "max": bounds[1]} for k in (0, 1)},
        "targets": targets,
    }
    (tmp_path / "fit.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return main(["--config-root", str(tmp_path), "fit", str(tmp_path / "fit.yaml"), "-o", str(tmp_path / "out")])


def test_radii_that_give_a_moment_arm_and_a_closing_ratio(tmp_path, capsys):
    """With springs k1, k2 and one flexor over both joints, forward statics gives q_i = r_i f / k_i,
    so q2 / q1 = (r2 / k2) / (r1 / k1): a 11 mm MCP moment arm and a PIP/MCP ratio of 1.5 need
    r1 = 11 mm and r2 = 1.5 * 11 * 0.05 / 0.1 = 8.25 mm."""
    rc = _fit(tmp_path, [
        {"kind": "moment_arm", "tendon": "flexor", "joint": "f_j1", "value": 11, "tolerance": 0.01},
        {"kind": "angle_ratio", "joint": "f_j2", "over": "f_j1", "actuator": "flexor", "pull": 5, "value": 1.5, "tolerance": 0.01},
    ])
    assert rc == 0, capsys.readouterr()
    doc = json.loads((tmp_path / "out" / "fit.json").read_text())
    p = doc["parameters"]
    assert p["hand.tendons.flexor.pulleys.0.radius"]["fitted"] == pytest.approx(11.0, abs=1e-4)
    assert p["hand.tendons.flexor.pulleys.1.radius"]["fitted"] == pytest.approx(8.25, abs=1e-3)
    assert doc["met"] and all(t["met"] for t in doc["targets"]) and doc["evaluations"] >= 3
    assert doc["targets"][0]["before"] == pytest.approx(6.0)  # the file's radius, before
    # The fitted hand: the file with only those numbers changed, comments kept; it loads and meets the targets.
    fitted = (tmp_path / "out" / "hand.fitted.yaml").read_text()
    assert "# MCP" in fitted and "# N/m" in fitted and fitted.count("\n") == HAND.count("\n")
    (tmp_path / "again.yaml").write_text(fitted)
    hand = load_hand(tmp_path / "again.yaml")
    assert hand.tendons[0].moment_arms[0] == pytest.approx(0.011, abs=1e-7)
    assert (tmp_path / "out" / "plots" / "targets.png").stat().st_size > 1000
    assert "every target met" in (tmp_path / "out" / "report.md").read_text()


def test_a_target_beyond_the_bounds_stops_on_the_bound_and_fails(tmp_path, capsys):
    rc = _fit(tmp_path, [{"kind": "moment_arm", "tendon": "flexor", "joint": "f_j1", "value": 30, "tolerance": 0.1}])
    assert rc == 3
    doc = json.loads((tmp_path / "out" / "fit.json").read_text())
    r1 = doc["parameters"]["hand.tendons.flexor.pulleys.0.radius"]
    assert r1["fitted"] == pytest.approx(20.0) and r1["on_bound"] == "max" and not doc["met"]
    assert "FAIL  moment_arm flexor f_j1" in capsys.readouterr().out


def test_a_target_naming_a_missing_tendon_is_an_error(tmp_path, capsys):
    rc = _fit(tmp_path, [{"kind": "moment_arm", "tendon": "nosuch", "joint": "f_j1", "value": 10, "tolerance": 0.1}])
    err = capsys.readouterr().err
    assert rc == 2 and "targets[0].tendon: unknown tendon 'nosuch'; valid: flexor" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
