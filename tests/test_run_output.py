"""What `handpipe run` and `simulate` print: every criterion by name with value and threshold in
the experiment file's units (3 significant digits), failed ones named, and the paths of the
report, contact sheet, video and rerun log, which exist; the README's opening paragraph names
the folders the first command really writes."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import yaml

from conftest import ROOT

EXPERIMENTS = ROOT / "configs" / "experiments"


def _handpipe(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    # --config-root: the temporary experiments name the shipped hand by its absolute path
    cmd = [sys.executable, "-m", "handpipe", "--config-root", str(ROOT / "configs"), *map(str, args)]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)


def test_readmes_first_command_writes_what_it_says_and_prints_where(tmp_path):
    readme = (ROOT / "README.md").read_text()
    first = readme.split("```bash\n", 1)[1].splitlines()[0]
    assert first.endswith("handpipe run configs/experiments/power_grasp.yaml")
    proc = _handpipe("run", EXPERIMENTS / "power_grasp.yaml", cwd=tmp_path)  # as the README runs it, from a clean folder
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    # The opening paragraph's folder and what it says is in it.
    para = readme.split("```", 2)[2].split("\n\n", 2)[1]
    run_dir = re.search(r"into `(outputs/[^`]+/)`", para).group(1)
    named = re.findall(r"`([a-z_]+/|[a-z_]+\.json)`", para.split(run_dir, 1)[1])
    assert named == ["build/", "sim/", "render/", "manifest.json"]
    for rel in named:
        assert (tmp_path / run_dir / rel).exists(), rel
    # Every criterion in the file's units, 3 significant digits: the can's lift in mm.
    metrics = json.loads((tmp_path / run_dir / "sim" / "metrics.json").read_text())
    lift = metrics["success"]["criteria"]["can_lift_m"]["value"]
    assert f"  PASS  can_lift_m: {lift * 1e3:.3g} mm (threshold 40 mm)" in out, out
    assert "touching_left: left_l2" in out
    # Where the report, sheet, video and rerun log are: printed, and there.
    shown = dict(re.findall(r"^  (report|sheet|video|rerun|metrics|manifest) +(\S+)$", out, re.M))
    assert set(shown) == {"report", "sheet", "video", "rerun", "metrics", "manifest"}, out
    for path in shown.values():
        assert Path(path if Path(path).is_absolute() else tmp_path / path).is_file(), path


def test_a_missed_criterion_is_named_with_its_value_and_threshold(tmp_path):
    doc = yaml.safe_load((EXPERIMENTS / "power_grasp.yaml").read_text())
    doc["hand"] = str(ROOT / "configs" / "hands" / "gripper3.yaml")
    doc["success"]["min_lift"] = 100  # mm: the hand lifts the can 60 mm
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    proc = _handpipe("run", tmp_path / "exp.yaml", "--stages", "build,simulate", "-o", tmp_path / "out", cwd=tmp_path)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    metrics = json.loads((tmp_path / "out" / "power_grasp" / "default" / "sim" / "metrics.json").read_text())
    lift = metrics["success"]["criteria"]["can_lift_m"]["value"]
    assert f"  FAIL  can_lift_m: {lift * 1e3:.3g} mm (threshold 100 mm)" in proc.stdout, proc.stdout
    assert "  FAIL: can_lift_m (" in proc.stdout
    # simulate says the same, in the same units.
    sim = _handpipe("simulate", tmp_path / "exp.yaml", "-o", tmp_path / "sim", "--no-progress", cwd=tmp_path)
    assert sim.returncode == 3 and f"FAIL  can_lift_m: {lift * 1e3:.3g} mm (threshold 100 mm)" in sim.stdout, sim.stdout
