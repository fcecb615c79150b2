"""Cycle statistics and tracking error of a hardware replay."""

from __future__ import annotations

import numpy as np
import pytest

from handpipe.hil.records import cycle_stats, tracking


def test_cycle_stats_of_a_perfect_and_a_jittery_clock():
    period = 0.01
    perfect = cycle_stats(np.arange(101) * period, period)
    assert perfect.mean == pytest.approx(period) and perfect.max_jitter == pytest.approx(0.0, abs=1e-12)
    assert perfect.missed == 0 and perfect.cycles == 101
    t = np.arange(101) * period
    t[50:] += 0.012  # one cycle starts 12 ms late: more than a period, one cycle is missed
    late = cycle_stats(t, period)
    assert late.max_jitter == pytest.approx(0.012) and late.missed == 1
    assert late.as_dict()["p99_jitter_fraction"] >= 0


def test_tracking_rms_and_max():
    cmd = {"a": np.array([0.0, 1.0, 2.0, 3.0])}
    meas = {"a": np.array([0.0, 1.1, 1.8, np.nan])}
    out = tracking(cmd, meas)["a"]
    assert out["samples"] == 3
    assert out["max"] == pytest.approx(0.2)
    assert out["rms"] == pytest.approx(np.sqrt((0.01 + 0.04) / 3))
