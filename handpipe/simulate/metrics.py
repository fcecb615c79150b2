"""Metrics of a run (metrics.json) and its success criteria.

All values SI. ``success.criteria`` lists every stated criterion with its
value, threshold and verdict, and every physics check that is on
(``physics_<quantity>``, from the ``physics`` section);
``success.passed`` is their conjunction.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from handpipe.simulate.engine import SimResult
from handpipe.simulate.experiment import ExperimentSpec
from handpipe.simulate.physics_checks import evaluate

#: A tendon within this of its upper limit [N] counts as at the limit.
LIMIT_TOL_N = 1e-9


def _f(x: Any) -> Any:
    """JSON-safe floats (NaN -> None)."""
    if isinstance(x, dict):
        return {k: _f(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_f(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def compute_metrics(exp: ExperimentSpec, result: SimResult) -> dict[str, Any]:
    """Every metric of the run, and the verdict on the experiment's success criteria."""
    hand = exp.hand
    tr = result.trajectory
    joints = hand.joint_names
    out: dict[str, Any] = {
        "experiment": exp.name,
        "hand": hand.name,
        "mode": exp.mode,
        "engine": exp.engine,
        "duration_s": exp.duration,
        "dt_s": exp.dt,
        "steps": result.steps,
        "wall_s": result.wall_s,
        "steps_per_s": result.steps / result.wall_s if result.wall_s > 0 else None,
        "real_time_factor": exp.duration / result.wall_s if result.wall_s > 0 else None,
    }
    q, q_ref = tr.matrix("q"), tr.matrix("q_ref")
    err = q - q_ref
    tracking = {
        "rms_rad": float(np.sqrt(np.mean(err**2))),
        "max_rad": float(np.abs(err).max()),
        "per_joint_rms_rad": {j: float(np.sqrt(np.mean(err[:, k] ** 2))) for k, j in enumerate(joints)},
    }
    if exp.mode == "tendon":
        tracking = {"note": "tendon mode tracks actuator pull-ins, not joint targets"}
        du = tr.matrix("u") - tr.matrix("u_ref")
        tracking["actuator_rms_m"] = float(np.sqrt(np.mean(du**2)))
        tracking["actuator_max_m"] = float(np.abs(du).max())
    out["tracking"] = tracking
    if hand.tendons:
        f = tr.matrix("tension")
        limits = np.array([t.tension_limits[1] for t in hand.tendons])
        at_limit = f >= limits[None, :] - LIMIT_TOL_N
        out["tendons"] = {
            "peak_n": {t: float(f[:, i].max()) for i, t in enumerate(hand.tendon_names)},
            "mean_n": {t: float(f[:, i].mean()) for i, t in enumerate(hand.tendon_names)},
            "min_n": float(f.min()),
            "limit_hit_samples": int(at_limit.any(axis=1).sum()),
            "limit_hit": bool(at_limit.any()),
        }
        if result.friction_dissipated is not None:
            ins = tr.matrix("tension_insertion")
            out["tendons"]["friction"] = {
                "dissipated_j": result.friction_dissipated,
                "peak_insertion_n": {t: float(ins[:, i].max()) for i, t in enumerate(hand.tendon_names)},
            }
    tips = {}
    for t in exp.keyframe_times:
        row = tr.at(float(t))
        tips[f"{t:g}"] = {fi.name: [row[f"tip/{fi.name}/{a}"] for a in "xyz"] for fi in hand.fingers}
    out["fingertips_at_keyframes_m"] = tips
    contacts = result.final_contacts
    links = sorted({c.link for c in contacts})
    out["contacts"] = {
        "final_links": links,
        "final_count": len(links),
        "final_points": len(contacts),
        "final_normal_force_n": float(sum(c.force for c in contacts)),
        "points": [
            {"link": c.link, "object": c.obj, "xyz_m": c.point.tolist(), "normal": c.normal.tolist(), "force_n": c.force}
            for c in contacts
        ],
    }
    if tr.contact_links():
        total = sum(tr.matrix("contact", [f"{l}/force" for l in tr.contact_links()]).T)
        out["contacts"]["max_total_normal_force_n"] = float(np.max(total))
    out["objects"] = _objects(exp, result)
    if result.health is None:  # simulate(health=False), a benchmark's run: it has no physics section
        raise ValueError("the metrics need the run's physics health: simulate it with health=True")
    out["physics"] = evaluate(result.health, exp.physics_checks)
    out["success"] = _success(exp, out, result)
    return _f(out)


def _objects(exp: ExperimentSpec, result: SimResult) -> dict[str, Any]:
    tr = result.trajectory
    out = {}
    w0, w1 = exp.hold_window
    for o in exp.objects:
        xyz = tr.matrix(f"object/{o.name}", ["x", "y", "z"])
        t = tr.time
        in_window = (t >= w0 - 1e-12) & (t <= w1 + 1e-12)
        start = tr.at(w0)
        p_start = np.array([start[f"object/{o.name}/{a}"] for a in "xyz"])
        slip = float(np.linalg.norm(xyz[in_window] - p_start, axis=1).max()) if in_window.any() else float("nan")
        entry: dict[str, Any] = {
            "initial_xyz_m": xyz[0].tolist(),
            "final_xyz_m": xyz[-1].tolist(),
            "lift_m": float(p_start[2] - xyz[0, 2]),
            "hold_window_s": [w0, w1],
            "slip_over_hold_m": slip,
        }
        pts = [c for c in result.final_contacts if c.obj == o.name]
        if len(pts) >= 2:
            from handpipe.simulate.grasp_quality import ferrari_canny

            center = xyz[-1]
            gq = ferrari_canny(
                np.array([c.point for c in pts]), np.array([c.normal for c in pts]), result.object_friction[o.name], center
            )
            entry["grasp_quality"] = {
                "epsilon": gq.epsilon, "volume": gq.volume, "force_closure": gq.force_closure,
                "contacts": gq.n_contacts, "torque_scale_m": gq.torque_scale,
            }
        out[o.name] = entry
    return out


def _success(exp: ExperimentSpec, m: dict[str, Any], result: SimResult) -> dict[str, Any]:
    s = exp.config.success
    ls = exp.length_scale
    crit: dict[str, dict[str, Any]] = {}

    def check(name: str, value: Any, threshold: Any, passed: bool) -> None:
        crit[name] = {"value": value, "threshold": threshold, "passed": bool(passed)}

    if s.max_tracking_rms is not None:
        v = m["tracking"].get("rms_rad", float("nan"))
        check("tracking_rms_rad", v, s.max_tracking_rms, v <= s.max_tracking_rms)
    if s.max_tension_limit_hits is not None:
        v = m.get("tendons", {}).get("limit_hit_samples", 0)
        check("tension_limit_hit_samples", v, s.max_tension_limit_hits, v <= s.max_tension_limit_hits)
    if s.lifted is not None:
        o = m["objects"][s.lifted]
        check(f"{s.lifted}_lift_m", o["lift_m"], s.min_lift * ls, o["lift_m"] >= s.min_lift * ls)
        check(f"{s.lifted}_slip_m", o["slip_over_hold_m"], s.max_slip * ls, o["slip_over_hold_m"] <= s.max_slip * ls)
    if s.min_contacts is not None:
        v = m["contacts"]["final_count"]
        check("final_contact_links", v, s.min_contacts, v >= s.min_contacts)
    links = set(m["contacts"]["final_links"])
    for t in s.touching:
        finger = next((f for f in exp.hand.fingers if f.name == t), None)
        names = set(finger.link_names) | {finger.tip_name} if finger else {t}
        check(f"touching_{t}", sorted(links & names), "any", bool(links & names))
    if s.final_posture is not None:
        q_end = result.trajectory.matrix("q")[-1]
        dev = float(np.abs(q_end - exp.hand.postures[s.final_posture]).max())
        check(f"final_posture_{s.final_posture}_rad", dev, s.final_posture_tol, dev <= s.final_posture_tol)
    # The physics checks are criteria too: a run that broke its own model has not passed.
    for c in m["physics"]["checks"].values():
        if c["threshold"] is not None:
            check(f"physics_{c['quantity']}", c["value"], c["threshold"], c["passed"])
    return {"passed": all(c["passed"] for c in crit.values()), "criteria": crit}
