"""Pictures under OSMesa: real content, posture changes, contact sheets, video, run renders."""

from __future__ import annotations

import io

import numpy as np
import pytest

from conftest import HANDS_DIR, ROOT
from handpipe.render.images import Camera, Painter, contact_sheet, png_bytes
from handpipe.render.scene import draw_model, pose_frame


@pytest.fixture(scope="module")
def paper(built):
    spec, art = built("paper_hand")
    dm = draw_model(spec, art.urdf, width=320, height=240)
    painter = Painter(dm, spec, 320, 240)
    yield spec, dm, painter
    painter.close()


def _palm(spec):
    return np.r_[spec.world_T_hand[:3, 3], 0.0, 0.0, 0.0, 1.0]


def test_render_has_the_hand_and_changes_with_posture(paper):
    spec, dm, painter = paper
    framing = (np.array([0.0, 0.0, 0.03]), 0.08)
    pose_frame(dm, spec.postures["open"], _palm(spec))
    open_img = painter.render(Camera("front"), framing=framing)
    # The same view with the hand's geoms made invisible: the background alone.
    rgba = dm.model.geom_rgba.copy()
    hand_geoms = np.isin(dm.model.geom_bodyid, list(dm.body_id.values()))
    dm.model.geom_rgba[hand_geoms, 3] = 0.0
    background = painter.render(Camera("front"), framing=framing)
    dm.model.geom_rgba[:] = rgba
    hand_px = np.any(np.abs(open_img.astype(int) - background.astype(int)) > 12, axis=2)
    assert open_img.shape == (240, 320, 3) and open_img.dtype == np.uint8
    assert 0.03 < hand_px.mean() < 0.6, hand_px.mean()  # the hand covers a plausible part of the picture
    pose_frame(dm, spec.postures["curl"], _palm(spec))
    curl_img = painter.render(Camera("front"), framing=framing)
    changed = np.any(np.abs(curl_img.astype(int) - open_img.astype(int)) > 12, axis=2)
    assert changed.mean() > 0.01  # curling the fingers changes the picture
    # PNG round trip through two decoders.
    import imageio.v3 as iio
    from PIL import Image

    data = png_bytes(open_img)
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(data))), open_img)
    np.testing.assert_array_equal(iio.imread(data), open_img)


def test_camera_presets_see_different_sides(paper):
    spec, dm, painter = paper
    pose_frame(dm, spec.postures["open"], _palm(spec))
    framing = painter.framing()
    views = {name: painter.render(Camera(name), framing=framing) for name in ("front", "side", "top")}
    assert np.abs(views["front"].astype(int) - views["side"].astype(int)).mean() > 5
    assert np.abs(views["front"].astype(int) - views["top"].astype(int)).mean() > 5
    with pytest.raises(ValueError, match="presets: front, side, top, iso"):
        painter.render(Camera("nadir"))


def test_contact_sheet_layout():
    tiles = [np.full((40, 60, 3), 30 * k, dtype=np.uint8) for k in range(5)]
    sheet = contact_sheet(tiles, [f"p{k}" for k in range(5)], columns=3, title="t")
    assert sheet.shape == (34 + 2 * (40 + 28), 3 * 60, 3)
    np.testing.assert_array_equal(sheet[34 + 68 : 34 + 68 + 40, 60:120], tiles[4])  # row 2, column 2


def test_render_command_on_a_hand_writes_postures_and_sheet(tmp_path):
    from PIL import Image

    from handpipe.cli import main
    from handpipe.resolve import load_hand

    assert main(["render", str(HANDS_DIR / "paper_hand.yaml"), "-o", str(tmp_path / "r")]) == 0
    spec = load_hand(HANDS_DIR / "paper_hand.yaml")
    for name in spec.postures:
        img = np.asarray(Image.open(tmp_path / "r" / "postures" / f"{name}.png"))
        assert img.shape == (400, 480, 3) and img.std() > 10
    sheet = Image.open(tmp_path / "r" / "contact_sheet.png")
    assert sheet.size == (4 * 480, 34 + 400 + 28)


def test_readme_shows_the_seed_hand_contact_sheet():
    text = (ROOT / "README.md").read_text()
    assert "docs/img/paper_hand_postures.png" in text
    assert "handpipe render configs/hands/paper_hand.yaml" in text
    assert (ROOT / "docs" / "img" / "paper_hand_postures.png").stat().st_size > 50_000
