"""MujocoWorld (handpipe.simulate.mujoco_world) in real MuJoCo: kinematics, contacts, holds, couplings, dynamics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from handpipe.compile.build import build  # noqa: E402
from handpipe.model.resolve import load_hand  # noqa: E402
from handpipe.simulate.experiment import load_experiment  # noqa: E402
from handpipe.simulate.mujoco_world import MujocoWorld  # noqa: E402

pytestmark = pytest.mark.usefixtures("shipped_configs_root")

ROOT = Path(__file__).resolve().parent.parent
HANDS = ROOT / "configs" / "hands"
EXPERIMENTS = ROOT / "configs" / "experiments"
G = 9.81


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    """hand name -> its build folder, built on first use."""
    cache: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in cache:
            cache[name] = build(load_hand(HANDS / f"{name}.yaml"), tmp_path_factory.mktemp(name) / "b").out_dir
        return cache[name]

    return get


def _world(exp, out_dir: Path) -> MujocoWorld:
    return MujocoWorld(exp, out_dir / "hand.mjcf.xml")


def _experiment(tmp_path: Path, hand: str, scene: str, physics: str = "", keyframe: str = "{t: 0.0, posture: open}") -> object:
    text = f"""
name: mj_test
hand: {HANDS / (hand + '.yaml')}
units: mm
angles: deg
physics: {{dt: 0.001, duration: 1.0, solver_iterations: 80{physics}}}
scene: {scene}
drive:
  mode: joint
  keyframes:
    - {keyframe}
outputs: {{rate: 100}}
"""
    path = tmp_path / "exp.yaml"
    path.write_text(text)
    return load_experiment(path)


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat()


def _palm_T(pose) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(pose[3:]).as_matrix()
    T[:3, 3] = pose[:3]
    return T


def _same_quat(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return min(np.abs(a - b).max(), np.abs(a + b).max())


@pytest.mark.parametrize(
    "experiment, hand", [("power_grasp", "gripper3"), ("pinch", "thumb_index")]
)
def test_tips_and_palm_match_pinocchio_fk(builds, experiment, hand):
    exp = load_experiment(EXPERIMENTS / f"{experiment}.yaml")
    world = _world(exp, builds(hand))
    try:
        spec = exp.hand
        kin = spec.kinematics()
        lim = spec.joint_limits
        rng = np.random.default_rng(0)
        postures = [lim[:, 0], lim[:, 1], 0.5 * (lim[:, 0] + lim[:, 1])] + [
            rng.uniform(lim[:, 0], lim[:, 1]) for _ in range(3)
        ]
        for q in postures:
            world.reset(q)
            qs, qd = world.state()
            assert np.array_equal(qs, q) and not qd.any()
            frames = kin.fk(q)
            want = np.array([(exp.world_T_hand @ frames[f.tip_name])[:3, 3] for f in spec.fingers])
            assert np.abs(world.tips() - want).max() < 1e-9
            palm = exp.world_T_hand @ frames[spec.palm_link]
            pose = world.palm_pose()
            assert np.abs(np.array(pose[:3]) - palm[:3, 3]).max() < 1e-9
            assert _same_quat(pose[3:], _quat_xyzw(palm[:3, :3])) < 1e-9
        # Tips follow the state after a step too (MuJoCo's body poses lag mj_step by one step).
        world.reset(postures[2])
        world.apply(np.zeros(spec.n_joints))
        world.step()
        q, _ = world.state()
        frames = kin.fk(q)
        T = _palm_T(world.palm_pose())
        if world.floating:
            # A driven palm is a free body held by a stiff weld: it gives a little in a step.
            assert np.abs(T[:3, 3] - exp.world_T_hand[:3, 3]).max() < 5e-5
        else:
            assert np.abs(T - exp.world_T_hand).max() < 1e-12
        want = np.array([(T @ frames[f.tip_name])[:3, 3] for f in spec.fingers])
        assert np.abs(world.tips() - want).max() < 1e-9
    finally:
        world.close()


def test_driven_base_moves_the_palm(builds):
    exp = load_experiment(EXPERIMENTS / "power_grasp.yaml")
    world = _world(exp, builds("gripper3"))
    try:
        assert world.floating
        q = np.array(exp.hand.tendon_set.reference)
        world.reset(q)
        before = np.array(world.palm_pose())
        # The palm is a free body welded to a mocap target (2-step time constant): moved at 40 mm/s,
        # as the power grasp lifts, it follows 0.2 s later within 2 dmax tc v = 0.16 mm of the target.
        step = np.array([0.01, -0.02, 0.03]) / 1000 * 40e-3 / np.linalg.norm([0.01, -0.02, 0.03])
        world.apply(np.zeros(exp.hand.n_joints))
        for k in range(1, 201):
            world.move_base(before[:3] + k * step)
            world.apply(np.zeros(exp.hand.n_joints))
            world.step()
        target = before[:3] + 200 * step
        after = np.array(world.palm_pose())
        assert np.linalg.norm(after[:3] - target) < 0.2e-3
        assert np.linalg.norm(after[:3] - before[:3]) == pytest.approx(np.linalg.norm(target - before[:3]), abs=0.2e-3)
        assert _same_quat(after[3:], before[3:]) < 1e-3
        kin = exp.hand.kinematics()
        T = _palm_T(tuple(after))
        qn, _ = world.state()
        frames = kin.fk(qn)
        want = np.array([(T @ frames[f.tip_name])[:3, 3] for f in exp.hand.fingers])
        assert np.abs(world.tips() - want).max() < 1e-9
    finally:
        world.close()


BOX_SCENE = """
  hand_pose: {xyz: [0, 0, 400]}
  table: {height: 50, size: [400, 400], friction: 0.8}
  objects:
    - {name: box, shape: box, size: [40, 30, 20], mass: 0.15, friction: 0.6, pose: {xyz: [10, 20, 62]}}"""


def test_dropped_box_settles_on_the_table(builds, tmp_path):
    exp = _experiment(tmp_path, "gripper3", BOX_SCENE)
    world = _world(exp, builds("gripper3"))
    try:
        n = exp.hand.n_joints
        world.reset(np.zeros(n))
        table_top, half = 0.05, 0.01
        for _ in range(600):
            world.apply(np.zeros(n))
            world.step()
        pose = world.object_poses()["box"]
        sink = table_top + half - pose[2]
        assert 0.0 < sink < 1e-4  # the compliant overlap: tens of micrometres
        assert abs(pose[0] - 0.01) < 1e-6 and abs(pose[1] - 0.02) < 1e-6
        assert _same_quat(pose[3:], [0, 0, 0, 1]) < 1e-6
        s = world.contact_summary()
        assert s.object_forces[0] == pytest.approx(0.15 * G, rel=0.02)
        assert s.depth == pytest.approx(sink, rel=0.02, abs=1e-7)
        assert set(s.pair) == {"box", "table"}
        assert not s.hand_touching and s.hand_force == 0.0
        assert world.link_contacts() == {} and world.final_contacts() == ()
    finally:
        world.close()


def test_held_object_stays_until_release_then_falls(builds, tmp_path):
    scene = """
  hand_pose: {xyz: [0, 0, 400]}
  objects:
    - {name: ball, shape: sphere, radius: 10, mass: 0.02, friction: 1.0, pose: {xyz: [0, 100, 100]}, held_until: 0.2}"""
    exp = _experiment(tmp_path, "gripper3", scene)
    world = _world(exp, builds("gripper3"))
    try:
        n = exp.hand.n_joints
        world.reset(np.zeros(n))
        dt = exp.dt
        z0 = 0.1
        k = 0
        while k * dt < 0.2 - 1e-12:
            world.release(k * dt)
            world.apply(np.zeros(n))
            world.step()
            k += 1
            assert abs(world.object_poses()["ball"][2] - z0) < 2e-6  # the weld's sag under gravity
        zr = world.object_poses()["ball"][2]
        drops = []
        for i in range(1, 51):
            world.release(k * dt)
            world.apply(np.zeros(n))
            world.step()
            k += 1
            drops.append((i * dt, zr - world.object_poses()["ball"][2]))
        for t, drop in drops:
            # Semi-implicit Euler: 0.5 g t (t + dt) after t / dt steps from rest.
            assert drop == pytest.approx(0.5 * G * t * (t + dt), rel=1e-3, abs=1e-6)
            assert drop == pytest.approx(0.5 * G * t * t, abs=G * dt * t)
    finally:
        world.close()


@pytest.mark.parametrize("tau_leader", [0.02, -0.01, 0.3])
def test_coupling_holds_under_torque_gravity_and_springs(builds, tmp_path, tau_leader):
    exp = _experiment(tmp_path, "paper_hand", "{hand_pose: {xyz: [0, 0, 0], rpy: [0, 90, 0]}}")
    world = _world(exp, builds("paper_hand"))
    try:
        hand = exp.hand
        (cpl,) = hand.tendon_set.couplings
        ts = hand.tendon_set
        k, rest, c = np.asarray(ts.joint_stiffness), np.asarray(ts.joint_rest), np.asarray(ts.joint_damping)
        pin = hand.kinematics()
        pin.set_gravity(exp.world_T_hand[:3, :3].T @ exp.gravity)
        dt = exp.dt
        q0 = np.array(hand.postures["open"], dtype=float)
        world.reset(q0)
        worst = 0.0
        for _ in range(400):
            # The loop's torques: springs and damping integrated implicitly (explicit damping on the
            # light thumb phalanges would diverge), the leader's torque explicitly.
            q, qd = world.state()
            M = pin.mass_matrix(q)
            h = pin.rnea(q, qd, np.zeros(len(q)))
            tau_e = -k * (q - rest)
            tau_e[cpl.leader] += tau_leader
            qd_next = np.linalg.solve(M + dt * np.diag(c) + dt * dt * np.diag(k), M @ qd + dt * (tau_e - h))
            world.apply(h + M @ (qd_next - qd) / dt)
            world.step()
            q, _ = world.state()
            worst = max(worst, abs(q[cpl.follower] - (cpl.ratio * q[cpl.leader] + cpl.offset)))
        lo = hand.joint_limits[cpl.leader][0]
        if tau_leader > 0:
            assert q[cpl.leader] - q0[cpl.leader] > 0.05  # the leader moved (to its upper limit for 0.3 N m)
        else:
            # Pushed onto its lower limit (the open posture's 0): the stiff limit holds it there.
            assert q0[cpl.leader] == lo and lo - q[cpl.leader] < np.radians(0.01)
        # Target 0.5 deg; measured 0.005 / 0.001 / 0.047 deg (the last with the leader on its limit).
        assert np.degrees(worst) < 0.1
    finally:
        world.close()


def test_applied_torque_gives_pinocchio_acceleration(builds, tmp_path):
    exp = _experiment(tmp_path, "gripper3", "{hand_pose: {xyz: [0, 0, 300]}}", physics=", gravity: [0, 0, 0]")
    world = _world(exp, builds("gripper3"))
    try:
        hand = exp.hand
        lim = hand.joint_limits
        kin = hand.kinematics()
        rng = np.random.default_rng(1)
        for _ in range(3):
            q = rng.uniform(lim[:, 0] + 0.3 * (lim[:, 1] - lim[:, 0]), lim[:, 1] - 0.3 * (lim[:, 1] - lim[:, 0]))
            tau = rng.uniform(-1e-3, 1e-3, hand.n_joints)
            world.reset(q)
            world.apply(tau)
            world.step()
            _, qd = world.state()
            want = np.linalg.solve(kin.mass_matrix(q), tau)
            assert np.abs(qd / exp.dt - want).max() <= 1e-6 * np.abs(want).max()
    finally:
        world.close()


def test_hand_object_contacts_in_the_pinch(builds):
    """The pinch's pads closed on its sphere: contacts on the distal links, normals into the ball."""
    exp = load_experiment(EXPERIMENTS / "pinch.yaml")
    world = _world(exp, builds("thumb_index"))
    try:
        hand = exp.hand
        q = np.array(hand.postures["pinch"], dtype=float)
        world.reset(q)
        world.apply(np.zeros(hand.n_joints))
        world.step()
        s = world.contact_summary()
        assert s.hand_touching and s.hand_force > 0
        assert s.object_forces[0] == pytest.approx(s.hand_force, rel=1e-9)  # no table: all on the hand
        assert s.depth > 0 and "ball" in s.pair
        final = world.final_contacts()
        assert final and {c.obj for c in final} == {"ball"}
        assert sum(c.force for c in final) == pytest.approx(s.hand_force, rel=1e-9)
        centre = np.array(exp.objects[0].pose[:3, 3])
        r = exp.objects[0].radius
        for c in final:
            assert c.link in hand.link_names
            assert np.linalg.norm(c.point - centre) == pytest.approx(r, abs=1e-5)  # on the ball's surface
            assert c.normal @ (centre - c.point) > 0.99 * r  # points into the ball
        links = world.link_contacts()
        assert set(links) == {c.link for c in final}
        for link, (f, p) in links.items():
            mine = [c for c in final if c.link == link]
            assert f == pytest.approx(sum(c.force for c in mine))
            assert np.allclose(p, sum(c.force * c.point for c in mine) / f)
    finally:
        world.close()


def test_an_unstable_mujoco_step_is_an_error_not_a_reset(builds):
    """MuJoCo resets an unstable simulation and goes on (a run that would look complete):
    the world raises instead, naming the time and the warning."""
    from handpipe.errors import SimulationError

    exp = load_experiment(ROOT / "configs" / "experiments" / "figure8_postures.yaml")
    world = _world(exp, builds("paper_hand"))
    try:
        world.reset(np.zeros(exp.hand.n_joints))
        world.step()  # a healthy step
        world.d.qvel[world._dadr[0]] = float("nan")
        with pytest.raises(SimulationError, match=r"MuJoCo became unstable at t = .* \(mjWARN_BADQ"):
            world.step()
    finally:
        world.close()
    assert not Path("MUJOCO_LOG.TXT").exists() and not (ROOT / "MUJOCO_LOG.TXT").exists()


def test_same_experiment_in_mujoco_gives_the_same_bytes(tmp_path):
    """Determinism in the second engine: the same config twice, the same trajectory file."""
    import dataclasses
    import hashlib

    from handpipe.simulate.stage import run_simulation

    exp = load_experiment(ROOT / "configs" / "experiments" / "pinch.yaml")
    exp = dataclasses.replace(exp, engine="mujoco", duration=1.5)  # through the release at 1.3 s
    digests = [
        hashlib.sha256(run_simulation(exp, tmp_path / f"run{k}").trajectory.read_bytes()).hexdigest() for k in range(2)
    ]
    assert digests[0] == digests[1]
