"""handpipe compare: two real runs of one experiment side by side (handpipe.compare).

The experiment is the shipped power grasp cut to 0.5 s (the motor pulls 18 mm
in 0.3 s: the fingers close on the can and squeeze it), in mm and deg. The
change is a tendon stiffness of the gripper (left_flexor, 2000 -> 1500 N/m)
in a copy of the shipped hand: q, tips, tensions, contacts and the can move.
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from conftest import HANDS_DIR, ROOT
from handpipe.cli import main
from test_regression import _soft_hand  # gripper3 with the left flexor at 1500 N/m

#: Configs written into tmp folders reference the shipped ones by absolute path (see conftest).
pytestmark = pytest.mark.usefixtures("shipped_configs_root")

#: The 'strict' run's compare: section, in the experiment's units (mm, deg): tight enough that
#: the soft flexor's early lag (0.36 mm at the left tip, 0.34 deg at left_j2, 0.06 s into the pull)
#: exceeds it; both fingers then end on their stops and the can, where only the tension differs.
STRICT = {"tip": {"max": 0.2, "rms": 0.02}, "q": {"max": 0.2}}


def _experiment(tmp: Path, file: str, hand: Path, *, name: str = "short_grasp", compare: dict | None = None) -> Path:
    doc = yaml.safe_load((ROOT / "configs" / "experiments" / "power_grasp.yaml").read_text())
    doc["name"] = name
    doc["hand"] = str(hand)
    doc["physics"]["duration"] = 0.5
    doc["drive"]["keyframes"] = [{"t": 0.0, "pull": {"close": 0}}, {"t": 0.3, "pull": {"close": 18}}]
    del doc["metrics"], doc["success"]  # the lift is later than 0.5 s
    if compare is not None:
        doc["compare"] = compare
    path = tmp / f"{file}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """name -> simulate folder: base, soft (stiffness change), strict (base + a compare: section), other (another experiment)."""
    tmp = tmp_path_factory.mktemp("compare")
    shipped = HANDS_DIR / "gripper3.yaml"
    configs = {
        "base": _experiment(tmp, "base", shipped),
        "soft": _experiment(tmp, "soft", _soft_hand(tmp)),
        "strict": _experiment(tmp, "strict", shipped, compare=STRICT),
        "other": _experiment(tmp, "other", shipped, name="other_grasp"),
    }
    out = {}
    for k, p in configs.items():
        out[k] = tmp / "runs" / k
        assert main(["simulate", str(p), "-o", str(out[k]), "--no-progress"]) == 0
    out["configs"] = configs
    return out


def _compare(capsys, *argv: str) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of ``handpipe compare ARGV``."""
    capsys.readouterr()
    rc = main(["compare", *map(str, argv)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _doc(out: Path) -> dict:
    return json.loads((out / "compare.json").read_text())


def _table(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """time and columns of a trajectory file, read with pyarrow alone."""
    t = pq.read_table(path)
    cols = {n: t.column(n).to_numpy() for n in t.column_names}
    return cols.pop("time"), cols


# ------------------------------------------------------------------ a run with itself


def _si_values(x, path=""):
    """Every 'si' number and metric 'diff' in a compare.json subtree, with its path."""
    if isinstance(x, dict):
        for k, v in x.items():
            if k in ("si", "diff") and not isinstance(v, dict):
                yield path + "." + k, v
            elif k != "tolerance":
                yield from _si_values(v, f"{path}.{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _si_values(v, f"{path}[{i}]")


def test_a_run_with_itself_differs_by_exactly_nothing(runs, tmp_path, capsys):
    rc, out, err = _compare(capsys, runs["base"], runs["base"], "-o", tmp_path / "self")
    assert rc == 0, err
    doc = _doc(tmp_path / "self")
    assert doc["passed"] and doc["experiment"] == "short_grasp"
    values = list(_si_values(doc["groups"]))
    assert len(values) > 200
    assert all(v == 0 for _, v in values), [(p, v) for p, v in values if v != 0][:5]
    for g in ("q", "tip", "object", "tension", "contact"):
        group = doc["groups"][g]
        assert group["columns"] and not group["only_in_a"] and not group["only_in_b"]
        assert group["rms"] == {"si": 0.0, "unit": 0.0} and group["verdict"] == "none"
        assert [k["time_s"] for k in group["keyframes"]] == [0.0, 0.3]
    m = doc["groups"]["metrics"]
    assert m["compared"] > 20 and m["differing"] == [] and m["verdict"] == "none"
    assert not any(k.startswith(("wall_s", "steps_per_s", "real_time_factor", "physics.")) for k in m["values"])
    assert "no tolerance stated" in out
    assert len([ln for ln in out.splitlines() if re.match(r"  (q|tip|object|tension|contact|metrics) ", ln)]) == 6


# ------------------------------------------------------------------ a hand parameter changed


def test_a_stiffness_change_moves_q_as_numpy_computes(runs, tmp_path, capsys):
    rc, out, err = _compare(capsys, runs["base"], runs["soft"], "-o", tmp_path / "c")
    assert rc == 0, err  # no tolerance stated: a report only
    doc = _doc(tmp_path / "c")
    ta, a = _table(runs["base"] / "trajectory.parquet")
    tb, b = _table(runs["soft"] / "trajectory.parquet")
    assert np.array_equal(ta, tb)  # same rate: no interpolation, so exactly B - A
    for group, cols in {"q": [c for c in a if c.startswith("q/")],
                        "tension": [c for c in a if c.startswith("tension/")],
                        "tip": [c for c in a if c.startswith("tip/")]}.items():
        d = np.stack([b[c] - a[c] for c in cols], axis=1)
        g = doc["groups"][group]
        assert g["columns"] == cols
        assert g["rms"]["si"] == pytest.approx(math.sqrt(np.mean(d**2)), rel=1e-12)
        i, j = np.unravel_index(np.argmax(np.abs(d)), d.shape)
        assert g["max"]["si"] == np.abs(d).max() > 0
        assert (g["max"]["column"], g["max"]["time_s"]) == (cols[j], ta[i])
        at = int(np.flatnonzero(ta == 0.3)[0])
        kf = {k["time_s"]: k for k in g["keyframes"]}[0.3]
        for jj, c in enumerate(cols):
            assert kf["diff"][c]["si"] == d[at, jj]
    q = doc["groups"]["q"]
    assert q["unit"] == "deg" and q["max"]["unit"] == pytest.approx(math.degrees(q["max"]["si"]), rel=1e-12)
    assert doc["groups"]["tip"]["unit"] == "mm"
    assert doc["groups"]["tip"]["rms"]["unit"] == pytest.approx(doc["groups"]["tip"]["rms"]["si"] * 1e3, rel=1e-12)
    assert doc["groups"]["tension"]["max"]["si"] > 1  # N: the soft flexor pulls less
    assert "tendons.peak_n.left_flexor" in doc["groups"]["metrics"]["differing"]

    # A tolerance just below the largest q difference fails, naming the group; just above passes.
    qmax = q["max"]["unit"]
    rc, out, err = _compare(capsys, runs["base"], runs["soft"], "-o", tmp_path / "c", "--tol", f"q.max={qmax * 0.99}")
    assert rc == 3, err
    fail = [ln for ln in out.splitlines() if ln.startswith("  FAIL ")]
    assert len(fail) == 1 and fail[0].startswith("  FAIL q: max") and "--tol q.max" in fail[0]
    assert re.search(r"^  q .*; FAIL$", out, re.M)
    by = _doc(tmp_path / "c")["groups"]["q"]["exceeded"][0]["by"]["unit"]
    assert by == pytest.approx(qmax * 0.01, rel=1e-9)
    rc, out, err = _compare(capsys, runs["base"], runs["soft"], "-o", tmp_path / "c", "--tol", f"q.max={qmax * 1.01}",
                            "--tol", f"q.rms={q['rms']['unit'] * 1.01}")
    assert rc == 0, out + err
    assert re.search(r"^  q .*; PASS$", out, re.M) and "PASS: every stated tolerance holds" in out
    # Metric tolerances (SI, patterns): the left flexor's peak tension moved by more than 1 N.
    rc, out, _ = _compare(capsys, runs["base"], runs["soft"], "-o", tmp_path / "c", "--tol", "metrics.tendons.peak_n.*=1")
    assert rc == 3 and "FAIL metrics: tendons.peak_n.left_flexor differs by" in out


# ------------------------------------------------------------------ tolerances in the file's units


def test_tolerances_of_the_compare_section_are_in_the_files_units(runs, tmp_path, capsys):
    rc, out, err = _compare(capsys, runs["strict"], runs["soft"], "-o", tmp_path / "s")
    doc = _doc(tmp_path / "s")
    tip, q = doc["groups"]["tip"], doc["groups"]["q"]
    tmax = tip["tolerance"]["max"]
    assert tmax["value"] == 0.2 and tmax["si"] == pytest.approx(2e-4, rel=1e-15) and tmax["source"] == "compare.tip.max"  # mm -> m
    assert tip["tolerance"]["rms"]["si"] == pytest.approx(2e-5, rel=1e-15)
    assert q["tolerance"]["max"]["si"] == pytest.approx(math.radians(0.2), rel=1e-15)  # deg -> rad
    assert "rms" not in q["tolerance"]
    # The verdicts follow the SI values (the strict run simulates as the base run does).
    assert tip["verdict"] == ("fail" if tip["max"]["si"] > 2e-4 or tip["rms"]["si"] > 2e-5 else "pass")
    assert q["verdict"] == ("fail" if q["max"]["si"] > math.radians(0.2) else "pass")
    assert tip["max"]["si"] > 2e-4 and q["max"]["si"] > math.radians(0.2)  # the stiffness change moves both past them
    assert rc == 3 and not doc["passed"]
    assert "max 0.2 mm" in out and "max 0.2 deg" in out and "  FAIL tip: max" in out and "  FAIL q: max" in out
    # The tolerances come from RUN_A's experiment: the other way round, none is stated.
    rc, out, _ = _compare(capsys, runs["soft"], runs["strict"], "-o", tmp_path / "r")
    assert rc == 0 and "different compare: tolerances" in out


def test_tol_overrides_the_section_and_bad_tol_is_refused(runs, tmp_path, capsys):
    rc, out, err = _compare(capsys, runs["strict"], runs["soft"], "-o", tmp_path / "o", "--tol", "tip.max=50",
                            "--tol", "tip.rms=50", "--tol", "q.max=45")
    assert rc == 0, out + err
    tol = _doc(tmp_path / "o")["groups"]["tip"]["tolerance"]
    assert tol["max"] == {"value": 50.0, "si": 0.05, "source": "--tol tip.max"}
    for bad, expect in [("q=1", "q.rms=VALUE or q.max=VALUE"), ("fingers.max=1", "valid groups: q, tip, object, tension, contact, metrics"),
                        ("tip.max=1mm", "is not a number"), ("tip.max=-1", ">= 0"), ("tip.max", "expected GROUP.rms=VALUE"),
                        ("tip.mean=1", "tip.rms=VALUE or tip.max=VALUE"), ("tip.max=nan", "finite")]:
        rc, out, err = _compare(capsys, runs["strict"], runs["soft"], "-o", tmp_path / "bad", "--tol", bad)
        assert rc == 2 and expect in err and "Traceback" not in err, (bad, err)
        assert err.startswith("error: <config>: --tol: ")
        assert not (tmp_path / "bad").exists()


def test_compare_section_errors_name_the_line(runs, tmp_path, capsys):
    path = tmp_path / "typo.yaml"
    text = runs["configs"]["strict"].read_text()
    path.write_text(text.replace("compare:\n  tip:\n    max: 0.2", "compare:\n  tip:\n    maxx: 0.2"))
    assert path.read_text() != text
    line = path.read_text().splitlines().index("    maxx: 0.2") + 1
    capsys.readouterr()
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:{line}:" in err and "compare.tip.maxx" in err and "valid keys here: rms, max" in err


# ------------------------------------------------------------------ refusals


def test_runs_of_different_experiments_are_refused(runs, tmp_path, capsys):
    rc, out, err = _compare(capsys, runs["base"], runs["other"], "-o", tmp_path / "x")
    assert rc == 2 and "Traceback" not in err
    assert f"{runs['other'] / 'metrics.json'}: experiment: is 'other_grasp'" in err and "'short_grasp'" in err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("broken, expect", [
    ("trajectory.parquet", "no such trajectory file"),
    ("metrics.json", "is not valid JSON"),
    ("experiment.yaml", "YAML syntax error"),
])
def test_a_missing_or_corrupt_file_is_named(runs, tmp_path, capsys, broken, expect):
    run = tmp_path / "run"
    shutil.copytree(runs["base"], run)
    if broken == "trajectory.parquet":
        (run / broken).unlink()
    else:
        (run / broken).write_text("{not: [closed\n")
    rc, out, err = _compare(capsys, runs["base"], run, "-o", tmp_path / "x")
    assert rc == 2 and err.startswith(f"error: {run / broken}") and expect in err, err
    assert not (tmp_path / "x").exists()


# ------------------------------------------------------------------ outputs


def test_plots_decode_report_links_exist_and_bytes_repeat(runs, tmp_path, capsys):
    from PIL import Image

    for name in ("one", "two"):
        rc, _, err = _compare(capsys, runs["base"], runs["soft"], "-o", tmp_path / name, "--tol", "tip.max=0.1")
        assert rc == 3, err
    one, two = tmp_path / "one", tmp_path / "two"
    assert sorted(p.name for p in one.iterdir()) == sorted(
        ["compare.json", "report.md", "q.png", "tip.png", "object.png", "tension.png", "contact.png"])
    for png in sorted(one.glob("*.png")):
        with Image.open(png) as im:
            im.load()
            assert im.format == "PNG" and im.size == (800, 550)
            pixels = np.asarray(im.convert("RGB")).reshape(-1, 3)
            assert len(np.unique(pixels, axis=0)) > 10  # curves, not a blank canvas
        assert png.read_bytes() == (two / png.name).read_bytes()
    assert (one / "compare.json").read_bytes() == (two / "compare.json").read_bytes()
    assert (one / "report.md").read_bytes() == (two / "report.md").read_bytes()
    report = (one / "report.md").read_text()
    links = re.findall(r"\]\(([^)#]+)\)", report)
    assert sorted(links) == sorted(p.name for p in one.glob("*.png"))
    assert all((one / link).is_file() for link in links)
    assert "**FAIL**" in report and "FAIL tip: max" in report
    for g in ("q", "tip", "object", "tension", "contact", "metrics"):
        assert f"\n## {g}\n" in report
    # A rerun into an earlier comparison replaces it; a folder of something else is refused.
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    rc, _, err = _compare(capsys, runs["base"], runs["soft"], "-o", tmp_path / "mine")
    assert rc == 2 and "refusing to overwrite" in err and (tmp_path / "mine" / "notes.txt").read_text() == "mine"


def test_a_pipeline_run_folder_and_the_default_output(runs, tmp_path, capsys):
    exp = tmp_path / "strict.yaml"
    shutil.copy(runs["configs"]["strict"], exp)
    assert main(["run", str(exp), "--stages", "build,simulate", "-o", str(tmp_path / "out")]) == 0
    run_dir = tmp_path / "out" / "short_grasp" / "default"
    rc, out, err = _compare(capsys, run_dir, runs["strict"])
    assert rc == 0, out + err  # the same experiment and hand: the same trajectory
    dest = run_dir / "compare_strict"
    doc = _doc(dest)
    assert doc["runs"]["a"]["name"] == "default" and doc["runs"]["a"]["sim_dir"] == str((run_dir / "sim").resolve())
    assert doc["groups"]["q"]["max"]["si"] == 0 and doc["passed"]
    assert f"in {dest}" in out
    # A compare: section is not part of the simulation: changing it leaves the sim stage cached.
    text = exp.read_text()
    exp.write_text(text.replace("    max: 0.2\n    rms: 0.02\n", "    max: 7\n    rms: 0.02\n", 1))
    assert exp.read_text() != text
    capsys.readouterr()
    assert main(["run", str(exp), "--stages", "build,simulate", "-o", str(tmp_path / "out")]) == 0
    assert re.search(r"^  sim +cached", capsys.readouterr().out, re.M)
