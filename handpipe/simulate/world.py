"""What a physics engine supplies to a simulation: the world, its state, its step and its contacts.

The simulation loop (:func:`handpipe.simulate.engine.simulate`) is engine-independent: the
drive schedule, the actuators, the tension law and the implicit step, the recording, the
physics health and the metrics are shared code. An engine is a :class:`World`: it builds
the hand (from the build folder), the table and the objects, holds objects until their
release time, drives the hand's base, reads the joint state, applies the joint torques the
loop computes, steps, and reports contacts. PyBullet: :mod:`handpipe.simulate.pybullet_world`;
MuJoCo: :mod:`handpipe.simulate.mujoco_world`.

Conventions (SI, world frame): joint arrays in ``hand.joint_names`` order; quaternions
``(x, y, z, w)``; objects in ``exp.objects`` order; body names in contacts are hand link
names, object names, or ``"table"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Protocol

import numpy as np


@dataclass(frozen=True)
class Contact:
    """A contact between a hand link and an object at the end of the run (world frame)."""

    link: str
    obj: str
    point: np.ndarray  # on the object [m]
    normal: np.ndarray  # into the object (the direction the finger pushes)
    force: float  # normal force [N]


@dataclass(frozen=True)
class ContactSummary:
    """The contacts of one step, as the physics health reads them.

    Attributes:
        hand_force: total normal force on the hand from every other body [N].
        object_forces: per object (``exp.objects`` order), the total normal force on it
            from every other body (hand, table, other objects) [N].
        depth: the deepest overlap of any two bodies [m] (0 without overlap).
        pair: the two bodies of that overlap (names), or None.
        hand_touching: any contact point on the hand, even one with no force.
    """

    hand_force: float
    object_forces: np.ndarray
    depth: float
    pair: Optional[tuple[str, str]]
    hand_touching: bool


class World(Protocol):
    """One run's world in one engine (see the module docstring for conventions)."""

    #: The hand's base is driven (moves with the drive's ``hand_xyz``); else it is fixed.
    floating: bool

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions [rad] and velocities [rad/s]."""

    def reset(self, q: np.ndarray) -> None:
        """Put the joints at ``q`` [rad], at rest."""

    def release(self, t: float) -> None:
        """Let go of every held object whose release time is at or before ``t`` [s]."""

    def move_base(self, xyz: np.ndarray) -> None:
        """Drive the hand's base (palm frame origin) to ``xyz`` [m] for the next step (orientation kept)."""

    def apply(self, tau: np.ndarray) -> None:
        """The joint torques [N m] for the next step (held over its substeps)."""

    def step(self) -> None:
        """Advance one control step (``exp.dt``, in ``exp.substeps`` engine steps)."""

    def contact_summary(self) -> ContactSummary:
        """The contacts of the last step, for the physics health."""

    def link_contacts(self) -> dict[str, tuple[float, np.ndarray]]:
        """Per hand link touching an object: total normal force [N] and force-weighted mean point [m]."""

    def final_contacts(self) -> tuple[Contact, ...]:
        """Every hand-object contact point with a positive normal force, now."""

    def object_poses(self) -> dict[str, tuple[float, ...]]:
        """Per object: ``(x, y, z, qx, qy, qz, qw)``."""

    def palm_pose(self) -> tuple[float, ...]:
        """The palm link frame: ``(x, y, z, qx, qy, qz, qw)``."""

    def tips(self) -> np.ndarray:
        """Fingertip positions (fingers in ``hand.fingers`` order, 3) [m]."""

    def close(self) -> None:
        """Free the engine's resources."""
