"""The tendon tension law, in one place: the engine, the statics and the scalar
:func:`handpipe.model.tendons.tension` all evaluate it here.

An elastic tendon of stiffness ``k`` [N/m], damping ``c`` [N s/m], pretension
``f0`` [N] and rest length ``l0`` [m], pulled in by ``u`` [m] (its actuator's
pull-in times its gain), at length ``l`` and length rate ``dl/dt``, pulls with

    f = f0 + k (l - (l0 - u)) + c dl/dt,        clipped to [0, f_max]:

it pulls only, and never beyond its upper tension limit. Its zero-tension
(slack) length is ``l0 - u - f0 / k``. A push-pull spring element (``pushes``,
MuJoCo's tendon springs) is clipped to [-f_max, f_max] instead: shorter than
its rest length it pushes.

An inextensible tendon has no law of its own: in statics it is a constraint
``l <= l0 - u``; in dynamics it is given a stiffness (the experiment's
``physics.inextensible_stiffness``, or :func:`inextensible_stiffness`) chosen
so stiff that it stretches at most :data:`INEXTENSIBLE_STRETCH_M` at the most
it can carry.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

if TYPE_CHECKING:
    from handpipe.model.resolve import HandSpec
    from handpipe.model.resolve_tendons import TendonSpec

#: Stretch [m] of an inextensible tendon at the most tension it can carry, in dynamics:
#: 10x below the 0.1 mm the physics health calls negligible.
INEXTENSIBLE_STRETCH_M = 1e-5


def inextensible_stiffness(t: "TendonSpec", hand: "HandSpec") -> float:
    """Stiffness [N/m] that dynamics gives an inextensible tendon: its largest possible
    tension (its upper limit, or its actuator's force limit if lower) over
    :data:`INEXTENSIBLE_STRETCH_M`.

    The engine integrates tendon stiffness implicitly, so any stiffness is stable; the
    stiffer, the closer to a constraint (an implicit Euler step damps what is faster than
    the step, which is what a constraint would remove).
    """
    f_max = t.tension_limits[1]
    act = hand.tendon_set.actuators.get(t.actuator)
    if act is not None and np.isfinite(act.max_force):
        f_max = min(f_max, act.max_force)
    return float(f_max / INEXTENSIBLE_STRETCH_M)


class TensionLaw:
    """The law for a set of tendons, vectorised (arrays over tendons, SI).

    Args:
        tendons: the tendons.
        stiffness: the stiffness of each [N/m]; default: the tendons' own, 0 for
            inextensible ones (no tension from the law: statics treats them as constraints).
    """

    def __init__(self, tendons: Sequence["TendonSpec"], stiffness: Optional[Sequence[float]] = None):
        self.names = tuple(t.name for t in tendons)
        self.elastic_mask = np.array([t.stiffness is not None for t in tendons], dtype=bool)
        if stiffness is None:
            stiffness = [t.stiffness if t.stiffness is not None else 0.0 for t in tendons]
        self.k = np.asarray(stiffness, dtype=float)
        self.c = np.array([t.damping for t in tendons], dtype=float)
        self.f0 = np.array([t.pretension for t in tendons], dtype=float)
        self.rest = np.array([t.rest_length for t in tendons], dtype=float)
        self.f_max = np.array([t.tension_limits[1] for t in tendons], dtype=float)
        self.pushes = np.array([t.pushes for t in tendons], dtype=bool)
        #: Lowest tension [N]: 0 (a tendon pulls only), -f_max for a push-pull spring element.
        self.f_min = np.where(self.pushes, -self.f_max, 0.0)

    @classmethod
    def for_dynamics(cls, hand: "HandSpec", inextensible: Optional[float] = None) -> "TensionLaw":
        """The law with every tendon elastic: inextensible ones at ``inextensible`` [N/m]
        when given, else at :func:`inextensible_stiffness`."""
        k = [
            t.stiffness if t.stiffness is not None else (inextensible or inextensible_stiffness(t, hand))
            for t in hand.tendons
        ]
        return cls(hand.tendons, k)

    def unclipped(self, length: np.ndarray, pull_in: np.ndarray, rate: np.ndarray | float = 0.0) -> np.ndarray:
        """``f0 + k (l - (l0 - u)) + c dl/dt`` [N], before clipping (negative: slack)."""
        return self.f0 + self.k * (length - (self.rest - pull_in)) + self.c * rate

    def clip(self, f: np.ndarray) -> np.ndarray:
        """Pull only (a push-pull element: push too), at most the upper tension limit [N]."""
        return np.clip(f, self.f_min, self.f_max)

    def tension(self, length: np.ndarray, pull_in: np.ndarray, rate: np.ndarray | float = 0.0) -> np.ndarray:
        """The tension [N] of every tendon: the law, clipped."""
        return self.clip(self.unclipped(length, pull_in, rate))

    def slack_length(self, pull_in: np.ndarray) -> np.ndarray:
        """Length [m] below which each tendon carries no tension (inextensible: its longest length)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            pre = np.where(self.k > 0, self.f0 / np.where(self.k > 0, self.k, 1.0), 0.0)
        return self.rest - pull_in - pre

    def stretch(self, length: np.ndarray, pull_in: np.ndarray) -> np.ndarray:
        """Stretch [m] beyond the slack length (0 when slack; negative when a push-pull element is compressed)."""
        s = length - self.slack_length(pull_in)
        return np.where(self.pushes, s, np.maximum(0.0, s))

    def energy(self, length: np.ndarray, pull_in: np.ndarray) -> float:
        """Elastic energy [J] stored in the tendons: ``sum k stretch^2 / 2`` (unclipped)."""
        s = self.stretch(length, pull_in)
        return float(0.5 * self.k @ s**2)

    def pull_in_for(self, tension: np.ndarray, length: np.ndarray) -> np.ndarray:
        """The pull-in [m] at which each tendon carries ``tension`` [N] at ``length`` [m]
        (the law's inverse, at rest; an inextensible tendon: the pull-in making it just taut)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            extra = np.where(self.k > 0, (tension - self.f0) / np.where(self.k > 0, self.k, 1.0), 0.0)
        return self.rest - length + extra
