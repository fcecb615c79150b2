"""What a fit's static targets measure on a resolved hand, and the checks that a target names
things the hand has (a joint the tendon crosses, a finger with a tip).

Units are the hand file's: lengths in its ``units``, angles in its ``angles``; tensions in N.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from handpipe.config.fit import Target
from handpipe.errors import ConfigError, Issue
from handpipe.model.resolve import HandSpec
from handpipe.model.templates import ANGLE_SCALE, LENGTH_SCALE


class TargetError(Exception):
    """A target that cannot be measured at these parameters (a posture no tensions hold, statics
    that do not converge); the fit treats it as far off and says so."""


def measure_all(hand: HandSpec, targets: Sequence[Target]) -> np.ndarray:
    """What each static target measures on ``hand`` (NaN for a target that cannot be measured
    there, e.g. a posture no tensions within limits hold), in the hand file's units."""
    from handpipe.model.statics import Statics
    from handpipe.model.tendons import TendonKinematics

    kin = TendonKinematics(hand)
    statics = Statics(kin)
    out = np.full(len(targets), np.nan)
    # Moment arms and excursions over ranges are tendon kinematics alone: every posture they
    # need in one batched evaluation (a table's 35 rows were 70 single calls, 40 % of a fit's
    # evaluation), each target then reads its rows.
    kinematic = [(i, _kinematic_postures(hand, t)) for i, t in enumerate(targets) if _is_kinematic(t)]
    if kinematic:
        L, R = kin.evaluate_batch(np.concatenate([Q for _, Q in kinematic]))
        assert R is not None
        row = 0
        for i, Q in kinematic:
            out[i] = _kinematic_value(hand, targets[i], L[row : row + len(Q)], R[row : row + len(Q)])
            row += len(Q)
    for i, t in enumerate(targets):
        if _is_kinematic(t):
            continue
        try:
            out[i] = _measure(hand, statics, t)
        except TargetError:
            pass
    return out


def _is_kinematic(t: Target) -> bool:
    """A target measured from tendon lengths and moment arms alone (no statics)."""
    return t.range is not None or t.kind == "moment_arm"


def _posture(hand: HandSpec, t: Target) -> np.ndarray:
    """The target's posture [rad] (the tendon set's reference when it names none)."""
    return np.array(hand.postures[t.posture] if t.posture else hand.tendon_set.reference, dtype=float)


def _kinematic_postures(hand: HandSpec, t: Target) -> np.ndarray:
    """The postures (k, n) [rad] a kinematic target is measured at: the range's two ends, or its posture."""
    q = _posture(hand, t)
    if t.range is None:
        return q[None, :]
    ang = ANGLE_SCALE[hand.config.angles]
    j = hand.joint_names.index(str(t.joint))
    Q = np.array([q, q])
    Q[0, j], Q[1, j] = t.range[0] * ang, t.range[1] * ang
    return Q


def _kinematic_value(hand: HandSpec, t: Target, L: np.ndarray, R: np.ndarray) -> float:
    """A kinematic target's value in the hand file's units from the lengths (k, m) [m] and moment
    arms (k, m, n) [m] at :func:`_kinematic_postures`."""
    ls, ang = LENGTH_SCALE[hand.config.units], ANGLE_SCALE[hand.config.angles]
    i = hand.tendon_names.index(str(t.tendon))
    j = hand.joint_names.index(str(t.joint))
    if t.range is not None:
        # R = -dl/dq, so the mean moment arm over [a, b] is (l(a) - l(b)) / (b - a) exactly, and
        # the pull-in over the range is l(a) - l(b): two lengths, no sampling.
        drop = float(L[0, i] - L[1, i])
        return drop / ((t.range[1] - t.range[0]) * ang) / ls if t.kind == "moment_arm" else drop / ls
    return float(R[0, i, j]) / ls


def _measure(hand: HandSpec, statics, t: Target) -> float:
    """A target measured through the statics (excursion at a posture, tension, angle, angle ratio)."""
    ls, ang = LENGTH_SCALE[hand.config.units], ANGLE_SCALE[hand.config.angles]
    q = _posture(hand, t)
    i = hand.tendon_names.index(str(t.tendon)) if t.tendon else -1
    j = hand.joint_names.index(str(t.joint)) if t.joint else -1
    if t.kind == "excursion":
        return float(statics.excursions({"p": q})["p"][i]) / ls
    if t.kind == "tension":
        wrenches = None
        if t.force is not None:
            tip = next(f.tip_name for f in hand.fingers if f.name == t.finger)
            # The tip presses ``force`` on the world: the world pushes back with -force.
            wrenches = {tip: [-t.force[0], -t.force[1], -t.force[2], 0.0, 0.0, 0.0]}
        res = statics.inverse(q, gravity=t.gravity, wrenches=wrenches)
        if not res.feasible or res.tensions is None:
            raise TargetError(res.message)
        return float(res.tensions[i])
    assert t.actuator is not None and t.pull is not None
    slack = [x.name for x in hand.tendons if x.actuator != t.actuator and not hand.tendon_set.actuators[x.actuator].passive]
    res_f = statics.forward({t.actuator: t.pull * ls}, slack=slack)
    if not res_f.converged:
        raise TargetError(f"forward statics did not converge under {t.actuator} pulling {t.pull:g}")
    angle = float(res_f.q[j]) / ang
    if t.kind == "angle":
        return angle
    over = float(res_f.q[hand.joint_names.index(str(t.over))]) / ang
    if over == 0:
        raise TargetError(f"{t.over} does not move under {t.actuator} pulling {t.pull:g}: no ratio")
    return angle / over


def check_targets(hand: HandSpec, targets: Sequence[Target], at: Callable[[int, str, str], Issue]) -> None:
    """Every target's names against ``hand``: unknown names (listing the valid ones), a moment arm,
    excursion range or tension of a tendon at a joint it does not cross, a range outside the
    joint's limits, a finger without that name. ``at(k, field, message)`` makes the issue of
    target k's field (at its line). All problems in one :class:`ConfigError`."""
    from handpipe.model.routing_checks import crossed_joints
    from handpipe.model.tendons import TendonKinematics

    issues = []
    fingers = tuple(f.name for f in hand.fingers)
    for k, t in enumerate(targets):
        for field, valid in (("tendon", hand.tendon_names), ("joint", hand.joint_names), ("over", hand.joint_names),
                             ("posture", tuple(hand.postures)), ("actuator", hand.actuator_names), ("finger", fingers)):
            v = getattr(t, field)
            if v is not None and v not in valid:
                issues.append(at(k, field, f"unknown {field} {v!r}; valid: {', '.join(valid) or '(none)'}"))
    if issues:
        raise ConfigError(issues)
    crossed = crossed_joints(hand, TendonKinematics(hand))
    ang = ANGLE_SCALE[hand.config.angles]
    for k, t in enumerate(targets):
        if t.tendon is not None and t.joint is not None and t.joint not in crossed[t.tendon]:
            issues.append(at(k, "joint", f"tendon {t.tendon!r} does not cross joint {t.joint!r}: it has no moment arm "
                             f"there; it crosses {', '.join(crossed[t.tendon]) or '(no joint)'}"))
        if t.range is not None and t.joint is not None:
            lo, hi = hand.joint_limits[hand.joint_names.index(t.joint)]
            if t.range[0] * ang < lo - 1e-9 or t.range[1] * ang > hi + 1e-9:
                issues.append(at(k, "range", f"range {list(t.range)} leaves joint {t.joint!r}'s limits "
                                 f"[{lo / ang:g}, {hi / ang:g}] {hand.config.angles}"))
    if issues:
        raise ConfigError(issues)
