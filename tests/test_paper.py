"""The paper's own checks: Table I, Figures 2, 4 and 5, and drive (Figure 8)."""

from __future__ import annotations

import numpy as np
import pytest

from handpipe import Finger, Hand, translation
from handpipe.model.kinematics import dh_transform, rotation

PI = np.pi


def test_figure4_dh_table_and_size():
    # Figure 2: lengths=[3 3 2]; f=Finger(lengths) -> type index1. Figure 4 prints f.DH and f.Size.
    f = Finger([3, 3, 2])
    assert f.type == "index1"
    expected = np.array([[0, PI / 2, 0, 0], [3, -PI / 2, 0, 0], [3, 0, 0, 0], [2, 0, 0, 0]])
    np.testing.assert_array_equal(f.dh, expected)
    assert f.n_joints == 4
    assert f.size[0] == 8
    # Figure 4 prints Size = [8.0000 1.0000 1.3333].
    np.testing.assert_allclose(f.size, [8.0, 1.0, 4.0 / 3.0], rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "ftype, lengths, rows",
    [
        # Table I patterns, extended to the number of phalanges given.
        ("index2", [5, 4, 2], [[5, 0, 0, 0], [4, 0, 0, 0], [2, 0, 0, 0]]),
        ("index3", [3, 3, 4, 2], [[0, -PI / 2, 0, 0], [3, 0, 0, 0], [3, 0, 0, 0], [4, 0, 0, 0], [2, 0, 0, 0]]),
        ("thumb1", [4, 3, 2], [[0, PI / 2, 0, 0], [4, 0, 0, 0], [3, 0, 0, 0], [2, 0, 0, 0]]),
        ("index1", [3, 3], [[0, PI / 2, 0, 0], [3, -PI / 2, 0, 0], [3, 0, 0, 0]]),
        ("index1", [3, 3, 2, 1, 1], [[0, PI / 2, 0, 0], [3, -PI / 2, 0, 0], [3, 0, 0, 0], [2, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]]),
    ],
)
def test_table1_patterns(ftype, lengths, rows):
    f = Finger(lengths, ftype)
    np.testing.assert_array_equal(f.dh, np.array(rows, dtype=float))


def test_table1_nominal_dof_with_three_phalanges():
    # Table I headings: Index 1 4 DOF, Index 2 3 DOF, Index 3 4 DOF, Thumb 1 4 DOF.
    assert {t: Finger([3, 2, 1], t).n_joints for t in ("index1", "index2", "index3", "thumb1")} == {
        "index1": 4, "index2": 3, "index3": 4, "thumb1": 4,
    }


def test_eq1_frames_are_the_product_of_elementary_transforms():
    f = Finger([3, 3, 2], joint_offset=[0.1, 0, -0.2, 0])
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(f.joint_limits[:, 0], f.joint_limits[:, 1])
        T = f.base
        for (a, alpha, d, theta), qk in zip(f.dh, q):
            # Eq. (1): T(i) = T(i-1) Rz(theta) Tz(d) Tx(a) Rx(alpha), written out with basic matrices.
            T = T @ rotation("z", theta + qk) @ translation("z", d) @ translation("x", a) @ rotation("x", alpha)
        np.testing.assert_allclose(f.dh_frames(q)[-1], T, atol=1e-12)
        np.testing.assert_allclose(f.fk(q)["finger_tip"], T, atol=1e-12)
        assert np.allclose(dh_transform(3, 0.3, 1, 0.2), rotation("z", 0.2) @ translation("z", 1) @ translation("x", 3) @ rotation("x", 0.3))


def test_figure5_operations():
    f1 = Finger([3, 3, 2], "index1")
    f2 = Finger([5, 4, 2], "index2")
    f3 = Finger([3, 3, 4, 2], "index3")
    f1.base = translation("x", -2) @ f1.base
    f2.base = translation("x", 2) @ f2.base
    f1.current_joints = [PI / 6, 0, PI / 6, PI / 6]
    np.testing.assert_allclose(f1.base[:3, 3], [-2, 0, 0])
    np.testing.assert_allclose(f2.base[:3, 3], [2, 0, 0])
    # Fully extended fingers stand upright (hand +z) at their bases.
    np.testing.assert_allclose(f2.fk()["finger_tip"][:3, 3], [2, 0, 11], atol=1e-12)
    np.testing.assert_allclose(f3.fk()["finger_tip"][:3, 3], [0, 0, 12], atol=1e-12)
    # f1 is flexed by pi/6 at three flexion joints in one plane: its tip is the planar chain sum.
    tip = f1.fk()["finger_tip"][:3, 3]
    a1, a2, a3 = PI / 6, PI / 3, PI / 2
    planar = np.array([3 * np.cos(a1) + 3 * np.cos(a2) + 2 * np.cos(a3), 3 * np.sin(a1) + 3 * np.sin(a2) + 2 * np.sin(a3)])
    # Upright mounting: the finger's x0 is hand +z, flexion curls toward the palm side (-y).
    np.testing.assert_allclose(tip, [-2, -planar[1], planar[0]], atol=1e-12)


def test_current_joints_are_checked():
    f = Finger([3, 3, 2])
    with pytest.raises(ValueError, match="expected 4 joint values"):
        f.current_joints = [0, 0]
    with pytest.raises(ValueError, match="outside their limits"):
        f.current_joints = [0, 0, 3.0, 0]


def test_hand_drive_interpolates_postures():
    f1 = Finger([3, 3, 2], name="index")
    f2 = Finger([5, 4, 2], "index2", name="middle", base=translation("x", 2) @ Finger([5, 4, 2], "index2").base)
    hand = Hand([f1, f2], postures={"curl": [0.5, 0, 0.5, 0.5, 0.4, 0.4, 0.4]})
    assert hand.joint_names[:2] == ("index_j1", "index_j2")
    motion = hand.drive([np.zeros(7), "curl"], steps=4)
    assert motion.q.shape == (5, 7)
    np.testing.assert_allclose(motion.q[2], hand.posture("curl") / 2)
    tips = motion.frames["middle_tip"]
    assert tips.shape == (5, 4, 4)
    # Each sample equals a fresh fk of its posture.
    for q, T in zip(motion.q, tips):
        np.testing.assert_allclose(hand.fk(q)["middle_tip"], T, atol=1e-12)
    np.testing.assert_allclose(hand.current_joints, hand.posture("curl"))


def test_hand_stores_copies_and_names_unnamed_fingers():
    f = Finger([3, 3, 2])
    hand = Hand([f, Finger([3, 3, 2], base=translation("x", 2) @ f.base)])
    assert [g.name for g in hand.fingers] == ["finger1", "finger2"]
    f.base = translation("x", 5) @ f.base
    np.testing.assert_allclose(hand.fingers[0].base[:3, 3], [0, 0, 0])


def test_human_hand_pinch_brings_thumb_and_index_tips_together():
    from conftest import HANDS_DIR
    from handpipe.model.resolve import load_hand

    spec = load_hand(HANDS_DIR / "human_hand.yaml")
    T = spec.fk(spec.postures["pinch"])
    assert np.linalg.norm(T["thumb_tip"][:3, 3] - T["index_tip"][:3, 3]) < 1e-3
    T0 = spec.fk(spec.postures["open"])
    assert np.linalg.norm(T0["thumb_tip"][:3, 3] - T0["index_tip"][:3, 3]) > 0.05
