"""Hostile config input (issue 11, findings 4-6): every case is refused cleanly, at its line, without quoting.

Each test writes a real file (into a copy of configs/ when it needs the
shipped references) and runs ``handpipe validate`` through the CLI's entry
point in-process: exit 2, no traceback, ``error: <file>:<line>:...`` lines
with the number of the limit crossed, and nothing of a non-config file's
content in the output.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import textwrap
from pathlib import Path

import pytest
import yaml

from conftest import ROOT

from handpipe.cli import main
from handpipe.config import load
from handpipe.errors import MAX_PRINTED_ISSUES

HAND = textwrap.dedent(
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
    """
).lstrip()


def validate(path: Path | str) -> tuple[int, list[str], str]:
    """``handpipe validate PATH``: exit code, stderr lines, stdout."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["validate", str(path)])
    return code, err.getvalue().splitlines(), out.getvalue()


def refused(path: Path | str) -> list[tuple[int | None, str, str]]:
    """Validate a file that must be refused; its error lines as (line, field path, message)."""
    code, lines, out = validate(path)
    assert code == 2, (code, lines, out)
    assert lines and "Traceback" not in "\n".join(lines), lines
    found = []
    for line in lines:
        m = re.match(rf"^error: {re.escape(str(path))}(?::(\d+)(?::\d+)?)?: (\S+): (.*)$", line)
        assert m, f"not an error line of {path}: {line!r}"
        found.append((int(m[1]) if m[1] else None, m[2], m[3]))
    return found


def write(tmp_path: Path, text: str | bytes, name: str = "hand.yaml") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return path


def line_of(text: str, marker: str) -> int:
    return next(k + 1 for k, line in enumerate(text.splitlines()) if marker in line)


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """A copy of configs/, for files that reference the shipped hands."""
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    return tmp_path / "configs"


# --- size and depth -------------------------------------------------------------------------


@pytest.mark.parametrize("form", ["flow", "block"])
def test_500_deep_nesting_is_refused_at_the_64th_level(tmp_path: Path, form: str) -> None:
    if form == "flow":
        text = HAND + "palm: " + "[" * 500 + "]" * 500 + "\n"
    else:
        text = HAND + "palm:\n" + "".join("  " * (i + 1) + "k:\n" for i in range(500)) + "  " * 501 + "v: 1\n"
    [(line, path, message)] = refused(write(tmp_path, text))
    assert "nested more than 64 deep" in message
    palm = line_of(text, "palm:")
    # The document is level 1, palm's value level 2 (flow: on palm's line; block: on the next line, one level a line).
    assert line == (palm if form == "flow" else palm + 64)


def test_nesting_up_to_the_limit_reaches_the_models(tmp_path: Path) -> None:
    text = HAND + "palm: " + "[" * 63 + "]" * 63 + "\n"  # 64 levels with the document
    [(line, path, message)] = refused(write(tmp_path, text))
    assert path == "palm" and "expected a mapping" in message


def test_200k_item_list_in_an_8_mb_file_is_refused_before_it_is_parsed(tmp_path: Path) -> None:
    text = HAND + "postures:\n  big:\n    f1:\n" + "      - 12.500000000000000000000000000000\n" * 200_000
    path = write(tmp_path, text)
    assert path.stat().st_size > 8_000_000 > load.MAX_BYTES
    [(line, field, message)] = refused(path)
    assert line is None and field == "<document>"
    assert f"the file is {path.stat().st_size} bytes" in message and f"at most {load.MAX_BYTES} bytes" in message


def test_200k_item_list_within_the_size_limit_is_refused_at_the_value_over_the_limit(tmp_path: Path) -> None:
    text = HAND + "postures:\n  big:\n    f1:\n" + "      - 1\n" * 200_000
    path = write(tmp_path, text)
    assert path.stat().st_size < load.MAX_BYTES
    [(line, field, message)] = refused(path)
    assert f"more than {load.MAX_NODES} values" in message
    # Counted in file order: the values of HAND and the posture's keys come first.
    first = line_of(text, "      - 1")
    assert first < line < first + load.MAX_NODES


def test_dev_zero_a_fifo_and_a_folder_are_refused_without_reading(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)  # nobody writes to it: reading would block forever
    for path, words in (("/dev/zero", "not a regular file (a character device)"), (fifo, "not a regular file (a named pipe)"),
                        (tmp_path, "is a folder")):
        [(line, field, message)] = refused(path)
        assert field == "<document>" and words in message, message


def test_proc_environ_is_refused_and_not_quoted(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HANDPIPE_TEST_SECRET", "s3cr3t-token-value")
    code, lines, out = validate("/proc/self/environ")
    assert code == 2 and len(lines) == 1
    assert "is a file of the kernel (/proc, /sys), not a config file" in lines[0]
    assert "s3cr3t" not in lines[0] + out


# --- aliases --------------------------------------------------------------------------------


BOMB = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + "".join(
    f"{b}: &{b} [{','.join(['*' + a] * 9)}]\n" for a, b in zip("abcdefgh", "bcdefghi")
)


def test_billion_laughs_is_refused_at_the_alias_that_crosses_the_limit(tmp_path: Path) -> None:
    path = write(tmp_path, BOMB)
    assert path.stat().st_size < 1024
    [(line, field, message)] = refused(path)
    # 9 ** 9 strings if expanded. Sizes: a 1 + 9, b 1 + 9 * 10, c 820, d 7381; the 6th *d in e crosses 50,000.
    assert load.MAX_NODES == 50_000
    assert message == "alias *d (7381 values) takes the file over 50000 values, the limit for a config"
    assert line == line_of(BOMB, "e: &e")


def test_aliases_within_the_limits_work(tmp_path: Path) -> None:
    text = HAND.replace("lengths: [30, 20, 10]\n  - name: f2", "lengths: &l [30, 20, 10]\n  - name: f2", 1)
    text = text.replace("type: index2\n    lengths: [30, 20, 10]", "type: index2\n    lengths: *l")
    assert "*l" in text
    code, lines, out = validate(write(tmp_path, text))
    assert code == 0 and out.startswith("ok:"), lines


def test_too_many_aliases_and_broken_aliases_are_refused(tmp_path: Path) -> None:
    many = HAND + "x: &x 1\nys: [" + ", ".join(["*x"] * (load.MAX_ALIASES + 1)) + "]\n"
    [(line, _, message)] = refused(write(tmp_path, many, "many.yaml"))
    assert f"more than {load.MAX_ALIASES} aliases" in message and line == line_of(many, "ys:")
    for text, words in ((HAND + "palm: *nowhere\n", "alias *nowhere has no complete anchor"),
                        (HAND + "palm: &s [*s]\n", "alias *s has no complete anchor"),
                        (HAND + "palm: &p 1\nframe: &p 2\n", "anchor &p is defined twice (first on line")):
        [(line, _, message)] = refused(write(tmp_path, text))
        assert words in message, message
        assert line == len(text.splitlines())


# --- tags -----------------------------------------------------------------------------------

REFUSED_TAGS = ("!!python/object/apply:os.system", "!!python/name:os.system", "!evil", "!!binary", "!!timestamp",
                "!!set", "!!omap", "!!map", "!!seq", "!<tag:example.com,2024:thing>")


@pytest.mark.parametrize("form", ["scalar", "sequence", "mapping"])
@pytest.mark.parametrize("tag", REFUSED_TAGS)
def test_tags_are_refused_at_their_line_in_every_form(tmp_path: Path, tag: str, form: str) -> None:
    value = {"scalar": "aGVsbG8=", "sequence": "['echo hi']", "mapping": "{margin: 1}"}[form]
    text = HAND + f"palm: {tag} {value}\n"
    [(line, field, message)] = refused(write(tmp_path, text))
    shown = "!<tag:example.com,2024:thing>" if tag.startswith("!<") else tag
    assert message.startswith(f"tag {shown.replace('!<', '').rstrip('>') if tag.startswith('!<') else shown} is not allowed")
    assert (line, field) == (line_of(text, "palm:"), "palm")


def test_binary_tag_does_not_name_the_hand(tmp_path: Path) -> None:
    text = HAND.replace("name: demo", "name: !!binary aGVsbG8=")
    code, lines, out = validate(write(tmp_path, text))
    assert code == 2 and "hello" not in out + "\n".join(lines)
    assert "tag !!binary is not allowed" in lines[0]


def test_standard_scalar_tags_are_read_as_their_type(tmp_path: Path) -> None:
    text = HAND.replace("name: demo", "name: !!str demo").replace("units: mm", "units: !<tag:yaml.org,2002:str> mm")
    text += "density: !!float 1100\npalm: {margin: !!int 2, thickness: !!null }\n"
    code, lines, out = validate(write(tmp_path, text))
    assert code == 0, lines
    from handpipe.config.hand import HandConfig

    cfg, _ = load.load_model(HandConfig, tmp_path / "hand.yaml")
    assert (cfg.name, cfg.units, cfg.density, cfg.palm.margin, cfg.palm.thickness) == ("demo", "mm", 1100.0, 2.0, None)
    [(line, field, message)] = refused(write(tmp_path, HAND + "density: !!int 3.5\n"))
    assert field == "density" and message == "cannot read '3.5' as a whole number"


def test_merge_keys_are_refused_at_their_line(tmp_path: Path) -> None:
    text = "base: &b {units: mm, angles: deg}\n<<: *b\n" + HAND.replace("units: mm\nangles: deg\n", "")
    found = refused(write(tmp_path, text))
    assert (2, "<document>", "merge keys (<<) are not supported; write the keys out") in found


# --- strict types ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "config, old, new, field, message",
    [
        # issue 11: 'max_force: true' was 1 N, "radius: '6.5'" was 6.5
        ("hands/gripper3.yaml", "max_force: 150", "max_force: true", "actuators.close.max_force",
         "expected a number, got true"),
        ("experiments/power_grasp.yaml", "radius: 25", "radius: '6.5'", "scene.objects[0].radius",
         "expected a number, got '6.5'"),
        ("hardware/sim_gripper.yaml", "direction: 1", "direction: true", "actuators[0].direction",
         "must be 1 or -1, got true"),
        ("experiments/figure8_postures.yaml", "outputs: {rate: 100}", "outputs: {rate: '100'}", "outputs.rate",
         "expected a number, got '100'"),
        ("experiments/figure8_postures.yaml", "seed: 0}", "seed: 0.0}", "physics.seed", "expected a whole number, got 0.0"),
        ("experiments/figure8_postures.yaml", "seed: 0}", "seed: false}", "physics.seed",
         "expected a whole number, got false"),
        ("experiments/figure8_postures.yaml", "  mode: joint\n", "  mode: joint\n  gains: {feedforward: 1}\n",
         "drive.gains.feedforward", "expected true or false, got 1"),
        ("experiments/figure8_postures.yaml", "  mode: joint\n", "  mode: joint\n  gains: {feedforward: 'yes'}\n",
         "drive.gains.feedforward", "expected true or false, got 'yes'"),
    ],
    ids=["max_force_true", "radius_string", "direction_true", "rate_string", "seed_float", "seed_false",
         "feedforward_1", "feedforward_yes"],
)
def test_a_value_of_another_type_is_refused_at_its_line(tree: Path, config: str, old: str, new: str, field: str,
                                                        message: str) -> None:
    path = tree / config
    text = path.read_text()
    assert old in text
    text = text.replace(old, new)
    path.write_text(text)
    [(line, got_field, got_message)] = refused(path)
    assert (got_field, got_message) == (field, message)
    assert line == line_of(text, new.strip().splitlines()[-1].strip())


def test_a_whole_number_of_5000_digits_is_refused(tmp_path: Path) -> None:
    [(line, field, message)] = refused(write(tmp_path, HAND + "density: 1" + "0" * 5000 + "\n"))
    assert (field, message) == ("density", "cannot read 5001 characters as a whole number")


# --- no quoting of what is not a config ------------------------------------------------------

PASSWD = "root:x:0:0:root:/root:/bin/bash\nsecretuser:x:1000:1000:Secret User:/home/secretuser:/bin/sh\n"


def test_a_text_file_given_as_a_hand_is_described_not_quoted(tree: Path) -> None:
    (tree / "hands" / "passwd").write_text(PASSWD)
    path = tree / "experiments" / "pinch.yaml"
    path.write_text(re.sub(r"(?m)^hand: .*$", "hand: ../hands/passwd", path.read_text()))
    code, lines, out = validate(path)
    assert code == 2 and len(lines) == 1, lines
    assert "secretuser" not in lines[0] + out and "/bin/" not in lines[0]
    assert f"found a string of {len(yaml.safe_load(PASSWD))} characters; is this a config file?" in lines[0]


@pytest.mark.parametrize(
    "content, words",
    [
        (b"name: demo\nsecret: top\x00secret\n", "control character #x00 on line 2 (binary data?)"),
        (b"\x89PNG\r\n\x1a\nsecretsecret", "byte 0x89 on line 1 is not UTF-8"),
        (b"- secret one\n- secret two\n", "found a list of 2 item(s)"),
        (b"secret words here", "found a string of 17 characters"),
        (b"12345", "found a single number"),
    ],
)
def test_non_config_content_is_described_not_quoted(tmp_path: Path, content: bytes, words: str) -> None:
    [(line, field, message)] = refused(write(tmp_path, content))
    assert words in message and "secret" not in message and "12345" not in message


def test_long_values_are_cut_in_messages(tmp_path: Path) -> None:
    text = HAND.replace("lengths: [30, 20, 10]\n  - name: f2", f"lengths: [30, 20, '{'w' * 300}']\n  - name: f2", 1)
    [(line, field, message)] = refused(write(tmp_path, text))
    assert field == "fingers[0].lengths[2]" and message.endswith("...' (a string of 300 characters)")
    assert "w" * (load.MAX_QUOTE + 1) not in message


def test_syntax_error_messages_do_not_quote_long_snippets(tmp_path: Path) -> None:
    alias = "x" * 500
    [(line, field, message)] = refused(write(tmp_path, HAND + f"palm: *{alias}\n"))
    assert "x" * (load.MAX_QUOTE + 1) not in message and line == len(HAND.splitlines()) + 1


# --- error output ---------------------------------------------------------------------------


def test_error_lines_are_capped_with_a_count_of_the_rest(tmp_path: Path) -> None:
    text = HAND + "".join(f"unknown_{k}: 1\n" for k in range(200))
    found = refused(write(tmp_path, text))
    assert len(found) == MAX_PRINTED_ISSUES + 1
    assert [f for _, f, _ in found[:3]] == ["unknown_0", "unknown_1", "unknown_2"]
    assert found[-1][2] == f"... and {200 - MAX_PRINTED_ISSUES} more problems (the first {MAX_PRINTED_ISSUES} are shown)"


def test_problems_beyond_those_kept_are_counted(tmp_path: Path) -> None:
    n = 3 * load.MAX_ISSUES
    text = HAND.replace("lengths: [30, 20, 10]\n  - name: f2", "lengths: [" + ", ".join(["x"] * n) + "]\n  - name: f2", 1)
    found = refused(write(tmp_path, text))
    # Every item is a problem, and so is the list's length (at most 12): n + 1, of which 50 are printed.
    assert found[-1][2] == f"... and {n + 1 - MAX_PRINTED_ISSUES} more problems (the first {MAX_PRINTED_ISSUES} are shown)"


def test_two_documents_are_refused(tmp_path: Path) -> None:
    text = HAND + "---\n" + HAND
    [(line, field, message)] = refused(write(tmp_path, text))
    assert line == len(HAND.splitlines()) + 1 and "more than one YAML document" in message


def test_line_breaks_and_terminal_escapes_are_printed_escaped(tree: Path) -> None:
    # YAML's double-quoted escapes: \L is U+2028 (a line break to str.splitlines), \e is ESC.
    path = tree / "experiments" / "pinch.yaml"
    path.write_text(re.sub(r"(?m)^hand: .*$", lambda _: 'hand: "../hands/a\\Lb\\e[31m.yaml"', path.read_text()))
    code, lines, out = validate(path)
    assert code == 2 and len(lines) == 1 and lines[0].startswith(f"error: {path}:"), lines
    assert "a\\u2028b\\x1b[31m.yaml" in lines[0] and "\x1b" not in lines[0]


def test_exponents_without_a_dot_are_numbers_and_quoted_numbers_are_not(tmp_path: Path) -> None:
    # YAML 1.1 (PyYAML) reads 1e-3 and 2.5e3 as text; YAML 1.2, and handpipe, as numbers.
    text = HAND + "density: 1.1e3\npalm: {margin: 1e-1, thickness: 5E0}\n"
    code, lines, out = validate(write(tmp_path, text))
    assert code == 0, lines
    from handpipe.config.hand import HandConfig

    cfg, _ = load.load_model(HandConfig, tmp_path / "hand.yaml")
    assert (cfg.density, cfg.palm.margin, cfg.palm.thickness) == (1100.0, 0.1, 5.0)
    [(line, field, message)] = refused(write(tmp_path, HAND + "density: '1.1e3'\n"))
    assert (field, message) == ("density", "expected a number, got '1.1e3'")
