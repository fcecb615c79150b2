"""Physics health and the tension that acts: every run measured against its own model.

References: the quasi-static closed form of a two-joint pulley finger, the resting depth of
a box read from its pose, the joint limits and coupling law applied to the recorded
trajectory, Pinocchio's energies of the recorded states, and runs that break their model
on purpose (a sphere placed inside the thumb)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from conftest import HANDS_DIR, ROOT
from handpipe.cli import main
from handpipe.simulate.experiment import load_experiment
from handpipe.simulate.stage import run_simulation
from handpipe.trajectory import read_parquet

pytestmark = pytest.mark.usefixtures("shipped_configs_root")

HEALTH = ROOT / "tests" / "data" / "health"

TWO_JOINT = """
name: two_joint
units: mm
angles: deg
density: 1000
palm: {margin: 6, length: 0, thickness: 10, rpy: [90, 0, 0]}
fingers:
  - {name: f, type: index2, lengths: [50, 40], width: 16, height: 14, base: {xyz: [0, 0, 5]}, style: box}
joint_defaults: {stiffness: 0.0, damping: 0.0}
joints:
  f_j1: {stiffness: 0.1}
  f_j2: {stiffness: 0.05}
actuators:
  m: {max_pull: 20, max_speed: 100, max_force: 1000}
tendons:
  - {name: flex, actuator: m, pulleys: [{joint: f_j1, radius: 10}, {joint: f_j2, radius: 8}]}
"""


def _ramp(tmp_path, physics: dict):
    (tmp_path / "hand.yaml").write_text(TWO_JOINT)
    doc = {
        "name": "ramp", "hand": "hand.yaml", "units": "mm", "angles": "deg",
        "physics": {"dt": 0.001, "duration": 2.0, "gravity": [0, 0, 0], **physics},
        "drive": {"mode": "tendon", "interpolation": "linear",
                  "keyframes": [{"t": 0, "pull": {"m": 0}}, {"t": 2, "pull": {"m": 10}}]},
        "outputs": {"rate": 100},
    }
    (tmp_path / "ramp.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return run_simulation(load_experiment(tmp_path / "ramp.yaml"), tmp_path / "run")


# --------------------------------------------------------- the tension that acts
@pytest.mark.parametrize("physics", [{"inextensible_stiffness": 1e6}, {}], ids=["k=1e6", "default-stiffness"])
def test_reported_tension_is_the_quasi_static_closed_form_during_a_slow_pull(tmp_path, physics):
    """An inextensible pulley tendon (radii 10 and 8 mm) pulled in 10 mm over 2 s against joint
    springs 0.1 and 0.05 N m/rad, no gravity: at every instant r_i f = k_i q_i and the pull-in is
    taken up by the joints and the tendon's own stretch, so f = u / (sum r_i^2 / k_i + 1 / k_t).

    Before, the column read the tension before the implicit step: 5.2 N where this is 0.22 N
    (the excess k_t du/dt dt)."""
    art = _ramp(tmp_path, physics)
    tr = art.result.trajectory
    k_t = physics.get("inextensible_stiffness", 1000.0 / 1e-5)  # default: the tendon's 1000 N limit over 0.01 mm
    compliance = 0.010**2 / 0.1 + 0.008**2 / 0.05 + 1.0 / k_t
    f, u = tr.matrix("tension")[:, 0], tr.matrix("u")[:, 0]
    # The finger starts from rest on its stops: its first (undamped) swing has died out by 0.6 s
    # (the joints' share of the pull-in is then within 0.7 %; 1.0-1.1 % at 0.5 s).
    settled = tr.time >= 0.6
    np.testing.assert_allclose(f[settled], u[settled] / compliance, rtol=0.01)
    # The joints share the pull-in as the springs say: q_i = r_i f / k_i.
    q = tr.matrix("q")
    np.testing.assert_allclose(q[settled], np.column_stack([0.010 * f[settled] / 0.1, 0.008 * f[settled] / 0.05]), rtol=0.01)
    m = art.metrics
    assert m["tendons"]["peak_n"]["flex"] == pytest.approx(0.010 / compliance, rel=0.01)
    # The inextensible tendon stretched f / k_t, which the health reports (far below 0.1 mm).
    stretch = m["physics"]["worst"]["inextensible_stretch_m"]
    assert stretch["value"] == pytest.approx(f.max() / k_t, rel=0.02) and stretch["where"] == "flex"
    assert stretch["value"] < 1e-4 and art.passed


def test_tension_limit_clips_the_acting_tension_and_the_motion(tmp_path):
    """A 2 N tension limit: the finger stops where 2 N holds it (q_i = r_i 2 / k_i) and the
    column never exceeds 2 N, although the pull-in goes on."""
    text = TWO_JOINT.replace("pulleys:", "tension_limits: [0, 2], pulleys:")
    (tmp_path / "hand.yaml").write_text(text)
    doc = {
        "name": "clip", "hand": "hand.yaml", "units": "mm", "angles": "deg",
        "physics": {"dt": 0.001, "duration": 2.0, "gravity": [0, 0, 0]},
        "drive": {"mode": "tendon", "interpolation": "linear",
                  "keyframes": [{"t": 0, "pull": {"m": 0}}, {"t": 1.5, "pull": {"m": 10}}]},
    }
    (tmp_path / "clip.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    tr = run_simulation(load_experiment(tmp_path / "clip.yaml"), tmp_path / "run").result.trajectory
    f = tr.matrix("tension")[:, 0]
    assert f.max() <= 2.0 + 1e-12
    np.testing.assert_allclose(tr.matrix("q")[-1], [0.010 * 2 / 0.1, 0.008 * 2 / 0.05], rtol=0.02)


# ------------------------------------------------------------- failing checks
def _overlapping_pinch(tmp_path, checks: dict | None = None):
    """The pinch with its thumb in the open posture, which overlaps the held sphere by 15 mm."""
    doc = yaml.safe_load((ROOT / "configs" / "experiments" / "pinch.yaml").read_text())
    doc["hand"] = str(HANDS_DIR / "thumb_index.yaml")
    doc["drive"]["keyframes"][0] = {"t": 0.0, "posture": "open", "hand_xyz": [0, 0, 0]}
    doc["physics"]["duration"] = 0.3
    doc["metrics"] = {"hold_window": [0.2, 0.3]}
    doc["success"] = {}
    doc["outputs"] = {"rate": 100}
    if checks is not None:
        doc["physics_checks"] = checks
    path = tmp_path / "overlap.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_a_run_that_breaks_its_model_fails_naming_the_check(tmp_path, capsys):
    path = _overlapping_pinch(tmp_path)
    assert main(["simulate", str(path), "-o", str(tmp_path / "run"), "--no-progress"]) == 3
    out = capsys.readouterr().out
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    ph = m["physics"]
    assert not m["success"]["passed"] and not ph["passed"]
    assert "max_penetration" in ph["failed"] and "max_contact_force_ratio" in ph["failed"]
    pen = ph["checks"]["max_penetration"]
    assert pen["value"] > 0.01 and pen["where"] == "thumb_l4 / ball" and pen["time_s"] < 0.01
    assert m["success"]["criteria"]["physics_penetration_m"]["passed"] is False
    # The CLI names the check, its value in mm, where and when.
    line = next(ln for ln in out.splitlines() if "[max_penetration]" in ln)
    assert line.strip().startswith("FAIL") and "thumb_l4 / ball" in line and f"{pen['value'] * 1e3:.4g} mm" in line
    assert "broke its own model: " in out and "max_penetration" in out
    # The report says so at its top and lists the check with its time and place.
    from handpipe.render.report import report_markdown

    text = report_markdown(tmp_path / "run", m)
    head = text.split("## ")[0]
    assert "broke its own model" in head and "`max_penetration`" in head
    row = next(ln for ln in text.splitlines() if ln.startswith("| bodies overlapping"))
    assert "FAIL" in row and "thumb_l4 / ball" in row


def test_thresholds_are_set_in_the_files_units_or_turned_off(tmp_path):
    # 20 mm allows the 15 mm overlap; the force ratio is measured but not checked.
    path = _overlapping_pinch(tmp_path, {"max_penetration": 20, "max_contact_force_ratio": "off"})
    assert main(["simulate", str(path), "-o", str(tmp_path / "run"), "--no-progress"]) == 0
    ph = json.loads((tmp_path / "run" / "metrics.json").read_text())["physics"]
    assert ph["checks"]["max_penetration"]["threshold"] == pytest.approx(0.020)
    assert ph["checks"]["max_contact_force_ratio"]["threshold"] is None
    assert ph["checks"]["max_contact_force_ratio"]["value"] > 50  # still measured
    # In radians, the limit threshold is taken as radians.
    doc = yaml.safe_load(path.read_text())
    doc["angles"] = "rad"
    doc["drive"]["keyframes"] = [{"t": 0.0, "posture": "open"}]
    doc["physics_checks"] = {"max_limit_overshoot": 0.002}
    (tmp_path / "rad.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    exp = load_experiment(tmp_path / "rad.yaml")
    assert exp.physics_checks["max_limit_overshoot"] == 0.002
    assert exp.physics_checks["max_coupling_error"] == pytest.approx(math.radians(0.5))  # the default, in SI


@pytest.mark.parametrize("value", [-1, "loose", True])
def test_a_bad_threshold_is_an_error_at_its_line(tmp_path, capsys, value):
    path = _overlapping_pinch(tmp_path, {"max_penetration": value})
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    hit = [ln for ln in err.splitlines() if "physics_checks.max_penetration: " in ln]
    assert len(hit) == 1 and "expected a number >= 0 (in the file's units) or 'off'" in hit[0], err
    assert hit[0].startswith(f"error: {path}:") and hit[0].split(":")[2].isdigit()


# ---------------------------------------------------------- health vs references
def test_penetration_is_the_resting_depth_read_from_the_pose(tmp_path):
    """A 2 kg box settling on the table: Bullet's deepest overlap is how far the box's
    bottom sank below the table top, as its recorded pose says (1 kHz, every step)."""
    doc = {
        "name": "settle", "hand": str(HANDS_DIR / "paper_hand.yaml"), "units": "mm", "angles": "deg",
        "physics": {"dt": 0.001, "duration": 0.5},
        "scene": {"table": {"height": -200}, "objects": [
            {"name": "block", "shape": "box", "size": [40, 40, 40], "mass": 2.0, "pose": {"xyz": [150, 0, -180]}}]},
        "drive": {"mode": "joint", "keyframes": [{"t": 0, "posture": "open"}]},
        "outputs": {"rate": 1000},
    }
    (tmp_path / "settle.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    art = run_simulation(load_experiment(tmp_path / "settle.yaml"), tmp_path / "run")
    z = art.result.trajectory.matrix("object/block", ["z"])[:, 0]
    sink = -0.200 - (z - 0.020)  # below the table top, from the box centre's height
    pen = art.metrics["physics"]["worst"]["penetration_m"]
    assert pen["where"] == "table / block"
    assert pen["value"] == pytest.approx(sink.max(), rel=0.05)
    assert 1e-5 < pen["value"] < 1e-3  # compliant contact: a fraction of a millimetre under 20 N
    # The table carries the box: about its weight once settled (the force ratio's reference).
    assert art.metrics["physics"]["per_object_force_ratio"]["block"] < 2.0


@pytest.fixture(scope="module")
def free_run(tmp_path_factory):
    """The paper's posture sequence (a coupling f3_j5 = 0.8 f3_j4), fixed base, every step recorded."""
    tmp = tmp_path_factory.mktemp("free")
    doc = yaml.safe_load((ROOT / "configs" / "experiments" / "figure8_postures.yaml").read_text())
    doc["hand"] = str(HANDS_DIR / "paper_hand.yaml")
    doc["physics"]["duration"] = 2.0
    doc["drive"]["keyframes"] = doc["drive"]["keyframes"][:3]
    doc["success"] = {}
    doc["outputs"] = {"rate": 1000}
    (tmp / "free.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    exp = load_experiment(tmp / "free.yaml")
    return exp, run_simulation(exp, tmp / "run")


def test_limit_and_coupling_worsts_are_those_of_the_recorded_trajectory(free_run):
    exp, art = free_run
    tr = read_parquet(art.trajectory)
    q = tr.matrix("q", exp.hand.joint_names)
    lo, hi = exp.hand.joint_limits[:, 0], exp.hand.joint_limits[:, 1]
    over = np.maximum(np.maximum(lo - q, q - hi), 0.0)
    ph = art.metrics["physics"]
    assert ph["worst"]["limit_overshoot_rad"]["value"] == pytest.approx(over.max(), abs=1e-15)
    names = exp.hand.joint_names
    (cpl,) = exp.hand.tendon_set.couplings
    err = np.abs(q[:, cpl.follower] - (cpl.ratio * q[:, cpl.leader] + cpl.offset))
    assert names[cpl.follower] == "f3_j5" and cpl.ratio == 0.8
    assert ph["worst"]["coupling_error_rad"]["value"] == pytest.approx(err.max(), abs=1e-15)
    assert ph["worst"]["coupling_error_rad"]["time_s"] == pytest.approx(tr.time[int(np.argmax(err))])
    assert 0 < err.max() < math.radians(0.05)  # the gear holds, with its position feedback


def test_no_energy_from_nowhere_in_free_motion(free_run):
    """Kinetic plus gravitational energy (Pinocchio, from the recorded states) changes by the
    work of the recorded torques: the largest gain beyond that over any stretch is what the
    health reports, and it is small (the engine's integration error)."""

    exp, art = free_run
    tr = read_parquet(art.trajectory)
    q, qd, tau = tr.matrix("q"), tr.matrix("qd"), tr.matrix("tau")
    pin = exp.hand.kinematics()
    pin.set_gravity(exp.world_T_hand[:3, :3].T @ exp.gravity)
    energy = np.array([0.5 * v @ pin.mass_matrix(x) @ v + pin.potential_energy(x) for x, v in zip(q, qd)])
    work = np.einsum("ij,ij->i", tau[:-1], np.diff(q, axis=0))
    resid = np.diff(energy) - work
    best = run = 0.0
    for r in resid:
        run = max(run + r, 0.0)
        best = max(best, run)
    ph = art.metrics["physics"]
    assert ph["free_motion_s"] == pytest.approx(exp.duration, abs=2e-3)
    assert ph["worst"]["energy_gain_j"]["value"] == pytest.approx(best, rel=1e-6, abs=1e-12)
    moved = float(np.abs(np.diff(energy)).sum())
    assert moved > 1e-3 and best < 1e-3 * moved  # a real motion, and no energy made by the engine


# ------------------------------------------------------- the hand of the issue
def test_five_finger_box_grasp_keeps_coupling_limits_and_forces(tmp_path):
    """The hand a new user writes from the README: five fingers, a coupling ring_j3 = 0.75 ring_j2
    on a finger that touches the box, one motor pulling six via-point tendons, a box grasp and
    lift. Before: coupling 57 deg off, joints 20 deg past their limits, 300 N on an 80 g box."""
    out = tmp_path / "run"
    assert main(["simulate", str(HEALTH / "box_grasp.yaml"), "-o", str(out), "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["success"]["passed"]
    assert m["objects"]["box"]["lift_m"] > 0.02
    assert {"ring_l1", "ring_l2", "ring_l3"} & set(m["contacts"]["final_links"])
    w = m["physics"]["worst"]
    assert w["coupling_error_rad"]["value"] <= math.radians(0.5)
    assert w["limit_overshoot_rad"]["value"] <= math.radians(1.0)
    assert w["object_force_ratio"]["value"] <= 50.0
    assert w["penetration_m"]["value"] <= 1e-3
    # The coupling error, recomputed from the trajectory's samples, is within the per-step worst.
    tr = read_parquet(out / "trajectory.parquet")
    j2, j3 = tr.matrix("q", ["ring_j2", "ring_j3"]).T
    assert 0 < np.abs(j3 - 0.75 * j2).max() <= w["coupling_error_rad"]["value"] + 1e-15
    assert j2.max() > math.radians(2)  # the coupled PIP flexed (3.3 deg: the box face stops the ring tip early)
    weight = 0.08 * 9.80665
    assert m["contacts"]["max_total_normal_force_n"] <= 50 * weight


def test_recorder_reduces_designed_rows_to_their_worst_cases():
    """Rows whose worst cases are known by construction: a joint 0.02 rad past its upper limit
    at step 3, a coupling 0.01 rad off at step 5, an overlap of 2 mm between the hand and an
    object at step 2, and an energy that rises by 0.3 J without work over a free stretch."""
    from handpipe.simulate.health import HealthRecorder
    from handpipe.simulate.world import ContactSummary

    rec = HealthRecorder(
        steps=7, dt=0.01, joint_names=["a", "b"], limits=np.array([[0.0, 1.0], [-1.0, 1.0]]),
        couplings=[("b", 0, 1, 0.5, 0.1)], tendon_names=["t"], object_names=["cube"], object_masses=[0.1],
        energy=True, inextensible_k=[np.nan],
    )
    qa = [0.5, 0.6, 0.7, 1.02, 0.9, 0.8, 0.7, 0.6]
    for k, a in enumerate(qa):
        b = 0.5 * a + 0.1 + (0.01 if k == 5 else 0.0)
        force = 3.0 if k == 2 else 0.5
        contacts = ContactSummary(force, np.array([force]), 0.002 if k == 2 else 0.0005, ("hand_link", "cube"), True)
        rec.observe(k, np.array([a, b]), np.array([0.0, 0.0]), contacts)
        rec.tensions(k, np.array([float(k)]))
        # Energy 1 J, rising 0.1 J per step over steps 4-7 without work; step 2 is in contact.
        rec.mechanics(k, 1.0 + 0.1 * max(0, k - 4), 0.0, free=k != 2)
    h = rec.health()
    assert (h.limit_overshoot_rad.value, h.limit_overshoot_rad.time, h.limit_overshoot_rad.where) == pytest.approx((0.02, 0.03, "a"))
    assert h.coupling_error_rad.value == pytest.approx(0.01) and h.coupling_error_rad.time == pytest.approx(0.05)
    assert h.penetration_m.value == pytest.approx(0.002) and h.penetration_m.where == "hand_link / cube"
    assert h.object_force_ratio.value == pytest.approx(3.0 / (0.1 * 9.80665))
    assert h.contact_force_step_n.value == pytest.approx(2.5)
    assert h.tension_step_n.value == pytest.approx(1.0)
    assert h.energy_gain_j.value == pytest.approx(0.3) and h.energy_gain_j.time == pytest.approx(0.07)
    assert h.free_motion_s == pytest.approx(0.05)  # steps 0-1 and 3-7 are free on both ends: 5 steps
