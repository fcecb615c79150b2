"""Pictures under OSMesa: real content, posture changes, contact sheets, video, run renders."""

from __future__ import annotations

import io

import numpy as np
import pytest

from conftest import HANDS_DIR, ROOT
from handpipe.render.images import Camera, Painter, contact_sheet, png_bytes
from handpipe.render.scene import draw_model, pose_frame

#: Configs written into tmp folders reference the shipped ones by absolute path (see conftest).
pytestmark = pytest.mark.usefixtures("shipped_configs_root")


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
    from handpipe.model.resolve import load_hand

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


@pytest.fixture(scope="module")
def swept_run(tmp_path_factory):
    from handpipe.simulate.experiment import load_experiment
    from handpipe.simulate.stage import run_simulation

    tmp = tmp_path_factory.mktemp("swept")
    text = (ROOT / "configs" / "experiments" / "power_grasp.yaml").read_text()
    text = text.replace("hand: ../hands/gripper3.yaml", f"hand: {HANDS_DIR / 'gripper3.yaml'}")
    text += "render: {width: 160, height: 120, fps: 8, cameras: [{name: iso}, {name: wide, position: [300, -300, 250], look_at: [0, 30, 60], fov: 50}]}\n"
    (tmp / "pg.yaml").write_text(text)
    run_simulation(load_experiment(tmp / "pg.yaml"), tmp / "sim")
    return tmp / "sim"


@pytest.mark.parametrize("jobs", [1, 2])
def test_render_run_writes_frames_video_sheet_log_plots_report(tmp_path, swept_run, jobs):
    import imageio.v3 as iio
    from PIL import Image

    from handpipe.render.stage import render_run

    out = tmp_path / f"r{jobs}"
    art = render_run(swept_run, out, jobs=jobs)
    n = int(5.0 * 8) + 1  # duration 5 s at 8 frames/s, both ends included
    assert art.frames == n
    for cam in ("iso", "wide"):
        pngs = sorted((out / "frames" / cam).glob("*.png"))
        assert len(pngs) == n and np.asarray(Image.open(pngs[0])).shape == (120, 160, 3)
        frames = iio.imread(out / f"video_{cam}.mp4", plugin="FFMPEG", index=None)
        assert frames.shape[0] == n and frames.shape[1:3] == (120, 160)  # the video plays back what was asked
    # The can moves up between the first and last frame: the pictures differ.
    first, last = (np.asarray(Image.open(out / "frames" / "iso" / f"{k:05d}.png"), dtype=int) for k in (0, n - 1))
    assert np.abs(first - last).mean() > 2
    assert (out / "contact_sheet.png").is_file() and (out / "run.rrd").stat().st_size > 10_000
    assert (out / "plots" / "joints.png").is_file() and "contact_sheet.png" in (out / "report.md").read_text()


def test_split_frames_equal_single_process_frames(tmp_path, swept_run):
    from handpipe.render.stage import render_run

    a, b = render_run(swept_run, tmp_path / "a", jobs=1), render_run(swept_run, tmp_path / "b", jobs=2)
    for k in (0, 7, 20, 40):
        assert (a.out_dir / "frames/iso" / f"{k:05d}.png").read_bytes() == (b.out_dir / "frames/iso" / f"{k:05d}.png").read_bytes()


def test_render_command_on_a_build_folder(tmp_path, built):
    from handpipe.cli import main

    spec, art = built("gripper3")
    assert main(["render", str(art.out_dir), "-o", str(tmp_path / "g"), "--camera", "top"]) == 0
    assert sorted(p.stem for p in (tmp_path / "g" / "postures").glob("*.png")) == sorted(spec.postures)
    assert main(["render", str(art.out_dir), "-o", str(tmp_path / "x"), "--camera", "nadir"]) == 2
    assert not (tmp_path / "x").exists()
