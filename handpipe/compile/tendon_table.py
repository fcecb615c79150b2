"""The tendon table: ``tendons.csv`` (flat, one row per tendon) and ``tendons.json`` (full routing).

tendons.csv columns, all SI:

=====================  ==========================================================
name                   tendon name
actuator               actuator that pulls it
gain                   tendon pull-in per unit actuator pull-in [-]
routing                ``pulley`` (constant moment arms) or ``path`` (via points)
stiffness_n_per_m      axial stiffness [N/m]; ``inf`` for an inextensible tendon
damping_n_s_per_m      axial damping [N s/m]
rest_length_m          unstretched length at zero pull-in [m]
pretension_n           tension at the rest length [N]
tension_min_n          lower tension limit [N]
tension_max_n          upper tension limit [N]
length_ref_m           length at the reference posture [m]
r/<joint>              moment arm at the reference posture [m], one column per
                       joint; positive: pulling flexes (increases q)
=====================  ==========================================================
"""

from __future__ import annotations

import csv
import io
import json
import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from handpipe.model.resolve_tendons import TendonSpec
    from handpipe.model.resolve import HandSpec
    from handpipe.model.statics import FingerStructure

CSV_NAME = "tendons.csv"
JSON_NAME = "tendons.json"
FIXED_COLUMNS = (
    "name", "actuator", "gain", "routing", "stiffness_n_per_m", "damping_n_s_per_m", "rest_length_m",
    "pretension_n", "tension_min_n", "tension_max_n", "length_ref_m",
)


def _num(x: float) -> str:
    return "inf" if math.isinf(x) else repr(float(x) + 0.0)


def tendon_csv(hand: "HandSpec", lengths: np.ndarray, R: np.ndarray) -> str:
    """tendons.csv text for lengths (m,) and moment arms (m, n) at the reference posture."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*FIXED_COLUMNS, *(f"r/{j}" for j in hand.joint_names)])
    for t, length, row in zip(hand.tendons, lengths, R):
        w.writerow(
            [
                t.name, t.actuator, _num(t.gain), t.kind,
                _num(t.stiffness if t.stiffness is not None else math.inf), _num(t.damping), _num(t.rest_length),
                _num(t.pretension), _num(t.tension_limits[0]), _num(t.tension_limits[1]), _num(length),
                *(_num(v) for v in row),
            ]
        )
    return buf.getvalue()


def read_tendon_csv(text: str) -> list[dict[str, object]]:
    """Parse tendons.csv back: numbers as floats, ``r`` as a dict joint -> moment arm [m]."""
    rows = []
    for raw in csv.DictReader(io.StringIO(text)):
        row: dict[str, object] = {k: raw[k] for k in ("name", "actuator", "routing")}
        for k in FIXED_COLUMNS:
            if k not in row:
                row[k] = float(raw[k])
        row["r"] = {k[2:]: float(v) for k, v in raw.items() if k.startswith("r/")}
        rows.append(row)
    return rows


def structure_report(structure: "list[FingerStructure]") -> list[dict]:
    """The structure-matrix analysis as plain data."""
    return [
        {
            "finger": s.finger,
            "joints": list(s.joints),
            "tendons": list(s.tendons),
            "rank": s.rank,
            "positive_null_vector": s.positive_null.tolist() if s.positive_null is not None else None,
            "controllable": s.controllable,
            "flexed_by": {k: list(v) for k, v in s.flexed_by.items()},
            "extended_by": {k: list(v) for k, v in s.extended_by.items()},
            "returned_by": s.returned_by,
        }
        for s in structure
    ]


def _friction_routing(t: "TendonSpec", joints: tuple[str, ...], routing: dict) -> None:
    """Add a tendon's wrap surfaces and friction to its routing entry (only where it has them,
    so that a frictionless hand's tendons.json is what it always was)."""
    if t.wraps:
        routing["wraps"] = [
            {
                "after_point": w.after, "link": w.link, "kind": w.kind, "radius_m": w.radius,
                "centre_m": w.pose[:3, 3].tolist(), "axis": w.pose[:3, 2].tolist(),
                "side_m": (w.pose[:3, :3] @ w.side + w.pose[:3, 3]).tolist() if w.side is not None else None,
                "friction": w.friction,
            }
            for w in t.wraps
        ]
    if not t.has_friction:
        return
    if t.kind == "path":
        for point, mu in zip(routing["points"], t.point_friction):
            point["friction"] = mu
    else:
        by_joint = {joints[j]: (mu, w0) for j, mu, w0 in zip(t.pulley_order, t.pulley_friction, t.pulley_wrap)}
        for p in routing["pulleys"]:
            p["friction"], p["wrap_angle_rad"] = by_joint[p["joint"]]
        routing["pulley_order"] = [joints[j] for j in t.pulley_order]
    if t.sheath is not None:
        routing["sheath"] = {"bend_rad": t.sheath.bend, "friction": t.sheath.friction, "compliance_m_per_n": t.sheath.compliance}
    routing["presliding_m"] = t.presliding


def tendon_json(hand: "HandSpec", lengths: np.ndarray, R: np.ndarray, structure: "list[FingerStructure]") -> str:
    """tendons.json: every pulley and via point, springs, couplings, actuators, structure, SI."""
    ts = hand.tendon_set
    joints = hand.joint_names
    tendons = []
    for t, length, row in zip(hand.tendons, lengths, R):
        if t.kind == "pulley":
            routing = {
                "kind": "pulley",
                "free_length_m": t.free_length,
                "pulleys": [
                    {"joint": joints[j], "radius_m": abs(float(r)), "side": "flexor" if r > 0 else "extensor"}
                    for j, r in enumerate(t.moment_arms)  # type: ignore[arg-type]
                    if r != 0
                ],
            }
        else:
            routing = {"kind": "path", "points": [{"link": link, "xyz_m": xyz.tolist()} for link, xyz in t.path]}
        _friction_routing(t, joints, routing)
        tendons.append(
            {
                "name": t.name,
                "actuator": t.actuator,
                "gain": t.gain,
                "routing": routing,
                "stiffness_n_per_m": t.stiffness,
                "damping_n_s_per_m": t.damping,
                "rest_length_m": t.rest_length,
                "pretension_n": t.pretension,
                "tension_limits_n": list(t.tension_limits),
                "length_ref_m": float(length),
                "moment_arms_ref_m": {joints[j]: float(r) for j, r in enumerate(row)},
            }
        )
    doc = {
        "units": {"length": "m", "angle": "rad", "force": "N", "joint_stiffness": "N m/rad"},
        "reference_posture": {j: float(v) for j, v in zip(joints, ts.reference)},
        "joints": {
            j: {"stiffness": float(k), "rest": float(r), "damping": float(c)}
            for j, k, r, c in zip(joints, ts.joint_stiffness, ts.joint_rest, ts.joint_damping)
        },
        "couplings": [
            {"joint": joints[c.follower], "follows": joints[c.leader], "ratio": c.ratio, "offset": c.offset} for c in ts.couplings
        ],
        "actuators": {
            a.name: {
                "tendons": list(a.tendons),
                "min_pull_m": a.min_pull,
                "max_pull_m": None if math.isinf(a.max_pull) else a.max_pull,
                "max_speed_m_s": None if math.isinf(a.max_speed) else a.max_speed,
                "max_force_n": None if math.isinf(a.max_force) else a.max_force,
                "time_constant_s": a.time_constant,
            }
            for a in ts.actuators.values()
        },
        "tendons": tendons,
        "structure": structure_report(structure),
    }
    return json.dumps(doc, indent=2) + "\n"
