"""One exception tree for handpipe.

A user mistake raises a :class:`ConfigError` that carries one :class:`Issue`
per problem; the CLI prints one line per issue and exits with code 2. Failures
of a stage on valid input (a backend refusing a model, a write that fails)
raise the other subclasses and exit with code 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

#: Exit code of the CLI when the input is wrong (bad config, bad arguments).
EXIT_USER_ERROR = 2
#: Exit code of the CLI when a stage fails on valid input.
EXIT_STAGE_ERROR = 1
#: Exit code of the CLI when a run completes but misses a success criterion it states.
EXIT_CRITERIA = 3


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
                out += f".{part}" if out else str(part)
        return out or "<document>"

    def __str__(self) -> str:
        where = str(self.file) if self.file is not None else "<config>"
        if self.line is not None:
            where += f":{self.line}"
            if self.column is not None:
                where += f":{self.column}"
        return f"{where}: {self.dotted_path}: {self.message}"


class HandpipeError(Exception):
    """Base class of every error handpipe raises on purpose."""


class ConfigError(HandpipeError):
    """A config (YAML file or Python arguments) is invalid."""

    def __init__(self, issues: list[Issue] | tuple[Issue, ...]):
        self.issues = tuple(issues)
        super().__init__("\n".join(str(i) for i in self.issues))


class BuildError(HandpipeError):
    """Compiling a valid hand into its artifacts failed."""


class SimulationError(HandpipeError):
    """A simulation stage failed."""


class RenderError(HandpipeError):
    """A render stage failed."""


class HardwareError(HandpipeError):
    """Talking to hardware failed or a safety check stopped the run."""
