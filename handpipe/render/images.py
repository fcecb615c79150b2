"""Headless pictures with MuJoCo's renderer (OSMesa; MUJOCO_GL is set in handpipe/__init__.py).

Cameras are named presets (front, side, top, iso) or free ones (position,
look-at, field of view). Tendons are drawn along their routes, coloured from
blue (slack) to red (the run's highest tension); contact forces as arrows.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from handpipe.render.scene import DrawModel

if TYPE_CHECKING:
    from handpipe.resolve import HandSpec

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


@dataclass(frozen=True)
class Camera:
    """A camera: a preset name, or a position and a look-at point [m]; field of view [deg]."""

    name: str = "front"
    position: Optional[tuple[float, float, float]] = None
    look_at: Optional[tuple[float, float, float]] = None
    fov: float = 45.0


def _free_camera(cam: Camera, center: np.ndarray, extent: float):  # type: ignore[no-untyped-def]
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
    ) -> np.ndarray:
        """An RGB image (H, W, 3) uint8 of the posed model.

        Args:
            tensions: per tendon [N], to colour the routes (None: grey).
            tension_scale: the tension [N] drawn fully red.
            contacts: (point [m], toward [m], force [N]) per contact: an arrow from the point toward ``toward``.
            framing: (centre, half-extent) to keep the camera fixed across frames.
        """
        import mujoco

        center, extent = framing if framing is not None else self.framing()
        self.dm.model.vis.global_.fovy = camera.fov
        self.renderer.update_scene(self.dm.data, camera=_free_camera(camera, center, extent))
        scn = self.renderer.scene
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

    def tendon_routes(self) -> list[np.ndarray]:
        """World points of every tendon's route in the current pose.

        Via-point tendons: their points. Pulley tendons: through each crossed joint's
        axis, offset by the moment arm to the flexor (+y of the link) or extensor side.
        """
        data, ids = self.dm.data, self.dm.body_id
        routes = []
        for t in self.hand.tendons:
            if t.kind == "path":
                pts = [data.xpos[ids[link]] + data.xmat[ids[link]].reshape(3, 3) @ xyz for link, xyz in t.path]
            else:
                pts = []
                for j, r in enumerate(t.moment_arms):  # type: ignore[arg-type]
                    if r == 0:
                        continue
                    link = self.hand.joint_names[j].replace("_j", "_l")
                    R = data.xmat[ids[link]].reshape(3, 3)
                    pts.append(data.xpos[ids[link]] + R @ np.array([0.0, r, 0.0]))
                if pts:
                    last = self.hand.joint_names[int(np.flatnonzero(t.moment_arms)[-1])].replace("_j", "_l")  # type: ignore[arg-type]
                    finger = last.rsplit("_l", 1)[0]
                    tip = ids[f"{finger}_tip"]
                    side = np.sign(t.moment_arms[np.flatnonzero(t.moment_arms)[-1]])  # type: ignore[index]
                    pts.append(data.xpos[tip] - data.xmat[tip].reshape(3, 3) @ np.array([0.004, -side * 0.003, 0.0]))
            routes.append(np.array(pts))
        return routes


def _heat(x: float) -> np.ndarray:
    """Blue (0) to red (1)."""
    x = float(np.clip(x, 0.0, 1.0))
    return np.array([x, 0.25 * (1 - abs(2 * x - 1)), 1.0 - x, 1.0])


def _add_connector(scn, kind, width: float, a: np.ndarray, b: np.ndarray, rgba: np.ndarray) -> None:  # type: ignore[no-untyped-def]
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
