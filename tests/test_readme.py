"""The README's Python examples run as written, and say what they claim."""

from __future__ import annotations

import re

import numpy as np

from conftest import ROOT


def test_readme_python_blocks_run(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 3
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), ns)
    np.testing.assert_array_equal(ns["f"].dh, [[0, np.pi / 2, 0, 0], [3, -np.pi / 2, 0, 0], [3, 0, 0, 0], [2, 0, 0, 0]])
    assert ns["motion"].q.shape == (21, 12)
    assert ns["motion"].frames["finger1_tip"].shape == (21, 4, 4)
    assert (tmp_path / "outputs" / "fig5" / "hand.urdf").is_file()


def test_readme_opens_with_the_two_commands():
    lines = (ROOT / "README.md").read_text().splitlines()
    block = lines[lines.index("```bash") + 1 : lines.index("```bash") + 3]
    assert block[0].startswith("bash .ci/setup && .venv/bin/handpipe ")
    assert block[1] == "bash .ci/setup && .venv/bin/python -m pytest -q"
    assert "bash .ci/setup\n.venv/bin/python -m pytest -q" in (ROOT / ".ci" / "run").read_text()


def test_readme_ci_regression_example_is_what_ci_runs():
    text = (ROOT / "README.md").read_text()
    block = next(b for b in re.findall(r"```bash\n(.*?)```", text, flags=re.S) if "handpipe check" in b)
    script = (ROOT / ".ci" / "regression").read_text()
    for line in block.strip().splitlines():
        assert line in script.splitlines(), line
    assert "bash .ci/regression" in (ROOT / ".ci" / "run").read_text()
    # Every shipped experiment has its committed baseline.
    experiments = {p.stem for p in (ROOT / "configs" / "experiments").glob("*.yaml")}
    assert experiments == {p.stem for p in (ROOT / "configs" / "baselines").glob("*.json")}
