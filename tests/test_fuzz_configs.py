"""Fuzz: seeded mutants of every shipped config through the real CLI, in-process.

Every mutant (a deleted or duplicated key, a changed type, an extreme
number, a truncation, flipped bytes, a tag, deep nesting, aliases, unicode;
see tests/fuzz_mutations.py) is written next to the shipped configs in a copy
of configs/, so that its references (``hand: ../hands/gripper3.yaml``)
resolve, and given to ``handpipe validate``. The rule for every mutant: no
uncaught exception, exit 0 or 2, and on exit 2 every line of stderr is
``error: <file>:...``. A sample of the mutants that validate also runs: hands
through ``build`` (exit 0 or 2), experiments cut to 0.1 s through
``simulate`` (exit 0, 2 or 3); no traceback.

``HANDPIPE_FUZZ_MUTANTS`` (per config, default 36) and ``HANDPIPE_FUZZ_SEED``
explore further locally; the failures list the mutant file and its mutation.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import traceback
from pathlib import Path

import pytest
import yaml

from conftest import ROOT
from fuzz_mutations import mutants

from handpipe.cli import main

SHIPPED = sorted(
    p.relative_to(ROOT / "configs")
    for kind in ("hands", "experiments", "hardware", "sweeps")
    for p in (ROOT / "configs" / kind).glob("*.yaml")
)
N_MUTANTS = int(os.environ.get("HANDPIPE_FUZZ_MUTANTS", "36"))
SEED = os.environ.get("HANDPIPE_FUZZ_SEED", "0")
#: Hand mutants sent through build and experiment mutants through simulate (each), cut to SIM_DURATION [s].
N_SIMULATED = 4
#: Mutants per config looked at for that sample (the first ones: every mutator twice), and the mutators
#: whose mutants can validate (the others break the YAML or the file's shape).
N_CANDIDATES = 24
VALUE_MUTATORS = ("delete_key", "change_type", "extreme_number", "every_number", "unicode_text")
SIM_DURATION = 0.1


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of configs/, where the mutants are written beside the originals."""
    root = tmp_path_factory.mktemp("fuzz") / "configs"
    shutil.copytree(ROOT / "configs", root)
    return root


def run(argv: list[str]) -> tuple[int | None, str, str]:
    """``handpipe <argv>`` in-process: exit code (None for an uncaught exception), stdout, stderr or the traceback."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except BaseException:  # noqa: BLE001 - the point of the test: nothing may escape main()
            return None, out.getvalue(), err.getvalue() + traceback.format_exc()
    return code, out.getvalue(), err.getvalue()


def problems(code: int | None, stderr: str, tree: Path, allowed: set[int]) -> str | None:
    """What breaks the rule in one run, or None."""
    if code is None or "Traceback" in stderr:
        return f"uncaught exception:\n{stderr[-1500:]}"
    if code not in allowed:
        return f"exit {code}:\n{stderr[-800:]}"
    if code == 2:
        bad = [line for line in stderr.splitlines() if not line.startswith(f"error: {tree}")]
        if bad:
            return f"error lines not of the form 'error: <file>:...': {bad[:3]}"
    return None


def write_mutants(tree: Path, config: Path) -> list[tuple[Path, str]]:
    source = tree / config
    text = source.read_text(encoding="utf-8")
    out = []
    for k, (data, what) in enumerate(mutants(text, f"{SEED}:{config}", N_MUTANTS)):
        path = source.with_name(f"mutant{k:03d}_{source.name}")
        path.write_bytes(data)
        out.append((path, what))
    return out


@pytest.mark.parametrize("config", SHIPPED, ids=[str(p) for p in SHIPPED])
def test_mutants_validate_cleanly(tree: Path, config: Path) -> None:
    failures, codes = [], []
    for path, what in write_mutants(tree, config):
        code, _, stderr = run(["validate", str(path)])
        codes.append(code)
        problem = problems(code, stderr, tree, {0, 2})
        if problem:
            failures.append(f"{path.name} ({what}): {problem}")
    assert not failures, f"{len(failures)} of {len(codes)} mutants break the rule:\n\n" + "\n\n".join(failures)
    # The mutants are not all refused for one reason (e.g. an unreadable copy): most are refused, some pass.
    assert codes.count(2) >= len(codes) // 3, codes


def _valid(tree: Path, kind: str, edit=None) -> list[tuple[Path, str]]:  # type: ignore[no-untyped-def]
    """Mutants of the shipped ``kind`` configs that validate (after ``edit`` of their data, when given)."""
    out = []
    for config in (c for c in SHIPPED if c.parts[0] == kind):
        for path, what in write_mutants(tree, config)[:N_CANDIDATES]:
            if not what.startswith(VALUE_MUTATORS) or run(["validate", str(path)])[0] != 0:
                continue
            if edit is not None:  # a mutant that validates is safe to read with PyYAML
                data = yaml.safe_load(path.read_bytes())
                if not edit(data):
                    continue
                path = path.with_name("edited_" + path.name)
                path.write_text(yaml.safe_dump(data, sort_keys=False))
                if run(["validate", str(path)])[0] != 0:
                    continue
            out.append((path, what))
    return out


def _spread(items: list, n: int) -> list:  # type: ignore[type-arg]
    return items[:: max(1, len(items) // n)][:n]


def _short(data: dict) -> bool:  # type: ignore[type-arg]
    """Cut an experiment to :data:`SIM_DURATION`: the keyframes after it go, the hold window is all of it."""
    physics, drive = data.setdefault("physics", {}), data.get("drive")
    if not isinstance(physics, dict) or not isinstance(drive, dict) or not isinstance(drive.get("keyframes"), list):
        return False
    physics["duration"] = SIM_DURATION
    frames = drive["keyframes"]
    drive["keyframes"] = [k for k in frames if not isinstance(k, dict) or not isinstance(k.get("t"), (int, float))
                          or k["t"] <= SIM_DURATION] or frames[:1]
    # The whole short run is the hold window, sampled at 1 kHz (enough samples in it for the metrics).
    data["metrics"] = {**(data["metrics"] if isinstance(data.get("metrics"), dict) else {}),
                       "hold_window": [0.0, SIM_DURATION]}
    data["outputs"] = {**(data["outputs"] if isinstance(data.get("outputs"), dict) else {}), "rate": 1000}
    return True


def test_mutated_hands_build_and_experiments_simulate_cleanly(tree: Path, tmp_path: Path) -> None:
    """A sample of the mutants that validate: hands through build, experiments (cut short) through simulate."""
    hands, experiments = _valid(tree, "hands"), _valid(tree, "experiments", _short)
    assert len(hands) >= N_SIMULATED and len(experiments) >= N_SIMULATED, (len(hands), len(experiments))
    runs = [(["build", str(p), "-o", str(tmp_path / f"b{k}")], what, {0, 2}) for k, (p, what) in enumerate(_spread(hands, N_SIMULATED))]
    runs += [(["simulate", str(p), "-o", str(tmp_path / f"s{k}"), "--no-progress"], what, {0, 2, 3})
             for k, (p, what) in enumerate(_spread(experiments, N_SIMULATED))]
    failures = []
    for argv, what, allowed in runs:
        code, _, stderr = run(argv)
        problem = problems(code, stderr, tree, allowed)
        if problem:
            failures.append(f"{' '.join(argv[:2])} ({what}): {problem}")
    assert not failures, "\n\n".join(failures)
