"""A MuJoCo model to draw: the built hand (its palm a mocap body, so the hand can move),
the table, the objects (mocap bodies), a floor, lights and a sky.

Only for pictures: physics stays in PyBullet. Bodies are placed per frame from a
Trajectory with :func:`pose_frame`.

The scene is fitted to what it shows (:func:`fit_scene`, before the first picture): the
box around the hand and the objects over every frame sets the floor (below the box's
lowest point; well below the table when there is one), the model's centre and extent
(the near and far planes follow from them) and the shadow map, which covers that box and
the table and nothing else, so its texels are small. :func:`place_lights` aims the one
shadow-casting (key) light at the box from behind the camera; the fill light casts no
shadow (two shadow-casting lights drew every shadow twice) and the floor casts none on
itself (a plane shadowing itself is what made the dotted moire, "shadow acne", on it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

if TYPE_CHECKING:
    import mujoco

    from handpipe.model.resolve import HandSpec
    from handpipe.simulate.experiment import ObjectSpec, TableSpec

#: Colours (RGBA) of the hand, the objects and the table.
HAND_RGBA = (0.86, 0.72, 0.62, 1.0)
OBJECT_RGBA = (0.25, 0.55, 0.85, 1.0)
TABLE_RGBA = (0.55, 0.45, 0.35, 1.0)
#: Geom group of the objects (the hand's visual shapes are group 1, hidden ones 3): rays that
#: test whether an object is in view can look for the objects alone.
OBJECT_GROUP = 2
#: Shadow map [texels a side]: over the fitted box, about 0.3 mm a texel for a hand on a table
#: (4096 looks the same and costs OSMesa ~20 ms more a frame).
SHADOW_MAP_PX = 2048
#: The floor: this far below the lowest point of what is framed [m], and at least this far
#: below a table's top [m].
FLOOR_GAP_M = 0.004
FLOOR_BELOW_TABLE_M = 0.3
#: Key light: it comes from behind the camera, this many degrees to its left (seen from the
#: camera), and this many degrees above the horizon; the fill light from the other side.
KEY_AZIMUTH_OFFSET = 25.0
KEY_ELEVATION = 58.0
FILL_AZIMUTH_OFFSET = -120.0
FILL_ELEVATION = 40.0
#: Smallest extent of a fitted scene [m] (a degenerate box still gets a camera and a shadow).
MIN_EXTENT_M = 0.03


@dataclass
class DrawModel:
    """A compiled MuJoCo model of a hand and its scene, with index maps for posing it.

    Attributes:
        qpos_adr: qpos address of every hand joint, in handpipe's joint order.
        palm_mocap: mocap index of the palm; object_mocap: object name -> mocap index.
        body_id: link name -> MuJoCo body id.
        hand_geoms: ids of the hand's drawn geoms; object_geoms: of the objects' geoms.
        floor_geom, key_light, fill_light: ids of the floor and of the two lights.
        table_box: (low, high) corners [m] of the table top, or None.
        shadow_box: (low, high) corners [m] of what casts shadows (set by :func:`fit_scene`).
    """

    model: "mujoco.MjModel"
    data: "mujoco.MjData"
    qpos_adr: np.ndarray
    palm_mocap: int
    object_mocap: dict[str, int]
    body_id: dict[str, int]
    hand_geoms: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    object_geoms: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    floor_geom: int = -1
    key_light: int = 0
    fill_light: int = 1
    table_box: Optional[tuple[np.ndarray, np.ndarray]] = None
    shadow_box: Optional[tuple[np.ndarray, np.ndarray]] = None


def draw_model(
    hand: "HandSpec",
    urdf: Path,
    *,
    table: "Optional[TableSpec]" = None,
    objects: "Sequence[ObjectSpec]" = (),
    width: int = 640,
    height: int = 480,
) -> DrawModel:
    """Load the build's URDF into MuJoCo and add the scene around it (call :func:`fit_scene`
    before the first picture to fit the floor, the clipping planes and the shadows to it)."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.visual.global_.offwidth = max(width, 640)
    spec.visual.global_.offheight = max(height, 480)
    spec.visual.quality.shadowsize = SHADOW_MAP_PX
    # The headlight (from the camera, no shadow) only lifts the dark sides: the key light models.
    spec.visual.headlight.ambient = [0.15, 0.15, 0.15]
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]
    spec.visual.headlight.specular = [0.1, 0.1, 0.1]
    for body in spec.bodies:
        # MuJoCo reads a URDF <visual> as a geom of group 1 without contacts, a <collision> as one of
        # group 0: draw a link's visual shapes (a DH link's mesh, not its convex hull; an imported
        # link's meshes, not the boxes approximating them), or its collision shapes if it has no other.
        geoms = list(body.geoms)
        has_visual = any(g.group == 1 for g in geoms)
        for g in geoms:
            if has_visual and g.group != 1:
                g.rgba = [0, 0, 0, 0]
                g.group = 3
            else:
                g.rgba = list(HAND_RGBA)
            g.contype = 0
            g.conaffinity = 0
    spec.body(hand.palm_link).mocap = True
    spec.add_texture(
        name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.92, 0.94, 0.97], rgb2=[0.55, 0.62, 0.72], width=256, height=256,
    )
    spec.add_texture(
        name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.82, 0.82, 0.82], rgb2=[0.74, 0.74, 0.74], width=256, height=256,
    )
    mat = spec.add_material(name="floor", texrepeat=[20, 20], reflectance=0.05)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    # The floor: well below the table, or below the palm for a hand on its own (until fit_scene
    # puts it below the lowest point of what is framed). It casts no shadow: on itself that is acne.
    floor_z = table.height - FLOOR_BELOW_TABLE_M if table is not None else -(hand.palm.length + 0.05)
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1], pos=[0, 0, floor_z],
        material="floor", contype=0, conaffinity=0, castshadow=False,
    )
    # One light casts the shadows; place_lights aims both at the fitted scene.
    spec.worldbody.add_light(name="key", pos=[0.4, -0.6, 1.2], dir=[-0.3, 0.5, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                             diffuse=[0.65, 0.65, 0.65], specular=[0.2, 0.2, 0.2], castshadow=True)
    spec.worldbody.add_light(name="fill", pos=[-0.5, 0.4, 0.8], dir=[0.4, -0.3, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                             diffuse=[0.3, 0.3, 0.3], specular=[0.0, 0.0, 0.0], castshadow=False)
    table_box = None
    if table is not None:
        spec.worldbody.add_geom(
            name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[table.size[0] / 2, table.size[1] / 2, 0.01],
            pos=[table.xy[0], table.xy[1], table.height - 0.01], rgba=list(TABLE_RGBA), contype=0, conaffinity=0,
        )
        half = np.array([table.size[0] / 2, table.size[1] / 2, 0.01])
        mid = np.array([table.xy[0], table.xy[1], table.height - 0.01])
        table_box = (mid - half, mid + half)
    for o in objects:
        body = spec.worldbody.add_body(name=f"object_{o.name}", mocap=True)
        kw = dict(rgba=list(OBJECT_RGBA), contype=0, conaffinity=0, group=OBJECT_GROUP)
        if o.shape == "box":
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=(np.asarray(o.size) / 2).tolist(), **kw)
        elif o.shape == "sphere":
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[o.dimension("radius"), 0, 0], **kw)
        elif o.shape == "cylinder":
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[o.dimension("radius"), o.dimension("height") / 2, 0], **kw)
        else:
            spec.add_mesh(name=f"object_{o.name}_mesh", file=str(o.mesh_file()), scale=[o.scale] * 3)
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"object_{o.name}_mesh", **kw)
    model = spec.compile()
    data = mujoco.MjData(model)
    qpos_adr = np.array(
        [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in hand.joint_names], dtype=int
    )
    body_id = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in hand.link_names}
    palm_mocap = int(model.body_mocapid[body_id[hand.palm_link]])
    object_body = {
        o.name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"object_{o.name}") for o in objects
    }
    object_mocap = {name: int(model.body_mocapid[b]) for name, b in object_body.items()}
    visible = model.geom_rgba[:, 3] > 0
    hand_geoms = np.flatnonzero(np.isin(model.geom_bodyid, list(body_id.values())) & visible)
    object_geoms = np.flatnonzero(np.isin(model.geom_bodyid, list(object_body.values())))
    return DrawModel(
        model, data, qpos_adr, palm_mocap, object_mocap, body_id, hand_geoms=hand_geoms, object_geoms=object_geoms,
        floor_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor"),
        key_light=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, "key"),
        fill_light=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, "fill"),
        table_box=table_box,
    )


def pose_frame(
    dm: DrawModel,
    q: np.ndarray,
    palm: Optional[np.ndarray] = None,
    objects: Optional[dict[str, np.ndarray]] = None,
) -> None:
    """Place the hand at joints ``q`` [rad], its palm at pose ``palm`` (x, y, z, qx, qy, qz, qw; world),
    and objects at their poses (same layout), then update the model's kinematics."""
    import mujoco

    dm.data.qpos[dm.qpos_adr] = q
    if palm is not None:
        dm.data.mocap_pos[dm.palm_mocap] = palm[:3]
        dm.data.mocap_quat[dm.palm_mocap] = [palm[6], palm[3], palm[4], palm[5]]  # MuJoCo: w first
    for name, pose in (objects or {}).items():
        k = dm.object_mocap[name]
        dm.data.mocap_pos[k] = pose[:3]
        dm.data.mocap_quat[k] = [pose[6], pose[3], pose[4], pose[5]]
    mujoco.mj_kinematics(dm.model, dm.data)
    mujoco.mj_camlight(dm.model, dm.data)


def geom_bounds(dm: DrawModel, geoms: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounds (low, high) [m] of geoms in the current pose: exact for
    spheres, capsules, cylinders, ellipsoids and boxes, through the vertices for meshes."""
    import mujoco

    m, d = dm.model, dm.data
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    T = mujoco.mjtGeom
    for g in geoms:
        c, R, s, t = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), m.geom_size[g], m.geom_type[g]
        if t == T.mjGEOM_MESH:
            k = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[k] : m.mesh_vertadr[k] + m.mesh_vertnum[k]]
            p = c + v @ R.T
            lo, hi = np.minimum(lo, p.min(axis=0)), np.maximum(hi, p.max(axis=0))
            continue
        if t == T.mjGEOM_SPHERE:
            e = np.full(3, s[0])
        elif t == T.mjGEOM_CAPSULE:
            e = np.abs(R[:, 2]) * s[1] + s[0]
        elif t == T.mjGEOM_CYLINDER:
            e = np.abs(R[:, 2]) * s[1] + s[0] * np.sqrt(np.clip(1.0 - R[:, 2] ** 2, 0.0, 1.0))
        elif t == T.mjGEOM_ELLIPSOID:
            e = np.sqrt((R**2) @ (s**2))
        elif t == T.mjGEOM_BOX:
            e = np.abs(R) @ s
        else:  # anything else: its bounding box in its own frame
            c = c + R @ m.geom_aabb[g, :3]
            e = np.abs(R) @ m.geom_aabb[g, 3:]
        lo, hi = np.minimum(lo, c - e), np.maximum(hi, c + e)
    return lo, hi


def scene_points(dm: DrawModel) -> np.ndarray:
    """Points (N, 3) [m] that bound what a picture frames in the current pose: the corners of the
    world bounds of each of the hand's drawn geoms and of the objects' geoms, the link origins
    and the objects' positions."""
    pts = []
    for g in (*dm.hand_geoms, *dm.object_geoms):
        lo, hi = geom_bounds(dm, [g])
        pts.append(np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)]))
    pts.append(np.array([dm.data.xpos[b] for b in dm.body_id.values()]).reshape(-1, 3))
    pts.append(np.array([dm.data.mocap_pos[k] for k in dm.object_mocap.values()]).reshape(-1, 3))
    return np.concatenate(pts)


def fit_scene(dm: DrawModel, lo: np.ndarray, hi: np.ndarray) -> None:
    """Fit the floor, the model's centre and extent, the clipping planes and the shadow map to
    the box ``lo``..``hi`` [m] (what the pictures frame, over all of them).

    The floor goes :data:`FLOOR_GAP_M` below the box (a thumb pointing down stays above it),
    and at least :data:`FLOOR_BELOW_TABLE_M` below a table. The shadow map covers the box and
    the table top. Call it before a :class:`~handpipe.render.images.Painter` draws its first
    picture: MuJoCo reads the shadow settings when it makes the rendering context.
    """
    m = dm.model
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    extent = max(float(np.linalg.norm(hi - lo)) / 2, MIN_EXTENT_M)
    floor_z = float(lo[2]) - FLOOR_GAP_M
    if dm.table_box is not None:
        floor_z = min(floor_z, float(dm.table_box[1][2]) - FLOOR_BELOW_TABLE_M)
    if dm.floor_geom >= 0:
        m.geom_pos[dm.floor_geom, 2] = floor_z
    m.stat.center[:] = (lo + hi) / 2
    m.stat.extent = extent
    # Near and far planes (fractions of the extent): in front of the closest camera, past the floor's far edge.
    m.vis.map.znear = 0.02
    m.vis.map.zfar = 12.0 + 4.0 / extent
    # What casts shadows: the box and the table top. A directional light's shadow map spans
    # +-shadowclip * extent around the light's axis, which place_lights aims at their centre.
    slo, shi = lo, hi
    if dm.table_box is not None:
        slo, shi = np.minimum(slo, dm.table_box[0]), np.maximum(shi, dm.table_box[1])
    m.vis.map.shadowclip = 1.05 * max(float(np.linalg.norm(shi - slo)) / 2, MIN_EXTENT_M) / extent
    dm.shadow_box = (slo, shi)


def place_lights(dm: DrawModel, azimuth: float) -> None:
    """Aim the key light (the one shadow caster) and the fill light at the fitted scene, for a
    camera looking along ``azimuth`` [deg] (MuJoCo's: 90 looks along +y). Call after :func:`fit_scene`."""
    import mujoco

    m = dm.model
    if dm.shadow_box is not None:
        slo, shi = dm.shadow_box
    else:
        slo, shi = m.stat.center - m.stat.extent, m.stat.center + m.stat.extent
    centre = (slo + shi) / 2
    radius = max(float(np.linalg.norm(shi - slo)) / 2, MIN_EXTENT_M)
    for light, offset, elevation in ((dm.key_light, KEY_AZIMUTH_OFFSET, KEY_ELEVATION),
                                     (dm.fill_light, FILL_AZIMUTH_OFFSET, FILL_ELEVATION)):
        az, el = math.radians(azimuth + offset), math.radians(elevation)
        d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)])
        m.light_dir[light] = d
        # The shadow camera sits at the light's position: outside what casts shadows.
        m.light_pos[light] = centre - d * (2.0 * radius + 0.05)
    mujoco.mj_camlight(m, dm.data)


def hand_pose_matrix(pose: np.ndarray) -> np.ndarray:
    """4x4 world transform from (x, y, z, qx, qy, qz, qw)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(pose[3:7]).as_matrix()
    T[:3, 3] = pose[:3]
    return T
