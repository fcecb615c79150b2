"""Hardware configs (handpipe.config.hardware) and the pre-flight safety checks (handpipe.hil.safety)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from handpipe.config.hardware import HardwareConfig, check_against_hand, load_hardware
from handpipe.config.load import load_model
from handpipe.errors import ConfigError
from handpipe.hil.safety import (
    ActuatorLimits,
    Preflight,
    limits_from_config,
    preflight,
    rate_limit,
    stopping_velocity,
    violations_table,
)
from handpipe.model.resolve import load_hand

ROOT = Path(__file__).resolve().parents[1]
HW = ROOT / "configs" / "hardware"


@pytest.fixture(autouse=True)
def _shipped_configs_are_inside_the_config_root(monkeypatch):
    """Configs written to tmp_path name the shipped hands by absolute path: allow configs/ as a config root."""
    monkeypatch.setenv("HANDPIPE_CONFIG_ROOT", str(ROOT / "configs"))
HANDS = ROOT / "configs" / "hands"
TOL = 1e-9

#: Configs written into tmp folders reference the shipped ones by absolute path (see conftest).
pytestmark = pytest.mark.usefixtures("shipped_configs_root")


# --------------------------------------------------------------------------- shipped configs
@pytest.mark.parametrize(
    "name, hand, drives",
    [("sim_gripper", "gripper3", ["close"]), ("sim_paper_hand", "paper_hand", ["f1_j1", "f1_j2", "f1_j3", "f1_j4"])],
)
def test_shipped_configs_fit_their_hands(name, hand, drives):
    cfg, _ = load_model(HardwareConfig, HW / f"{name}.yaml")
    assert cfg.bus.interface == "virtual"
    assert [d.name for d in cfg.actuators] == drives
    assert [d.node_id for d in cfg.actuators] == list(range(1, len(drives) + 1))
    assert all(d.protocol == "cia402" for d in cfg.actuators)
    spec = load_hand((HW / cfg.hand).resolve())
    assert spec.name == hand
    assert check_against_hand(cfg, spec) == []
    hw = load_hardware(HW / f"{name}.yaml")
    assert hw.hand.name == hand


def test_sim_gripper_values():
    cfg, _ = load_model(HardwareConfig, HW / "sim_gripper.yaml")
    (d,) = cfg.actuators
    assert (d.name, d.kind, d.node_id, d.units_per_count) == ("close", "actuator", 1, 1e-6)
    assert (d.min, d.max, d.max_velocity) == (0.0, 0.030, 0.06)
    assert cfg.bus.bitrate == 1_000_000 and cfg.loop.rate_hz == 100 and cfg.loop.on_end == "disable"
    assert d.to_counts(0.015) == 15000 and d.from_counts(15000) == pytest.approx(0.015)


def test_sim_paper_hand_limits_inside_joint_limits():
    cfg, _ = load_model(HardwareConfig, HW / "sim_paper_hand.yaml")
    spec = load_hand(HANDS / "paper_hand.yaml")
    lim = dict(zip(spec.joint_names, spec.joint_limits))
    for d in cfg.actuators:
        assert d.kind == "joint" and d.units_per_count == 1e-5
        assert lim[d.name][0] <= d.min < d.max <= lim[d.name][1]


# --------------------------------------------------------------------------- bad configs
GOOD = """\
hand: {hand}
bus: {interface: virtual, channel: test}
actuators:
  - name: close
    kind: actuator
    node_id: 1
    protocol: cia402
    units_per_count: 1.0e-6
    min: 0.0
    max: 0.03
    max_velocity: 0.06
    max_acceleration: 1.0
loop: {following_error_max: 0.002}
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "hw.yaml"
    p.write_text(text.replace("{hand}", str(HANDS / "gripper3.yaml")), encoding="utf-8")
    return p


def _issues(tmp_path: Path, text: str, loader=None) -> dict[str, str]:
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        (loader or (lambda path: load_model(HardwareConfig, path)))(p)
    for i in e.value.issues:
        assert i.file == p and i.line is not None, str(i)
    return {i.dotted_path: i.message for i in e.value.issues}


def test_good_config_loads(tmp_path):
    cfg, _ = load_model(HardwareConfig, _write(tmp_path, GOOD))
    assert cfg.loop.heartbeat_ms == 100 and cfg.loop.feedback_timeout_s == 0.05 and cfg.bus.fd is False
    assert load_hardware(_write(tmp_path, GOOD)).config == cfg


def test_duplicate_node_id_and_name(tmp_path):
    second = """\
  - {name: close, kind: actuator, node_id: 1, protocol: cia402, units_per_count: 1.0e-6,
     min: 0.0, max: 0.03, max_velocity: 0.06, max_acceleration: 1.0}
"""
    text = GOOD.replace("loop:", second + "loop:")
    got = _issues(tmp_path, text)
    assert set(got) == {"actuators[1].node_id", "actuators[1].name"}
    assert "duplicate node_id 1 (also actuators[0])" in got["actuators[1].node_id"]
    assert "duplicate name 'close'" in got["actuators[1].name"]


def test_min_above_max(tmp_path):
    got = _issues(tmp_path, GOOD.replace("max: 0.03", "max: -0.01"))
    assert set(got) == {"actuators[0].max"}
    assert "must be above min" in got["actuators[0].max"]


def test_dbc_fields_required_iff_dbc(tmp_path):
    text = GOOD.replace("protocol: cia402", "protocol: dbc\n    setpoint_message: Setpoint")
    got = _issues(tmp_path, text)
    assert set(got) == {"actuators[0].setpoint_signal", "actuators[0].feedback_message", "actuators[0].feedback_signal"}
    assert all("required for protocol dbc" in m for m in got.values())
    dbc = GOOD.replace(
        "protocol: cia402",
        "protocol: dbc\n    setpoint_message: S\n    setpoint_signal: s\n    feedback_message: F\n    feedback_signal: f",
    )
    got = _issues(tmp_path, dbc)
    assert set(got) == {"dbc_file"}
    got = _issues(tmp_path, GOOD.replace("protocol: cia402", "protocol: cia402\n    feedback_signal: f"))
    assert set(got) == {"actuators[0].feedback_signal"} and "only for protocol dbc" in got["actuators[0].feedback_signal"]


def test_rest_posture_iff_rest(tmp_path):
    got = _issues(tmp_path, GOOD.replace("{following_error_max: 0.002}", "{following_error_max: 0.002, on_end: rest}"))
    assert set(got) == {"loop.rest_posture"}
    text = GOOD.replace("{following_error_max: 0.002}", "{following_error_max: 0.002, rest_posture: open}")
    assert set(_issues(tmp_path, text)) == {"loop.rest_posture"}
    text = GOOD.replace("{following_error_max: 0.002}", "{following_error_max: 0.002, on_end: rest, rest_posture: nope}")
    got = _issues(tmp_path, text, load_hardware)
    assert set(got) == {"loop.rest_posture"} and "open, close, pinch" in got["loop.rest_posture"]


def test_bad_scalars(tmp_path):
    text = GOOD.replace("node_id: 1", "node_id: 200").replace("{following_error_max: 0.002}", "{following_error_max: 0.002, rate_hz: 0}")
    assert set(_issues(tmp_path, text)) == {"actuators[0].node_id", "loop.rate_hz"}


def test_unknown_actuator_lists_valid_ones(tmp_path):
    got = _issues(tmp_path, GOOD.replace("name: close", "name: squeeze"), load_hardware)
    assert set(got) == {"actuators[0].name"}
    assert "not an actuator of hand 'gripper3'" in got["actuators[0].name"] and "actuators: close" in got["actuators[0].name"]
    text = GOOD.replace("name: close", "name: left_j9").replace("kind: actuator", "kind: joint")
    got = _issues(tmp_path, text, load_hardware)
    msg = got["actuators[0].name"]
    assert "joints: left_j1, left_j2, right_j1, right_j2, opposed_j1, opposed_j2" in msg
    got = _issues(tmp_path, GOOD.replace("name: close", "name: left_j1"), load_hardware)
    assert "use kind joint" in got["actuators[0].name"]


def test_limits_outside_hand(tmp_path):
    # left_j1 of gripper3 (index2) is limited to [0, 90] deg.
    joint = (
        GOOD.replace("name: close", "name: left_j1")
        .replace("kind: actuator", "kind: joint")
        .replace("min: 0.0", "min: -0.2")
        .replace("max: 0.03", "max: 1.0")
    )
    got = _issues(tmp_path, joint, load_hardware)
    assert set(got) == {"actuators[0].min"} and "joint limits of left_j1 [0, 1.5708] rad" in got["actuators[0].min"]
    got = _issues(tmp_path, joint.replace("max: 1.0", "max: 2.0"), load_hardware)
    assert set(got) == {"actuators[0].min", "actuators[0].max"}
    got = _issues(tmp_path, GOOD.replace("max: 0.03", "max: 0.05").replace("max_velocity: 0.06", "max_velocity: 0.1"), load_hardware)
    assert set(got) == {"actuators[0].max", "actuators[0].max_velocity"}
    assert "pull range of actuator close [0, 0.03] m" in got["actuators[0].max"]
    cfg, _ = load_model(HardwareConfig, _write(tmp_path, joint))
    issues = check_against_hand(cfg, load_hand(HANDS / "gripper3.yaml"))
    assert [loc for loc, _ in issues] == [("actuators", 0, "min")]


# --------------------------------------------------------------------------- preflight
RATE = 100.0
DT = 1.0 / RATE
LIM = ActuatorLimits(min=0.0, max=0.030, max_velocity=0.06, max_acceleration=1.2)


def _fd(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite-difference velocity and acceleration, starting from rest (as the drive sees it)."""
    v = np.diff(x, prepend=x[0]) / DT
    a = np.diff(v, prepend=0.0) / DT
    return v, a


def _assert_within(x: np.ndarray, lim: ActuatorLimits) -> None:
    v, a = _fd(x)
    assert x.min() >= lim.min - TOL and x.max() <= lim.max + TOL
    assert np.abs(v).max() <= lim.max_velocity + TOL
    assert np.abs(a).max() <= lim.max_acceleration + TOL


def _smooth(t: np.ndarray) -> np.ndarray:
    """A motion within LIM: starts at rest, peak speed 0.0157 m/s, peak acceleration 0.025 m/s^2."""
    return 0.010 + 0.005 * (1 - np.cos(np.pi * t))


def _bump(t: np.ndarray, t0: float = 0.5, width: float = 1.0, height: float = 0.013) -> np.ndarray:
    """A raised-cosine bump: peak speed height*pi/width, peak acceleration 2 height pi^2/width^2."""
    s = np.clip((t - t0) / width, 0.0, 1.0)
    return height * 0.5 * (1 - np.cos(2 * np.pi * s))


def test_within_limits_is_ok_and_resampled():
    t = np.linspace(0.0, 2.0, 1001)  # a 500 Hz simulation
    y = _smooth(t)
    pre = preflight(t, {"close": y}, {"close": LIM}, RATE)
    assert isinstance(pre, Preflight) and pre.ok and pre.violations == ()
    grid = np.arange(201) * DT
    np.testing.assert_allclose(pre.times, grid, atol=1e-12)
    np.testing.assert_array_equal(pre.setpoints["close"], np.interp(pre.times, t, y))
    clamp = preflight(t, {"close": y}, {"close": LIM}, RATE, mode="clamp")
    assert clamp.ok and clamp.violations == ()
    np.testing.assert_array_equal(clamp.setpoints["close"], pre.setpoints["close"])
    assert "no violations" in violations_table(pre)


def test_uneven_times_and_end_off_grid():
    t = np.sort(np.r_[0.0, np.random.default_rng(0).uniform(0, 1.234, 300), 1.234])
    y = _smooth(t)
    pre = preflight(t, {"close": y}, {"close": LIM}, RATE)
    assert pre.ok and len(pre.times) == 125 and pre.times[-1] >= 1.234
    np.testing.assert_array_equal(pre.setpoints["close"], np.interp(pre.times, t, y))


def test_position_excursion_refused_listing_exactly_those_samples():
    t = np.linspace(0.0, 4.0, 2001)
    y = _smooth(t) + _bump(t)  # peaks at 0.033 m at t = 1 s, speed and acceleration within limits
    grid = np.arange(401) * DT
    expect = np.interp(grid, t, y)
    bad = np.flatnonzero(expect > LIM.max)
    assert 10 < len(bad) < 100
    pre = preflight(t, {"close": y}, {"close": LIM}, RATE)
    assert not pre.ok and pre.setpoints is None
    assert [v.index for v in pre.violations] == bad.tolist()
    assert {v.limit for v in pre.violations} == {"position"} and {v.actuator for v in pre.violations} == {"close"}
    for v in pre.violations:
        assert v.time == pytest.approx(grid[v.index]) and v.value == pytest.approx(expect[v.index])
        assert v.clamped <= LIM.max
    table = violations_table(pre, max_lines=5)
    assert table.splitlines()[0].startswith(f"{len(bad)} sample(s) violate")
    assert len(table.splitlines()) == 2 + 5 + 1 and f"and {len(bad) - 5} more" in table


def test_velocity_and_acceleration_violations_refused():
    t = np.array([0.0, 0.5, 0.51, 2.0])
    y = np.array([0.0, 0.0, 0.02, 0.02])  # 2 m/s between 0.5 and 0.51 s
    pre = preflight(t, {"close": y}, {"close": LIM}, RATE)
    kinds = {v.index: v.limit for v in pre.violations}
    assert kinds == {51: "velocity", 52: "acceleration"}


def test_clamp_stays_within_limits_and_keeps_far_samples():
    t = np.linspace(0.0, 4.0, 2001)
    y = _smooth(t) + _bump(t)
    refused = preflight(t, {"close": y}, {"close": LIM}, RATE)
    pre = preflight(t, {"close": y}, {"close": LIM}, RATE, mode="clamp")
    assert pre.ok
    x = pre.setpoints["close"]
    _assert_within(x, LIM)
    expect = np.interp(pre.times[:401], t, y)
    changed = np.flatnonzero(np.abs(x[:401] - expect) > 1e-12)
    assert [v.index for v in pre.violations] == changed.tolist()
    assert {v.index for v in refused.violations} <= set(changed.tolist())
    for v in pre.violations:
        assert v.clamped == x[v.index] and v.value == pytest.approx(expect[v.index])
    bad = np.array([v.index for v in refused.violations])
    far = [k for k in range(401) if np.min(np.abs(bad - k)) > 40]
    assert len(far) > 250
    np.testing.assert_array_equal(x[far], expect[far])


def test_clamp_steps_and_several_drives():
    lims = {"close": LIM, "j": ActuatorLimits(-1.0, 1.0, 3.0, 30.0)}
    t = np.array([0.0, 0.3, 0.31, 1.0, 1.01, 1.5])
    targets = {"close": np.array([0.0, 0.0, 0.05, 0.05, -0.01, -0.01]), "j": np.array([0, 0, 2.0, 2.0, -2.0, -2.0])}
    pre = preflight(t, targets, lims, RATE, mode="clamp")
    n = len(pre.times)
    assert n > 151  # cycles added after the end to come to rest at the last target
    for name, lim in lims.items():
        x = pre.setpoints[name]
        assert len(x) == n
        _assert_within(x, lim)
        assert x[-1] == pytest.approx(np.clip(targets[name][-1], lim.min, lim.max), abs=1e-12)
        assert abs(_fd(x)[0][-1]) <= lim.max_acceleration * DT + TOL  # it can stop in the next cycle
    assert {v.actuator for v in pre.violations} == {"close", "j"}
    assert "more" in violations_table(pre, max_lines=3)


@pytest.mark.parametrize("seed", range(5))
def test_clamp_random_targets_never_exceed_limits(seed):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 3, 60))
    y = rng.uniform(-0.02, 0.05, 60)
    pre = preflight(t, {"close": y}, {"close": LIM}, RATE, mode="clamp")
    _assert_within(pre.setpoints["close"], LIM)


def test_bad_arguments():
    t = np.linspace(0, 1, 11)
    with pytest.raises(ValueError, match="no limits for other"):
        preflight(t, {"other": t}, {"close": LIM}, RATE)
    with pytest.raises(ValueError, match="strictly increasing"):
        preflight(t[::-1], {"close": t}, {"close": LIM}, RATE)
    with pytest.raises(ValueError, match="mode"):
        preflight(t, {"close": t}, {"close": LIM}, RATE, mode="ignore")
    with pytest.raises(ValueError):
        ActuatorLimits(1.0, 0.0, 1.0, 1.0)


def test_limits_from_config():
    cfg, _ = load_model(HardwareConfig, HW / "sim_gripper.yaml")
    assert limits_from_config(cfg) == {"close": ActuatorLimits(0.0, 0.03, 0.06, 1.2, tolerance=1e-5, resolution=1e-6)}


# --------------------------------------------------------------------------- rate_limit
def _bang_bang_time(distance: float, vmax: float, amax: float) -> float:
    """Minimum time [s] to move ``distance`` from rest to rest with |v| <= vmax, |a| <= amax."""
    if distance >= vmax**2 / amax:
        return distance / vmax + vmax / amax
    return 2.0 * math.sqrt(distance / amax)


@pytest.mark.parametrize(
    "start, goal, vmax, amax",
    [(0.0, 0.03, 0.06, 1.2), (0.0, 0.001, 0.06, 1.2), (0.2, -0.8, 3.0, 30.0), (0.0, 0.2, 3.0, 30.0), (0.0, 1.5, 3.0, 30.0)],
)
def test_rate_limit_reaches_step_in_minimum_time(start, goal, vmax, amax):
    x, v, k = start, 0.0, 0
    lo, hi = min(start, goal), max(start, goal)
    while not (x == goal and v == 0.0):
        x2, v2 = rate_limit(x, goal, vmax, amax, v, DT)
        assert abs(v2) <= vmax + TOL and abs(v2 - v) / DT <= amax + TOL
        assert lo - 1e-12 <= x2 <= hi + 1e-12  # no overshoot
        assert v2 == pytest.approx((x2 - x) / DT)
        x, v, k = x2, v2, k + 1
        assert k < 10_000
    assert abs(k * DT - _bang_bang_time(abs(goal - start), vmax, amax)) <= DT


def test_rate_limit_respects_position_limits_and_tracks():
    # Heading for the upper limit at full speed: it brakes in time and stops on it.
    x, v = 0.0, 0.0
    for _ in range(300):
        x2, v2 = rate_limit(x, 1.0, 0.06, 1.2, v, DT, upper=0.03)
        assert x2 <= 0.03 and abs(v2 - v) / DT <= 1.2 + TOL
        x, v = x2, v2
    assert x == pytest.approx(0.03) and v == pytest.approx(0.0, abs=1e-12)
    # On a feasible moving target it follows exactly.
    x, v = 0.0, 0.0
    for k in range(1, 50):
        target = 0.5 * 0.1 * (k * DT) ** 2
        x, v = rate_limit(x, target, 0.06, 1.2, v, DT, target_velocity=(target - 0.5 * 0.1 * ((k - 1) * DT) ** 2) / DT)
        assert x == pytest.approx(target, abs=1e-15)


def test_stopping_velocity_profile():
    a, dt = 1.2, DT
    for d in [0.0, 1e-6, a * dt * dt, 0.003, 0.0137]:
        v = stopping_velocity(d, a, dt)
        moved, s = 0.0, v
        while s > 0:
            moved += s * dt
            s -= a * dt
        assert moved == pytest.approx(d, abs=1e-15)
