"""Reading a finished run: its folder, metrics.json, the experiment as run and its trajectory.

Two layouts are accepted: a ``handpipe simulate`` folder (``metrics.json`` at
its top) and a ``handpipe run`` folder (the same files under ``sim/``).
Every user mistake (no such folder, not a run, a corrupt file) raises
:class:`~handpipe.errors.ConfigError` naming the file and what was expected.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from handpipe.errors import ConfigError, Issue

METRICS = "metrics.json"
EXPERIMENT = "experiment.yaml"
TRAJECTORY = "trajectory.parquet"
#: Where a ``handpipe run`` folder keeps its simulate output.
RUN_SIM_DIR = "sim"


def _error(path: Path, message: str, *, line: int | None = None, column: int | None = None) -> ConfigError:
    return ConfigError([Issue((), message, file=path, line=line, column=column)])


def find_sim_dir(path: Path) -> Path:
    """The folder that holds metrics.json: ``path`` itself, or ``path/sim`` for a run folder.

    A path to a ``metrics.json`` file is taken as its folder.
    """
    path = Path(path)
    if path.is_file() and path.name == METRICS:
        return path.parent
    if not path.exists():
        raise _error(path, "no such folder (expected a handpipe run or simulate output folder)")
    if not path.is_dir():
        raise _error(path, "is not a folder (expected a handpipe run or simulate output folder)")
    for candidate in (path, path / RUN_SIM_DIR):
        if (candidate / METRICS).is_file():
            return candidate
    raise _error(
        path,
        f"is not a finished run: expected {METRICS} (a 'handpipe simulate' folder) or "
        f"{RUN_SIM_DIR}/{METRICS} (a 'handpipe run' folder); a run that stopped early has neither",
    )


def read_json(path: Path, what: str) -> Any:
    """Parse a JSON file; a missing or corrupt one is a :class:`ConfigError` naming ``what`` it should be."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise _error(path, f"no such file (expected {what})") from None
    except (OSError, UnicodeDecodeError) as e:
        raise _error(path, f"cannot be read ({e}); expected {what}") from None
    try:
        return json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as e:
        raise _error(path, f"is not valid JSON ({e.msg}); expected {what}", line=e.lineno, column=e.colno) from None
    except _DuplicateKey as e:
        raise _error(path, f"duplicate key {e.key!r}; expected {what}") from None


class _DuplicateKey(ValueError):
    def __init__(self, key: str):
        super().__init__(key)
        self.key = key


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    # json.loads keeps the last of two equal keys silently; in a hand-edited baseline
    # that hides the edit that was meant.
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def read_metrics(sim_dir: Path) -> dict[str, Any]:
    """metrics.json of a run folder (SI values)."""
    path = sim_dir / METRICS
    data = read_json(path, "the metrics of a handpipe run")
    if not isinstance(data, dict) or not isinstance(data.get("experiment"), str):
        raise _error(path, "is not a handpipe metrics file (expected a JSON object with an 'experiment' name)")
    return data


def experiment_path(sim_dir: Path) -> Path:
    """The experiment as run (``experiment.yaml`` beside metrics.json); it must exist."""
    path = sim_dir / EXPERIMENT
    if not path.is_file():
        raise _error(path, f"no such file (every handpipe run writes the experiment as run beside {METRICS})")
    return path
