"""Tendons, actuators, joint springs and couplings, as written in a hand config.

Lengths in the hand file's ``units``, angles in its ``angles``; forces in N,
stiffnesses in N/m (tendons) and N m/rad (joints). Names of joints, links and
postures are checked against the hand in :mod:`handpipe.resolve`.
"""

from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import Field, field_validator, model_validator

from handpipe.config import bounds as B
from handpipe.config.base import Model, Name

NonNeg = Annotated[float, Field(ge=0)]
Positive = Annotated[float, Field(gt=0)]
#: A position or distance [length unit], bounded by :data:`handpipe.config.bounds.COORD` in SI.
Coord = Annotated[float, B.COORD]


class JointProps(Model):
    """Passive properties of one joint."""

    stiffness: Annotated[NonNeg, B.JOINT_STIFFNESS] = 0.0
    """Torsional spring [N m/rad]."""
    rest: Annotated[float, B.ANGLE] = 0.0
    """Spring rest angle [angle unit]."""
    damping: Annotated[NonNeg, B.JOINT_DAMPING] = 0.0
    """Viscous damping [N m s/rad]."""


class Coupling(Model):
    """A joint that follows another: q_joint = ratio * q_follows + offset (a URDF <mimic>)."""

    joint: Name
    """The follower joint, e.g. index_j4 (DIP)."""
    follows: Name
    """The leader joint, e.g. index_j3 (PIP)."""
    ratio: Annotated[float, B.RATIO] = 1.0
    """Multiplier (URDF mimic multiplier)."""
    offset: Annotated[float, B.ANGLE] = 0.0
    """Offset [angle unit]."""


class Pulley(Model):
    """A constant moment arm at one joint."""

    joint: Name
    """Joint the tendon crosses."""
    radius: Annotated[Positive, B.SIZE]
    """Moment arm [length unit]."""
    side: Literal["flexor", "extensor"] = "flexor"
    """flexor: pulling flexes (positive joint torque); extensor: pulling extends."""


class ViaPoint(Model):
    """A point the tendon runs through, fixed on a link (origin, eyelet, sheath, insertion)."""

    link: Name
    """Link it is fixed to: palm, <finger>_l<k>, or <finger>_tip."""
    xyz: tuple[Coord, Coord, Coord]
    """Position in the link frame [length unit]."""


class Actuator(Model):
    """A motor that pulls one or more tendons."""

    max_pull: Optional[Annotated[Positive, B.COORD]] = None
    """Largest pull-in [length unit]; none: unlimited."""
    min_pull: Coord = 0.0
    """Smallest pull-in [length unit]; negative lets the actuator pay out beyond rest."""
    max_speed: Optional[Annotated[Positive, B.SPEED]] = None
    """Largest pull-in speed [length unit/s]."""
    max_force: Optional[Annotated[Positive, B.FORCE]] = None
    """Largest total tendon force it can hold [N]."""
    time_constant: Annotated[NonNeg, B.TIME_CONSTANT] = 0.0
    """First-order response time [s] (used by the dynamics stage)."""

    @model_validator(mode="after")
    def _range(self) -> "Actuator":
        if self.max_pull is not None and self.min_pull > self.max_pull:
            raise ValueError(f"min_pull {self.min_pull} is above max_pull {self.max_pull}")
        return self


class Tendon(Model):
    """One tendon: its routing, elasticity, rest length, limits and actuator."""

    name: Name
    """Tendon name; columns tension/<name>, length/<name>."""
    actuator: Optional[Name] = None
    """Actuator that pulls it; default: an actuator of its own, named like the tendon."""
    gain: Annotated[Positive, B.GAIN] = 1.0
    """Tendon pull-in per unit of actuator pull-in (a shared motor's pulley ratio)."""
    pulleys: Optional[Annotated[tuple[Pulley, ...], Field(min_length=1)]] = None
    """Constant moment arms: l(q) = free_length - sum(+-r_j q_j)."""
    free_length: Optional[Annotated[Positive, B.TENDON_LENGTH]] = None
    """Pulley tendons: length at q = 0 [length unit]. Default 100 mm; only differences matter."""
    path: Optional[tuple[ViaPoint, ...]] = None
    """Spatial routing: origin, eyelets, insertion (at least two points)."""
    stiffness: Optional[Annotated[Positive, B.TENDON_STIFFNESS]] = None
    """Axial stiffness [N/m]; leave out for an inextensible tendon."""
    damping: Annotated[NonNeg, B.TENDON_DAMPING] = 0.0
    """Axial damping [N s/m]."""
    rest_length: Optional[Annotated[Positive, B.TENDON_LENGTH]] = None
    """Unstretched length at zero pull-in [length unit]."""
    taut_at: Optional[Name] = None
    """Posture at which the tendon is just taut at zero pull-in (instead of rest_length).
    Default: the hand's reference posture."""
    pretension: Annotated[NonNeg, B.FORCE] = 0.0
    """Tension at the rest length with zero pull-in [N] (elastic tendons)."""
    tension_limits: tuple[Annotated[NonNeg, B.FORCE], Annotated[Positive, B.FORCE]] = (0.0, 1000.0)
    """Smallest and largest tension [N]."""

    @field_validator("path")
    @classmethod
    def _two_points(cls, v: Optional[tuple[ViaPoint, ...]]) -> Optional[tuple[ViaPoint, ...]]:
        if v is not None and len(v) < 2:
            raise ValueError(f"a path needs at least two points (origin and insertion), got {len(v)}")
        return v

    @field_validator("tension_limits")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError(f"lower tension limit {v[0]} is above the upper {v[1]}")
        return v

    @model_validator(mode="after")
    def _one_routing(self) -> "Tendon":
        if (self.pulleys is None) == (self.path is None):
            raise ValueError("give exactly one routing: 'pulleys' (moment arms) or 'path' (via points)")
        if self.rest_length is not None and self.taut_at is not None:
            raise ValueError("give either 'rest_length' or 'taut_at', not both")
        if self.free_length is not None and self.path is not None:
            raise ValueError("'free_length' is for pulley tendons; a path's length comes from its points")
        if self.pretension > 0 and self.stiffness is None:
            raise ValueError("'pretension' needs an elastic tendon ('stiffness'); an inextensible one has none")
        return self
