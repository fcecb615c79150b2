"""Routing checks (issue 16, "routing you can check"): a valid route that is probably not what was
meant is warned about, at build and in ``handpipe tendons``, never silently."""

from __future__ import annotations

import json
import math
import textwrap

import pytest
import yaml

from conftest import HANDS_DIR, SHIPPED_HANDS
from handpipe.config.hand import HandConfig
from handpipe.model.resolve import load_hand, resolve_hand
from handpipe.model.routing_checks import RoutingWarning, routing_warnings
from handpipe.model.tendons import TendonKinematics

#: The new user's first routing: a DH index1 finger whose flexor eyelets were all put at +y, as on
#: the phalanges after the flexion joints; but on index_l2, after the abduction joint, +y is the
#: side of the finger (its palmar side is -z). 6.5 mm on the abduction joint, 1.2 mm on the MCP.
NEW_USER = """
name: new_user
units: mm
angles: deg
fingers:
  - {name: index, type: index1, lengths: [45, 25, 20], width: 16, height: 14}
tendons:
  - name: flexor
    path:
      - {link: palm, xyz: [0, -5, -30]}
      - {link: index_l2, xyz: [10, 9, 0]}
      - {link: index_l2, xyz: [38, 9, 0]}
      - {link: index_l3, xyz: [5, 9, 0]}
      - {link: index_l3, xyz: [20, 9, 0]}
      - {link: index_l4, xyz: [8, 9, 0]}
"""

#: One planar two-phalanx finger (the gripper3 finger) on a plate: a base for hands made here.
FINGER = """
name: {name}
units: mm
angles: deg
palm: {{margin: 6, length: 0, thickness: 12, rpy: [90, 0, 0]}}
fingers:
  - {{name: f, type: index2, lengths: [60, 45], width: 20, height: {height}, base: {{xyz: [0, 0, 6]}}, style: box}}
"""


def _hand(text: str, **extra):
    cfg = yaml.safe_load(textwrap.dedent(text))
    cfg.update(extra)
    return resolve_hand(HandConfig.model_validate(cfg))


def _finger(name: str, tendons: list, height: float = 16, **extra):
    return _hand(FINGER.format(name=name, height=height), tendons=tendons, **extra)


def _of(warnings: list[RoutingWarning], check: str) -> list[RoutingWarning]:
    return [w for w in warnings if w.check == check]


# ----------------------------------------------------------------------------- 1: largest moment arm elsewhere
def test_the_new_users_flexor_is_warned_about_naming_the_abduction_joint():
    hand = _hand(NEW_USER)
    R = TendonKinematics(hand).moment_arms(hand.tendon_set.reference)
    assert R[0, 1] == pytest.approx(6.54e-3, abs=5e-5) and R[0, 0] == pytest.approx(1.21e-3, abs=5e-5)  # the user's numbers
    found = _of(routing_warnings(hand), "wrong_joint")
    assert [(w.tendon, w.joint, w.where) for w in found] == [("flexor", "index_j2", "reference posture")]
    msg = found[0].message
    assert "index_j2 (abduction)" in msg and "+6.54 mm" in msg and "+1.21 mm (index_j1)" in msg
    assert "acts_on: [index_j2]" in msg  # what to write if it is meant to abduct


def test_an_mcp_flexor_with_its_largest_moment_arm_on_the_abduction_joint_is_warned_about():
    """The brief's form of the case: the largest |moment arm| is on the abduction joint."""
    cfg = yaml.safe_load(NEW_USER)
    cfg["tendons"][0]["path"] = cfg["tendons"][0]["path"][:3]  # palm -> two eyelets on index_l2
    hand = resolve_hand(HandConfig.model_validate(cfg))
    found = _of(routing_warnings(hand), "wrong_joint")
    assert [w.joint for w in found] == ["index_j2"]


def test_the_same_flexor_on_the_palmar_side_and_correct_routings_warn_nothing_for_check_1():
    cfg = yaml.safe_load(NEW_USER)
    for p in cfg["tendons"][0]["path"]:
        if p["link"] == "index_l2":  # palmar on index_l2 is -z
            p["xyz"] = [p["xyz"][0], 0, -9]
    hand = resolve_hand(HandConfig.model_validate(cfg))
    assert _of(routing_warnings(hand), "wrong_joint") == []
    for name in ("gripper3", "human_hand", "paper_hand", "thumb_index"):
        assert _of(routing_warnings(load_hand(HANDS_DIR / f"{name}.yaml")), "wrong_joint") == [], name


def test_acts_on_names_the_joints_meant_and_warns_where_the_moment_arm_is_larger():
    tendons = [
        {"name": "dip_flexor", "acts_on": ["f_j2"], "pulleys": [{"joint": "f_j1", "radius": 10}, {"joint": "f_j2", "radius": 5}]},
        {"name": "both", "acts_on": ["f_j1", "f_j2"], "pulleys": [{"joint": "f_j1", "radius": 10}, {"joint": "f_j2", "radius": 5}]},
        {"name": "typo", "acts_on": ["f_j7"], "pulleys": [{"joint": "f_j1", "radius": 10}]},
        {"name": "uncrossed", "acts_on": ["f_j1", "f_j2"], "pulleys": [{"joint": "f_j1", "radius": 10}]},
    ]
    found = _of(routing_warnings(_finger("acts", tendons)), "wrong_joint")
    assert [(w.tendon, w.joint) for w in found] == [("dip_flexor", "f_j1"), ("typo", "f_j7"), ("uncrossed", "f_j2")]
    assert "+10.00 mm" in found[0].message and "largest +5.00 mm on f_j2" in found[0].message
    assert "no joint of this hand" in found[1].message and "does not cross" in found[2].message


def test_acts_on_tells_an_abductor_from_a_misrouted_flexor():
    cfg = yaml.safe_load(NEW_USER)
    cfg["tendons"][0]["path"] = cfg["tendons"][0]["path"][:3]
    cfg["tendons"][0]["acts_on"] = ["index_j2"]
    assert _of(routing_warnings(resolve_hand(HandConfig.model_validate(cfg))), "wrong_joint") == []


def test_acts_on_lists_each_joint_once():
    cfg = yaml.safe_load(NEW_USER)
    cfg["tendons"][0]["acts_on"] = ["index_j2", "index_j2"]
    with pytest.raises(ValueError, match="listed twice: index_j2"):
        HandConfig.model_validate(cfg)


# ----------------------------------------------------------------------------- 2: sign change
def test_a_sign_change_is_found_where_the_tendons_line_passes_the_joint_axis():
    """A tendon from an eyelet on f_l1, 10 mm before the middle joint and 4 mm palmar (A), to one
    on f_l2, 8 mm after it and 12 mm dorsal (B). Its moment arm at f_j2 is the distance from the
    joint axis to line AB, zero where that line passes the axis: where B, turned by q about the
    axis, lies on A's ray or its opposite, q* = atan2(4, -10) - atan2(-12, 8) - pi."""
    tendons = [{"name": "t", "path": [{"link": "f_l1", "xyz": [50, 4, 0]}, {"link": "f_l2", "xyz": [8, -12, 0]}]}]
    hand = _finger("sign", tendons, height=6)
    found = _of(routing_warnings(hand), "sign_change")
    assert [(w.tendon, w.joint) for w in found] == [("t", "f_j2")]
    q_star = math.atan2(4, -10) - math.atan2(-12, 8) - math.pi
    assert 0 < q_star < math.radians(90)
    assert found[0].joint_values[0] == pytest.approx(q_star, abs=1e-7)
    assert f"f_j2 = {math.degrees(q_star):.1f} deg" in found[0].message
    assert "f_j2 from 0.0 to 90.0 deg, other joints at the reference posture" == found[0].where
    # negative (extends) below q*, positive above: pulling drives the joint away from q*
    assert "away from" in found[0].message


def test_gripper_flexors_keep_their_sign_and_pulley_tendons_are_not_swept():
    for name in ("gripper3", "friction_finger", "human_hand"):
        assert _of(routing_warnings(load_hand(HANDS_DIR / f"{name}.yaml")), "sign_change") == [], name


# ----------------------------------------------------------------------------- 3: through a link
def test_a_segment_through_a_phalanx_is_found():
    """From under the palm straight up the finger's axis to just past its tip: through f_l1 (a
    link neither end is on) and f_l2 (the insertion's link, 8 mm deeper than the insertion); the
    palm, which the origin's segment leaves through, is not named."""
    tendons = [{"name": "straight", "path": [{"link": "palm", "xyz": [0, 0, -14]}, {"link": "f_l2", "xyz": [46, 0, 0]}]}]
    found = _of(routing_warnings(_finger("through", tendons)), "through_link")
    by_link = {w.link: w for w in found}
    assert set(by_link) == {"f_l1", "f_l2"}
    w = by_link["f_l1"]
    assert (w.tendon, w.joint, w.where) == ("straight", "f_j1", "reference posture")
    assert "path[0] (palm) -> path[1] (f_l2)" in w.message and "8.0 mm deep through link f_l1" in w.message


def test_eyelets_on_the_surface_do_not_count_as_crossing_their_link():
    """gripper3's flexor eyelets sit 2 mm off the phalanges (10 mm off the axis of a 16 mm high box)."""
    tendons = [{"name": "flexor", "path": [
        {"link": "palm", "xyz": [0, -4, -14]}, {"link": "f_l1", "xyz": [4, 8, 0]}, {"link": "f_l1", "xyz": [48, 8.5, 0]},
        {"link": "f_l2", "xyz": [12, 8, 0]}, {"link": "f_l2", "xyz": [38, 7.5, 0]}]}]  # on the surface, or 0.5 mm in
    assert _of(routing_warnings(_finger("surface", tendons)), "through_link") == []
    tendons[0]["path"][2]["xyz"] = [48, -10, 0]  # the second eyelet on the back: the segments to and from it cut across
    found = _of(routing_warnings(_finger("surface", tendons)), "through_link")
    assert {(w.message.split(": its segment ")[1].split(" passes")[0], w.link) for w in found} == {
        ("path[1] (f_l1) -> path[2] (f_l1)", "f_l1"), ("path[2] (f_l1) -> path[3] (f_l2)", "f_l1"),
        ("path[2] (f_l1) -> path[3] (f_l2)", "f_l2"),
    }
    assert all(w.where == "reference posture" for w in found)


# ----------------------------------------------------------------------------- 4: slack where it should be taut
def test_a_pretensioned_extensor_is_slack_below_where_it_was_made_taut():
    """An elastic extensor pulley (r = 5 mm, k = 1000 N/m, 0.5 N pretension), just taut with its
    pretension at f_j1 = 45 deg: l = l0 + r (q - 45 deg), slack below the slack length
    l0 - 0.5 / 1000, i.e. for q < 45 deg - 0.5 / (1000 * 0.005) rad."""
    tendons = [
        {"name": "ext", "stiffness": 1000, "pretension": 0.5, "pulleys": [{"joint": "f_j1", "radius": 5, "side": "extensor"}]},
        {"name": "flex", "stiffness": 1000, "pulleys": [{"joint": "f_j1", "radius": 5}]},  # motor-driven, no pretension
    ]
    hand = _finger("slack", tendons, postures={"mid": {"f": [45, 0]}}, reference_posture="mid")
    found = _of(routing_warnings(hand), "slack")
    assert [(w.tendon, w.joint) for w in found] == [("ext", "f_j1")]
    lo, hi = found[0].joint_values
    assert lo == pytest.approx(0.0) and hi == pytest.approx(math.radians(45) - 0.1, abs=1e-8)
    assert "slack for f_j1 from 0.0 deg to 39.3 deg" in found[0].message and "pretensioned to 0.5 N" in found[0].message


def test_a_passive_spring_tendon_is_checked_and_a_push_pull_one_is_not():
    tendons = [
        {"name": "spring", "actuator": "springs", "stiffness": 500, "pulleys": [{"joint": "f_j2", "radius": 4}]},
        {"name": "push", "actuator": "springs", "stiffness": 500, "pushes": True, "pulleys": [{"joint": "f_j2", "radius": 4}]},
    ]
    hand = _finger("springs", tendons, actuators={"springs": {"passive": True}})
    found = _of(routing_warnings(hand), "slack")
    assert [(w.tendon, w.joint) for w in found] == [("spring", "f_j2")]
    assert found[0].joint_values[0] > 0 and found[0].joint_values[1] == pytest.approx(math.radians(90))


# ----------------------------------------------------------------------------- the shipped hands
@pytest.mark.parametrize("name", SHIPPED_HANDS)
def test_no_check_fires_on_a_shipped_hand(name):
    """What each check finds on the shipped hands: nothing (see the module docstring for why the Aero
    Hand's tendons, inside its links, and gripper3's eyelets, which sink into the palm with the
    phalanx at full flexion, are not counted against their routes)."""
    assert [w.line for w in routing_warnings(load_hand(HANDS_DIR / f"{name}.yaml"))] == []


# ----------------------------------------------------------------------------- build and CLI
def test_build_and_tendons_report_the_warnings(tmp_path, capsys):
    from handpipe.cli import main

    path = tmp_path / "new_user.yaml"
    path.write_text(NEW_USER)
    assert main(["build", str(path), "-o", str(tmp_path / "build")]) == 0
    out = capsys.readouterr().out
    lines = [line.strip() for line in out.splitlines() if line.strip().startswith("WARNING")]
    assert any("index_j2 (abduction)" in line for line in lines)
    doc = json.loads((tmp_path / "build" / "build.json").read_text())
    got = doc["routing_warnings"]
    assert [w["check"] for w in got] == [w.check for w in routing_warnings(load_hand(path))]
    assert got[0] | {"message": ""} == {"check": "wrong_joint", "tendon": "flexor", "joint": "index_j2", "link": None,
                                         "where": "reference posture", "joint_values": [], "message": ""}
    assert len(lines) == len(got)

    assert main(["tendons", str(path), "-o", str(tmp_path / "tendons"), "--steps", "3"]) == 0
    out = capsys.readouterr().out
    assert sum(line.strip().startswith("WARNING") and "index_j2 (abduction)" in line for line in out.splitlines()) == 1
    routing = json.loads((tmp_path / "tendons" / "routing.json").read_text())
    assert routing["hand"] == "new_user" and routing["routing_warnings"] == got


def test_a_hand_without_warnings_builds_with_an_empty_list(built):
    _, art = built("gripper3")
    assert json.loads(art.build_json.read_text())["routing_warnings"] == []
