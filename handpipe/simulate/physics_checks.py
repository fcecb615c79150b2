"""The physics checks of a run: its health (:mod:`handpipe.simulate.health`) against thresholds.

Each check names a worst case of :class:`~handpipe.simulate.health.PhysicsHealth`
and a threshold in SI: the experiment's ``physics_checks`` (in its file's
units) or the default here. A run over a threshold is not a pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional

from handpipe.config.experiment import PhysicsChecks
from handpipe.simulate.health import PhysicsHealth


@dataclass(frozen=True)
class CheckRule:
    """One check: the health quantity it reads, its default [SI] (None: off), and how the
    file's value converts to SI ("length", "angle" or "" for none)."""

    field: str
    health: str
    default: Optional[float]
    unit: str
    what: str
    hint: str = ""


#: Every check, in the order reports list them.
RULES: tuple[CheckRule, ...] = (
    CheckRule("max_limit_overshoot", "limit_overshoot_rad", math.radians(1.0), "angle", "joint past its limit",
              "a light link pushed onto its stop gets past it in one step (Bullet adds a limit constraint only "
              "once a joint is on its limit): raise physics.substeps (e.g. 2)"),
    CheckRule("max_coupling_error", "coupling_error_rad", math.radians(0.5), "angle", "coupling off its ratio",
              "a coupled joint held by a limit or a contact: raise physics.substeps or physics.solver_iterations"),
    CheckRule("max_penetration", "penetration_m", 1e-3, "length", "bodies overlapping",
              "at t = 0: an object placed inside a link; later: a grip pressing harder than "
              "physics.contact_stiffness carries"),
    CheckRule("max_contact_force_ratio", "object_force_ratio", 50.0, "", "contact force on an object over its weight",
              "an object overlapping a link at the start, a fast approach, or a squeeze that the drive forces"),
    CheckRule("max_hand_contact_force", "hand_contact_force_n", None, "", "total contact force on the hand"),
    CheckRule("max_energy_gain", "energy_gain_j", 1e-4, "", "energy gained in free motion without work",
              "the engine made energy: a smaller physics.dt or more substeps"),
    CheckRule("max_inextensible_stretch", "inextensible_stretch_m", 1e-4, "length", "inextensible tendon stretched"),
    CheckRule("max_contact_force_step", "contact_force_step_n", None, "", "one-step change of the hand's contact force"),
    CheckRule("max_tension_step", "tension_step_n", None, "", "one-step change of a tension"),
    CheckRule("max_velocity_step", "velocity_step_rad_s", None, "angle", "one-step change of a joint velocity"),
)


#: What usually makes a check fail, by check name (printed under a failed check).
HINTS: dict[str, str] = {r.field: r.hint for r in RULES}


def thresholds(cfg: PhysicsChecks, length_scale: float, angle_scale: float) -> dict[str, Optional[float]]:
    """Every check's threshold [SI] from the experiment's section (None: not checked)."""
    out: dict[str, Optional[float]] = {}
    for r in RULES:
        v = getattr(cfg, r.field)
        if v is None:
            out[r.field] = r.default
        elif v == "off":
            out[r.field] = None
        else:
            out[r.field] = float(v) * {"length": length_scale, "angle": angle_scale, "": 1.0}[r.unit]
    return out


def evaluate(health: PhysicsHealth, limits: dict[str, Optional[float]]) -> dict[str, Any]:
    """The ``physics`` section of metrics.json: every worst case, the per-name worsts, and the checks.

    ``checks[name]``: value, threshold (None when off), passed, time_s, where.
    ``passed``: every check that is on passed.
    """
    worst = health.worst()
    checks = {}
    for r in RULES:
        w = worst[r.health]
        limit = limits.get(r.field)
        checks[r.field] = {
            "quantity": r.health, "what": r.what, "value": w.value, "threshold": limit,
            "passed": True if limit is None else bool(w.value <= limit), "time_s": w.time, "where": w.where,
        }
    return {
        "passed": all(c["passed"] for c in checks.values()),
        "failed": [name for name, c in checks.items() if not c["passed"]],
        "worst": {k: w.as_dict() for k, w in worst.items()},
        "per_joint_limit_overshoot_rad": health.per_joint_overshoot_rad,
        "per_coupling_error_rad": health.per_coupling_error_rad,
        "per_object_force_ratio": health.per_object_force_ratio,
        "per_tendon_tension_step_n": health.per_tendon_step_n,
        "free_motion_s": health.free_motion_s,
        "checks": checks,
    }


#: How a health quantity is shown to people: (factor from SI, unit).
DISPLAY = {"_rad": (180.0 / math.pi, "deg"), "_rad_s": (180.0 / math.pi, "deg/s"), "_m": (1e3, "mm"),
           "_n": (1.0, "N"), "_j": (1.0, "J"), "_ratio": (1.0, "x weight")}


def shown(quantity: str, value: Optional[float]) -> str:
    """``value`` [SI] of a health quantity in the unit people read it in (deg, mm, N, J)."""
    if value is None:
        return "off"
    for suffix in ("_rad_s", "_rad", "_m", "_n", "_j", "_ratio"):
        if quantity.endswith(suffix):
            factor, unit = DISPLAY[suffix]
            return f"{value * factor:.4g} {unit}"
    return f"{value:.4g}"


def check_lines(physics: dict[str, Any]) -> list[str]:
    """One line per check of a metrics.json ``physics`` section: verdict, value, threshold, when, where."""
    out = []
    for name, c in physics["checks"].items():
        verdict = "off " if c["threshold"] is None else ("PASS" if c["passed"] else "FAIL")
        at = f" at {c['time_s']:.3f} s ({c['where']})" if c.get("time_s") is not None else ""
        out.append(f"{verdict}  {c['what']}: {shown(c['quantity'], c['value'])}"
                   f" (max {shown(c['quantity'], c['threshold'])}){at}  [{name}]")
        hint = HINTS.get(name, "")
        if not c["passed"] and hint:
            out.append(f"      likely: {hint}")
    return out
