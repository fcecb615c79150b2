"""Keyframe schedules: targets interpolated in time, with their rates.

``linear``: piecewise linear. ``cubic``: a C2 cubic spline through every
keyframe with zero velocity at the first and last. ``min_jerk``: the
minimum-jerk quintic on each segment (zero velocity and acceleration at each
keyframe), ``10 s^3 - 15 s^4 + 6 s^5``. Before the first keyframe the first
target holds; after the last, the last.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Optional

import numpy as np

if TYPE_CHECKING:
    from scipy.interpolate import CubicSpline


@dataclass(frozen=True)
class Schedule:
    """Targets (K, d) at increasing times (K,) [s], and how to interpolate them."""

    times: np.ndarray
    values: np.ndarray
    interpolation: str = "min_jerk"
    _spline: Optional[CubicSpline] = field(default=None, init=False, repr=False, compare=False)  # cubic: set from the knots

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        v = np.asarray(self.values, dtype=float).reshape(len(t), -1)
        if len(t) == 0:
            raise ValueError("a schedule needs at least one keyframe")
        if np.any(np.diff(t) <= 0):
            raise ValueError("keyframe times must increase")
        if self.interpolation not in ("linear", "cubic", "min_jerk"):
            raise ValueError(f"unknown interpolation {self.interpolation!r}; valid: linear, cubic, min_jerk")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)
        spline = None
        if self.interpolation == "cubic" and len(t) >= 2:
            from scipy.interpolate import CubicSpline

            spline = CubicSpline(t, v, axis=0, bc_type="clamped")
        object.__setattr__(self, "_spline", spline)

    @property
    def dim(self) -> int:
        return self.values.shape[1]

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Target, its rate and its second derivative at time ``t`` [s]."""
        times, values = self.times, self.values
        zero = np.zeros(self.dim)
        if t <= times[0] or len(times) == 1:
            return values[0].copy(), zero, zero.copy()
        if t >= times[-1]:
            return values[-1].copy(), zero, zero.copy()
        if self._spline is not None:
            sp = self._spline
            return sp(t), sp(t, 1), sp(t, 2)
        k = int(np.searchsorted(times, t, side="right")) - 1
        t0, t1 = times[k], times[k + 1]
        h = t1 - t0
        s = (t - t0) / h
        dv = values[k + 1] - values[k]
        if self.interpolation == "linear":
            return values[k] + s * dv, dv / h, zero
        # Minimum jerk: p(s) = 10 s^3 - 15 s^4 + 6 s^5.
        p = s**3 * (10 - 15 * s + 6 * s**2)
        dp = 30 * s**2 * (1 - s) ** 2
        ddp = 60 * s * (1 - s) * (1 - 2 * s)
        return values[k] + p * dv, dp * dv / h, ddp * dv / h**2

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Targets, rates and second derivatives at many times at once: three (T, d) arrays."""
        t = np.asarray(times, dtype=float)
        knots, values = self.times, self.values
        T, d = len(t), self.dim
        if len(knots) == 1:
            return np.repeat(values[:1], T, axis=0), np.zeros((T, d)), np.zeros((T, d))
        inside = (t > knots[0]) & (t < knots[-1])
        x = np.where(t[:, None] <= knots[0], values[0], values[-1]).astype(float)
        v, a = np.zeros((T, d)), np.zeros((T, d))
        ti = t[inside]
        if self._spline is not None:
            sp = self._spline
            x[inside], v[inside], a[inside] = sp(ti), sp(ti, 1), sp(ti, 2)
            return x, v, a
        k = np.searchsorted(knots, ti, side="right") - 1
        h = (knots[k + 1] - knots[k])[:, None]
        s = (ti[:, None] - knots[k][:, None]) / h
        dv = values[k + 1] - values[k]
        if self.interpolation == "linear":
            x[inside], v[inside] = values[k] + s * dv, dv / h
            return x, v, a
        p = s**3 * (10 - 15 * s + 6 * s**2)
        dp = 30 * s**2 * (1 - s) ** 2
        ddp = 60 * s * (1 - s) * (1 - 2 * s)
        x[inside], v[inside], a[inside] = values[k] + p * dv, dp * dv / h, ddp * dv / h**2
        return x, v, a

