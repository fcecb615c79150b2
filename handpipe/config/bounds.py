"""Physical bounds of config values: one table, checked in the file's units at the value's line.

A bound is SI. It rides along a model field as ``Annotated[float, BOUND]``
metadata (pydantic ignores it); :func:`bound_problems` walks a validated
config and reports every value outside its bound, converting lengths and
angles with the file's ``units``/``angles`` first and stating the range in
those units. The resolvers (:func:`handpipe.model.resolve.resolve_hand`,
:func:`handpipe.simulate.experiment.resolve_experiment`) call it before they
compute anything, so that no later stage sees a value it cannot handle (a
phalanx 5e-324 mm long, a gravity of 1e308 m/s^2).

The bounds are far outside any hand a designer builds, and inside what the
later stages handle: float32 meshes (STL), PyBullet's solver, the URDF and
MJCF writers.
"""

from __future__ import annotations

import math
import types
import typing
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel

Loc = tuple[str | int, ...]


@dataclass(frozen=True)
class Bound:
    """The valid range of one kind of value, in SI.

    Attributes:
        lo, hi: the range [SI unit].
        unit: SI unit: "m" and "m/s" are converted from the file's length unit,
            "rad" from its angle unit; any other unit is the file's too.
        what: what kind of value, for the error message.
        lo_open: lo itself is not allowed (a strictly positive value).
    """

    lo: float
    hi: float
    unit: str
    what: str
    lo_open: bool = False

    def contains(self, si: float) -> bool:
        """Whether ``si`` [SI unit] lies in the range."""
        return (si > self.lo if self.lo_open else si >= self.lo) and si <= self.hi


# Sizes: 0.1 mm is below any printed or machined phalanx, pulley or object a hand
# grasps, and keeps float32 STL vertices well resolved; 10 m is beyond any hand.
SIZE = Bound(1e-4, 10.0, "m", "a size (phalanx length, width, height, palm thickness, pulley radius, object or table size)")
#: Positions, offsets, pull-ins and lift/slip thresholds: within 100 m of the origin (a lab, not a planet).
COORD = Bound(-100.0, 100.0, "m", "a position or distance")
#: Tendon rest and free lengths.
TENDON_LENGTH = Bound(1e-4, 100.0, "m", "a tendon length", lo_open=False)
#: Actuator speeds.
SPEED = Bound(0.0, 100.0, "m/s", "a speed", lo_open=True)
#: Angles: at most one turn either way (joint limits, offsets, postures, rpy, DH twists).
ANGLE = Bound(-2 * math.pi, 2 * math.pi, "rad", "an angle (at most one turn either way)")
#: Angle tolerances and tracking errors.
ANGLE_TOL = Bound(0.0, 2 * math.pi, "rad", "an angle tolerance", lo_open=True)
#: Aerogel (~1 kg/m^3) to four times osmium (22,590 kg/m^3).
DENSITY = Bound(1.0, 1e5, "kg/m^3", "a density")
#: 1 mg to 1 t.
MASS = Bound(1e-6, 1e3, "kg", "a mass")
FRICTION = Bound(0.0, 10.0, "", "a friction coefficient")
#: Tendon friction along its route (pulley, eyelet, wrap surface, sheath): PTFE on steel is ~0.05,
#: a cable in a bare metal sheath ~0.3; 2 is past any lubricated or dry pair a hand uses.
TENDON_FRICTION = Bound(0.0, 2.0, "", "a tendon friction coefficient")
#: A sheath's total bend: a Bowden cable through a forearm and wrist turns well under ten turns.
BEND = Bound(0.0, 20 * math.pi, "rad", "a sheath bend angle (up to ten turns)")
#: A sheath's axial compliance: 1 m/N is beyond any sheath that transmits force.
COMPLIANCE = Bound(0.0, 1.0, "m/N", "a sheath compliance")
#: Dahl's presliding displacement of tendon friction: 1 um (a steel cable on a polished pin)
#: to 10 mm (a soft polymer tendon in a long sheath).
PRESLIDING = Bound(1e-6, 1e-2, "m", "a presliding displacement")
JOINT_STIFFNESS = Bound(0.0, 1e4, "N m/rad", "a joint stiffness")
JOINT_DAMPING = Bound(0.0, 1e3, "N m s/rad", "a joint damping")
#: A 1 mm steel cable 10 mm long is ~2e6 N/m; 1e8 leaves a factor 50.
TENDON_STIFFNESS = Bound(0.0, 1e8, "N/m", "a tendon stiffness", lo_open=True)
TENDON_DAMPING = Bound(0.0, 1e6, "N s/m", "a tendon damping")
#: 100 kN (10 t): no hand's tendon or motor comes near.
CONTACT_STIFFNESS = Bound(1.0, 1e9, "N/m", "a contact stiffness")
CONTACT_DAMPING = Bound(0.0, 1e6, "N s/m", "a contact damping", lo_open=True)
FORCE = Bound(0.0, 1e5, "N", "a force")
#: A shared motor's pulley ratio.
GAIN = Bound(1e-3, 1e3, "", "a gain", lo_open=False)
#: A coupling's ratio (URDF mimic multiplier).
RATIO = Bound(-100.0, 100.0, "", "a coupling ratio")
#: Mesh unit to metres: 1e-9 (STL in nm) to 1000 (in km).
SCALE = Bound(1e-9, 1e3, "", "a mesh scale")
#: Simulated time: an hour is beyond any experiment (a grasp takes seconds).
TIME = Bound(0.0, 3600.0, "s", "a time")
DURATION = Bound(0.0, 3600.0, "s", "a duration", lo_open=True)
#: Integration step: 1 us to 1 s (and shorter than the duration, see MAX_STEPS).
DT = Bound(1e-6, 1.0, "s", "a time step")
#: Trajectory samples per second; at most one per step in practice (the engine records every step then).
RATE = Bound(0.01, 1e6, "1/s", "a sample rate")
#: Rendered frames per second of simulated time.
FPS = Bound(0.0, 1000.0, "1/s", "a frame rate", lo_open=True)
#: PD bandwidth and damping ratio.
BANDWIDTH = Bound(0.0, 1e4, "rad/s", "a bandwidth", lo_open=True)
DAMPING_RATIO = Bound(0.0, 100.0, "", "a damping ratio", lo_open=True)
#: First-order actuator response.
TIME_CONSTANT = Bound(0.0, 100.0, "s", "a time constant")

#: Largest |gravity| [m/s^2]: 100 g.
MAX_GRAVITY = 1000.0
#: Most engine steps of one run (duration / dt x substeps): at a few thousand
#: steps per second, about an hour of computing; more is a mistake in dt or duration.
MAX_STEPS = 10_000_000


def bound_problems(model: BaseModel, length_scale: float, angle_scale: float, length_unit: str, angle_unit: str) -> list[tuple[Loc, str]]:
    """Every value of a validated config outside its bound, as (field path, message).

    Args:
        length_scale: metres per length unit of the file; angle_scale: radians per angle unit.
        length_unit, angle_unit: the file's unit names, for the messages.
    """
    units = _Units(length_scale, angle_scale, length_unit, angle_unit)
    out: list[tuple[Loc, str]] = []
    _walk_model(model, (), units, out)
    return out


@dataclass(frozen=True)
class _Units:
    ls: float
    ang: float
    length: str
    angle: str

    def factor_and_name(self, unit: str) -> tuple[float, str]:
        """SI per file unit, and the file's name of the unit."""
        if unit == "m":
            return self.ls, self.length
        if unit == "m/s":
            return self.ls, f"{self.length}/s"
        if unit == "rad":
            return self.ang, self.angle
        if unit == "m/N":
            return self.ls, f"{self.length}/N"
        return 1.0, unit


def _walk_model(m: BaseModel, loc: Loc, units: _Units, out: list[tuple[Loc, str]]) -> None:
    for name, info in type(m).model_fields.items():
        _walk(getattr(m, name), info.annotation, tuple(info.metadata), loc + (name,), units, out)


def _walk(value: Any, tp: Any, meta: tuple, loc: Loc, units: _Units, out: list[tuple[Loc, str]]) -> None:
    if value is None:
        return
    while typing.get_origin(tp) is typing.Annotated:
        args = typing.get_args(tp)
        tp, meta = args[0], meta + tuple(args[1:])
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            if _matches(value, arg):
                _walk(value, arg, meta, loc, units, out)
                return
        return
    if isinstance(value, BaseModel):
        _walk_model(value, loc, units, out)
        return
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        own = [b for b in meta if isinstance(b, Bound)]  # the innermost (last) wins over a collection's
        bound = own[-1] if own else None
        if bound is not None:
            factor, name = units.factor_and_name(bound.unit)
            if not bound.contains(value * factor):
                out.append((loc, _message(value, bound, factor, name)))
        return
    args = typing.get_args(tp)
    # A bound on a collection (``Annotated[Range, ANGLE]``) holds for its items.
    inherited = tuple(b for b in meta if isinstance(b, Bound))
    if isinstance(value, (tuple, list)):
        for i, v in enumerate(value):
            if len(args) == 2 and args[1] is Ellipsis:
                item = args[0]
            else:
                item = args[i] if i < len(args) else Any
            _walk(v, item, inherited, loc + (i,), units, out)
    elif isinstance(value, dict):
        item = args[1] if len(args) == 2 else Any
        for k, v in value.items():
            _walk(v, item, inherited, loc + (k,), units, out)


def _matches(value: Any, tp: Any) -> bool:
    """Whether ``value`` is of the union member ``tp`` (Annotated and generics stripped)."""
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    base = typing.get_origin(tp) or tp
    return isinstance(base, type) and isinstance(value, base)


def _message(value: float, b: Bound, factor: float, unit: str) -> str:
    lo, hi = b.lo / factor, b.hi / factor
    rng = f"{'(' if b.lo_open else '['}{_num(lo)}, {_num(hi)}]" + (f" {unit}" if unit else "")
    return f"{_num(value)} is outside {rng}, the valid range of {b.what}"


def _num(v: float) -> str:
    """A number as short as it reads exactly (5e-324, not 4.94066e-324)."""
    short, exact = f"{v:.6g}", repr(float(v))
    return exact if len(exact) <= len(short) or float(short) != v else short
