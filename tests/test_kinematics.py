"""Small kinematic helpers: rpy round trips (gimbal lock included), frames, joint origins."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handpipe.model.kinematics import matrix_to_rpy, rotation, rpy_to_matrix


def test_rpy_matches_scipy_extrinsic_xyz():
    rng = np.random.default_rng(3)
    for rpy in rng.uniform(-np.pi, np.pi, size=(200, 3)):
        rpy[1] /= 2  # pitch in (-pi/2, pi/2)
        R = rpy_to_matrix(rpy)
        np.testing.assert_allclose(R, Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-12)


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_rpy_round_trip_at_gimbal_lock(pitch):
    for roll, yaw in [(0.3, -1.2), (0.0, 0.0), (2.0, 1.0)]:
        R = rpy_to_matrix([roll, pitch, yaw])
        np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-12)


def test_rotation_helpers_are_right_handed():
    np.testing.assert_allclose(rotation("z", np.pi / 2)[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rotation("x", np.pi / 2)[:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rotation("y", np.pi / 2)[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-15)
