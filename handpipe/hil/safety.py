"""Safety checks of a trajectory before (and while) it is replayed on hardware.

Pure functions on numbers, no bus. Units are each drive's SI unit: positions
in rad (joint drives) or m (actuator drives), velocities per s, accelerations
per s^2; times in s, rates in Hz.

* :func:`preflight` resamples target positions at the loop's cycle rate and
  checks them against position, velocity and acceleration limits; it refuses
  (lists every violating sample) or clamps (returns safe setpoints and lists
  every sample it changed).
* :func:`rate_limit` is one cycle of the same limiter, for the online loop;
  :func:`move_to` runs it until a drive rests at a goal (the move to the
  first sample, the stop ramp), :func:`plan_start` puts that move in front
  of the setpoints once the drives' actual positions are known, and
  :func:`plan_stop` brings moving drives to rest (the shortest stop the
  limiter allows) when a run ends early or, against its plan, while moving.
* :func:`check_bounds` refuses a trajectory too long (``max_duration_s``) or
  a rate outside ``RATE_HZ_RANGE`` before anything is allocated.

Velocities and accelerations are finite differences of consecutive setpoints
one cycle ``dt = 1 / rate_hz`` apart, ``v[k] = (x[k] - x[k-1]) / dt`` and
``a[k] = (v[k] - v[k-1]) / dt``, which is what a drive commanded by
setpoints at the cycle rate sees. The drive is taken to be at rest at the
first setpoint (``v[0] = 0``; the loop moves it there first) and to hold the
last one (it must be able to stop within one cycle after it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Literal, Mapping, Optional

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from handpipe.config.hardware import HardwareConfig

LimitKind = Literal["position", "velocity", "acceleration"]
Mode = Literal["refuse", "clamp"]

#: Relative slack of the limit checks, so that values exactly at a limit (up to round-off) pass.
REL_TOL = 1e-9
#: A clamped sample that moved less than this from the input counts as unchanged [SI unit].
CHANGE_TOL = 1e-12
#: Most cycles clamp mode adds after the end to bring a drive to rest at the last target.
MAX_TAIL_CYCLES = 100_000
#: Cycle rates a replay may run at [Hz]: below 1 Hz a drive's watchdog cannot see a stall in time,
#: above 2 kHz no CAN bus carries a SYNC and a setpoint per drive each cycle.
RATE_HZ_RANGE = (1.0, 2000.0)
#: Default longest trajectory a replay accepts [s] (``loop.max_duration_s``).
MAX_DURATION_S = 3600.0


class BoundsError(ValueError):
    """A trajectory too long, or a rate out of range, for a replay (refused before any allocation)."""


@dataclass(frozen=True)
class ActuatorLimits:
    """Motion limits of one drive.

    Attributes:
        min: lowest position [rad or m].
        max: highest position [rad or m], above ``min``.
        max_velocity: speed limit [rad/s or m/s], > 0.
        max_acceleration: acceleration limit [rad/s^2 or m/s^2], > 0.
        tolerance: a target at most this far outside [min, max] is taken as on the limit,
            clipped there and not reported [rad or m], >= 0 (a simulated joint resting on a
            limit dips a few micro-radians past it).
        resolution: one encoder count [rad or m], >= 0; moves planned here (:func:`move_to`)
            keep a count per cycle of margin so that the rounded counts obey the limits too.
    """

    min: float
    max: float
    max_velocity: float
    max_acceleration: float
    tolerance: float = 0.0
    resolution: float = 0.0

    def __post_init__(self) -> None:
        vals = (self.min, self.max, self.max_velocity, self.max_acceleration, self.tolerance, self.resolution)
        if not all(math.isfinite(v) for v in vals) or self.tolerance < 0 or self.resolution < 0:
            raise ValueError(f"limits must be finite, got {vals}")
        if not self.min < self.max:
            raise ValueError(f"min ({self.min}) must be below max ({self.max})")
        if not (self.max_velocity > 0 and self.max_acceleration > 0):
            raise ValueError(
                f"max_velocity and max_acceleration must be > 0, got {self.max_velocity}, {self.max_acceleration}"
            )


def limits_from_config(cfg: "HardwareConfig") -> dict[str, ActuatorLimits]:
    """The :class:`ActuatorLimits` of every drive of a hardware config, by drive name."""
    tol = cfg.loop.limit_tolerance
    return {
        d.name: ActuatorLimits(d.min, d.max, d.max_velocity, d.max_acceleration, tol, d.units_per_count)
        for d in cfg.actuators
    }


@dataclass(frozen=True)
class Violation:
    """One sample that breaks a limit (refuse) or that clamping changed (clamp).

    Attributes:
        actuator: drive name.
        index: sample index in the resampled setpoints (cycle number).
        time: time of that sample [s].
        value: the target there (resampled input) [rad or m].
        clamped: the safe setpoint there (what clamp mode sends) [rad or m].
        limit: the limit broken: ``position``, ``velocity`` or ``acceleration``
            (the first of these, in this order, that the input breaks; for a
            sample clamp mode changed only to stay within the others' reach,
            the limit that bound the rate limiter).
    """

    actuator: str
    index: int
    time: float
    value: float
    clamped: float
    limit: LimitKind


@dataclass(frozen=True)
class Preflight:
    """Result of :func:`preflight`.

    Attributes:
        ok: the setpoints may be sent (refuse: no violation; clamp: always True).
        mode: ``refuse`` or ``clamp``.
        rate_hz: cycle rate of the setpoints [Hz].
        times: (N,) time of every cycle [s], from the trajectory's first time;
            clamp mode may add cycles after the end to bring drives to rest.
        setpoints: drive -> (N,) safe positions [rad or m], read-only; None when refused.
        violations: every violating (refuse) or changed (clamp) sample, by drive then index.
        input_cycles: cycles of the resampled targets (clamp mode's cycles to rest come after them);
            0 when not known (a Preflight made by hand).
    """

    ok: bool
    mode: Mode
    rate_hz: float
    times: np.ndarray
    setpoints: Optional[Mapping[str, np.ndarray]]
    violations: tuple[Violation, ...]
    input_cycles: int = 0


# --------------------------------------------------------------------------- limiter
def stopping_velocity(distance: float, max_acceleration: float, dt: float) -> float:
    """Highest speed [unit/s] for the next cycle from which a drive can still stop within ``distance``.

    Exact for the discrete profile: this cycle moves ``v * dt``, then every
    cycle the speed drops by at most ``max_acceleration * dt`` until 0; the
    sum of those moves equals ``distance`` [unit] at the returned ``v``.
    Returns 0 for ``distance <= 0``.
    """
    if not distance > 0:
        return 0.0
    step = max_acceleration * dt  # speed change per cycle
    h = step * dt  # distance unit of the profile
    m = distance / h
    # Largest n with n (n + 1) / 2 <= m: a profile of n + 1 cycles at speeds (n + f), ..., f times step.
    n = int((math.sqrt(1.0 + 8.0 * m) - 1.0) / 2.0)
    while n * (n + 1) / 2 > m:
        n -= 1
    while (n + 1) * (n + 2) / 2 <= m:
        n += 1
    f = (m - n * (n + 1) / 2) / (n + 1)
    return (n + min(max(f, 0.0), 1.0)) * step


def stopping_distance(velocity: float, max_acceleration: float, dt: float) -> float:
    """Distance [unit] a drive whose last step moved at ``velocity`` [unit/s] covers until rest, its speed
    dropping by ``max_acceleration * dt`` [unit/s] every cycle of ``dt`` [s]: the shortest stop.

    The inverse of :func:`stopping_velocity` (the same discrete profile): from ``stopping_distance(v)``
    away the limiter's next speed is ``|v| - max_acceleration * dt``, so it brakes at the limit.
    """
    step = max_acceleration * dt
    u = abs(velocity) / step
    n = math.ceil(u) - 1  # cycles still moving after this one, at speeds (u - 1) ... (u - n) steps
    return step * dt * (n * u - n * (n + 1) / 2) if n > 0 else 0.0


def holds(velocity: float, max_acceleration: float, dt: float) -> bool:
    """True if a drive whose last step moved at ``velocity`` [unit/s] may hold its setpoint from the next
    cycle on: it stops within one cycle ``dt`` [s] inside ``max_acceleration`` [unit/s^2]."""
    return abs(velocity) <= max_acceleration * dt * (1 + REL_TOL)


def _signed_stop(d: float, a: float, dt: float) -> float:
    return math.copysign(stopping_velocity(abs(d), a, dt), d) if d != 0 else 0.0


def _limit_step(
    x: float,
    v: float,
    target: float,
    target_velocity: float,
    vmax: float,
    amax: float,
    dt: float,
    lower: float,
    upper: float,
) -> tuple[float, float, Optional[LimitKind]]:
    """One limiter cycle: (new position, new velocity, the limit that bound it or None)."""
    # Time-optimal tracking of a target moving at target_velocity: close the gap
    # d (seen from the target) as fast as possible without having to overshoot it.
    d = (target - x) - target_velocity * dt
    h = amax * dt * dt
    one_step = abs(d) <= h  # the gap closes in this cycle: land on the target exactly
    want = target_velocity + (d / dt if one_step else _signed_stop(d, amax, dt))
    # Hard limits: speed, acceleration, and staying able to stop inside [lower, upper].
    acc_lo, acc_hi = v - amax * dt, v + amax * dt
    lo, hi = max(acc_lo, -vmax), min(acc_hi, vmax)
    if lo > hi:  # the previous speed was above vmax: slow down as hard as allowed
        lo = hi = min(max(0.0, acc_lo), acc_hi) if v > 0 else max(min(0.0, acc_hi), acc_lo)
    stop_hi = stopping_velocity(upper - x, amax, dt) if math.isfinite(upper) else math.inf
    stop_lo = -stopping_velocity(x - lower, amax, dt) if math.isfinite(lower) else -math.inf
    s_lo, s_hi = max(lo, stop_lo), min(hi, stop_hi)
    if s_lo > s_hi:  # cannot stay stoppable (bad previous state): brake as hard as allowed
        s_lo = s_hi = lo if stop_hi < lo else hi
    new_v = min(max(want, s_lo), s_hi)
    bound: Optional[LimitKind] = None
    if abs(new_v - want) > 1e-12 * vmax:  # round-off of the bounds does not count as binding
        bound = "velocity" if abs(new_v) >= vmax * (1 - 1e-12) else "acceleration"
    if bound is None and one_step:
        new_x = float(target)  # land exactly on it (also what a feasible input keeps unchanged)
    else:
        new_x = x + new_v * dt
    new_x = min(max(new_x, lower), upper)
    return new_x, (new_x - x) / dt, bound


def rate_limit(
    previous: float,
    target: float,
    max_velocity: float,
    max_acceleration: float,
    previous_velocity: float,
    dt: float,
    *,
    target_velocity: float = 0.0,
    lower: float = -math.inf,
    upper: float = math.inf,
) -> tuple[float, float]:
    """One cycle of a velocity- and acceleration-limited tracker, for the online loop.

    Args:
        previous: last setpoint sent [rad or m].
        target: where the drive should go [rad or m].
        max_velocity: speed limit [unit/s], > 0.
        max_acceleration: acceleration limit [unit/s^2], > 0.
        previous_velocity: ``(previous - the one before) / dt`` [unit/s].
        dt: cycle time [s], > 0.
        target_velocity: how fast the target moves [unit/s] (0 for a fixed set point).
        lower, upper: position limits [unit]; the output stays inside them and
            never moves so fast towards one that it could not stop before it.

    Returns:
        (setpoint [unit], its velocity ``(setpoint - previous) / dt`` [unit/s]).
        Given a previous state within the limits, ``|velocity| <= max_velocity``
        and ``|velocity - previous_velocity| / dt <= max_acceleration``; a step
        of the target is reached, at rest, in the minimum time such a profile
        allows (to within one cycle), without overshoot.
    """
    if not (dt > 0 and max_velocity > 0 and max_acceleration > 0):
        raise ValueError(f"dt, max_velocity and max_acceleration must be > 0, got {dt}, {max_velocity}, {max_acceleration}")
    x, v, _ = _limit_step(
        float(previous), float(previous_velocity), float(target), float(target_velocity),
        float(max_velocity), float(max_acceleration), float(dt), float(lower), float(upper),
    )
    return x, v


# --------------------------------------------------------------------------- preflight
def cycle_times(t0: float, t1: float, rate_hz: float) -> np.ndarray:
    """Cycle times from ``t0`` at ``rate_hz`` covering [t0, t1] [s]: the last one is at or just past ``t1``."""
    dt = 1.0 / rate_hz
    n = int(math.ceil((t1 - t0) * rate_hz - 1e-9)) + 1
    return t0 + np.arange(max(n, 1)) * dt


def check_bounds(times: np.ndarray, rate_hz: float, max_duration_s: float = MAX_DURATION_S) -> None:
    """Raise :class:`BoundsError` if ``times`` [s] span more than ``max_duration_s`` [s] or ``rate_hz`` is out of range.

    Costs nothing: a replay resamples at the rate, so its memory and time grow with duration x rate.
    """
    lo, hi = RATE_HZ_RANGE
    if not lo <= rate_hz <= hi:
        raise BoundsError(f"rate {rate_hz:g} Hz is outside {lo:g}..{hi:g} Hz")
    span = float(times[-1] - times[0]) if len(times) else 0.0
    if span > max_duration_s:
        raise BoundsError(
            f"the trajectory lasts {span:.6g} s, more than loop.max_duration_s = {max_duration_s:g} s "
            f"({span * rate_hz:.3g} cycles at {rate_hz:g} Hz); split it or raise the limit"
        )


def snap_to_limits(x: np.ndarray, lim: ActuatorLimits) -> np.ndarray:
    """``x`` [unit] with values at most ``lim.tolerance`` outside [min, max] moved onto the limit (others kept)."""
    near_lo = (x < lim.min) & (x >= lim.min - lim.tolerance)
    near_hi = (x > lim.max) & (x <= lim.max + lim.tolerance)
    return np.where(near_lo, lim.min, np.where(near_hi, lim.max, x))


def _first_violation(x: np.ndarray, lim: ActuatorLimits, dt: float) -> list[Optional[LimitKind]]:
    """Per sample, the first limit (position, velocity, acceleration) the sequence breaks there."""
    n = len(x)
    span = lim.max - lim.min
    pos_bad = (x < lim.min - REL_TOL * span) | (x > lim.max + REL_TOL * span)
    v = np.zeros(n)
    v[1:] = np.diff(x) / dt
    a = np.zeros(n)
    a[1:] = np.diff(v) / dt
    vel_bad = np.abs(v) > lim.max_velocity * (1 + REL_TOL)
    acc_bad = np.abs(a) > lim.max_acceleration * (1 + REL_TOL)
    # After the last setpoint the drive holds: it must stop within one cycle.
    if n and not holds(float(v[-1]), lim.max_acceleration, dt):
        acc_bad[-1] = True
    out: list[Optional[LimitKind]] = []
    for p, vb, ab in zip(pos_bad, vel_bad, acc_bad):
        out.append("position" if p else "velocity" if vb else "acceleration" if ab else None)
    return out


def _clamp(x: np.ndarray, lim: ActuatorLimits, dt: float) -> tuple[np.ndarray, list[Optional[LimitKind]]]:
    """Clip positions, then rate-limit sample by sample; adds cycles at the end until at rest."""
    r = np.clip(x, lim.min, lim.max)
    out: list[float] = []
    bounds: list[Optional[LimitKind]] = []
    pos, vel = float(r[0]), 0.0
    for k in range(len(r)):
        rv = (r[k] - r[k - 1]) / dt if k else 0.0
        pos, vel, b = _limit_step(
            pos, vel, float(r[k]), float(rv), lim.max_velocity, lim.max_acceleration, dt, lim.min, lim.max
        )
        out.append(pos)
        bounds.append(b)
    out.extend(_settle(pos, vel, float(r[-1]), lim.max_velocity, lim.max_acceleration, dt, lim, MAX_TAIL_CYCLES))
    return np.asarray(out), bounds


def _settle(
    pos: float, vel: float, goal: float, vmax: float, amax: float, dt: float, lim: ActuatorLimits, max_cycles: int
) -> list[float]:
    """The limiter's setpoints from (pos, vel) until at rest on ``goal`` (at most ``max_cycles``)."""
    out: list[float] = []
    for _ in range(max_cycles):
        # Done once on the goal and slow enough to stop within one cycle (the drive then holds).
        if abs(pos - goal) <= CHANGE_TOL and holds(vel, amax, dt):
            break
        pos, vel, _b = _limit_step(pos, vel, goal, 0.0, vmax, amax, dt, lim.min, lim.max)
        out.append(pos)
    return out


def move_time(distance: float, max_velocity: float, max_acceleration: float) -> float:
    """Time [s] of a rest-to-rest move over ``distance`` [unit] at the limits [unit/s, unit/s^2] (trapezoid)."""
    d, v, a = abs(distance), max_velocity, max_acceleration
    return d / v + v / a if d > v * v / a else 2.0 * math.sqrt(d / a)


def _move_limits(lim: ActuatorLimits, dt: float, margin: bool = True) -> tuple[float, float]:
    """(vmax, amax) for a planned move: one count per cycle of margin, so rounded counts stay within the limits.

    Rounding moves each setpoint by at most half a count: a speed by one count per
    cycle, an acceleration by two counts per cycle squared. Never below half the limit.
    Without ``margin``, the limits themselves (what the pre-flight checks, in SI).
    """
    if not margin:
        return lim.max_velocity, lim.max_acceleration
    q = lim.resolution
    return max(lim.max_velocity - q / dt, 0.5 * lim.max_velocity), max(lim.max_acceleration - 2 * q / dt**2, 0.5 * lim.max_acceleration)


def move_to(
    start: float, goal: float, lim: ActuatorLimits, dt: float, start_velocity: float = 0.0, margin: bool = True
) -> np.ndarray:
    """Setpoints [unit] one cycle ``dt`` [s] apart from ``start`` (moving at ``start_velocity`` [unit/s]) to rest on ``goal``.

    The limiter of :func:`preflight` (with :func:`_move_limits`' count margin unless ``margin`` is
    False): no step breaks a limit, the last setpoint is ``goal`` and the drive can hold it. Both
    ends must lie inside [min, max]. Empty when already at rest on the goal.
    """
    if not (lim.min <= start <= lim.max and lim.min <= goal <= lim.max):
        raise ValueError(f"a move from {start} to {goal} leaves [{lim.min}, {lim.max}]")
    vmax, amax = _move_limits(lim, dt, margin)
    cycles = int(math.ceil((move_time(goal - start, vmax, amax) + 2 * vmax / amax) / dt)) + 10
    return np.asarray(_settle(float(start), float(start_velocity), float(goal), vmax, amax, dt, lim, cycles), dtype=float)


def stop_ramp(position: float, velocity: float, lim: ActuatorLimits, dt: float) -> np.ndarray:
    """Setpoints [unit] one cycle ``dt`` [s] apart that bring a drive from ``position`` [unit], whose last
    step moved at ``velocity`` [unit/s], to rest: the shortest stop within the limits.

    :func:`move_to` (the limiter, with its count margin) from the current state to where braking at the
    acceleration limit ends (:func:`stopping_distance`), then that rest position once more, so that the
    last step before a disable is still (velocity 0). Empty when the drive may hold where it is
    (:func:`holds`, the pre-flight's rule for the last setpoint).

    Setpoints braking towards a position limit at the acceleration limit itself (clamp mode's, or a
    trajectory's) leave no room for the margin: then the ramp brakes at the limit, as they would have
    (in counts, the trajectory's own rounding: README's count margin). A state the limiter allowed can
    always stop inside [min, max] that way; the rest position is clipped there against round-off.
    """
    if holds(velocity, lim.max_acceleration, dt):
        return np.empty(0)
    # A setpoint a hair outside the limits (within their tolerance, on the start move) is where the ramp begins.
    wide = replace(lim, min=min(lim.min, position), max=max(lim.max, position))
    for margin in (True, False):
        _vmax, amax = _move_limits(lim, dt, margin)
        rest = position + math.copysign(stopping_distance(velocity, amax, dt), velocity)
        if wide.min <= rest <= wide.max:
            break
    rest = min(max(rest, wide.min), wide.max)
    ramp = move_to(position, rest, wide, dt, start_velocity=velocity, margin=margin)
    return np.append(ramp, rest)


def plan_stop(state: Mapping[str, tuple[float, float]], limits: Mapping[str, ActuatorLimits], rate_hz: float) -> dict[str, np.ndarray]:
    """Every drive's :func:`stop_ramp` [unit], from ``state``: drive -> (last setpoint [unit], its velocity [unit/s]).

    The ramps have one length: a drive at rest before the slowest holds its rest position. Empty
    arrays when every drive may hold where it is. ``rate_hz``: cycle rate [Hz].
    """
    dt = 1.0 / rate_hz
    ramps = {name: stop_ramp(x, v, limits[name], dt) for name, (x, v) in state.items()}
    n = max((len(r) for r in ramps.values()), default=0)
    out = {}
    for name, r in ramps.items():
        arr = np.concatenate([r, np.full(n - len(r), r[-1] if len(r) else state[name][0])])
        arr.setflags(write=False)
        out[name] = arr
    return out


@dataclass(frozen=True)
class StartPlan:
    """Result of :func:`plan_start`.

    Attributes:
        ok: the run may start (every drive inside its limits, and close enough or moved).
        setpoints: drive -> the move to the first sample, then the setpoints [unit], read-only;
            None when refused.
        cycles_added: cycles of that move (0 when every drive rests on its first sample).
        drives: drive -> ``actual``, ``first`` [unit], ``distance`` (first - actual) [unit],
            ``move_s`` (a move at the limits) [s], ``within_tolerance``, ``inside_limits``.
    """

    ok: bool
    setpoints: Optional[Mapping[str, np.ndarray]]
    cycles_added: int
    drives: Mapping[str, Mapping[str, float | bool]]


def plan_start(
    actual: Mapping[str, float],
    setpoints: Mapping[str, np.ndarray],
    limits: Mapping[str, ActuatorLimits],
    rate_hz: float,
    tolerance: float,
    move: bool,
) -> StartPlan:
    """Join where the drives are to where the setpoints start, through the limiter.

    Args:
        actual: drive -> its actual position, read from the drive after enabling [unit].
        setpoints: drive -> the pre-flight checked setpoints [unit] (the drive at rest at the first).
        limits: drive -> its :class:`ActuatorLimits`.
        rate_hz: cycle rate [Hz].
        tolerance: largest |first - actual| [unit] started without asking (``loop.start_tolerance``).
        move: start from any distance (``--move-to-start``); else refuse beyond ``tolerance``.

    A drive outside its limits (by more than their ``tolerance``) is always refused: no
    move may start there. Otherwise, even within ``tolerance``, the way from ``actual`` to
    the first sample is :func:`move_to`'s (never a jump), every drive then holds its first
    sample until the slowest arrives, and the setpoints follow.
    """
    dt = 1.0 / rate_hz
    report: dict[str, dict[str, float | bool]] = {}
    for name, x in setpoints.items():
        lim, a, first = limits[name], float(actual[name]), float(x[0])
        inside = lim.min - lim.tolerance <= a <= lim.max + lim.tolerance
        report[name] = {
            "actual": a, "first": first, "distance": first - a,
            "move_s": move_time(first - a, lim.max_velocity, lim.max_acceleration),
            "within_tolerance": abs(first - a) <= tolerance, "inside_limits": inside,
        }
    ok = all(r["inside_limits"] for r in report.values()) and (move or all(r["within_tolerance"] for r in report.values()))
    if not ok:
        return StartPlan(False, None, 0, MappingProxyType(report))
    moves = {}
    for name, x in setpoints.items():
        a, lim = float(actual[name]), limits[name]
        # A start a hair outside the limits (within their tolerance) is where the move begins, not a jump onto them.
        wide = replace(lim, min=min(lim.min, a), max=max(lim.max, a))
        moves[name] = move_to(a, float(x[0]), wide, dt)
    n = max(len(m) for m in moves.values())
    out = {}
    for name, x in setpoints.items():
        m = moves[name]
        arr = np.concatenate([m, np.full(n - len(m), float(x[0])), np.asarray(x, dtype=float)])
        arr.setflags(write=False)
        out[name] = arr
    return StartPlan(True, MappingProxyType(out), n, MappingProxyType(report))


def start_table(plan: StartPlan, tolerance: float) -> str:
    """The drives of a refused :class:`StartPlan` as text: where each is, where the setpoints start, how far."""
    lines = [f"  {'drive':<10} {'actual':>12} {'first':>12} {'distance':>12}  move at the limits"]
    for name, r in plan.drives.items():
        note = "" if r["inside_limits"] else "  OUTSIDE its limits: move it inside by hand first"
        if r["inside_limits"] and not r["within_tolerance"]:
            note = f"  beyond the start tolerance {tolerance:g}"
        lines.append(f"  {name:<10} {r['actual']:>12.6g} {r['first']:>12.6g} {r['distance']:>12.6g}  {r['move_s']:.3g} s{note}")
    return "\n".join(lines)


def preflight(
    times: np.ndarray,
    targets: Mapping[str, np.ndarray],
    limits: Mapping[str, ActuatorLimits],
    rate_hz: float,
    mode: Mode = "refuse",
    max_duration_s: float = MAX_DURATION_S,
) -> Preflight:
    """Resample targets at the cycle rate and check (or clamp) them against the drives' limits.

    Args:
        times: (T,) strictly increasing sample times of the targets [s].
        targets: drive name -> (T,) target positions [rad or m]; every name needs limits.
        limits: drive name -> its :class:`ActuatorLimits`.
        rate_hz: cycle rate of the loop [Hz]; targets are linearly interpolated
            at ``times[0] + k / rate_hz`` (held after the end).
        mode: ``refuse``: ``ok`` is False if any sample breaks a limit, every
            such sample is listed, no setpoints. ``clamp``: positions are
            clipped into [min, max], then velocity and acceleration limited
            sample by sample (the output never exceeds them); every sample that
            changed is listed and ``ok`` is True.
            Either way, a target at most ``tolerance`` outside [min, max] is
            first clipped onto the limit without being reported.
        max_duration_s: longest trajectory accepted [s].

    Raises:
        BoundsError: the trajectory spans more than ``max_duration_s`` or the rate is
            outside ``RATE_HZ_RANGE`` (checked before resampling allocates anything).
        ValueError: bad arguments (shapes, non-finite values, unknown drives, mode).
    """
    if mode not in ("refuse", "clamp"):
        raise ValueError(f"mode must be 'refuse' or 'clamp', got {mode!r}")
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or len(t) == 0 or not np.all(np.isfinite(t)):
        raise ValueError(f"times must be a non-empty 1-D array of finite numbers, got shape {t.shape}")
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("times must be strictly increasing")
    missing = [n for n in targets if n not in limits]
    if missing:
        raise ValueError(f"no limits for {', '.join(missing)}; drives with limits: {', '.join(limits) or 'none'}")
    if not targets:
        raise ValueError("no targets")
    check_bounds(t, float(rate_hz), max_duration_s)
    dt = 1.0 / float(rate_hz)
    grid = cycle_times(float(t[0]), float(t[-1]), float(rate_hz))
    resampled: dict[str, np.ndarray] = {}
    for name, values in targets.items():
        y = np.asarray(values, dtype=float)
        if y.shape != t.shape:
            raise ValueError(f"targets[{name!r}] has shape {y.shape}, times {t.shape}")
        if not np.all(np.isfinite(y)):
            raise ValueError(f"targets[{name!r}] has non-finite values")
        resampled[name] = snap_to_limits(np.interp(grid, t, y), limits[name])

    violations: list[Violation] = []
    clamped: dict[str, np.ndarray] = {}
    for name, x in resampled.items():
        lim = limits[name]
        kinds = _first_violation(x, lim, dt)
        safe, bounds = _clamp(x, lim, dt)
        clamped[name] = safe
        for k in range(len(x)):
            if mode == "refuse":
                kind = kinds[k]
            else:
                changed = abs(safe[k] - x[k]) > CHANGE_TOL
                kind = (kinds[k] or bounds[k] or "acceleration") if changed else None
            if kind is not None:
                violations.append(Violation(name, k, float(grid[k]), float(x[k]), float(safe[k]), kind))

    if mode == "refuse":
        ok = not violations
        setpoints = {n: v.copy() for n, v in resampled.items()} if ok else None
        out_times = grid
    else:
        ok = True
        n = max(len(v) for v in clamped.values())
        out_times = float(t[0]) + np.arange(n) * dt
        setpoints = {k: np.concatenate([v, np.full(n - len(v), v[-1])]) for k, v in clamped.items()}
    out_times.setflags(write=False)
    if setpoints is not None:
        for arr in setpoints.values():
            arr.setflags(write=False)
    return Preflight(
        ok=ok,
        mode=mode,
        rate_hz=float(rate_hz),
        times=out_times,
        setpoints=MappingProxyType(setpoints) if setpoints is not None else None,
        violations=tuple(violations),
        input_cycles=len(grid),
    )


def violations_table(pre: Preflight, max_lines: int = 20) -> str:
    """The violations of ``pre`` as text: one line per sample, at most ``max_lines``, then a count of the rest."""
    if not pre.violations:
        return f"no violations ({pre.mode}, {len(pre.times)} cycles at {pre.rate_hz:g} Hz)"
    verb = "violate a limit" if pre.mode == "refuse" else "were changed by clamping"
    lines = [f"{len(pre.violations)} sample(s) {verb}:"]
    width = max(len("actuator"), *(len(v.actuator) for v in pre.violations[:max_lines]))
    lines.append(f"  {'actuator':<{width}}  {'index':>6}  {'time [s]':>9}  {'target':>12}  {'clamped':>12}  limit")
    for v in pre.violations[:max_lines]:
        lines.append(
            f"  {v.actuator:<{width}}  {v.index:>6d}  {v.time:>9.4f}  {v.value:>12.6g}  {v.clamped:>12.6g}  {v.limit}"
        )
    rest = len(pre.violations) - max_lines
    if rest > 0:
        by_drive: dict[str, int] = {}
        for v in pre.violations[max_lines:]:
            by_drive[v.actuator] = by_drive.get(v.actuator, 0) + 1
        lines.append(f"  ... and {rest} more ({', '.join(f'{k}: {n}' for k, n in by_drive.items())})")
    return "\n".join(lines)


#: Changed samples (and intervals of them) hil.json's "clamp" lists per drive; the counts cover every one.
MAX_LISTED = 1000


def clamp_report(pre: Preflight, units: Mapping[str, str], max_listed: int = MAX_LISTED) -> dict:
    """hil.json's "clamp": what clamp mode changed, per drive, in each drive's unit (``units``: drive -> "m" or "rad").

    Per drive: ``changed`` (every sample that differs from the resampled target, the count covers all),
    ``by_limit`` (how many per limit that bound them), ``worst`` (the largest |clamped - original|: its
    cycle index, time [s], original, clamped, change, limit; None if nothing changed), ``first_s`` and
    ``last_s``, ``intervals`` ([first_s, last_s, samples] of each run of consecutive changed cycles) and
    ``samples`` ({index, time_s, original, clamped, limit} in time order), both at most ``max_listed``
    with ``intervals_not_listed`` and ``samples_not_listed`` counting the rest. ``cycles_added_after_end``:
    cycles clamp mode appended to bring drives to rest at the last target (not changed samples: new ones).
    """
    by_drive: dict[str, list[Violation]] = {name: [] for name in units}
    for v in pre.violations:
        by_drive.setdefault(v.actuator, []).append(v)
    drives: dict[str, dict] = {}
    for name, vs in by_drive.items():
        counts = {kind: 0 for kind in ("position", "velocity", "acceleration")}
        for v in vs:
            counts[v.limit] += 1
        worst = max(vs, key=lambda v: abs(v.clamped - v.value), default=None)
        runs: list[list[float]] = []
        prev = -2
        for v in vs:
            if v.index == prev + 1:
                runs[-1][1] = v.time
                runs[-1][2] += 1
            else:
                runs.append([v.time, v.time, 1])
            prev = v.index
        drives[name] = {
            "unit": units.get(name, ""),
            "changed": len(vs),
            "by_limit": counts,
            "worst": None if worst is None else {
                "index": worst.index, "time_s": worst.time, "original": worst.value, "clamped": worst.clamped,
                "change": worst.clamped - worst.value, "limit": worst.limit,
            },
            "first_s": vs[0].time if vs else None,
            "last_s": vs[-1].time if vs else None,
            "intervals": [[a, b, int(n)] for a, b, n in runs[:max_listed]],
            "intervals_not_listed": max(len(runs) - max_listed, 0),
            "samples": [{"index": v.index, "time_s": v.time, "original": v.value, "clamped": v.clamped, "limit": v.limit}
                        for v in vs[:max_listed]],
            "samples_not_listed": max(len(vs) - max_listed, 0),
        }
    n_in = pre.input_cycles or len(pre.times)
    return {
        "rate_hz": pre.rate_hz,
        "cycles": n_in,
        "cycles_added_after_end": len(pre.times) - n_in,
        "changed": len(pre.violations),
        "listed_per_drive_at_most": max_listed,
        "drives": drives,
    }


def clamp_summary_lines(report: dict, where: str = "hil.json") -> list[str]:
    """What :func:`clamp_report` found, for a terminal: a count, then per drive its count and worst change."""
    drives = report["drives"]
    hit = {k: d for k, d in drives.items() if d["changed"]}
    if not hit:
        lines = [f"clamp: no setpoint changed: all {report['cycles']} cycles were within the drives' limits"]
    else:
        cut = any(d["samples_not_listed"] for d in hit.values())
        listed = (f"the first {report['listed_per_drive_at_most']} per drive listed" if cut else "every one listed")
        lines = [f"clamp: {report['changed']} setpoint(s) of {report['cycles']} cycles changed to stay within the limits of "
                 f"{len(hit)} of {len(drives)} drive(s) ({listed} in {where} \"clamp\"):"]
        width = max(len(k) for k in hit)
        for name, d in hit.items():
            w, u = d["worst"], d["unit"]
            kinds = ", ".join(f"{k} {n}" for k, n in d["by_limit"].items() if n)
            lines.append(f"  {name:<{width}}  {d['changed']} changed ({kinds}) between {d['first_s']:.3f} s and {d['last_s']:.3f} s; "
                         f"worst {abs(w['change']):.6g} {u} at {w['time_s']:.3f} s: {w['original']:.6g} {u} -> {w['clamped']:.6g} {u}")
    if report["cycles_added_after_end"]:
        lines.append(f"  {report['cycles_added_after_end']} cycle(s) added after the end to bring the drives to rest")
    return lines
