"""A fit file: a hand, the parameters to vary (dotted paths, bounds in the hand file's units) and
the targets, each with a weight and a tolerance (see :mod:`handpipe.fit`)."""

from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import Field, model_validator

from handpipe.config.base import Model, Name


class Bounds(Model):
    """A parameter's range, in the hand file's units."""

    min: float
    max: float

    @model_validator(mode="after")
    def _ordered(self) -> "Bounds":
        if not self.min < self.max:
            raise ValueError(f"min {self.min} must be below max {self.max}")
        return self


class Target(Model):
    """One target. ``kind`` says what is measured (in the hand file's units: lengths in its
    ``units``, angles in its ``angles``):

    * ``moment_arm``: tendon ``tendon``'s moment arm at joint ``joint`` at ``posture`` (default: the reference);
    * ``excursion``: the pull-in tendon ``tendon`` needs to be just taut at ``posture``;
    * ``angle``: joint ``joint``'s angle when actuator ``actuator`` pulls in ``pull`` alone (forward statics);
    * ``angle_ratio``: joint ``joint``'s angle over joint ``over``'s under that pull.
    """

    kind: Literal["moment_arm", "excursion", "angle", "angle_ratio"]
    value: float
    """The value aimed at."""
    tolerance: Annotated[float, Field(gt=0)]
    """How far from ``value`` counts as met; also the residual's scale (residual = (achieved - value) / tolerance)."""
    weight: Annotated[float, Field(gt=0)] = 1.0
    tendon: Optional[Name] = None
    joint: Optional[Name] = None
    over: Optional[Name] = None
    posture: Optional[Name] = None
    actuator: Optional[Name] = None
    pull: Optional[float] = None

    @model_validator(mode="after")
    def _fields(self) -> "Target":
        need = {"moment_arm": ("tendon", "joint"), "excursion": ("tendon", "posture"),
                "angle": ("joint", "actuator", "pull"), "angle_ratio": ("joint", "over", "actuator", "pull")}[self.kind]
        missing = [f for f in need if getattr(self, f) is None]
        if missing:
            raise ValueError(f"a {self.kind} target needs {', '.join(missing)}")
        return self


class FitConfig(Model):
    """A fit: vary ``parameters`` of ``hand`` to meet ``targets`` (weighted least squares)."""

    name: Name
    hand: str
    """Hand file, relative to this file."""
    parameters: Annotated[dict[str, Bounds], Field(min_length=1)]
    """``hand.<dotted path>`` -> bounds (the sweeps' paths; the hand file's units)."""
    targets: Annotated[tuple[Target, ...], Field(min_length=1)]
    max_evaluations: Annotated[int, Field(ge=1, le=100000)] = 400
    """Most hand evaluations the solver may make."""
