"""One exception tree for handpipe.

A user mistake raises a :class:`ConfigError` that carries one :class:`Issue`
per problem; the CLI prints one line per issue and exits with code 2. Failures
of a stage on valid input (a backend refusing a model, a write that fails)
raise the other subclasses and exit with code 1.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

#: Exit code of the CLI when the input is wrong (bad config, bad arguments).
EXIT_USER_ERROR = 2
#: Exit code of the CLI when a stage fails on valid input.
EXIT_STAGE_ERROR = 1
#: Exit code of the CLI when a run completes but misses a success criterion it states.
EXIT_CRITERIA = 3
#: Most problems the CLI prints for one command; one more line counts the rest.
MAX_PRINTED_ISSUES = 50
#: Longest key shown in a field path [characters]; a longer one is cut.
_MAX_PATH_PART = 60


@dataclass(frozen=True)
class Issue:
    """One problem in one place of a config.

    Attributes:
        path: field path inside the document, e.g. ``("fingers", 1, "type")``.
        message: what is wrong, what was expected and the valid values.
        file: the config file, when the config came from one.
        line: 1-based line of the offending key or value, when known.
        column: 1-based column, when known.
    """

    path: tuple[str | int, ...]
    message: str
    file: Path | None = None
    line: int | None = None
    column: int | None = None

    @property
    def dotted_path(self) -> str:
        """The field path as ``fingers[1].type``."""
        out = ""
        for part in self.path:
            if isinstance(part, int):
                out += f"[{part}]"
            else:
                part = part if len(part) <= _MAX_PATH_PART else part[: _MAX_PATH_PART - 3] + "..."
                out += f".{part}" if out else part
        return out or "<document>"

    def __str__(self) -> str:
        where = str(self.file) if self.file is not None else "<config>"
        if self.line is not None:
            where += f":{self.line}"
            if self.column is not None:
                where += f":{self.column}"
        return _one_line(f"{where}: {self.dotted_path}: {self.message}")


#: What would break an issue's line or reach the terminal as a command: line and paragraph
#: separators, and every control character but the tab (a YAML "\e[31m" is an escape sequence).
_NOT_PRINTED = re.compile("[\x00-\x08\x0a-\x1f\x7f-\x9f\u2028\u2029]")


def _one_line(text: str) -> str:
    """``text`` with every character of :data:`_NOT_PRINTED` written as its escape (``\\n``, ``\\u2028``)."""
    return _NOT_PRINTED.sub(lambda m: repr(m.group())[1:-1], text)


def issue_lines(issues: Sequence[Issue], more: int = 0, limit: int = MAX_PRINTED_ISSUES) -> list[str]:
    """The lines to print for ``issues``: the first ``limit``, then one line that counts the rest.

    Args:
        issues: the problems, in the order to print them.
        more: problems found beyond ``issues`` (counted, not kept).
        limit: how many to print.

    The count line has the same ``<file>: <path>: <message>`` form, naming the
    file of the last problem shown.
    """
    lines = [str(i) for i in issues[:limit]]
    rest = len(issues[limit:]) + more
    if rest:
        last = issues[min(limit, len(issues)) - 1] if issues else None
        where = str(last.file) if last is not None and last.file is not None else "<config>"
        shown = f"the first {min(limit, len(issues))} are shown"
        lines.append(f"{where}: <document>: ... and {rest} more problem{'s' if rest > 1 else ''} ({shown})")
    return lines


class Terminated(BaseException):
    """SIGTERM (a cancelled CI job, a batch scheduler's kill), raised by the CLI's handler so that every
    clean-up on the way out runs: a HIL run's controlled stop, the manifest's "interrupted", ffmpeg and
    temporaries removed. A BaseException, like KeyboardInterrupt, so that no ``except Exception`` takes it;
    not a KeyboardInterrupt, which the CLI framework turns into a silent exit 130."""


class HandpipeError(Exception):
    """Base class of every error handpipe raises on purpose."""


class ConfigError(HandpipeError):
    """A config (YAML file or Python arguments) is invalid.

    Attributes:
        issues: the problems, one per place.
        more: how many further problems were found but not kept (a hostile
            file can hold tens of thousands; see :func:`issue_lines`).
    """

    def __init__(self, issues: list[Issue] | tuple[Issue, ...], more: int = 0):
        self.issues = tuple(issues)
        self.more = more
        super().__init__()

    def __str__(self) -> str:  # on demand: the lines of 50,000 issues are not built to be dropped
        return "\n".join(issue_lines(self.issues, self.more, limit=len(self.issues)))


class BuildError(HandpipeError):
    """Compiling a valid hand into its artifacts failed."""


class SimulationError(HandpipeError):
    """A simulation stage failed."""


class RenderError(HandpipeError):
    """A render stage failed."""


class HardwareError(HandpipeError):
    """Talking to hardware failed or a safety check stopped the run."""
