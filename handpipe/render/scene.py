"""A MuJoCo model to draw: the built hand (its palm a mocap body, so the hand can move),
the table, the objects (mocap bodies), a floor, lights and a sky.

Only for pictures: physics stays in PyBullet. Bodies are placed per frame from a
Trajectory with :func:`pose_frame`.
"""

from __future__ import annotations

from dataclasses import dataclass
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


@dataclass
class DrawModel:
    """A compiled MuJoCo model of a hand and its scene, with index maps for posing it.

    Attributes:
        qpos_adr: qpos address of every hand joint, in handpipe's joint order.
        palm_mocap: mocap index of the palm; object_mocap: object name -> mocap index.
        body_id: link name -> MuJoCo body id.
    """

    model: "mujoco.MjModel"
    data: "mujoco.MjData"
    qpos_adr: np.ndarray
    palm_mocap: int
    object_mocap: dict[str, int]
    body_id: dict[str, int]


def draw_model(
    hand: "HandSpec",
    urdf: Path,
    *,
    table: "Optional[TableSpec]" = None,
    objects: "Sequence[ObjectSpec]" = (),
    width: int = 640,
    height: int = 480,
) -> DrawModel:
    """Load the build's URDF into MuJoCo and add the scene around it."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.visual.global_.offwidth = max(width, 640)
    spec.visual.global_.offheight = max(height, 480)
    spec.visual.quality.shadowsize = 1024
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
    # The floor: well below the table, or below the palm for a hand on its own.
    floor_z = table.height - 0.3 if table is not None else -(hand.palm.length + 0.05)
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1], pos=[0, 0, floor_z],
        material="floor", contype=0, conaffinity=0,
    )
    spec.worldbody.add_light(name="key", pos=[0.4, -0.6, 1.2], dir=[-0.3, 0.5, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.7, 0.7, 0.7])
    spec.worldbody.add_light(name="fill", pos=[-0.5, 0.4, 0.8], dir=[0.4, -0.3, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.3, 0.3, 0.3])
    if table is not None:
        spec.worldbody.add_geom(
            name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[table.size[0] / 2, table.size[1] / 2, 0.01],
            pos=[table.xy[0], table.xy[1], table.height - 0.01], rgba=list(TABLE_RGBA), contype=0, conaffinity=0,
        )
    for o in objects:
        body = spec.worldbody.add_body(name=f"object_{o.name}", mocap=True)
        kw = dict(rgba=list(OBJECT_RGBA), contype=0, conaffinity=0)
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
    object_mocap = {
        o.name: int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"object_{o.name}")])
        for o in objects
    }
    return DrawModel(model, data, qpos_adr, palm_mocap, object_mocap, body_id)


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


def hand_pose_matrix(pose: np.ndarray) -> np.ndarray:
    """4x4 world transform from (x, y, z, qx, qy, qz, qw)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(pose[3:7]).as_matrix()
    T[:3, 3] = pose[:3]
    return T
