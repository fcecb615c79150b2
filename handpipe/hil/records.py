"""What a hardware replay leaves behind: feedback.parquet and hil.json, from pure computations.

``feedback.parquet`` is a Trajectory: for a joint actuator ``q_ref/<joint>``
(commanded) and ``q/<joint>`` (measured) [rad]; for a tendon actuator
``u_ref/<actuator>`` and ``u/<actuator>`` [m]; sampled at every cycle.
``hil.json`` holds the tracking error per actuator, cycle-time statistics and
why and when the run ended.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np


@dataclass(frozen=True)
class CycleStats:
    """Cycle timing of a run [s]: period asked, mean and p99 of the measured period, worst jitter."""

    period: float
    cycles: int
    mean: float
    p99: float
    max_jitter: float
    missed: int

    def as_dict(self) -> dict:
        return {
            "period_s": self.period, "cycles": self.cycles, "mean_period_s": self.mean,
            "p99_period_s": self.p99, "max_jitter_s": self.max_jitter, "missed_cycles": self.missed,
            "p99_jitter_fraction": abs(self.p99 - self.period) / self.period if self.period > 0 else None,
        }


def cycle_stats(start_times: Sequence[float], period: float) -> CycleStats:
    """Statistics of cycle start times [s]; a cycle that started more than half a period late is missed."""
    t = np.asarray(start_times, dtype=float)
    if len(t) < 2:
        return CycleStats(period, len(t), float("nan"), float("nan"), 0.0, 0)
    dt = np.diff(t)
    ideal = t[0] + period * np.arange(len(t))
    lateness = t - ideal
    return CycleStats(
        period=period,
        cycles=len(t),
        mean=float(dt.mean()),
        p99=float(np.percentile(dt, 99)),
        max_jitter=float(np.abs(dt - period).max()),
        missed=int(np.sum(np.diff(np.floor((lateness + period / 2) / period)) > 0)),
    )


def tracking(commanded: Mapping[str, np.ndarray], measured: Mapping[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per actuator: RMS and max |measured - commanded| [SI], over the samples where both exist."""
    out = {}
    for name, cmd in commanded.items():
        meas = np.asarray(measured[name], dtype=float)
        ok = np.isfinite(meas) & np.isfinite(cmd)
        err = meas[ok] - np.asarray(cmd, dtype=float)[ok]
        out[name] = {
            "rms": float(np.sqrt(np.mean(err**2))) if err.size else float("nan"),
            "max": float(np.abs(err).max()) if err.size else float("nan"),
            "samples": int(err.size),
        }
    return out
