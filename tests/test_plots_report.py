"""Plots (handpipe.render.plots) and report.md (handpipe.render.report) of real simulated runs.

The shipped power_grasp (tendon drive, contacts, an object) and figure8_postures
(joint drive, free space) experiments are simulated once for the module.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest
from matplotlib.image import imread

from conftest import ROOT
from handpipe.render import plots as P
from handpipe.render.report import REPORT, write_report
from handpipe.simulate.experiment import load_experiment
from handpipe.simulate.stage import run_simulation
from handpipe.trajectory import build_trajectory

EXPERIMENTS = ROOT / "configs" / "experiments"
RUNS = ("power_grasp", "figure8_postures")
#: The plots each run gets: power_grasp has everything; figure8 touches nothing (no contacts.png)
#: but has tendon columns (all tensions 0 in a joint drive), so it keeps tendons.png.
EXPECTED = {
    "power_grasp": {"joints.png", "tendons.png", "contacts.png", "tracking.png"},
    "figure8_postures": {"joints.png", "tendons.png", "tracking.png"},
}
C0 = np.array([0x1F, 0x77, 0xB4]) / 255.0  # matplotlib's first cycle colour


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """name -> (artifacts, plot paths) for each shipped run, simulated and plotted once."""
    out = {}
    for name in RUNS:
        art = run_simulation(load_experiment(EXPERIMENTS / f"{name}.yaml"), tmp_path_factory.mktemp(name) / "sim")
        out[name] = (art, P.run_plots(art.result.trajectory, art.metrics, art.out_dir / "plots"))
    return out


def _lines(fig) -> dict:
    return {line.get_gid(): line for ax in fig.axes for line in ax.lines if line.get_gid()}


def _titles(fig) -> str:
    return " ".join([fig.get_suptitle(), *(ax.get_title() for ax in fig.axes)])


# --------------------------------------------------------------------- the PNGs
@pytest.mark.parametrize("name", RUNS)
def test_pngs_decode_have_a_plausible_size_and_are_not_blank(runs, name):
    art, paths = runs[name]
    traj = art.result.trajectory
    assert [p.name for p in paths] == [n for n in P.PLOT_NAMES if n in EXPECTED[name]]
    # Written atomically: no temporary files are left next to the plots.
    assert {p.name for p in (art.out_dir / "plots").iterdir()} == EXPECTED[name]
    for path in paths:
        img = imread(path)
        h, w = img.shape[:2]
        assert img.ndim == 3 and img.shape[2] in (3, 4)
        assert 300 <= h <= 3000 and 500 <= w <= 3000, (path.name, img.shape)
        # The size is the figure's at the dpi it is made at: the figure and its PNG agree pixel for pixel.
        fw, fh = P.figure(path.name, traj, art.metrics).get_size_inches() * P.DPI
        assert (w, h) == (round(fw), round(fh))
        rgb = img[..., :3]
        assert rgb.std() > 0.05, f"{path.name} looks blank"
        # Some plotted (saturated) colour, not only black, white and grey.
        assert (rgb.max(axis=2) - rgb.min(axis=2) > 0.3).mean() > 0.001, f"{path.name} has no coloured lines"


@pytest.mark.parametrize("name", RUNS)
def test_rerendering_gives_identical_bytes(runs, name, tmp_path):
    art, paths = runs[name]
    again = P.run_plots(art.result.trajectory, art.metrics, tmp_path / "plots")
    assert [p.name for p in again] == [p.name for p in paths]
    for a, b in zip(paths, again):
        assert a.read_bytes() == b.read_bytes(), a.name
    # And into the same folder again.
    before = {p.name: p.read_bytes() for p in paths}
    P.run_plots(art.result.trajectory, art.metrics, art.out_dir / "plots")
    assert {p.name: p.read_bytes() for p in paths} == before


# ------------------------------------------------------------- the data drawn
@pytest.mark.parametrize("name", RUNS)
def test_joints_figure_draws_every_joint_in_degrees_grouped_by_finger(runs, name):
    art, _ = runs[name]
    traj = art.result.trajectory
    fig = P.joints_figure(traj, art.metrics)
    lines = _lines(fig)
    tendon = art.metrics["mode"] == "tendon"
    fingers = {"power_grasp": ["left", "right", "opposed"], "figure8_postures": ["f1", "f2", "f3", "thumb"]}[name]
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == fingers
    for ax in visible:
        # Each joint is drawn in its finger's subplot.
        for line in ax.lines:
            assert line.get_gid().split("/", 1)[1].startswith(ax.get_title() + "_")
    for j in traj.joint_names():
        q = lines[f"q/{j}"]
        np.testing.assert_array_equal(q.get_xdata(), traj.time)
        np.testing.assert_allclose(q.get_ydata(), np.degrees(traj.columns[f"q/{j}"]), rtol=0, atol=1e-12)
        if tendon:
            # q_ref is not a command in a tendon drive: no dashed line.
            assert f"q_ref/{j}" not in lines
        else:
            ref = lines[f"q_ref/{j}"]
            assert ref.get_linestyle() == "--" and ref.get_color() == q.get_color()
            np.testing.assert_allclose(ref.get_ydata(), np.degrees(traj.columns[f"q_ref/{j}"]), rtol=0, atol=1e-12)
    assert len(lines) == len(traj.joint_names()) * (1 if tendon else 2)
    assert name in _titles(fig) and traj.meta["hand"] in _titles(fig)


def test_tendon_and_contact_figures_draw_the_trajectory(runs):
    art, _ = runs["power_grasp"]
    traj, m = art.result.trajectory, art.metrics
    fig = P.tendons_figure(traj, m)
    lines = _lines(fig)
    assert set(lines) == {f"tension/{t}" for t in traj.tendon_names()} | {f"u/{a}" for a in traj.actuator_names()} | {
        f"u_ref/{a}" for a in traj.actuator_names()
    }
    for t in traj.tendon_names():
        np.testing.assert_array_equal(lines[f"tension/{t}"].get_ydata(), traj.columns[f"tension/{t}"])
    for a in traj.actuator_names():
        np.testing.assert_allclose(lines[f"u/{a}"].get_ydata(), 1e3 * traj.columns[f"u/{a}"], atol=1e-12)
        np.testing.assert_allclose(lines[f"u_ref/{a}"].get_ydata(), 1e3 * traj.columns[f"u_ref/{a}"], atol=1e-12)
        assert lines[f"u_ref/{a}"].get_linestyle() == "--"
    assert "power_grasp" in _titles(fig) and "gripper3" in _titles(fig)

    fig = P.contacts_figure(traj, m)
    lines = _lines(fig)
    touching = [l for l in traj.contact_links() if traj.columns[f"contact/{l}/force"].max() > 0]
    assert touching and set(touching) >= set(m["contacts"]["final_links"])
    assert set(lines) == {f"contact/{l}/force" for l in touching} | {"contact/total"}
    for l in touching:
        np.testing.assert_array_equal(lines[f"contact/{l}/force"].get_ydata(), traj.columns[f"contact/{l}/force"])
    total = lines["contact/total"].get_ydata()
    np.testing.assert_allclose(total, sum(traj.columns[f"contact/{l}/force"] for l in traj.contact_links()), atol=1e-9)
    assert total.max() == pytest.approx(m["contacts"]["max_total_normal_force_n"])
    assert "power_grasp" in _titles(fig) and "gripper3" in _titles(fig)


@pytest.mark.parametrize("name", RUNS)
def test_tracking_figure_draws_the_error_the_metrics_report(runs, name):
    art, _ = runs[name]
    traj, m = art.result.trajectory, art.metrics
    lines = _lines(P.tracking_figure(traj, m))
    if m["mode"] == "tendon":
        assert set(lines) == {f"u-u_ref/{a}" for a in traj.actuator_names()}
        err = [lines[f"u-u_ref/{a}"].get_ydata() / 1e3 for a in traj.actuator_names()]
        np.testing.assert_allclose(np.sqrt(np.mean(np.square(err))), m["tracking"]["actuator_rms_m"], rtol=1e-9)
    else:
        assert set(lines) == {f"q-q_ref/{j}" for j in traj.joint_names()}
        for j in traj.joint_names():
            want = np.degrees(traj.columns[f"q/{j}"] - traj.columns[f"q_ref/{j}"])
            np.testing.assert_allclose(lines[f"q-q_ref/{j}"].get_ydata(), want, atol=1e-12)
            rms = np.radians(np.sqrt(np.mean(want**2)))
            assert rms == pytest.approx(m["tracking"]["per_joint_rms_rad"][j], rel=1e-9, abs=1e-15)


def _step_trajectory(with_ref: bool = True, **extra):
    t = np.linspace(0.0, 1.0, 101)
    step = np.where(t >= 0.5, np.pi / 2, 0.0)  # 0 deg, then 90 deg from t = 0.5 s
    groups = {"q": {"index_j1": step}, **({"q_ref": {"index_j1": step}} if with_ref else {}), **extra}
    return build_trajectory(t, groups, {"experiment": "step_test", "hand": "toy", "mode": "joint"})


def test_a_known_step_lands_on_the_pixels_it_should(tmp_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    # Without q_ref: only the measured line is drawn in C0, so its pixels are the ones found.
    traj = _step_trajectory(with_ref=False)
    (path,) = [p for p in P.run_plots(traj, {}, tmp_path) if p.name == P.JOINTS]
    assert [l.get_gid() for ax in P.joints_figure(traj).axes for l in ax.lines] == ["q/index_j1"]
    fig = P.joints_figure(traj)
    FigureCanvasAgg(fig).draw()
    assert P.render_png(fig) == path.read_bytes()  # the figure inspected here is the PNG written
    img = imread(path)[..., :3]
    h = img.shape[0]
    (ax,) = [a for a in fig.axes if a.get_visible()]
    assert ax.get_title() == "index"
    legend = ax.get_legend().get_window_extent()
    is_c0 = np.linalg.norm(img - C0, axis=2) < 0.12
    to_data = ax.transData.inverted()
    checked = 0
    for t in (0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95):
        x = ax.transData.transform((t, 0.0))[0]
        col = int(round(x))
        rows = np.flatnonzero(is_c0[:, col])
        # Leave out the legend's line sample (also C0) if the legend sits over this column.
        rows = [r for r in rows if not legend.contains(x, h - r)]
        assert rows, f"no line pixel at t = {t}"
        y_deg = to_data.transform((x, h - float(np.median(rows))))[1]
        assert y_deg == pytest.approx(0.0 if t < 0.5 else 90.0, abs=2.0), t
        checked += 1
    assert checked == 10
    # The riser sits at t = 0.5 s (between the samples 0.49 and 0.50): mid-height there is C0.
    x_mid, y_mid = ax.transData.transform((0.495, 45.0))
    window = is_c0[int(round(h - y_mid)) - 2: int(round(h - y_mid)) + 3, int(round(x_mid)) - 3: int(round(x_mid)) + 4]
    assert window.any()
    # ... and nowhere else at mid-height: no C0 pixel at 45 deg away from the step.
    row = int(round(h - y_mid))
    for t in (0.2, 0.8):
        x = ax.transData.transform((t, 45.0))[0]
        if not legend.contains(x, h - row):
            assert not is_c0[row - 2: row + 3, int(round(x)) - 2: int(round(x)) + 3].any(), t


# ----------------------------------------------------------------- plot rules
def test_which_plots_a_run_gets_and_stale_plots_are_removed(tmp_path):
    t = np.linspace(0.0, 1.0, 101)
    # Contact columns that never see a force: no contacts.png; no tendon columns: no tendons.png.
    zero = np.zeros_like(t)
    nan = np.full_like(t, np.nan)
    no_touch = _step_trajectory(contact={"index_l1": {"force": zero, "x": nan, "y": nan, "z": nan}})
    assert [p.name for p in P.run_plots(no_touch, {}, tmp_path)] == [P.JOINTS, P.TRACKING]
    touch = _step_trajectory(
        contact={"index_l1": {"force": np.where(t > 0.6, 2.0, 0.0), "x": nan, "y": nan, "z": nan}},
        tension={"index_fdp": 5 * t}, u={"close": 0.01 * t}, u_ref={"close": 0.01 * t},
    )
    assert [p.name for p in P.run_plots(touch, {}, tmp_path)] == list(P.PLOT_NAMES)
    assert [p.name for p in P.run_plots(no_touch, {}, tmp_path)] == [P.JOINTS, P.TRACKING]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([P.JOINTS, P.TRACKING])  # stale ones removed
    assert P.finger_groups(["index_j1", "index_j2", "little_finger_j1", "wrist"], ["index", "little_finger"]) == {
        "index": ["index_j1", "index_j2"], "little_finger": ["little_finger_j1"], "joints": ["wrist"],
    }


# ---------------------------------------------------------------------- report
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)]+)\)")


def _criteria_rows(text: str) -> dict[str, list[str]]:
    block = text.split("## Success criteria\n\n", 1)[1].split("\n\n", 1)[0].splitlines()
    assert block[0] == "| criterion | value | threshold | result |"
    return {cells[0]: cells for cells in ([c.strip() for c in row.strip("|").split(" | ")] for row in block[2:])}


@pytest.mark.parametrize("name", RUNS)
def test_report_links_existing_files_and_lists_every_criterion(runs, name):
    art, paths = runs[name]
    m = art.metrics
    media = art.out_dir / "media dir"
    media.mkdir(exist_ok=True)
    sheet = media / "contact_sheet.png"
    sheet.write_bytes(paths[0].read_bytes())
    video = media / "video.mp4"
    video.write_bytes(b"\x00\x00\x00\x18ftypmp42")
    report = write_report(art.out_dir, m, {"contact sheet": sheet, "video": video}, paths)
    assert report == art.out_dir / REPORT
    text = report.read_text()
    assert not [p for p in art.out_dir.iterdir() if p.name.endswith(".tmp")]

    targets = _LINK.findall(text)
    linked = [(art.out_dir / unquote(t)).resolve() for t in targets]
    assert all(p.is_file() for p in linked), targets
    assert set(linked) == {p.resolve() for p in [*paths, sheet, video]}
    assert all(not Path(unquote(t)).is_absolute() for t in targets)
    assert "![contact sheet](media%20dir/contact_sheet.png)" in text and "[video](media%20dir/video.mp4)" in text

    rows = _criteria_rows(text)
    crit = m["success"]["criteria"]
    assert list(rows) == list(crit)
    for cname, c in crit.items():
        assert rows[cname][3] == ("PASS" if c["passed"] else "FAIL")
    for key in ("experiment", "hand"):
        assert f"| {key} | {m[key]} |" in text
    assert f"| mode | {m['mode']} drive |" in text
    assert f"| steps/s | {m['steps_per_s']:.0f} |" in text
    assert f"| real-time factor | {m['real_time_factor']:.3g} |" in text
    assert f"| duration (simulated) | {m['duration_s']:g} s" in text
    assert ("**PASS**" if m["success"]["passed"] else "**FAIL**") in text
    if name == "power_grasp":
        can = m["objects"]["can"]
        assert f"| grasp quality epsilon (Ferrari-Canny) | {can['grasp_quality']['epsilon']:.4g} |" in text
        assert f"| lift (at the start of the hold window) | {1e3 * can['lift_m']:.4g} mm |" in text
        assert f"| slip over the hold window | {1e3 * can['slip_over_hold_m']:.4g} mm |" in text
        for t, peak in m["tendons"]["peak_n"].items():
            assert f"| {t} | {peak:.4g} |" in text
        assert "## Contacts" in text and ", ".join(m["contacts"]["final_links"]) in text
        assert f"actuator pull-in error RMS: {1e3 * m['tracking']['actuator_rms_m']:.4g} mm" in text
    else:
        assert "## Objects" not in text
        for j, v in m["tracking"]["per_joint_rms_rad"].items():
            assert f"| {j} | {np.degrees(v):.3g} |" in text


def test_report_shows_failed_criteria_and_refuses_missing_files(runs, tmp_path):
    art, paths = runs["power_grasp"]
    m = copy.deepcopy(art.metrics)
    first = next(iter(m["success"]["criteria"]))
    m["success"]["criteria"][first]["passed"] = False
    m["success"]["passed"] = False
    text = write_report(tmp_path, m, {}, paths).read_text()
    rows = _criteria_rows(text)
    assert rows[first][3] == "FAIL"
    assert all(r[3] == "PASS" for n, r in rows.items() if n != first)
    n = len(m["success"]["criteria"])
    assert f"**FAIL** ({n - 1} of {n} criteria passed)" in text
    for t in _LINK.findall(text):  # plots outside the report's folder: relative links with ..
        assert t.startswith("../") and (tmp_path / unquote(t)).resolve().is_file()

    fresh = tmp_path / "fresh"
    with pytest.raises(FileNotFoundError, match="video.mp4"):
        write_report(fresh, m, {"video": fresh / "video.mp4"}, paths)
    assert not (fresh / REPORT).exists()

    m["success"] = {"passed": True, "criteria": {}}
    assert "The experiment states no success criteria." in write_report(tmp_path, m, {}, []).read_text()
