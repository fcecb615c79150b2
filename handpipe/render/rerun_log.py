"""Trajectory -> a rerun recording (``.rrd``) to scrub through in the rerun viewer.

:func:`write_rrd` writes one recording with a single timeline, ``sim_time``
(a duration, the trajectory's ``time`` in seconds), and no viewer: the file
is opened later with ``rerun run.rrd``. Everything that changes over time is
sent column-wise (``send_columns``: one call per entity for all samples), so
a long trajectory costs a few hundred calls, not one per sample.

ENTITIES

=================================== ===================== ====================================================
entity                              archetype             content
=================================== ===================== ====================================================
``/``                               ViewCoordinates       right-handed, z up (static)
``hand/<link>``                     Transform3D           world_T_link over time, for every link of the hand
                                                          (palm, finger links, tips): the palm pose from the
                                                          ``base/<palm>/*`` columns times ``hand.fk(q)[link]``
``hand/<link>``                     Mesh3D                ``meshes/<link>.stl`` of the build, in the link
                                                          frame (static; palm and finger links)
``hand/<finger>_tip``               TransformAxes3D       a small axis triad at each tip frame (static)
``tendons/<tendon>``                LineStrips3D          the tendon's route over time, coloured by tension
``wraps/<tendon>/<k>``              Transform3D,          the tendon's k-th wrap surface: its frame's world
                                    Cylinders3D or        pose over time (world_T_link times the wrap's pose)
                                    Ellipsoids3D          and its shape, translucent (static; a cylinder of
                                                          the wrap radius, :data:`WRAP_LENGTH_RADII` radii
                                                          long along the wrap axis, or a sphere)
``objects/<name>``                  Transform3D           the object's pose over time (``object/<name>/*``)
``objects/<name>``                  Boxes3D, Ellipsoids3D, the object's shape in its frame (static)
                                    Cylinders3D, Mesh3D
``contacts/<link>/point``           Points3D              the force-weighted contact point; empty without contact
``contacts/<link>/force``           Arrows3D              the link's total normal force (see below)
``plots/q/<joint>``                 Scalars               joint angle [rad]
``plots/q_ref/<joint>``             Scalars               commanded joint angle [rad]
``plots/tracking_error/<joint>``    Scalars               q - q_ref [rad], for joints with both columns
``plots/tension/<tendon>``          Scalars               tendon tension [N]
``plots/tension_motor/<tendon>``    Scalars               hands with tendon friction: tension at the motor [N]
``plots/tension_insertion/<t>``     Scalars               ... at the insertion [N]
``plots/friction_state/<tendon>``   Scalars               ... Dahl friction state (+1 pulling, -1 releasing)
``plots/u/<actuator>``              Scalars               actuator pull-in [m]
``plots/u_ref/<actuator>``          Scalars               commanded pull-in [m]
``plots/contact_force/<link>``      Scalars               total normal contact force on the link [N]
=================================== ===================== ====================================================

All entities under ``hand/``, ``objects/`` and ``wraps/`` are siblings, so each
transform is a world pose (rerun composes transforms down the entity tree).

Tendon routes. A via-point tendon is drawn through the world positions of its
path points; one with wrap surfaces along
:meth:`handpipe.model.tendons.TendonKinematics.route_points` (its via points and
:data:`WRAP_ARC_SAMPLES` points on the arc over each active wrap, so a row's
point count changes when a wrap lifts off), placed by the palm's world pose.
A pulley tendon (constant moment arms, no geometry) is drawn,
per finger it crosses, as a polyline from a short lead-in on the palm side
through each joint origin from the first to the last joint it crosses, then
to an insertion on the last crossed link (80 % along that link); each point
is offset by the signed moment arm along the link frame's y axis (+y, the
side that flexion turns towards, for flexors; -y for extensors). The colour
goes from blue (slack) through yellow to red at the tendon's upper tension
limit (or, when the limit is infinite, the largest tension in the trajectory).

Contact forces. The trajectory holds one total normal force and one mean
contact point per link, but no normals. The arrow is drawn from the contact
point towards the centre of the nearest object at that time (the force the
link exerts on the object), ``force_scale`` metres per newton long; with no
object it points up (+z, as for a contact with the table). The direction is
an approximation: for a flat face it is not the surface normal.

The file is written atomically: the recording goes to a temporary file in
the target's folder, which replaces ``path`` only when the recording is
complete; on any failure the temporary file is removed and an existing
``path`` is left untouched.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from handpipe.errors import RenderError
from handpipe.render.images import WRAP_ARC_SAMPLES, WRAP_LENGTH_RADII  # drawn as in the frames

if TYPE_CHECKING:
    from handpipe.model.resolve import HandSpec
    from handpipe.simulate.experiment import ObjectSpec
    from handpipe.trajectory import Trajectory

#: The recording's timeline: simulation time, logged as a duration.
TIMELINE = "sim_time"
#: Default arrow length per newton of contact force [m/N].
DEFAULT_FORCE_SCALE = 0.002
#: Where along the last crossed link a pulley tendon is drawn to end (fraction of the link).
PULLEY_INSERTION = 0.8
#: Line radius of a tendon strip [m].
TENDON_RADIUS = 0.0006
#: Radius of a contact point marker [m].
CONTACT_RADIUS = 0.002
#: Length of the axis triad drawn at each tip frame [m].
TIP_AXIS_LENGTH = 0.01

_POSE_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw")
_PALM_RGBA = (150, 150, 160, 255)
_FINGER_RGBA = (
    (66, 133, 244, 255),
    (219, 68, 55, 255),
    (244, 180, 0, 255),
    (15, 157, 88, 255),
    (171, 71, 188, 255),
    (0, 172, 193, 255),
)
_OBJECT_RGBA = (230, 140, 40, 255)
#: Trajectory column groups plotted as they are, under ``plots/<group>/<name>``.
_PLOT_GROUPS = ("q", "q_ref", "tension", "u", "u_ref", "tension_motor", "tension_insertion", "friction_state")
_CONTACT_RGBA = (255, 40, 200, 255)
_WRAP_RGBA = (90, 190, 215, 90)
_TENSION_STOPS = np.array([[70, 110, 200], [250, 210, 50], [220, 30, 30]], dtype=float)


def write_rrd(
    hand: HandSpec,
    build_dir: Path,
    traj: Trajectory,
    path: Path,
    objects: Iterable[ObjectSpec] = (),
    app_id: str = "handpipe",
    *,
    force_scale: float = DEFAULT_FORCE_SCALE,
) -> Path:
    """Write ``traj`` of ``hand`` as a rerun recording to ``path`` (atomically) and return ``path``.

    Args:
        hand: the resolved hand the trajectory was simulated with.
        build_dir: its build folder (``meshes/<link>.stl`` in each link's frame, metres).
        traj: the trajectory; needs ``q/<joint>`` for every joint of ``hand``. Without
            ``base/<palm>/*`` columns the palm is placed at ``hand.world_T_hand``.
        path: the ``.rrd`` file to write (its folder is created).
        objects: scene objects (:class:`~handpipe.simulate.experiment.ObjectSpec`) whose
            shapes are drawn; their poses come from the ``object/<name>/*`` columns
            (the object's configured pose when it has none). Objects of the
            trajectory without a spec get a pose and an axis triad only.
        app_id: the recording's application id.
        force_scale: contact force arrow length per newton [m/N].

    Raises:
        RenderError: a joint column or a link mesh is missing or unreadable, or rerun failed.
    """
    build_dir, path = Path(build_dir), Path(path)
    objects = tuple(objects)
    if not (force_scale > 0 and math.isfinite(force_scale)):
        raise RenderError(f"force_scale must be a positive number of metres per newton, got {force_scale!r}")
    missing = [j for j in hand.joint_names if f"q/{j}" not in traj.columns]
    if missing:
        raise RenderError(
            f"trajectory lacks the joint columns {', '.join(f'q/{j}' for j in missing)} of hand {hand.name!r}"
        )
    if hand.imported is not None:  # every link with a shape (meshes/<link>.stl, see compile.build)
        mesh_links = tuple(l.name for l in hand.tree.links if l.geoms)
    else:
        mesh_links = (hand.palm_link, *(link for f in hand.fingers for link in f.link_names))
    mesh_dir = build_dir / "meshes"
    absent = [link for link in mesh_links if not (mesh_dir / f"{link}.stl").is_file()]
    if absent:
        raise RenderError(f"build folder {build_dir} lacks the meshes {', '.join(f'meshes/{n}.stl' for n in absent)}")

    try:
        import rerun as rr
    except ImportError as exc:
        raise RenderError(f"writing {path} needs the rerun SDK (pip install rerun-sdk): {exc}") from exc

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; the recording should look like any file
    rec = None
    try:
        rec = rr.RecordingStream(app_id)
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        rec.save(tmp)
        name = traj.meta.get("experiment") or traj.meta.get("hand") or hand.name
        rec.send_recording_name(str(name))
        _Writer(rr, rec, hand, traj, force_scale).write_all(mesh_dir, mesh_links, objects)
        rec.flush(timeout_sec=60.0)
        rec.disconnect()  # closes the file, after writing the footer (chunk manifest)
        rec = None
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        if rec is not None:
            with contextlib.suppress(Exception):  # the original error matters more
                rec.disconnect()
        tmp.unlink(missing_ok=True)
        if isinstance(exc, Exception) and not isinstance(exc, RenderError):
            raise RenderError(f"writing the rerun recording {path} failed: {type(exc).__name__}: {exc}") from exc
        raise
    return path


# ----------------------------------------------------------------------------- geometry helpers
def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w), normalised here -> (..., 3, 3) rotation matrices."""
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (x, y, z, w) with w >= 0.

    Vectorised Shepperd method: per matrix, the branch with the largest pivot
    (trace or a diagonal entry) is used, so no division by a small number.
    """
    m = np.asarray(rot, dtype=float)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    d = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    pivots = np.concatenate([d.sum(axis=1, keepdims=True), d], axis=1)  # trace, m00, m11, m22
    which = np.argmax(pivots, axis=1)
    q = np.empty((len(m), 4))
    sel = which == 0  # w largest
    if np.any(sel):
        mm = m[sel]
        s = np.sqrt(1.0 + pivots[sel, 0]) * 2.0
        q[sel] = np.stack(
            [(mm[:, 2, 1] - mm[:, 1, 2]) / s, (mm[:, 0, 2] - mm[:, 2, 0]) / s, (mm[:, 1, 0] - mm[:, 0, 1]) / s, 0.25 * s],
            axis=1,
        )
    for i in range(3):  # x, y or z largest
        j, k = (i + 1) % 3, (i + 2) % 3
        sel = which == i + 1
        if not np.any(sel):
            continue
        mm = m[sel]
        s = np.sqrt(np.maximum(1.0 + mm[:, i, i] - mm[:, j, j] - mm[:, k, k], 0.0)) * 2.0
        part = np.empty((len(mm), 4))
        part[:, i] = 0.25 * s
        part[:, j] = (mm[:, j, i] + mm[:, i, j]) / s
        part[:, k] = (mm[:, k, i] + mm[:, i, k]) / s
        part[:, 3] = (mm[:, k, j] - mm[:, j, k]) / s
        q[sel] = part
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q.reshape(shape + (4,))


def palm_poses(hand: HandSpec, traj: Trajectory) -> np.ndarray:
    """(T, 4, 4) world_T_palm from the ``base/<palm>/*`` columns, or ``hand.world_T_hand`` throughout."""
    prefix = f"base/{hand.palm_link}"
    n = len(traj)
    if f"{prefix}/x" not in traj.columns:
        return np.broadcast_to(np.asarray(hand.world_T_hand, dtype=float), (n, 4, 4)).copy()
    pose = traj.matrix(prefix, _POSE_FIELDS)
    out = np.zeros((n, 4, 4))
    out[:, :3, :3] = quat_to_matrix(pose[:, 3:])
    out[:, :3, 3] = pose[:, :3]
    out[:, 3, 3] = 1.0
    return out


def link_world_frames(hand: HandSpec, traj: Trajectory) -> dict[str, np.ndarray]:
    """link -> (T, 4, 4) world_T_link for every link of ``hand`` (palm, finger links, tips)."""
    q = traj.matrix("q", hand.joint_names)
    world = palm_poses(hand, traj)
    n = len(traj)
    local = {name: np.empty((n, 4, 4)) for name in hand.frame_names}
    for i in range(n):
        for name, T in hand.fk(q[i]).items():
            local[name][i] = T
    out = {hand.palm_link: world}
    for name in hand.frame_names:
        out[name] = world @ local[name]
    return out


def _points_in_world(frames: np.ndarray, xyz: np.ndarray | Sequence[float]) -> np.ndarray:
    """(T, 3) world positions of a point fixed at ``xyz`` in a frame given as (T, 4, 4)."""
    return frames[:, :3, :3] @ np.asarray(xyz, dtype=float) + frames[:, :3, 3]


def tendon_strips(hand: HandSpec, frames: dict[str, np.ndarray], tendon: Any, q: np.ndarray) -> list[np.ndarray]:
    """A tendon's route as a list of (T, k, 3) world polylines (one per finger crossed; see the module doc).

    ``frames`` as from :func:`link_world_frames`; ``q`` (T, n) the joint angles in ``hand.joint_names`` order.
    """
    if tendon.kind == "path":
        if len(tendon.path) < 2:
            return []
        return [np.stack([_points_in_world(frames[link], xyz) for link, xyz in tendon.path], axis=1)]
    from handpipe.model.resolve import FingerSpec

    arms = np.asarray(tendon.moment_arms, dtype=float)
    strips = []
    first = 0  # index of the finger's first joint in the hand joint vector
    for f in hand.fingers:
        if not isinstance(f, FingerSpec):  # an imported finger (ChainSpec) has no DH rows to place a pulley's path on
            first += f.n_joints
            continue
        r = arms[first : first + f.n_joints]
        crossed = np.flatnonzero(r != 0.0)
        if crossed.size:
            k0, k1 = int(crossed[0]), int(crossed[-1])
            # Lead-in: proximal of the first crossed joint, in that joint's frame at zero angle.
            zero = frames[f.link_names[k0]] @ _rot_z(-q[:, first + k0])
            lead = 0.5 * (_link_length(f, k0) or min(x for x in f.lengths if x > 0))
            pts = [_points_in_world(zero, (-lead, r[k0], 0.0))]
            arm = r[k0]
            for k in range(k0, k1 + 1):
                arm = r[k] if r[k] != 0.0 else arm  # a joint between crossed ones: keep the side
                pts.append(_points_in_world(frames[f.link_names[k]], (0.0, arm, 0.0)))
            if _link_length(f, k1) > 0:
                a, d = PULLEY_INSERTION * float(f.dh.a[k1]), PULLEY_INSERTION * float(f.dh.d[k1])
                pts.append(_points_in_world(frames[f.link_names[k1]], (a, r[k1], d)))
            strips.append(np.stack(pts, axis=1))
        first += f.n_joints
    return strips


def wrapped_routes(hand: HandSpec, frames: dict[str, np.ndarray], q: np.ndarray) -> dict[int, list[np.ndarray]]:
    """tendon index -> per sample its world route (k_i, 3) along ``route_points``, for every
    via-point tendon with wrap surfaces (see the module doc); ``frames`` and ``q`` as for
    :func:`tendon_strips`."""
    wrapped = [i for i, t in enumerate(hand.tendons) if t.kind == "path" and t.wraps]
    if not wrapped:
        return {}
    from handpipe.model.tendons import TendonKinematics

    kin = TendonKinematics(hand)
    palm = frames[hand.palm_link]
    out: dict[int, list[np.ndarray]] = {i: [] for i in wrapped}
    for k in range(len(q)):
        routes = kin.route_points(q[k], arc_samples=WRAP_ARC_SAMPLES)
        R, o = palm[k, :3, :3], palm[k, :3, 3]
        for i in wrapped:
            out[i].append(np.asarray(routes[i]) @ R.T + o)
    return out


def _link_length(finger: Any, k: int) -> float:
    """|a| + |d| of DH row k [m]: 0 for a link without length (e.g. an abduction link)."""
    return abs(float(finger.dh.a[k])) + abs(float(finger.dh.d[k]))


def _rot_z(angle: np.ndarray) -> np.ndarray:
    """(T, 4, 4) rotations about z by ``angle`` (T,) [rad]."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = out[..., 3, 3] = 1.0
    return out


def tension_colors(tension: np.ndarray, reference: float) -> np.ndarray:
    """(T, 4) uint8 RGBA: blue at zero tension, yellow at half ``reference``, red at or above it."""
    f = np.clip(np.asarray(tension, dtype=float) / reference, 0.0, 1.0) * (len(_TENSION_STOPS) - 1)
    i = np.minimum(f.astype(int), len(_TENSION_STOPS) - 2)
    w = (f - i)[:, None]
    rgb = _TENSION_STOPS[i] * (1 - w) + _TENSION_STOPS[i + 1] * w
    out = np.full((len(f), 4), 255, dtype=np.uint8)
    out[:, :3] = np.round(rgb).astype(np.uint8)
    return out


def load_mesh(path: Path, scale: float = 1.0):
    """A triangle mesh from an STL file as loaded (no vertex merging, so faces stay flat), times ``scale``."""
    import trimesh

    try:
        mesh = trimesh.load(str(path), file_type="stl", process=False, force="mesh")
    except Exception as exc:
        raise RenderError(f"cannot read mesh {path}: {type(exc).__name__}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise RenderError(f"mesh {path} holds no triangles")
    if scale != 1.0:
        mesh.apply_scale(scale)
    return mesh


# ----------------------------------------------------------------------------- the writer
class _Writer:
    """Logs one trajectory into an open recording stream."""

    def __init__(self, rr: Any, rec: Any, hand: HandSpec, traj: Trajectory, force_scale: float):
        self.rr, self.rec, self.hand, self.traj = rr, rec, hand, traj
        self.force_scale = force_scale
        # Integer nanoseconds, rounded: rerun turns a float array of seconds into
        # nanoseconds by truncation (np.arange(501) * 0.01 gives 2.05 s -> 2049999999 ns).
        self.time_ns = np.round(np.asarray(traj.time, dtype=float) * 1e9).astype(np.int64)
        self.q = traj.matrix("q", hand.joint_names)

    # -- low level
    def _times(self) -> list[Any]:
        return [self.rr.TimeColumn(TIMELINE, duration=self.time_ns.astype("timedelta64[ns]"))]

    def _columns(self, entity: str, columns: Any) -> None:
        self.rec.send_columns(entity, indexes=self._times(), columns=columns, strict=True)

    def _static(self, entity: str, *archetypes: Any) -> None:
        self.rec.log(entity, *archetypes, static=True, strict=True)

    def _mesh3d(self, mesh: Any, rgba: Sequence[int]):
        v = np.asarray(mesh.vertices, dtype=np.float32)
        f = np.asarray(mesh.faces, dtype=np.uint32)
        normals = np.zeros_like(v)
        fn = np.asarray(mesh.face_normals, dtype=np.float32)
        normals[f[:, 0]] = fn
        normals[f[:, 1]] = fn
        normals[f[:, 2]] = fn
        return self.rr.Mesh3D(vertex_positions=v, triangle_indices=f, vertex_normals=normals, albedo_factor=rgba)

    # -- content
    def write_all(self, mesh_dir: Path, mesh_links: Sequence[str], objects: Sequence[ObjectSpec]) -> None:
        rr = self.rr
        self._static("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        frames = link_world_frames(self.hand, self.traj)
        self.write_hand(frames, mesh_dir, mesh_links)
        self.write_tendons(frames)
        self.write_wraps(frames)
        centres = self.write_objects(objects)
        self.write_contacts(centres)
        self.write_plots()

    def write_hand(self, frames: dict[str, np.ndarray], mesh_dir: Path, mesh_links: Sequence[str]) -> None:
        rr, hand = self.rr, self.hand
        colour = {hand.palm_link: _PALM_RGBA}
        for i, f in enumerate(hand.fingers):
            for link in f.link_names:
                colour[link] = _FINGER_RGBA[i % len(_FINGER_RGBA)]
        for link in mesh_links:  # links on no finger's chain (an imported hand's fixed parts): the palm's colour
            self._static(f"hand/{link}", self._mesh3d(load_mesh(mesh_dir / f"{link}.stl"), colour.get(link, _PALM_RGBA)))
        for f in hand.fingers:
            self._static(f"hand/{f.tip_name}", rr.TransformAxes3D(TIP_AXIS_LENGTH))
        for link in hand.link_names:
            T = frames[link]
            # Quaternions, not mat3x3: rerun converts a mat3x3 column one matrix at a time in Python.
            quat = matrix_to_quat(T[:, :3, :3])
            self._columns(f"hand/{link}", rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=quat))

    def write_tendons(self, frames: dict[str, np.ndarray]) -> None:
        rr, traj = self.rr, self.traj
        tensions = traj.matrix("tension")
        observed = float(np.max(tensions)) if tensions.size else 0.0
        n = len(traj)
        routes = wrapped_routes(self.hand, frames, self.q)
        for i, t in enumerate(self.hand.tendons):
            strips = tendon_strips(self.hand, frames, t, self.q) if i not in routes else []
            if not strips and i not in routes:
                continue
            entity = f"tendons/{t.name}"
            self._static(entity, rr.LineStrips3D.from_fields(radii=[TENDON_RADIUS]))
            key = f"tension/{t.name}"
            if key in traj.columns:
                limit = t.tension_limits[1]
                ref = limit if math.isfinite(limit) and limit > 0 else observed
                colors = tension_colors(traj.columns[key], ref if ref > 0 else 1.0)
            else:
                colors = np.tile(np.array([128, 128, 128, 255], dtype=np.uint8), (n, 1))
            per_row = len(strips) if i not in routes else 1
            if i in routes:
                rows = routes[i]
                same = len({len(r) for r in rows}) == 1
                # One strip per row; its point count changes where a wrap surface lifts off.
                flat: Any = np.ascontiguousarray(np.stack(rows)) if same else [np.ascontiguousarray(r) for r in rows]
            elif per_row == 1:
                flat = np.ascontiguousarray(strips[0])  # (T, k, 3): rerun's numpy fast path
            else:
                # Row i holds one strip per finger crossed, the rows one after the other.
                flat = [s[i] for i in range(n) for s in strips]
            cols = rr.LineStrips3D.columns(strips=flat, colors=np.repeat(colors, per_row, axis=0))
            if per_row != 1:
                cols = cols.partition([per_row] * n)
            self._columns(entity, cols)

    def write_wraps(self, frames: dict[str, np.ndarray]) -> None:
        """Every tendon's wrap surfaces: static shape, world pose over time."""
        rr = self.rr
        for t in self.hand.tendons:
            for k, w in enumerate(t.wraps if t.kind == "path" else ()):
                entity = f"wraps/{t.name}/{k}"
                r = float(w.radius)
                if w.kind == "sphere":
                    shape = rr.Ellipsoids3D(half_sizes=[[r, r, r]], colors=[_WRAP_RGBA], fill_mode="solid")
                else:
                    shape = rr.Cylinders3D(lengths=[WRAP_LENGTH_RADII * r], radii=[r], colors=[_WRAP_RGBA], fill_mode="solid")
                self._static(entity, shape)
                T = frames[w.link] @ np.asarray(w.pose, dtype=float)
                self._columns(entity, rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=matrix_to_quat(T[:, :3, :3])))

    def write_objects(self, objects: Sequence[ObjectSpec]) -> list[np.ndarray]:
        """Log the objects; return each object's world centre over time, (T, 3)."""
        rr, traj = self.rr, self.traj
        n = len(traj)
        centres = []
        specs = {o.name: o for o in objects}
        names = list(dict.fromkeys([*specs, *traj.object_names()]))
        for name in names:
            entity = f"objects/{name}"
            o = specs.get(name)
            if o is None:
                self._static(entity, rr.TransformAxes3D(TIP_AXIS_LENGTH * 2))
            else:
                self._static(entity, self._object_shape(o))
            if f"object/{name}/x" in traj.columns:
                pose = traj.matrix(f"object/{name}", _POSE_FIELDS)
                quat = pose[:, 3:] / np.linalg.norm(pose[:, 3:], axis=1, keepdims=True)
                self._columns(entity, rr.Transform3D.columns(translation=pose[:, :3], quaternion=quat))
                centres.append(pose[:, :3])
            else:
                T = np.asarray(o.pose, dtype=float)  # type: ignore[union-attr]
                self._static(entity, rr.Transform3D(translation=T[:3, 3], quaternion=matrix_to_quat(T[:3, :3])))
                centres.append(np.broadcast_to(T[:3, 3], (n, 3)))
        return centres

    def _object_shape(self, o: ObjectSpec):
        rr = self.rr
        if o.shape == "box":
            return rr.Boxes3D(half_sizes=[np.asarray(o.size, dtype=float) / 2], colors=[_OBJECT_RGBA], fill_mode="solid")
        if o.shape == "sphere":
            r = o.dimension("radius")
            return rr.Ellipsoids3D(half_sizes=[[r, r, r]], colors=[_OBJECT_RGBA], fill_mode="solid")
        if o.shape == "cylinder":
            # rerun's cylinders run along z, centred on the origin, as PyBullet's do.
            return rr.Cylinders3D(lengths=[o.dimension("height")], radii=[o.dimension("radius")], colors=[_OBJECT_RGBA], fill_mode="solid")
        if o.shape == "mesh":
            if o.stl is None:
                raise RenderError(f"mesh object {o.name!r} has no STL file")
            return self._mesh3d(load_mesh(Path(o.stl), float(o.scale)), _OBJECT_RGBA)
        raise RenderError(f"object {o.name!r}: unknown shape {o.shape!r}")

    def write_contacts(self, centres: Sequence[np.ndarray]) -> None:
        rr, traj = self.rr, self.traj
        n = len(traj)
        for link in traj.contact_links():
            force = traj.columns[f"contact/{link}/force"]
            if f"contact/{link}/x" not in traj.columns:
                continue
            p = traj.matrix(f"contact/{link}", ["x", "y", "z"])
            on = np.all(np.isfinite(p), axis=1) & (force > 0)
            lengths = on.astype(int)
            pts = p[on]
            self._static(f"contacts/{link}/point", rr.Points3D.from_fields(radii=[CONTACT_RADIUS], colors=[_CONTACT_RGBA]))
            self._columns(f"contacts/{link}/point", rr.Points3D.columns(positions=pts).partition(lengths))
            direction = np.tile([0.0, 0.0, 1.0], (n, 1))
            if centres:
                stack = np.stack(centres, axis=0)  # (objects, T, 3)
                delta = stack - p[None]
                dist = np.linalg.norm(delta, axis=2)
                nearest = np.argmin(np.where(np.isfinite(dist), dist, np.inf), axis=0)
                d = delta[nearest, np.arange(n)]
                norm = np.linalg.norm(d, axis=1)
                ok = np.isfinite(norm) & (norm > 1e-9)
                direction[ok] = d[ok] / norm[ok, None]
            vectors = (direction * (force * self.force_scale)[:, None])[on]
            self._static(f"contacts/{link}/force", rr.Arrows3D.from_fields(colors=[_CONTACT_RGBA]))
            self._columns(
                f"contacts/{link}/force",
                rr.Arrows3D.columns(origins=pts, vectors=vectors).partition(lengths),
            )

    def write_plots(self) -> None:
        rr, traj = self.rr, self.traj
        for column, values in traj.columns.items():
            group, _, name = column.partition("/")
            if group in _PLOT_GROUPS and "/" not in name:
                self._columns(f"plots/{column}", rr.Scalars.columns(scalars=values))
        for name in traj.joint_names():
            ref = f"q_ref/{name}"
            if ref in traj.columns:
                err = traj.columns[f"q/{name}"] - traj.columns[ref]
                self._columns(f"plots/tracking_error/{name}", rr.Scalars.columns(scalars=err))
        for link in traj.contact_links():
            self._columns(f"plots/contact_force/{link}", rr.Scalars.columns(scalars=traj.columns[f"contact/{link}/force"]))
