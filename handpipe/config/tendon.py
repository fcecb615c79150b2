"""Tendons, actuators, joint springs and couplings, as written in a hand config.

Lengths in the hand file's ``units``, angles in its ``angles``; forces in N,
stiffnesses in N/m (tendons) and N m/rad (joints). Names of joints, links and
postures are checked against the hand in :mod:`handpipe.model.resolve`.
"""

from __future__ import annotations

import math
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
    friction: Optional[Annotated[NonNeg, B.TENDON_FRICTION]] = None
    """Friction coefficient of the tendon on this pulley (capstan law); default none."""
    wrap_angle: Optional[Annotated[NonNeg, B.ANGLE]] = None
    """Angle the tendon wraps the pulley at q = 0 [angle unit], default 0; the wrap grows with the joint
    angle on a flexor's pulley (wrap_angle + q) and shrinks on an extensor's (wrap_angle - q),
    never below 0. List a tendon's pulleys from its motor to its insertion: friction acts in that order."""


class ViaPoint(Model):
    """A point of a tendon's route, fixed on a link: a via point (origin, eyelet, insertion),
    or, with ``wrap``, a surface the tendon wraps around between the points before and after it
    (MuJoCo's spatial-tendon wrapping: the shortest path that does not enter the surface)."""

    link: Name
    """Link it is fixed to: palm, <finger>_l<k>, or <finger>_tip."""
    xyz: Optional[tuple[Coord, Coord, Coord]] = None
    """Position in the link frame [length unit]: the point, or a wrap surface's centre. Or give it
    in the link's anatomical directions instead (``palmar``, ``distal``, ``across``)."""
    palmar: Optional[Coord] = None
    """Instead of ``xyz``: offset toward the palm [length unit], the direction the fingertip moves
    when the link's finger flexes (``handpipe describe`` shows which frame axis that is per link)."""
    distal: Optional[Coord] = None
    """Instead of ``xyz``: offset along the finger toward its tip [length unit]."""
    across: Optional[Coord] = None
    """Instead of ``xyz``: offset across the finger [length unit] (distal x palmar)."""
    friction: Optional[Annotated[NonNeg, B.TENDON_FRICTION]] = None
    """Friction coefficient of the tendon on this eyelet or surface (default none); its wrap angle (the
    tendon's turn there) comes from the geometry at each posture. Not on the origin or the
    insertion (no tendon on one side of them): model a sheath at the origin with ``sheath``."""
    wrap: Optional[Literal["cylinder", "sphere"]] = None
    """A wrap surface instead of a via point: an (infinite) cylinder or a sphere."""
    radius: Optional[Annotated[Positive, B.SIZE]] = None
    """Wrap surfaces: radius [length unit]."""
    axis: Optional[tuple[Coord, Coord, Coord]] = None
    """Cylinders: direction of the axis in the link frame (default: the link's z axis)."""
    side: Optional[tuple[Coord, Coord, Coord]] = None
    """Wrap surfaces: a point in the link frame, outside the surface, on the side the tendon
    goes round (default: whichever way round is shorter; a path that misses the surface stays straight)."""

    @property
    def anatomical(self) -> bool:
        """Whether the point is given by palmar/distal/across offsets."""
        return any(v is not None for v in (self.palmar, self.distal, self.across))

    @model_validator(mode="after")
    def _one_position(self) -> "ViaPoint":
        if self.xyz is not None and self.anatomical:
            raise ValueError("give 'xyz' (the link frame) or 'palmar'/'distal'/'across' (its anatomical directions), not both")
        if self.xyz is None and not self.anatomical:
            raise ValueError("give the point's position: 'xyz' in the link frame, or 'palmar', 'distal' and 'across'")
        if self.anatomical and self.side is not None:
            raise ValueError("a wrap's 'side' is in link-frame xyz: give its centre in 'xyz' too")
        return self

    @model_validator(mode="after")
    def _wrap_fields(self) -> "ViaPoint":
        if self.wrap is None:
            given = [f for f in ("radius", "axis", "side") if getattr(self, f) is not None]
            if given:
                raise ValueError(f"{', '.join(given)} belong to a wrap surface: add 'wrap: cylinder' or 'wrap: sphere'")
            return self
        if self.radius is None:
            raise ValueError(f"a {self.wrap} wrap needs a 'radius'")
        if self.axis is not None:
            if self.wrap == "sphere":
                raise ValueError("a sphere has no axis; 'axis' is for cylinders")
            if not math.fsum(a * a for a in self.axis) > 0:
                raise ValueError("the cylinder axis [0, 0, 0] has no direction")
        if self.side is not None and self.xyz is not None:  # (an anatomical centre has no side: refused above)
            d = [s - c for s, c in zip(self.side, self.xyz)]
            if self.wrap == "cylinder":
                ax = self.axis or (0.0, 0.0, 1.0)
                norm = math.sqrt(math.fsum(a * a for a in ax))
                along = math.fsum(a * b for a, b in zip(d, ax)) / norm
                dist = math.sqrt(max(0.0, math.fsum(v * v for v in d) - along * along))
                what = "axis"
            else:
                dist, what = math.sqrt(math.fsum(v * v for v in d)), "centre"
            if not dist > self.radius:
                raise ValueError(
                    f"the side point is {dist:.6g} from the {self.wrap}'s {what}, inside its radius {self.radius:.6g}; "
                    "put it outside, on the side the tendon goes round"
                )
        return self


class Sheath(Model):
    """A Bowden sheath between the motor and the route's first point: the tendon slides inside it
    and loses tension by the capstan law over the sheath's total bend."""

    friction: Annotated[NonNeg, B.TENDON_FRICTION]
    """Friction coefficient of the tendon in the sheath."""
    bend: Optional[Annotated[NonNeg, B.BEND]] = None
    """Total bend angle of the sheath [angle unit]: the sum of its turns, whatever their plane."""
    path: Optional[Annotated[tuple[tuple[Coord, Coord, Coord], ...], Field(min_length=3)]] = None
    """Instead of ``bend``: points along the sheath [length unit]; its bend is the sum of the
    turning angles between consecutive pieces."""
    compliance: Annotated[NonNeg, B.COMPLIANCE] = 0.0
    """Axial compliance of the sheath [length unit/N]: it shortens by compliance x tension, in
    series with the tendon's own stretch."""

    @model_validator(mode="after")
    def _one_bend(self) -> "Sheath":
        if (self.bend is None) == (self.path is None):
            raise ValueError("give the sheath's 'bend' (an angle) or its 'path' (points), one of them")
        return self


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
    passive: bool = False
    """No motor: its tendons are springs that are never pulled (an imported MuJoCo spring tendon,
    an extensor spring). They keep acting at zero pull-in when another actuator is characterised
    alone (``handpipe tendons``' sweeps slack only the other motors' tendons), and are not swept."""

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
    sheath: Optional[Sheath] = None
    """A Bowden sheath between the motor and the route's first point."""
    pushes: bool = False
    """A push-pull spring element (as MuJoCo's tendon springs are): shorter than its rest length
    it pushes with k (rest_length - l) instead of going slack. Needs a ``stiffness``; no
    friction, sheath or pretension (a tendon proper only pulls: leave this false)."""
    presliding: Optional[Annotated[Positive, B.PRESLIDING]] = None
    """Friction's presliding displacement [length unit] (default 0.2 mm): after the tendon
    reverses, friction turns round over a few times this much sliding (Dahl's law), the dead
    band of a reversing motor. Matters only where the tendon has friction."""
    acts_on: Optional[Annotated[tuple[Name, ...], Field(min_length=1)]] = None
    """The joints this tendon is meant to move; a warning names any other joint where its moment
    arm is larger (:mod:`handpipe.model.routing_checks`). Default: none given (then a pulled tendon
    whose moment arm on an abduction or rotation joint is over twice that on the flexion joint at
    the same knuckle is warned about)."""

    @field_validator("path")
    @classmethod
    def _two_points(cls, v: Optional[tuple[ViaPoint, ...]]) -> Optional[tuple[ViaPoint, ...]]:
        if v is None:
            return v
        points = [p for p in v if p.wrap is None]
        if len(points) < 2:
            raise ValueError(f"a path needs at least two points (origin and insertion), got {len(points)}")
        for i, p in enumerate(v):
            if p.wrap is not None and (i == 0 or i == len(v) - 1 or v[i - 1].wrap is not None):
                raise ValueError(
                    f"path[{i}] is a wrap surface {'at an end of the path' if i in (0, len(v) - 1) else 'right after another'}: "
                    "a wrap sits between two via points (as in MuJoCo: site, geom, site)"
                )
        for i in (0, len(v) - 1):
            if v[i].friction:
                raise ValueError(
                    f"path[{i}] is the {'origin' if i == 0 else 'insertion'}: friction acts where the tendon turns between "
                    "two pieces; give it on an eyelet or wrap, or a 'sheath' at the origin"
                )
        return v

    @field_validator("acts_on")
    @classmethod
    def _distinct_joints(cls, v: Optional[tuple[str, ...]]) -> Optional[tuple[str, ...]]:
        if v is not None:
            twice = sorted({j for j in v if v.count(j) > 1})
            if twice:
                raise ValueError(f"joint(s) listed twice: {', '.join(twice)}")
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
        if self.pushes:
            frictional = self.sheath is not None or any(p.friction for p in (self.path or ())) or any(p.friction for p in (self.pulleys or ()))
            if self.stiffness is None or self.pretension > 0 or frictional:
                raise ValueError("'pushes: true' is for a spring element: give it a 'stiffness', and no pretension, friction or sheath")
        return self
