"""Headless pictures with MuJoCo's renderer (OSMesa; MUJOCO_GL is set in handpipe/__init__.py).

Cameras are named presets (front, side, top, iso) or free ones (position,
look-at, field of view). Tendons are drawn along their routes, coloured from
blue (slack) to red (the run's highest tension); contact forces as arrows.
A via-point tendon with wrap surfaces follows
:meth:`handpipe.model.tendons.TendonKinematics.route_points` (its arcs over the active
wraps), and each wrap surface is drawn translucent on its link: a cylinder of the
wrap's radius (:data:`WRAP_DRAW_SCALE` of it, so the tendon on it stays in front),
:data:`WRAP_LENGTH_RADII` radii long along its axis, or a sphere.
Hands without wrap surfaces are drawn as before (a route without wraps is its via points).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from handpipe.errors import RenderError
from handpipe.render.scene import DrawModel

if TYPE_CHECKING:
    from handpipe.model.resolve import HandSpec
    from handpipe.model.tendons import TendonKinematics

#: Named cameras: azimuth and elevation [deg] of a free camera looking at the hand.
PRESETS: dict[str, tuple[float, float]] = {
    "front": (90.0, -12.0),  # from the palm side (-y)
    "side": (180.0, -12.0),  # from +x
    "top": (90.0, -89.0),
    "iso": (125.0, -28.0),
}
#: Tendon line width [px] (drawn as GL lines: capsules would cost OSMesa ~1 ms each) and
#: contact arrow length per newton [m/N], up to a longest arrow [m].
TENDON_WIDTH_PX = 3.0
ARROW_MAX_M = 0.05
ARROW_M_PER_N = 0.01
#: Wrap surfaces: a cylinder is drawn this many radii long; their colour (translucent); they
#: are drawn this much smaller than their radius, so that a tendon lying on one stays in front
#: of it (not blended into it or hidden by the depth test).
WRAP_LENGTH_RADII = 2.0
WRAP_RGBA = (0.35, 0.75, 0.85, 0.35)
WRAP_DRAW_SCALE = 0.95
#: Points sampled along the arc over an active wrap surface.
WRAP_ARC_SAMPLES = 12


@dataclass(frozen=True)
class Camera:
    """A camera: a preset name, or a position and a look-at point [m]; field of view [deg]."""

    name: str = "front"
    position: Optional[tuple[float, float, float]] = None
    look_at: Optional[tuple[float, float, float]] = None
    fov: float = 45.0


def _free_camera(cam: Camera, center: np.ndarray, extent: float):
    import mujoco

    c = mujoco.MjvCamera()
    c.type = mujoco.mjtCamera.mjCAMERA_FREE
    if cam.position is not None:
        target = np.asarray(cam.look_at if cam.look_at is not None else center, dtype=float)
        d = target - np.asarray(cam.position, dtype=float)
        c.lookat[:] = target
        c.distance = float(np.linalg.norm(d))
        c.azimuth = math.degrees(math.atan2(d[1], d[0]))
        c.elevation = math.degrees(math.asin(d[2] / max(np.linalg.norm(d), 1e-12)))
        return c
    if cam.name not in PRESETS:
        raise ValueError(f"unknown camera preset {cam.name!r}; presets: {', '.join(PRESETS)}")
    c.lookat[:] = center if cam.look_at is None else cam.look_at
    # Far enough that the whole hand fits the field of view.
    c.distance = 1.05 * extent / math.tan(math.radians(cam.fov) / 2)
    c.azimuth, c.elevation = PRESETS[cam.name]
    return c


class Painter:
    """Renders frames of one DrawModel (reuses one OSMesa context)."""

    def __init__(self, dm: DrawModel, hand: "HandSpec", width: int = 640, height: int = 480):
        import mujoco

        self.dm, self.hand = dm, hand
        self.renderer = mujoco.Renderer(dm.model, height=height, width=width)
        self.width, self.height = width, height
        self._wrapped = [i for i, t in enumerate(hand.tendons) if t.kind == "path" and t.wraps]
        self._kin: Optional[TendonKinematics] = None  # built when a tendon has wrap surfaces

    def close(self) -> None:
        self.renderer.close()

    def framing(self) -> tuple[np.ndarray, float]:
        """Centre and half-extent [m] of the hand's link frames in the current pose."""
        pts = np.array([self.dm.data.xpos[b] for b in self.dm.body_id.values()])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 0.02)

    def render(
        self,
        camera: Camera,
        tensions: Optional[np.ndarray] = None,
        tension_scale: float = 1.0,
        contacts: Sequence[tuple[np.ndarray, np.ndarray, float]] = (),
        framing: Optional[tuple[np.ndarray, float]] = None,
        wraps: bool = True,
    ) -> np.ndarray:
        """An RGB image (H, W, 3) uint8 of the posed model.

        Args:
            tensions: per tendon [N], to colour the routes (None: grey).
            tension_scale: the tension [N] drawn fully red.
            contacts: (point [m], toward [m], force [N]) per contact: an arrow from the point toward ``toward``.
            framing: (centre, half-extent) to keep the camera fixed across frames.
            wraps: draw the wrap surfaces of the tendons (when the hand has any).
        """
        import mujoco

        center, extent = framing if framing is not None else self.framing()
        self.dm.model.vis.global_.fovy = camera.fov
        self.renderer.update_scene(self.dm.data, camera=_free_camera(camera, center, extent))
        scn = self.renderer.scene
        if wraps:
            for kind, radius, T in self.wrap_surfaces():
                _add_wrap(scn, kind, radius, T)
        for route, f in zip(self.tendon_routes(), tensions if tensions is not None else [None] * len(self.hand.tendons)):
            rgba = np.array([0.45, 0.45, 0.45, 1.0]) if f is None else _heat(f / max(tension_scale, 1e-9))
            for a, b in zip(route[:-1], route[1:]):
                _add_connector(scn, mujoco.mjtGeom.mjGEOM_LINE, TENDON_WIDTH_PX, a, b, rgba)
        for point, toward, force in contacts:
            d = np.asarray(toward) - np.asarray(point)
            n = np.linalg.norm(d)
            if n > 0 and force > 0:
                tip = point + d / n * min(force * ARROW_M_PER_N, ARROW_MAX_M)
                _add_connector(scn, mujoco.mjtGeom.mjGEOM_ARROW, 0.002, point, tip, np.array([0.1, 0.8, 0.2, 1.0]))
        return self.renderer.render().copy()

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) (column, row from the top left; fractional) of world points
        (N, 3) [m] in the last rendered image (the camera of the last :meth:`render`)."""
        import mujoco

        scn = self.renderer.scene
        cam = mujoco.mjv_averageCamera(scn.camera[0], scn.camera[1])  # mono: between the two eyes
        fwd, up = np.asarray(cam.forward, dtype=float), np.asarray(cam.up, dtype=float)
        right = np.cross(fwd, up)
        d = np.atleast_2d(np.asarray(points, dtype=float)) - np.asarray(cam.pos, dtype=float)
        x, y, z = d @ right, d @ up, d @ fwd
        if not cam.orthographic:
            x, y = x * cam.frustum_near / z, y * cam.frustum_near / z
        # mjr_render: a frustum width of 0 matches the viewport's aspect ratio.
        half_w = cam.frustum_width or 0.5 * self.width / self.height * (cam.frustum_top - cam.frustum_bottom)
        left = cam.frustum_center - half_w
        col = (x - left) / (2 * half_w) * self.width
        row = (cam.frustum_top - y) / (cam.frustum_top - cam.frustum_bottom) * self.height
        return np.stack([col, row], axis=1)

    def _hand_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Rotation and origin of the hand (palm) frame in the world, current pose."""
        pid = self.dm.body_id[self.hand.palm_link]
        return self.dm.data.xmat[pid].reshape(3, 3), np.asarray(self.dm.data.xpos[pid])

    def _kinematics(self) -> TendonKinematics:
        if self._kin is None:
            from handpipe.model.tendons import TendonKinematics

            self._kin = TendonKinematics(self.hand)
        return self._kin

    def wrap_surfaces(self) -> list[tuple[str, float, np.ndarray]]:
        """(kind, radius [m], world pose 4x4 of the wrap frame) of every tendon's wrap surface, current pose."""
        data, ids = self.dm.data, self.dm.body_id
        out = []
        for i in self._wrapped:
            for w in self.hand.tendons[i].wraps:
                T = np.eye(4)
                T[:3, :3] = data.xmat[ids[w.link]].reshape(3, 3)
                T[:3, 3] = data.xpos[ids[w.link]]
                out.append((w.kind, float(w.radius), T @ w.pose))
        return out

    def tendon_routes(self) -> list[np.ndarray]:
        """World points of every tendon's route in the current pose.

        Via-point tendons: their points; with wrap surfaces, the route of
        :meth:`~handpipe.model.tendons.TendonKinematics.route_points` (arcs over the active wraps).
        Pulley tendons: through each crossed joint's axis, offset by the moment arm to the
        flexor (+y of the link) or extensor side.
        """
        data, ids = self.dm.data, self.dm.body_id
        routes = []
        wrapped: list = []
        if self._wrapped:
            q = np.asarray(data.qpos[self.dm.qpos_adr], dtype=float)
            wrapped = self._kinematics().route_points(q, arc_samples=WRAP_ARC_SAMPLES)
            R_h, o_h = self._hand_frame()
        for i, t in enumerate(self.hand.tendons):
            if i in self._wrapped:
                pts = list(o_h + np.asarray(wrapped[i]) @ R_h.T)
            elif t.kind == "path":
                pts = [data.xpos[ids[link]] + data.xmat[ids[link]].reshape(3, 3) @ xyz for link, xyz in t.path]
            else:
                arms = t.moment_arms
                if arms is None:  # a pulley tendon always has them
                    raise RenderError(f"pulley tendon {t.name!r} has no moment arms")
                pts = []
                for j, r in enumerate(arms):
                    if r == 0:
                        continue
                    link = self.hand.joint_names[j].replace("_j", "_l")
                    R = data.xmat[ids[link]].reshape(3, 3)
                    pts.append(data.xpos[ids[link]] + R @ np.array([0.0, r, 0.0]))
                if pts:
                    last = self.hand.joint_names[int(np.flatnonzero(arms)[-1])].replace("_j", "_l")
                    finger = last.rsplit("_l", 1)[0]
                    tip = ids[f"{finger}_tip"]
                    side = np.sign(arms[np.flatnonzero(arms)[-1]])
                    pts.append(data.xpos[tip] - data.xmat[tip].reshape(3, 3) @ np.array([0.004, -side * 0.003, 0.0]))
            routes.append(np.array(pts))
        return routes


def _heat(x: float) -> np.ndarray:
    """Blue (0) to red (1)."""
    x = float(np.clip(x, 0.0, 1.0))
    return np.array([x, 0.25 * (1 - abs(2 * x - 1)), 1.0 - x, 1.0])


def _add_wrap(scn, kind: str, radius: float, T: np.ndarray) -> None:
    """A translucent wrap surface: a cylinder along the frame's z, or a sphere, at world pose ``T``."""
    import mujoco

    if scn.ngeom >= scn.maxgeom:
        return
    g = scn.geoms[scn.ngeom]
    r = WRAP_DRAW_SCALE * radius
    if kind == "sphere":
        gtype, size = mujoco.mjtGeom.mjGEOM_SPHERE, np.array([r, r, r])
    else:
        gtype, size = mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([r, 0.5 * WRAP_LENGTH_RADII * radius, 0.0])
    mujoco.mjv_initGeom(g, gtype, size, np.asarray(T[:3, 3], dtype=float), np.asarray(T[:3, :3], dtype=float).reshape(9),
                        np.asarray(WRAP_RGBA, dtype=np.float32))
    scn.ngeom += 1


def _add_connector(scn, kind, width: float, a: np.ndarray, b: np.ndarray, rgba: np.ndarray) -> None:
    import mujoco

    if scn.ngeom >= scn.maxgeom:
        return
    g = scn.geoms[scn.ngeom]
    mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.zeros(9), rgba.astype(np.float32))
    mujoco.mjv_connector(g, kind, width, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    scn.ngeom += 1


def png_bytes(image: np.ndarray) -> bytes:
    """PNG of an RGB image, the same bytes for the same pixels."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", optimize=False)
    return buf.getvalue()


def contact_sheet(images: Sequence[np.ndarray], labels: Sequence[str], columns: int = 4, title: str = "") -> np.ndarray:
    """A grid of images with a label under each (the paper's Figures 6-8), as one RGB image."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = images[0].shape[:2]
    cols = min(columns, len(images))
    rows = math.ceil(len(images) / cols)
    label_h, title_h = 28, 34 if title else 0
    sheet = Image.new("RGB", (cols * w, title_h + rows * (h + label_h)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default(size=18) if hasattr(ImageFont, "load_default") else None
    if title:
        draw.text((10, 6), title, fill=(20, 20, 20), font=font)
    for k, (img, label) in enumerate(zip(images, labels)):
        r, c = divmod(k, cols)
        x, y = c * w, title_h + r * (h + label_h)
        sheet.paste(Image.fromarray(img), (x, y))
        draw.text((x + 8, y + h + 4), label, fill=(20, 20, 20), font=font)
    return np.asarray(sheet)
