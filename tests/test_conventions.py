"""Link frames in anatomical words (issue 16, point 1): which axis of each finger link points
along the finger, toward the palm and across, checked against finite differences of the hand's
own kinematics; via points given by those directions; `handpipe describe`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from conftest import HANDS_DIR
from handpipe.config.hand import HandConfig
from handpipe.model.resolve import load_hand, resolve_hand
from handpipe.model.tendons import TendonKinematics


@pytest.mark.parametrize("name", ["paper_hand", "human_hand", "aero_hand"])
def test_palmar_is_where_the_fingertip_goes_when_the_finger_flexes(name):
    """Independent of the module: the tip's displacement under a small flexion of the first
    flexion joint at or after each link (finite differences of hand.fk), made perpendicular to
    the distal direction, in the link's frame, equals the link's palmar axis."""
    hand = load_hand(HANDS_DIR / f"{name}.yaml")
    axes = hand.link_axes()
    lim = hand.joint_limits
    q0 = np.clip(np.zeros(hand.n_joints), lim[:, 0], lim[:, 1])
    T0 = hand.fk(q0)
    start = 0
    checked = 0
    for f in hand.fingers:
        motions = f.dh.motion if hasattr(f, "dh") else ("flexion",) * f.n_joints
        for k, link in enumerate(f.link_names):
            flex = next((j for j in range(k, f.n_joints) if motions[j] == "flexion"), None)
            if flex is None:
                continue
            dq = np.zeros(hand.n_joints)
            dq[start + flex] = 1e-6
            move = (hand.fk(q0 + dq)[f.tip_name][:3, 3] - T0[f.tip_name][:3, 3]) / 1e-6
            R = T0[link][:3, :3]
            distal = R @ axes[link].distal
            move -= (move @ distal) * distal
            if np.linalg.norm(move) < 1e-6:
                continue
            np.testing.assert_allclose(R.T @ (move / np.linalg.norm(move)), axes[link].palmar, atol=1e-5, err_msg=link)
            checked += 1
        start += f.n_joints
    assert checked >= 8


def test_an_index1_fingers_palmar_side_changes_after_its_abduction_joint():
    """The new user's finding, now printed: on index1 the link after the abduction joint has its
    palmar side along -z, the phalanges after the flexion joints along +y."""
    hand = load_hand(HANDS_DIR / "paper_hand.yaml")
    axes = hand.link_axes()
    assert hand.finger("f1").dh.motion[1] == "abduction"
    assert axes["f1_l2"].axis_name(axes["f1_l2"].palmar) == "-z"
    assert axes["f1_l3"].axis_name(axes["f1_l3"].palmar) == "+y"
    assert axes["f1_l3"].axis_name(axes["f1_l3"].distal) == "+x"


def _finger(path):
    return resolve_hand(HandConfig.model_validate({
        "name": "one", "units": "mm", "angles": "deg",
        "fingers": [{"name": "f", "type": "index1", "lengths": [40, 25, 18]}],
        "joints": {"f_j1": {"stiffness": 0.1}, "f_j3": {"stiffness": 0.1}, "f_j4": {"stiffness": 0.1}},
        "tendons": [{"name": "flexor", "stiffness": 1000, "path": path}],
    }))


def test_via_points_in_anatomical_directions():
    """A flexor routed by palmar offsets, written without knowing the frames, has positive
    moment arms on the flexion joints it crosses and none on abduction; it is the same tendon as
    the one written in xyz with the axes handpipe describe prints."""
    anatomical = _finger([
        {"link": "palm", "xyz": [0, -8, -10]},
        {"link": "f_l2", "palmar": 7, "distal": 6},
        {"link": "f_l3", "palmar": 6, "distal": 20},
        {"link": "f_l4", "palmar": 5, "distal": 12},
    ])
    axes = anatomical.link_axes()
    written = [{"link": "palm", "xyz": [0, -8, -10]}]
    for link, palmar, distal in (("f_l2", 7, 6), ("f_l3", 6, 20), ("f_l4", 5, 12)):
        xyz = axes[link].point(distal, palmar, 0.0)
        written.append({"link": link, "xyz": [float(v) for v in xyz]})
    explicit = _finger(written)
    q = np.radians([0.0, 5.0, 20.0, 10.0])
    La, Ra = TendonKinematics(anatomical).evaluate(q)
    Le, Re = TendonKinematics(explicit).evaluate(q)
    np.testing.assert_allclose(La, Le, atol=1e-15)
    np.testing.assert_allclose(Ra, Re, atol=1e-15)
    motion = anatomical.finger("f").dh.motion
    for k, m in enumerate(motion):
        if m == "flexion" and k >= 1:  # f_l2 onward carry the points: j2..j4 are crossed
            assert Ra[0, k] > 1e-3, (k, Ra)
    with pytest.raises(Exception) as e:
        _finger([{"link": "palm", "xyz": [0, -8, -10], "palmar": 3}, {"link": "f_l2", "palmar": 7}])
    assert "not both" in str(e.value)


def test_describe_prints_every_link_and_draws_them(tmp_path, capsys):
    from handpipe.cli import main

    assert main(["describe", str(HANDS_DIR / "paper_hand.yaml"), "--plot", str(tmp_path / "c.png")]) == 0
    out = capsys.readouterr().out
    assert "  f1_l2                    after f1_j2 (abduction): distal +x, palmar -z, across +y" in out
    im = Image.open(tmp_path / "c.png")
    assert im.format == "PNG" and len(np.unique(np.asarray(im.convert("L")))) > 20
    assert main(["describe", str(HANDS_DIR / "paper_hand.yaml"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["link"] for r in rows} == set(load_hand(HANDS_DIR / "paper_hand.yaml").link_names[1:]) - {
        f"{f}_tip" for f in ("f1", "f2", "f3", "thumb")}
