"""Broken hand configs: every mistake is reported as one clean line per problem.

Each case is a small YAML text and what the CLI must say about it. The CLI
runs in a subprocess (``python -m handpipe build FILE -o OUT``) so that the
exit code, the absence of a traceback and the fact that nothing is written
are checked for real. Every error line must read

    error: <file>:<line>[:<col>]: <field path>: <message>

with the real line of the offending key or value in the YAML text (found by
a marker substring, never hard-coded), the exact field path, and key words
of a helpful message (the valid values, what was expected).
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import handpipe
from handpipe.errors import EXIT_USER_ERROR, ConfigError

REPO = Path(__file__).resolve().parent.parent
CONFIG_NAME = "hand.yaml"


@dataclass(frozen=True)
class Expect:
    """One error line the CLI must print.

    Attributes:
        path: the field path, as printed (``fingers[1].type``, ``<document>``).
        marker: a substring of the offending line; its line is the expected line number.
        words: substrings the message must contain.
        nth: which occurrence of ``marker`` (1-based), for markers that repeat.
        column: when set, a substring of the marker line whose start is the expected column.
    """

    path: str
    marker: str
    words: tuple[str, ...] = ()
    nth: int = 1
    column: str | None = None


@dataclass(frozen=True)
class Case:
    id: str
    text: str
    expect: tuple[Expect, ...]
    files: dict[str, bytes] = field(default_factory=dict)  # extra files next to the config


def y(text: str) -> str:
    return textwrap.dedent(text).lstrip("\n")


def case(id: str, text: str, *expect: Expect, files: dict[str, bytes] | None = None) -> Case:
    return Case(id, y(text), tuple(expect), files or {})


def line_of(text: str, marker: str, nth: int = 1) -> int:
    """1-based number of the line holding the ``nth`` occurrence of ``marker``."""
    hits = [k + 1 for k, line in enumerate(text.splitlines()) if marker in line]
    assert len(hits) >= nth, f"marker {marker!r} occurs {len(hits)} times in the case text, wanted #{nth}"
    return hits[nth - 1]


def column_of(text: str, line: int, needle: str) -> int:
    row = text.splitlines()[line - 1]
    assert needle in row, f"{needle!r} not on line {line}: {row!r}"
    return row.index(needle) + 1


# Two good fingers: f1 is an index1 (3 phalanges -> 4 joints), f2 an index2 (3 joints).
CASES: list[Case] = [
    # --- keys ---------------------------------------------------------------------------
    case(
        "unknown_top_level_key",
        """
        name: demo
        units: mm
        angles: deg
        colour: red
        fingers:
          - {name: f1, lengths: [30, 20, 10]}
        """,
        Expect("colour", "colour:", ("unknown key 'colour'", "valid keys here", "units", "fingers", "postures", "finger_types", "styles"), column="colour"),
    ),
    case(
        "unknown_finger_key",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
          - name: f2
            type: index2
            lengths: [30, 20, 10]
            colour: red
        """,
        Expect(
            "fingers[1].colour",
            "colour:",
            ("unknown key 'colour'", "name, type, lengths, width, height, base, joint_offset, joint_limits, style"),
            column="colour",
        ),
    ),
    case(
        "misspelt_key_suggests_and_reports_missing",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lenghts: [30, 20, 10]
        """,
        Expect("fingers[0].lengths", "- name: f1", ("required field 'lengths' is missing", "Phalanx lengths")),
        Expect("fingers[0].lenghts", "lenghts:", ("unknown key 'lenghts'", "did you mean 'lengths'", "valid keys here")),
    ),
    case(
        "unknown_key_in_base",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            base: {xyz: [0, 0, 0], rot: [0, 0, 0]}
        """,
        Expect("fingers[0].base.rot", "base:", ("unknown key 'rot'", "xyz, rpy, matrix"), column="rot"),
    ),
    case(
        "duplicate_yaml_key_top_level",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - {name: f1, lengths: [30, 20, 10]}
        units: cm
        """,
        Expect("units", "units: cm", ("duplicate key 'units'", "first defined on line 2")),
    ),
    case(
        "duplicate_yaml_key_in_finger",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            type: index1
            lengths: [40, 20, 10]
        """,
        Expect("fingers[0].lengths", "lengths: [40", ("duplicate key 'lengths'", "first defined on line 6")),
    ),
    case(
        "missing_units",
        """
        name: demo
        angles: deg
        fingers:
          - {name: f1, lengths: [30, 20, 10]}
        """,
        Expect("units", "name: demo", ("required field 'units' is missing", "Length unit")),
    ),
    # --- types and values ---------------------------------------------------------------
    case(
        "string_where_number_expected",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            width: wide
        """,
        Expect("fingers[0].width", "width: wide", ("expected a number", "'wide'"), column="wide"),
    ),
    case(
        "string_in_lengths",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, twenty, 10]
        """,
        Expect("fingers[0].lengths[1]", "twenty", ("expected a number", "'twenty'"), column="twenty"),
    ),
    case(
        "scalar_where_list_expected",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: 30
        """,
        Expect("fingers[0].lengths", "lengths: 30", ("expected a list", "got 30")),
    ),
    case(
        "negative_phalanx_length",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
          - name: f2
            type: index2
            lengths: [30, -20, 10]
        """,
        Expect("fingers[1].lengths[1]", "-20", ("greater than 0", "-20"), column="-20"),
    ),
    case(
        "empty_lengths",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: []
        """,
        Expect("fingers[0].lengths", "lengths: []", ("at least 1", "got 0")),
    ),
    case(
        "too_many_phalanges",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            type: index2
            lengths: [9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9]
        """,
        Expect("fingers[0].lengths", "lengths:", ("at most 12", "got 13")),
    ),
    case(
        "empty_fingers",
        """
        name: demo
        units: mm
        angles: deg
        fingers: []
        """,
        Expect("fingers", "fingers: []", ("at least 1", "got 0")),
    ),
    case(
        "fingers_without_value",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
        """,
        Expect("fingers", "fingers:", ("expected a list", "null")),
    ),
    case(
        "invalid_units",
        """
        name: demo
        units: inch
        angles: deg
        fingers:
          - {name: f1, lengths: [30, 20, 10]}
        """,
        Expect("units", "units: inch", ("'inch'", "'mm'", "'cm'", "'m'"), column="inch"),
    ),
    case(
        "nan_density",
        """
        name: demo
        units: mm
        angles: deg
        density: .nan
        fingers:
          - {name: f1, lengths: [30, 20, 10]}
        """,
        Expect("density", "density:", ("finite number",), column=".nan"),
    ),
    case(
        "inf_length",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, .inf]
        """,
        Expect("fingers[0].lengths[2]", ".inf", ("finite number",), column=".inf"),
    ),
    case(
        "xyz_with_two_numbers",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            base: {xyz: [1, 2]}
        """,
        Expect("fingers[0].base.xyz", "xyz:", ("expected 3 items", "got 2")),
    ),
    # --- names --------------------------------------------------------------------------
    *[
        case(
            f"hand_name_{kind}",
            f"""
            name: {bad}
            units: mm
            angles: deg
            fingers:
              - {{name: f1, lengths: [30, 20, 10]}}
            """,
            Expect("name", f"name: {bad}", ("[a-z][a-z0-9_]*", repr(bad)), column=bad),
        )
        for kind, bad in (("upper_case", "DemoHand"), ("leading_digit", "2hand"), ("dash", "demo-hand"))
    ],
    *[
        case(
            f"finger_name_{kind}",
            f"""
            name: demo
            units: mm
            angles: deg
            fingers:
              - name: f1
                lengths: [30, 20, 10]
              - name: {bad}
                lengths: [30, 20, 10]
            """,
            Expect("fingers[1].name", f"name: {bad}", ("[a-z][a-z0-9_]*", repr(bad)), column=bad),
        )
        for kind, bad in (("upper_case", "Thumb"), ("leading_digit", "1st"), ("dash", "left-index"))
    ],
    case(
        "finger_name_yaml_boolean",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: no
            lengths: [30, 20, 10]
        """,
        Expect("fingers[0].name", "name: no", ("expected a string", "quotes", "got false")),
    ),
    case(
        "duplicate_finger_names",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
          - name: f1
            type: index2
            lengths: [30, 20, 10]
        """,
        Expect("fingers[1].name", "name: f1", ("duplicate finger name 'f1'", "fingers[0]"), nth=2, column="f1"),
    ),
    # --- registries ---------------------------------------------------------------------
    case(
        "unknown_finger_type",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
          - name: f2
            type: index4
            lengths: [30, 20, 10]
        """,
        Expect("fingers[1].type", "type: index4", ("'index4'", "index1", "index2", "index3", "thumb1"), column="index4"),
    ),
    case(
        "unknown_style",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            style: plastic
        """,
        Expect("fingers[0].style", "style: plastic", ("'plastic'", "box", "capsule", "cylinder", "bone"), column="plastic"),
    ),
    case(
        "user_style_stl_missing",
        """
        name: demo
        units: mm
        angles: deg
        styles:
          printed:
            stl: parts/missing_part.stl
            axis: z
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            style: printed
        """,
        Expect("styles.printed.stl", "stl: parts/missing_part.stl", ("STL file not found", "missing_part.stl"), column="parts/"),
    ),
    case(
        "user_style_shadows_shipped",
        """
        name: demo
        units: mm
        angles: deg
        styles:
          bone:
            stl: bone.stl
        fingers:
          - name: f1
            lengths: [30, 20, 10]
        """,
        Expect("styles.bone", "bone:", ("'bone'", "already exists")),
        files={"bone.stl": b"solid empty\nendsolid empty\n"},
    ),
    # --- base poses ---------------------------------------------------------------------
    case(
        "base_matrix_not_orthonormal",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            base:
              matrix:
                - [1, 0.5, 0, 0]
                - [0, 1, 0, 0]
                - [0, 0, 1, 0]
                - [0, 0, 0, 1]
        """,
        Expect("fingers[0].base.matrix", "matrix:", ("not orthonormal",)),
    ),
    case(
        "base_matrix_bad_last_row",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            base:
              matrix:
                - [1, 0, 0, 5]
                - [0, 1, 0, 0]
                - [0, 0, 1, 0]
                - [0, 0, 1, 1]
        """,
        Expect("fingers[0].base.matrix", "matrix:", ("last row must be [0, 0, 0, 1]",)),
    ),
    case(
        "base_matrix_reflection",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            base:
              matrix: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]]
        """,
        Expect("fingers[0].base.matrix", "matrix:", ("determinant -1", "reflection")),
    ),
    case(
        "base_matrix_and_xyz",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            base:
              xyz: [0, 0, 5]
              matrix: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
        """,
        Expect("fingers[0].base", "base:", ("'matrix'", "'xyz'", "not both")),
    ),
    # --- joints -------------------------------------------------------------------------
    case(
        "joint_limits_wrong_count",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
          - name: f2
            type: index2
            lengths: [30, 20, 10]
            joint_limits: [[0, 90], [0, 90]]
        """,
        Expect("fingers[1].joint_limits", "joint_limits:", ("expected 3", "one per joint", "got 2")),
    ),
    case(
        "joint_limits_lower_above_upper",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            type: index2
            lengths: [30, 20, 10]
            joint_limits: [[0, 90], [30, 10], [0, 90]]
        """,
        Expect("fingers[0].joint_limits[1]", "joint_limits:", ("lower limit 30", "above upper limit 10")),
    ),
    case(
        "joint_offset_wrong_count",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
            joint_offset: [0, 0, 0]
        """,
        Expect("fingers[0].joint_offset", "joint_offset:", ("expected 4 values", "index1", "got 3")),
    ),
    # --- postures -----------------------------------------------------------------------
    case(
        "posture_unknown_finger",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - {name: f1, lengths: [30, 20, 10]}
          - {name: f2, type: index2, lengths: [30, 20, 10]}
        postures:
          grasp:
            f1: [10, 0, 10, 10]
            thumb: [10, 10, 10, 10]
        """,
        Expect("postures.grasp.thumb", "thumb:", ("unknown finger 'thumb'", "fingers: f1, f2"), column="thumb"),
    ),
    case(
        "posture_outside_limits",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - {name: f1, lengths: [30, 20, 10]}
          - {name: f2, type: index2, lengths: [30, 20, 10]}
        postures:
          grasp:
            f2: [10, 120, 10]
        """,
        Expect("postures.grasp.f2[1]", "f2: [10, 120", ("f2_j2", "120", "outside its limits", "[0, 90]"), column="120"),
    ),
    case(
        "posture_wrong_count",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - {name: f1, lengths: [30, 20, 10]}
        postures:
          open: {}
          grasp: {f1: [10, 10, 10]}
        """,
        Expect("postures.grasp.f1", "grasp:", ("expected 4 joint angles", "'f1'", "got 3"), column="f1"),
    ),
    # --- custom finger types ------------------------------------------------------------
    case(
        "finger_type_bad_length_expression",
        """
        name: demo
        units: mm
        angles: deg
        finger_types:
          claw:
            head:
              - {a: "L1+", alpha: 90}
            repeat: {a: L}
        fingers:
          - {name: f1, type: claw, lengths: [30, 20, 10]}
        """,
        Expect("finger_types.claw.head[0].a", "L1+", ("'L1+'", "'L1'", "'0.5*L2'"), column='"L1+"'),
    ),
    case(
        "finger_type_shadows_builtin",
        """
        name: demo
        units: mm
        angles: deg
        finger_types:
          index1:
            repeat: {a: L}
        fingers:
          - {name: f1, lengths: [30, 20, 10]}
        """,
        Expect("finger_types.index1", "  index1:", ("'index1'", "built in", "another name"), column="index1"),
    ),
    case(
        "finger_type_fixed_count_wrong_count",
        """
        name: demo
        units: mm
        angles: deg
        finger_types:
          pinch:
            description: two phalanges, no more, no less
            head:
              - {a: L1, motion: flexion}
              - {a: L2, motion: flexion}
        fingers:
          - name: f1
            type: pinch
            lengths: [30, 20, 10]
        """,
        Expect("fingers[0].lengths", "lengths: [30, 20, 10]", ("'pinch'", "exactly 2", "got 3")),
    ),
    case(
        "finger_type_repeat_row_references_fixed_length",
        """
        name: demo
        units: mm
        angles: deg
        finger_types:
          claw:
            repeat: {a: L1, motion: flexion}
        fingers:
          - {name: f1, type: claw, lengths: [30, 20, 10]}
        """,
        Expect("finger_types.claw.repeat.a", "repeat:", ("own length 'L'", "'L1'"), column="L1"),
    ),
    # --- documents that are not a hand at all -------------------------------------------
    case("empty_file", "", Expect("<document>", "", ("empty",))),
    case(
        "only_comments",
        """
        # a hand will go here
        """,
        Expect("<document>", "# a hand", ("empty",)),
    ),
    case(
        "top_level_list",
        """
        - name: demo
        - units: mm
        """,
        Expect("<document>", "- name: demo", ("expected a mapping", "list")),
    ),
    case(
        "yaml_unclosed_bracket",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [31, 21, 11
          - name: f2
            lengths: [30, 20, 10]
        """,
        Expect("<document>", "[31, 21, 11", ("YAML syntax error", "flow sequence", "not closed", "line 7"), column="["),
    ),
    case(
        "yaml_bad_indentation",
        """
        name: demo
        units: mm
        angles: deg
        fingers:
          - name: f1
            lengths: [30, 20, 10]
             type: index2
        """,
        Expect("<document>", "type: index2", ("YAML syntax error", "indentation"), column="type"),
    ),
    case(
        "yaml_tab_indentation",
        "name: demo\nunits: mm\nangles: deg\nfingers:\n  - name: f1\n\tlengths: [30, 20, 10]\n",
        Expect("<document>", "\tlengths", ("YAML syntax error", "tab")),
    ),
]

assert len(CASES) >= 22
assert len({c.id for c in CASES}) == len(CASES), "case ids must be unique"


def error_line_pattern(cfg: Path) -> re.Pattern[str]:
    return re.compile(rf"^error: {re.escape(str(cfg))}:(?P<line>\d+)(?::(?P<col>\d+))?: (?P<path>\S+): (?P<msg>.+)$")


def run_cli(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``python -m handpipe ARGS`` in a fresh interpreter, importing this checkout."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    return subprocess.run(
        [sys.executable, "-m", "handpipe", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


def write_case(tmp_path: Path, c: Case) -> Path:
    cfg = tmp_path / CONFIG_NAME
    cfg.write_text(c.text, encoding="utf-8")
    for name, data in c.files.items():
        (tmp_path / name).write_bytes(data)
    return cfg


def parse_errors(stderr: str, cfg: Path) -> list[re.Match[str]]:
    """Every stderr line must be an error line; returns their matches."""
    pattern = error_line_pattern(cfg)
    lines = [line for line in stderr.splitlines() if line.strip()]
    matches = []
    for line in lines:
        m = pattern.match(line)
        assert m, f"stderr line is not 'error: <file>:<line>[:<col>]: <path>: <message>':\n{line}\n--- stderr:\n{stderr}"
        matches.append(m)
    return matches


def check_expectations(text: str, matches: list[re.Match[str]], expect: tuple[Expect, ...], stderr: str) -> None:
    assert len(matches) == len(expect), f"expected {len(expect)} error line(s), got {len(matches)}:\n{stderr}"
    for m, e in zip(matches, expect):
        want_line = line_of(text, e.marker, e.nth) if text else 1
        assert m["path"] == e.path, f"field path {m['path']!r}, expected {e.path!r}:\n{stderr}"
        assert int(m["line"]) == want_line, f"{e.path}: line {m['line']}, expected {want_line}:\n{stderr}"
        if e.column is not None:
            want_col = column_of(text, want_line, e.column)
            assert m["col"] is not None and int(m["col"]) == want_col, (
                f"{e.path}: column {m['col']}, expected {want_col}:\n{stderr}"
            )
        for word in e.words:
            assert word in m["msg"], f"{e.path}: message lacks {word!r}: {m['msg']!r}"


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_broken_config_is_reported(tmp_path: Path, c: Case) -> None:
    cfg = write_case(tmp_path, c)
    before = sorted(p.name for p in tmp_path.iterdir())
    out_dir = tmp_path / "out"

    proc = run_cli("build", cfg, "-o", out_dir, cwd=tmp_path)

    assert proc.returncode == EXIT_USER_ERROR == 2, f"exit code {proc.returncode}\n{proc.stderr}"
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "built hand" not in proc.stdout, proc.stdout
    check_expectations(c.text, parse_errors(proc.stderr, cfg), c.expect, proc.stderr)
    assert not out_dir.exists(), "a failed build must not create its output folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "a failed build must write nothing"


THREE_PROBLEMS = y(
    """
    name: demo
    units: inch
    angles: deg
    colour: red
    fingers:
      - name: f1
        lengths: [30, -20, 10]
      - name: f2
        type: index2
        lengths: [30, 20, 10]
    """
)


def test_three_independent_problems_are_all_reported(tmp_path: Path) -> None:
    c = Case(
        "three",
        THREE_PROBLEMS,
        (
            Expect("units", "units: inch", ("'inch'", "'mm'", "'cm'", "'m'")),
            Expect("colour", "colour:", ("unknown key 'colour'",)),
            Expect("fingers[0].lengths[1]", "-20", ("greater than 0",)),
        ),
    )
    cfg = write_case(tmp_path, c)
    proc = run_cli("build", cfg, "-o", tmp_path / "out", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    matches = parse_errors(proc.stderr, cfg)
    # One line per problem; compare as a set of paths so the order pydantic uses does not matter.
    by_path = {m["path"]: m for m in matches}
    assert len(matches) == 3 and set(by_path) == {e.path for e in c.expect}, proc.stderr
    check_expectations(c.text, [by_path[e.path] for e in c.expect], c.expect, proc.stderr)
    assert not (tmp_path / "out").exists()


THREE_RESOLVE_PROBLEMS = y(
    """
    name: demo
    units: mm
    angles: deg
    fingers:
      - name: f1
        type: index9
        lengths: [30, 20, 10]
      - name: f2
        lengths: [30, 20, 10]
        style: velvet
      - name: f2
        type: index2
        lengths: [30, 20, 10]
    """
)


def test_three_cross_field_problems_are_all_reported(tmp_path: Path) -> None:
    c = Case(
        "three_resolve",
        THREE_RESOLVE_PROBLEMS,
        (
            Expect("fingers[0].type", "type: index9", ("'index9'", "index1, index2, index3, thumb1")),
            Expect("fingers[1].style", "style: velvet", ("'velvet'", "capsule")),
            Expect("fingers[2].name", "name: f2", ("duplicate finger name 'f2'",), nth=2),
        ),
    )
    cfg = write_case(tmp_path, c)
    proc = run_cli("build", cfg, "-o", tmp_path / "out", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    matches = parse_errors(proc.stderr, cfg)
    by_path = {m["path"]: m for m in matches}
    assert len(matches) == 3 and set(by_path) == {e.path for e in c.expect}, proc.stderr
    check_expectations(c.text, [by_path[e.path] for e in c.expect], c.expect, proc.stderr)
    assert not (tmp_path / "out").exists()


SCHEMA_AND_RESOLVE_PROBLEMS = y(
    """
    name: demo
    units: mm
    angles: deg
    fingers:
      - {name: f, type: index2, lengths: [40, 30]}
    couplings:
      - {joint: f_j2, follows: f_j2}
    actuators:
      m: {max_pull: 10, speed: 5}
    tendons:
      - {name: flexor, actuator: m, pulleys: [{joint: f_j9, radius: 5}]}
    """
)


def test_a_schema_error_does_not_hide_the_resolution_errors(tmp_path: Path) -> None:
    """Three independent mistakes of two kinds (issue 16): an unknown key in an actuator (the
    schema), a joint that follows itself and a pulley on a joint the hand lacks (the resolution,
    which used to run only once the schema passed: 1 error reported before, the other 2 after
    fixing it): all three at once, each at its line."""
    c = Case(
        "schema_and_resolve",
        SCHEMA_AND_RESOLVE_PROBLEMS,
        (
            Expect("actuators.m.speed", "speed: 5", ("unknown key 'speed'", "max_speed")),
            Expect("couplings[0].follows", "follows: f_j2", ("cannot follow itself",)),
            Expect("tendons[0].pulleys[0].joint", "joint: f_j9", ("unknown joint 'f_j9'", "f_j1, f_j2")),
        ),
    )
    cfg = write_case(tmp_path, c)
    proc = run_cli("validate", cfg, cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    matches = parse_errors(proc.stderr, cfg)
    by_path = {m["path"]: m for m in matches}
    assert len(matches) == 3 and set(by_path) == {e.path for e in c.expect}, proc.stderr
    check_expectations(c.text, [by_path[e.path] for e in c.expect], c.expect, proc.stderr)


GOOD = y(
    """
    name: demo
    units: mm
    angles: deg
    fingers:
      - name: f1
        lengths: [30, 20, 10]
      - name: f2
        type: index2
        lengths: [30, 20, 10]
    postures:
      grasp: {f1: [10, 0, 10, 10], f2: [10, 20, 30]}
    """
)


def test_validate_good_and_bad_file(tmp_path: Path) -> None:
    good = tmp_path / "good.yaml"
    good.write_text(GOOD, encoding="utf-8")
    bad = tmp_path / "bad.yaml"
    bad_text = GOOD.replace("type: index2", "type: index4")
    bad.write_text(bad_text, encoding="utf-8")

    proc = run_cli("validate", good, bad, cwd=tmp_path)

    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert f"ok: {good}" in proc.stdout, proc.stdout
    assert str(bad) not in proc.stdout, proc.stdout
    matches = parse_errors(proc.stderr, bad)
    check_expectations(
        bad_text, matches, (Expect("fingers[1].type", "type: index4", ("index1", "index2", "index3", "thumb1")),), proc.stderr
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "good.yaml"]


def test_good_config_validates(tmp_path: Path) -> None:
    """The cases above fail because of their mistake, not because the base config is broken."""
    cfg = tmp_path / CONFIG_NAME
    cfg.write_text(GOOD, encoding="utf-8")
    proc = run_cli("validate", cfg, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"ok: {cfg}"), proc.stdout


def test_missing_file(tmp_path: Path) -> None:
    cfg = tmp_path / "nowhere.yaml"
    proc = run_cli("build", cfg, "-o", tmp_path / "out", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert re.match(rf"^error: {re.escape(str(cfg))}: <document>: file not found$", proc.stderr.strip()), proc.stderr
    assert not (tmp_path / "out").exists()


# --- the Python API obeys the same rules ------------------------------------------------


def test_api_negative_length_raises_config_error() -> None:
    with pytest.raises(ConfigError) as info:
        handpipe.Finger([3, -1])
    assert "greater than 0" in str(info.value)
    assert len(info.value.issues) == 1


def test_api_unknown_type_raises_config_error_listing_types() -> None:
    with pytest.raises(ConfigError) as info:
        handpipe.Finger([3, 3, 2], "nope")
    assert "'nope'" in str(info.value)
    for name in ("index1", "index2", "index3", "thumb1"):
        assert name in str(info.value)


def test_api_config_error_is_the_public_one() -> None:
    assert handpipe.ConfigError is ConfigError
    assert issubclass(ConfigError, handpipe.HandpipeError)


def test_a_joint_entry_overrides_only_what_it_gives() -> None:
    """Issue 16 (found on the gripper): a joint listed under `joints:` with a stiffness alone got
    damping 0, not joint_defaults' 0.005 N m s/rad; now it keeps the default, and a rest or
    damping given in the entry still wins."""
    from handpipe.config.hand import HandConfig
    from handpipe.model.resolve import resolve_hand

    cfg = HandConfig.model_validate({
        "name": "d", "units": "mm", "angles": "deg",
        "fingers": [{"name": "f", "type": "index2", "lengths": [40, 30]}],
        "joint_defaults": {"stiffness": 0.01, "damping": 0.005, "rest": 5},
        "joints": {"f_j1": {"stiffness": 0.12}, "f_j2": {"damping": 0.002, "rest": 10}},
    })
    ts = resolve_hand(cfg).tendon_set
    assert list(ts.joint_stiffness) == [0.12, 0.01]
    assert list(ts.joint_damping) == [0.005, 0.002]
    assert ts.joint_rest[0] == pytest.approx(math.radians(5)) and ts.joint_rest[1] == pytest.approx(math.radians(10))
