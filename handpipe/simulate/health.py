"""Physics health of a run: how far the simulation strayed from its own model.

Measured at every control step (not only at the recorded samples) and reduced
at the end of the run:

* joint-limit overshoot [rad]: how far a joint went past its limits;
* coupling error [rad]: ``|q_f - (ratio q_l + offset)|`` of every coupling;
* penetration [m]: the deepest overlap of any two bodies (Bullet's negative
  contact distance);
* contact force: the total normal force on the hand [N], and on each object
  over its weight (at standard gravity, so that the ratio is defined without
  gravity too);
* one-step changes of the hand's total contact force [N], of every tendon's
  tension [N] and of every joint velocity [rad/s];
* the stretch of inextensible tendons [m] (tension over the stiffness dynamics gave them);
* energy created in free motion [J]: while nothing touches the hand and its
  base stands still, the hand's kinetic plus gravitational energy can change
  only by the work of the joint torques handpipe applied; what it gains beyond
  that came from the engine (constraint drift, integration).

:class:`HealthRecorder` keeps per-step rows in preallocated arrays (cheap in
the step loop); :meth:`HealthRecorder.health` reduces them to a
:class:`PhysicsHealth`, whose worst cases carry the time and the joint,
coupling, tendon or body pair where they happened. The thresholds a run must
meet are :mod:`handpipe.simulate.physics_checks`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from handpipe.simulate.world import ContactSummary

#: Standard gravity [m/s^2]: an object's weight for the contact-force ratio.
STANDARD_GRAVITY = 9.80665


@dataclass(frozen=True)
class Worst:
    """The worst value of one health quantity over a run: where and when it happened."""

    value: float
    time: Optional[float] = None  # [s]; None when nothing happened (value 0)
    where: Optional[str] = None  # joint, coupling, tendon or body pair

    def as_dict(self) -> dict:
        return {"value": float(self.value), "time_s": self.time, "where": self.where}


@dataclass(frozen=True)
class PhysicsHealth:
    """Worst cases of a run (SI) and the per-name worsts (joint, coupling, tendon, object)."""

    limit_overshoot_rad: Worst
    coupling_error_rad: Worst
    penetration_m: Worst
    hand_contact_force_n: Worst
    object_force_ratio: Worst
    contact_force_step_n: Worst
    tension_step_n: Worst
    velocity_step_rad_s: Worst
    energy_gain_j: Worst
    inextensible_stretch_m: Worst
    per_joint_overshoot_rad: dict[str, float] = field(default_factory=dict)
    per_coupling_error_rad: dict[str, float] = field(default_factory=dict)
    per_object_force_ratio: dict[str, float] = field(default_factory=dict)
    per_tendon_step_n: dict[str, float] = field(default_factory=dict)
    free_motion_s: float = 0.0  # how long the energy bookkeeping covered [s]

    def worst(self) -> dict[str, Worst]:
        """The run-wide worst cases by name."""
        return {
            "limit_overshoot_rad": self.limit_overshoot_rad,
            "coupling_error_rad": self.coupling_error_rad,
            "penetration_m": self.penetration_m,
            "hand_contact_force_n": self.hand_contact_force_n,
            "object_force_ratio": self.object_force_ratio,
            "contact_force_step_n": self.contact_force_step_n,
            "tension_step_n": self.tension_step_n,
            "velocity_step_rad_s": self.velocity_step_rad_s,
            "energy_gain_j": self.energy_gain_j,
            "inextensible_stretch_m": self.inextensible_stretch_m,
        }


class HealthRecorder:
    """Per-step rows of one run, kept for :meth:`health`.

    Args:
        steps: control steps of the run (rows ``steps + 1``).
        dt: control step [s].
        joint_names, limits: the hand's joints and their limits (n, 2) [rad].
        couplings: (name, leader index, follower index, ratio, offset [rad]).
        tendon_names: tendons (the tension rows' columns).
        object_names, object_masses: scene objects and their masses [kg].
        energy: keep the rows the energy bookkeeping needs (a fixed-base hand).
        inextensible_k: per tendon, the stiffness dynamics gave an inextensible tendon
            [N/m], NaN for an elastic one.
    """

    def __init__(
        self,
        *,
        steps: int,
        dt: float,
        joint_names: Sequence[str],
        limits: np.ndarray,
        couplings: Sequence[tuple[str, int, int, float, float]],
        tendon_names: Sequence[str],
        object_names: Sequence[str],
        object_masses: Sequence[float],
        energy: bool,
        inextensible_k: Sequence[float] | np.ndarray = (),
    ):
        rows = steps + 1
        n, m, no = len(joint_names), len(tendon_names), len(object_names)
        self.dt = dt
        self.joint_names = tuple(joint_names)
        self.limits = np.asarray(limits, dtype=float)
        self.couplings = tuple(couplings)
        self.tendon_names = tuple(tendon_names)
        self.object_names = tuple(object_names)
        self.weights = np.asarray(object_masses, dtype=float) * STANDARD_GRAVITY
        self.q = np.empty((rows, n))
        self.qd = np.empty((rows, n))
        self.f = np.zeros((rows, m))
        self.hand_force = np.zeros(rows)
        self.obj_force = np.zeros((rows, no))
        self.depth = np.zeros(rows)
        self.depth_pair: dict[int, tuple[str, str]] = {}  # row -> the bodies of its deepest overlap
        self.energy = energy
        self.e_mech = np.full(rows, np.nan)  # kinetic + gravitational [J]
        self.work = np.zeros(rows)  # work of the applied torques over the step from this row [J]
        self.free = np.zeros(rows, dtype=bool)  # nothing touches the hand and the base is still
        self.inext_k = np.asarray(inextensible_k, dtype=float).reshape(-1)
        self.rows = 0

    def observe(self, k: int, q: np.ndarray, qd: np.ndarray, contacts: ContactSummary) -> None:
        """Row k: the state at step k and the contacts the engine reported for it."""
        self.q[k] = q
        self.qd[k] = qd
        self.hand_force[k] = contacts.hand_force
        self.obj_force[k] = contacts.object_forces
        self.depth[k] = contacts.depth
        if contacts.pair is not None and contacts.depth > 0:
            self.depth_pair[k] = contacts.pair
        self.rows = k + 1

    def tensions(self, k: int, f: np.ndarray) -> None:
        """The tensions [N] that acted over the step from row k."""
        self.f[k] = f

    def mechanics(self, k: int, energy: float, work: float, free: bool) -> None:
        """Row k's kinetic + gravitational energy [J], the torques' work over its step [J],
        and whether the row is in free motion."""
        self.e_mech[k] = energy
        self.work[k] = work
        self.free[k] = free

    # ------------------------------------------------------------------ reduce
    def _time(self, k: int) -> float:
        return float(k * self.dt)

    def health(self) -> PhysicsHealth:
        """The run's worst cases from the rows observed so far."""
        r = self.rows
        q, qd, f = self.q[:r], self.qd[:r], self.f[:r]
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        over = np.maximum(np.maximum(lo - q, q - hi), 0.0)
        limit = _worst_of(over, self.joint_names, self._time)
        cpl_names = [c[0] for c in self.couplings]
        if self.couplings:
            err = np.column_stack([np.abs(q[:, fo] - (ratio * q[:, le] + off)) for _, le, fo, ratio, off in self.couplings])
        else:
            err = np.zeros((r, 0))
        coupling = _worst_of(err, cpl_names, self._time)
        depth = self.depth[:r]
        kd = int(np.argmax(depth)) if r else 0
        if r and depth[kd] > 0:
            a, b = self.depth_pair[kd]
            pen = Worst(float(depth[kd]), self._time(kd), f"{a} / {b}")
        else:
            pen = Worst(0.0)
        hand_f = self.hand_force[:r]
        kh = int(np.argmax(hand_f)) if r else 0
        hand = Worst(float(hand_f[kh]), self._time(kh), "hand") if r and hand_f[kh] > 0 else Worst(0.0)
        ratio = self.obj_force[:r] / self.weights[None, :] if len(self.weights) else np.zeros((r, 0))
        obj = _worst_of(ratio, self.object_names, self._time)
        d_hand = np.abs(np.diff(hand_f))[:, None]
        force_step = _worst_of(d_hand, ("hand",), lambda k: self._time(k + 1))
        tension_step = _worst_of(np.abs(np.diff(f, axis=0)), self.tendon_names, lambda k: self._time(k + 1))
        vel_step = _worst_of(np.abs(np.diff(qd, axis=0)), self.joint_names, lambda k: self._time(k + 1))
        energy, free_s = self._energy_gain(r)
        inext = np.isfinite(self.inext_k) if self.inext_k.size == f.shape[1] else np.zeros(f.shape[1], dtype=bool)
        stretch = f[:, inext] / self.inext_k[inext][None, :] if inext.any() else np.zeros((r, 0))
        return PhysicsHealth(
            limit_overshoot_rad=limit, coupling_error_rad=coupling, penetration_m=pen, hand_contact_force_n=hand,
            object_force_ratio=obj, contact_force_step_n=force_step, tension_step_n=tension_step,
            velocity_step_rad_s=vel_step, energy_gain_j=energy,
            inextensible_stretch_m=_worst_of(stretch, [n for n, i in zip(self.tendon_names, inext) if i], self._time),
            per_joint_overshoot_rad=_per_name(over, self.joint_names),
            per_coupling_error_rad=_per_name(err, cpl_names),
            per_object_force_ratio=_per_name(ratio, self.object_names),
            per_tendon_step_n=_per_name(np.abs(np.diff(f, axis=0)), self.tendon_names),
            free_motion_s=free_s,
        )

    def _energy_gain(self, r: int) -> tuple[Worst, float]:
        """The most energy [J] the hand gained beyond the applied torques' work over a stretch
        of free motion, and the free-motion time covered [s].

        Over a free step k -> k+1 the residual is ``E[k+1] - E[k] - W[k]``; the
        gain is the largest running sum of residuals within one free stretch
        (a stretch restarts the sum: a contact may exchange energy with objects).
        """
        if not self.energy or r < 2:
            return Worst(0.0), 0.0
        free = self.free[: r - 1] & self.free[1:r]
        resid = np.where(free, self.e_mech[1:r] - self.e_mech[: r - 1] - self.work[: r - 1], 0.0)
        best, best_k, run = 0.0, -1, 0.0
        for k in np.flatnonzero(free):  # a loop over free steps only; runs are restarted at gaps
            if k == 0 or not free[k - 1]:
                run = 0.0
            run = max(run + resid[k], 0.0)
            if run > best:
                best, best_k = run, int(k) + 1
        w = Worst(float(best), self._time(best_k), "hand") if best_k >= 0 else Worst(0.0)
        return w, float(free.sum() * self.dt)


def _worst_of(values: np.ndarray, names: Sequence[str], time_of) -> Worst:
    """The largest entry of (rows, names) values, with its row's time and its column's name."""
    if values.size == 0:
        return Worst(0.0)
    k, j = np.unravel_index(int(np.argmax(values)), values.shape)
    v = float(values[k, j])
    if not v > 0.0:
        return Worst(0.0)
    return Worst(v, time_of(int(k)), names[int(j)])


def _per_name(values: np.ndarray, names: Sequence[str]) -> dict[str, float]:
    if values.size == 0:
        return {str(n): 0.0 for n in names}
    return {str(n): float(values[:, j].max()) for j, n in enumerate(names)}
