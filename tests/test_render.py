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


@pytest.fixture(scope="module")
def swept_renders(swept_run, tmp_path_factory):
    """The swept run rendered in one process (-j 1) and on two worker processes (-j 2)."""
    from handpipe.render.stage import render_run

    tmp = tmp_path_factory.mktemp("swept_renders")
    return {jobs: render_run(swept_run, tmp / f"r{jobs}", jobs=jobs) for jobs in (1, 2)}


@pytest.mark.parametrize("jobs", [1, 2])
def test_render_run_writes_frames_video_sheet_log_plots_report(swept_renders, jobs):
    import imageio.v3 as iio
    from PIL import Image

    art = swept_renders[jobs]
    out = art.out_dir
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
    assert sorted(art.files) == sorted(p for p in out.rglob("*") if p.suffix in (".png", ".mp4", ".json") and "plots" not in p.parts)


def _same_render(a, b) -> None:
    """Two render folders hold the same files: every PNG (frames, contact sheet, plots) with the same
    pixels, every video read back by ffmpeg with the same frame count and frames, the same report and
    the same render.json but for its timing."""
    import json

    import imageio.v3 as iio
    from PIL import Image

    files = sorted(p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file())
    ja, jb = (json.loads((d / "render.json").read_text()) for d in (a, b))
    for rel in files:
        if rel.endswith(".png"):
            np.testing.assert_array_equal(np.asarray(Image.open(a / rel)), np.asarray(Image.open(b / rel)), err_msg=rel)
        elif rel.endswith(".mp4"):
            va, vb = (iio.imread(d / rel, plugin="FFMPEG", index=None) for d in (a, b))
            assert va.shape[0] == vb.shape[0] == ja["frames"], rel
            np.testing.assert_array_equal(va, vb, err_msg=rel)
    assert ja.pop("seconds") > 0 and jb.pop("seconds") > 0
    assert ja == jb
    assert (a / "report.md").read_text() == (b / "report.md").read_text()


def test_two_workers_render_what_one_process_renders(swept_renders):
    """-j 2 (frames split over two worker processes, each with its own OSMesa context and one GL
    thread, the video piped to one ffmpeg in frame order) writes the files -j 1 writes."""
    _same_render(swept_renders[1].out_dir, swept_renders[2].out_dir)
    # The PNGs are the same bytes, not only the same pixels.
    for p in sorted((swept_renders[1].out_dir / "frames").rglob("*.png")):
        assert p.read_bytes() == (swept_renders[2].out_dir / p.relative_to(swept_renders[1].out_dir)).read_bytes()


def test_a_batch_on_shared_workers_renders_each_run_as_alone(swept_run, swept_renders, tmp_path):
    """Three runs on one pool of two workers (two rendered whole by a worker each, the third split
    over both) give each run's -j 1 render; the workers run with one GL thread unless the
    environment says otherwise."""
    import os
    import shutil

    from handpipe.render.stage import RenderPool, render_targets

    runs = [swept_run] + [tmp_path / f"other{k}" for k in (1, 2)]  # a run's folder is named after its target
    for r in runs[1:]:
        shutil.copytree(swept_run, r)
    with RenderPool(2, gl_threads=0) as pool:
        assert pool.submit(os.getenv, "LP_NUM_THREADS").result() == os.environ.get("LP_NUM_THREADS", "0")
        done = dict(render_targets(runs, tmp_path / "batch", pool=pool))
    assert set(done) == set(runs)
    for t in runs:
        _same_render(swept_renders[1].out_dir, done[t].out_dir)


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_failed_render_leaves_no_folder(swept_run, tmp_path, jobs):
    """A run whose build is gone fails (in a worker with -j 2) and leaves neither its folder nor a
    temporary next to it."""
    import shutil

    from handpipe.render.stage import render_run

    broken = tmp_path / "broken" / "sim"
    shutil.copytree(swept_run, broken)
    (broken / "build" / "hand.urdf").unlink()
    out = tmp_path / "out" / "render"
    out.parent.mkdir()
    with pytest.raises(Exception):
        render_run(broken, out, jobs=jobs)
    assert list(out.parent.iterdir()) == []


def test_render_command_on_a_build_folder(tmp_path, built):
    from handpipe.cli import main

    spec, art = built("gripper3")
    assert main(["render", str(art.out_dir), "-o", str(tmp_path / "g"), "--camera", "top"]) == 0
    assert sorted(p.stem for p in (tmp_path / "g" / "postures").glob("*.png")) == sorted(spec.postures)
    assert main(["render", str(art.out_dir), "-o", str(tmp_path / "x"), "--camera", "nadir"]) == 2
    assert not (tmp_path / "x").exists()


# ---------------------------------------------------------------- what the pictures show (issue 16)
def _object_pixels(img: np.ndarray) -> np.ndarray:
    """Pixels of an object: OBJECT_RGBA (0.25, 0.55, 0.85) lit or shaded keeps its hue, r : g : b
    about 0.29 : 0.65 : 1 (the sky's blue is paler, a slack tendon's blue has no green)."""
    f = img.astype(float)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    rb, gb = r / np.maximum(b, 1.0), g / np.maximum(b, 1.0)
    return (b > 40) & (rb > 0.12) & (rb < 0.45) & (gb > 0.45) & (gb < 0.85)


def _floor_speckle(img: np.ndarray, threshold: float = 16.0) -> tuple[float, int]:
    """(fraction of isolated dark pixels, pixels looked at) in the flat floor.

    The floor is the grey checker (r = g = b within 5, brighter than 60): pixels that are
    floor over their whole 9 x 9 neighbourhood (away from the hand, the objects and the
    table, which are not grey). A pixel is an isolated dark one when it is darker (mean of
    r, g, b) than both its horizontal or both its vertical neighbours by more than
    ``threshold``; the checker's edges are steps and make none.
    """
    from scipy.ndimage import binary_erosion

    f = img.astype(int)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    grey = (np.abs(r - g) <= 5) & (np.abs(g - b) <= 5) & (f.min(axis=2) > 60)
    floor = binary_erosion(grey, structure=np.ones((9, 9), dtype=bool))[1:-1, 1:-1]
    lum = f.mean(axis=2)
    c = lum[1:-1, 1:-1]
    dark_h = (lum[1:-1, :-2] - c > threshold) & (lum[1:-1, 2:] - c > threshold)
    dark_v = (lum[:-2, 1:-1] - c > threshold) & (lum[2:, 1:-1] - c > threshold)
    n = int(floor.sum())
    return float(((dark_h | dark_v) & floor).sum()) / max(n, 1), n


@pytest.fixture(scope="module")
def power_grasp_frames(tmp_path_factory):
    """The power grasp simulated (5 s) and rendered as a user gets it: the render section's
    defaults (640 x 480, the default camera), one frame a second, no video."""
    from PIL import Image

    from handpipe.render.stage import render_run
    from handpipe.simulate.experiment import load_experiment
    from handpipe.simulate.stage import run_simulation

    tmp = tmp_path_factory.mktemp("power_grasp")
    text = (ROOT / "configs" / "experiments" / "power_grasp.yaml").read_text()
    text = text.replace("hand: ../hands/gripper3.yaml", f"hand: {HANDS_DIR / 'gripper3.yaml'}")
    (tmp / "pg.yaml").write_text(text + "render: {fps: 1, video: false}\n")
    run_simulation(load_experiment(tmp / "pg.yaml"), tmp / "sim")
    render_run(tmp / "sim", tmp / "render")
    return [np.asarray(Image.open(p)) for p in sorted((tmp / "render" / "frames").glob("*.png"))], tmp / "render"


def test_the_default_camera_keeps_the_lifted_can_in_the_frame_and_in_view(power_grasp_frames):
    """The can (found by its colour) lies inside the first and the last frame (lifted by 60 mm)
    with a margin of 3 % of the frame on every side, and the default camera sees it rather than
    the fingers in front of it: its pixels fill at least 60 % of their bounding box.

    Measured (can pixels; their bounding box, columns x rows of the 640 x 480 frame; the share of
    the box they fill), first and last frame:
    before the fix (b738f49): 5344 px, (267..361) x (251..422), 0.33; 6940 px, (269..372) x (134..332), 0.34
    (the iso camera looked from the palm's side, through the fingers);
    after: 15285 px, (267..361) x (249..435), 0.86; 17673 px, (271..365) x (136..347), 0.88
    (iso from the diagonal that shows the can: azimuth 215 deg).
    """
    frames, _ = power_grasp_frames
    assert len(frames) == 6  # 0..5 s at 1 frame/s
    for k in (0, len(frames) - 1):
        img = frames[k]
        h, w = img.shape[:2]
        ys, xs = np.nonzero(_object_pixels(img))
        assert len(xs) > 0.01 * h * w, len(xs)
        box = (xs.min(), ys.min(), xs.max(), ys.max())
        fill = len(xs) / ((box[2] - box[0] + 1) * (box[3] - box[1] + 1))
        assert box[0] >= 0.03 * w and box[2] <= 0.97 * w and box[1] >= 0.03 * h and box[3] <= 0.97 * h, (k, box)
        assert fill >= 0.6, (k, fill, box)


def test_the_floor_has_no_shadow_acne(power_grasp_frames):
    """No dotted moire on the floor: isolated dark pixels (:func:`_floor_speckle`) are fewer
    than 0.1 % of the flat floor in every frame of the run.

    Measured (fraction of isolated dark pixels; frames 0-2 / 3-5, the hand lifted in the latter):
    before the fix (b738f49): 0.025 / 0.030-0.031 (the fill light cast shadows too, the floor
    shadowed itself through a 1024-texel map over 1.5 m);
    after: 0.0000 in every frame (one shadow-casting light, the floor casting none, a
    2048-texel map over the hand, the can and the table).
    """
    for k, img in enumerate(power_grasp_frames[0]):
        frac, n = _floor_speckle(img)
        assert n > 0.05 * img.shape[0] * img.shape[1], n  # enough floor in view to judge
        assert frac < 0.001, (k, frac)


def test_the_power_grasp_render_states_its_scales(power_grasp_frames):
    """render.json and a legend in every frame say what the colours and the arrows' lengths mean."""
    import json
    import re

    frames, render_dir = power_grasp_frames
    info = json.loads((render_dir / "render.json").read_text())
    assert {k: v for k, v in info["view"].items() if k != "pinhole"} == {"camera": "iso", "azimuth": 215.0, "elevation": -28.0}
    assert info["arrow_m_per_n"] == 0.005
    tension, force = info["legend"]
    assert re.fullmatch(r"tendon tension: blue 0 N to red 3\d\.\d N", tension), tension
    assert force == "contact force: arrow 5 mm per N, at least 16 px"
    # The legend's warm-white box is in the bottom left of every frame (its left padding, free of text).
    for img in frames:
        assert np.all(img[-30:-6, 5] == (252, 248, 232))


def test_tendons_show_along_their_whole_route(paper):
    """Every point of every tendon route has the tendon's red within a pixel of it, the stretches
    inside the fingers included (drawn over them). Before the fix, 26 of the 30 points in view had none."""
    spec, dm, painter = paper
    pose_frame(dm, spec.postures["curl"], _palm(spec))
    img = painter.render(Camera("front"), tensions=np.full(len(spec.tendons), 10.0), tension_scale=10.0)
    f = img.astype(int)
    red = (f[..., 0] > 150) & (f[..., 1] < 90) & (f[..., 2] < 90)
    missed = total = 0
    for route in painter.tendon_routes():
        for c, r in np.rint(painter.project(route)).astype(int):
            if 1 <= c < img.shape[1] - 1 and 1 <= r < img.shape[0] - 1:
                total += 1
                missed += not red[r - 1 : r + 2, c - 1 : c + 2].any()
    assert total > 20 and missed == 0, (missed, total)


def test_a_contact_arrow_is_long_enough_to_see(paper):
    """A 1 N contact at 1 mm/N seen end-on (pointing at the camera) is still an arrow of at least
    ARROW_MIN_PX pixels, not a speck."""
    from handpipe.render.images import ARROW_MIN_PX, PRESETS, view_axes

    spec, dm, painter = paper
    pose_frame(dm, spec.postures["open"], _palm(spec))
    box = painter.scene_bounds()
    p = box.centre + np.array([0.0, -0.1, 0.0])
    forward = view_axes(*PRESETS["front"])[0]
    green = []
    for toward in (p + forward, p + np.array([1.0, 0.0, 0.0])):  # end-on, and across the view
        img = painter.render(Camera("front"), framing=box, contacts=[(p, toward, 1.0)], arrow_scale=0.001)
        f = img.astype(int)
        mask = (f[..., 1] > 150) & (f[..., 0] < 90) & (f[..., 2] < 120)
        ys, xs = np.nonzero(mask)
        green.append(max(xs.max() - xs.min(), ys.max() - ys.min()) + 1)
    scale = painter.height / 480
    assert min(green) >= ARROW_MIN_PX * scale - 2, green


def test_postures_put_the_floor_below_the_whole_hand(built):
    """The floor lies below the lowest point of the hand in every posture (not at the palm's
    bottom: the paper hand's thumb reaches lower in `spread`)."""
    from handpipe.render.scene import geom_bounds
    from handpipe.render.stage import _bounds

    spec, art = built("paper_hand")
    dm = draw_model(spec, art.urdf, width=160, height=120)
    painter = Painter(dm, spec, 160, 120)
    qs = list(spec.postures.values())
    painter.fit(_bounds(painter, lambda k: pose_frame(dm, qs[k], _palm(spec)), len(qs)))
    floor = dm.model.geom_pos[dm.floor_geom, 2]
    lowest = []
    for q in qs:
        pose_frame(dm, q, _palm(spec))
        lowest.append(geom_bounds(dm, dm.hand_geoms)[0][2])
    assert floor < min(lowest) and min(lowest) - floor < 0.01, (floor, lowest)
    palm_bottom = geom_bounds(dm, [g for g in dm.hand_geoms if dm.model.geom_bodyid[g] == dm.body_id[spec.palm_link]])[0][2]
    assert min(lowest) < palm_bottom - 0.005  # the thumb reaches below the palm: the old floor hid it
    painter.close()


def _readme_posture_commands() -> list[str]:
    """The shell lines of the README's code block that regenerates docs/img/paper_hand_postures.png."""
    text = (ROOT / "README.md").read_text()
    blocks = text.split("```")[1::2]
    block = next(b for b in blocks if "docs/img/paper_hand_postures.png" in b and "handpipe render" in b)
    return [line.strip() for line in block.splitlines()[1:] if line.strip() and not line.strip().startswith("#")]


def test_the_readme_posture_picture_is_what_its_command_renders(tmp_path):
    """The README's command, run here (into a tmp folder), gives the committed picture (mean
    absolute difference below 2/255; renders are deterministic on one machine)."""
    import shlex

    from PIL import Image

    from handpipe.cli import main

    render, copy = _readme_posture_commands()
    args = shlex.split(render)
    assert args[:2] == [".venv/bin/handpipe", "render"] and args[2] == "configs/hands/paper_hand.yaml", args
    out = args[args.index("-o") + 1]
    assert shlex.split(copy) == ["cp", f"{out}/contact_sheet.png", "docs/img/paper_hand_postures.png"]
    args[2] = str(ROOT / args[2])
    args[args.index("-o") + 1] = str(tmp_path / "render")
    assert main(args[1:]) == 0
    made = np.asarray(Image.open(tmp_path / "render" / "contact_sheet.png").convert("RGB"), dtype=float)
    committed = np.asarray(Image.open(ROOT / "docs" / "img" / "paper_hand_postures.png").convert("RGB"), dtype=float)
    assert made.shape == committed.shape
    assert np.abs(made - committed).mean() < 2.0, np.abs(made - committed).mean()


def _pinhole(cam: dict, points: np.ndarray) -> np.ndarray:
    """Pixel (column, row) of world points [m] by a pinhole camera written out here from
    render.json's record (eye, look-at, up, vertical field of view, image size)."""
    eye, at, up = (np.asarray(cam[k], dtype=float) for k in ("eye_m", "look_at_m", "up"))
    fwd = (at - eye) / np.linalg.norm(at - eye)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    d = np.atleast_2d(points) - eye
    x, y, z = d @ right, d @ up, d @ fwd
    f = cam["height_px"] / (2 * np.tan(np.radians(cam["fovy_deg"]) / 2))
    return np.stack([cam["width_px"] / 2 + f * x / z, cam["height_px"] / 2 - f * y / z], axis=1)


def test_the_recorded_camera_projects_the_can_and_the_fingertips_onto_their_pixels(power_grasp_frames):
    """render.json's camera, projected by a pinhole written in this test, puts the can's centre
    (from the trajectory) on can-coloured pixels of the first and the last frame (lifted 60 mm:
    it moves up the picture by as much as the projection says), and every fingertip on a pixel
    that is neither sky nor floor. A mirrored, flipped or differently framed picture fails."""
    import json

    from handpipe.trajectory import read_parquet

    frames, render_dir = power_grasp_frames
    cam = json.loads((render_dir / "render.json").read_text())["view"]["pinhole"]
    assert (cam["width_px"], cam["height_px"]) == (frames[0].shape[1], frames[0].shape[0])
    traj = read_parquet(render_dir.parent / "sim" / "trajectory.parquet")
    at = traj.sample(np.arange(len(frames), dtype=float))  # one frame a second from t = 0
    centres = []
    for k in (0, len(frames) - 1):
        img = frames[k]
        can = _object_pixels(img)
        (c, r), = _pinhole(cam, at.matrix("object/can", ["x", "y", "z"])[k])
        c, r = int(round(c)), int(round(r))
        # most of the 3 x 3 block round it (a finger's edge or a drawn tendon may cross one corner:
        # the grasp's contacts move the can by tens of um with the last bits of the arithmetic)
        assert can[r - 1:r + 2, c - 1:c + 2].sum() >= 6, (k, c, r, can[r - 1:r + 2, c - 1:c + 2])
        # the mirror images of that pixel are not the can's centre: the checks below would see it
        ys, xs = np.nonzero(can)
        centres.append((c, r, xs.mean(), ys.mean()))
        f = img.astype(int)
        grey = (np.abs(f[..., 0] - f[..., 1]) <= 5) & (np.abs(f[..., 1] - f[..., 2]) <= 5)
        sky = (f[..., 2] > f[..., 0] + 20) & ~can
        for finger in at.finger_tips():
            (tc, tr), = _pinhole(cam, at.matrix(f"tip/{finger}", ["x", "y", "z"])[k])
            tc, tr = int(round(tc)), int(round(tr))
            patch = ~(grey | sky)[tr - 2:tr + 3, tc - 2:tc + 3]
            assert patch.any(), (k, finger, tc, tr)
    # the lift moves the projected centre and the can's pixels up the picture alike (within 5 px)
    (c0, r0, x0, y0), (c1, r1, x1, y1) = centres
    assert r1 < r0 - 50 and abs((r1 - r0) - (y1 - y0)) < 5 and abs((c1 - c0) - (x1 - x0)) < 5, centres


def test_a_posed_hand_is_where_its_camera_record_projects_it(paper):
    """The paper hand, one finger curled (not symmetric in the picture): the centres of its geoms,
    projected by this test's pinhole from Painter.camera_record, fall on the hand's pixels (those
    that change when the hand's geoms are made invisible), and their left-right mirror images
    mostly do not: a mirrored or misplaced camera would fail."""
    spec, dm, painter = paper
    q = np.array(spec.postures["open"], dtype=float)
    q[: len(spec.fingers[0].joint_names)] = np.radians(60.0)  # curl the first finger only
    pose_frame(dm, q, _palm(spec))
    cam = Camera("iso")
    box = painter.scene_bounds()
    img = painter.render(cam, framing=box).astype(int)
    rgba = dm.model.geom_rgba.copy()
    hand_geoms = np.flatnonzero(np.isin(dm.model.geom_bodyid, list(dm.body_id.values())) & (rgba[:, 3] > 0))
    try:
        dm.model.geom_rgba[hand_geoms, 3] = 0.0
        background = painter.render(cam, framing=box).astype(int)
    finally:
        dm.model.geom_rgba[:] = rgba
    hand = np.abs(img - background).max(axis=2) > 30
    record = painter.camera_record(cam, framing=box)
    assert (record["width_px"], record["height_px"]) == (320, 240)
    px = np.rint(_pinhole(record, dm.data.geom_xpos[hand_geoms])).astype(int)
    inside = [(c, r) for c, r in px if 1 <= c < 319 and 1 <= r < 239]
    assert len(inside) >= 0.9 * len(px) and len(inside) > 10
    hits = np.mean([hand[r - 1:r + 2, c - 1:c + 2].any() for c, r in inside])
    mirrored = np.mean([hand[r - 1:r + 2, 319 - c - 1:319 - c + 2].any() for c, r in inside])
    assert hits >= 0.95 and mirrored < hits - 0.2, (hits, mirrored)
