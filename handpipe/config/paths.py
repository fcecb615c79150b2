"""File references in configs: where they may point and what they must be.

A reference is a config value naming a file: an experiment's ``hand``, a
style's ``stl``/``base``/``proximal``/``middle``/``distal``, an object's
``stl``, ``drive.file``, ``hil.hardware``, a sweep's ``experiment``, a
hardware config's ``hand`` and ``dbc_file``. The rule, in one place:

* A relative path is resolved from the folder of the file that writes it; an
  absolute one as it is. Symlinks are resolved before anything is checked.
* The result must lie inside the **config root**. The file named on the command
  line fixes it: the parent of that file's folder (``configs/experiments/x.yaml``
  -> ``configs/``), so a file may reference its siblings' folders but not
  ``../../../etc/passwd``; handpipe's own package data (the shipped DBC, style
  meshes) is always allowed. Every file loaded on behalf of that command (the
  experiment's hand, the hand's styles) is checked against the same root. The
  user widens it with ``HANDPIPE_CONFIG_ROOT=DIR`` (several folders separated
  by ``os.pathsep``) or ``handpipe --config-root DIR``, which sets that variable
  so that sweep workers inherit it.
* Whatever the root, only regular files are read: nothing under /proc, /sys or
  /dev, no folder, FIFO, socket or device.

Messages name the value and where it resolves to, never what the file holds.
"""

from __future__ import annotations

import functools
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from handpipe.config.load import Loc, Marks
from handpipe.errors import ConfigError

#: Environment variable with extra config roots (os.pathsep-separated).
ROOT_ENV = "HANDPIPE_CONFIG_ROOT"
#: handpipe's own data (shipped styles' meshes, the DBC and EDS files): always a valid place to reference.
PACKAGE_DATA = Path(__file__).resolve().parent.parent / "data"
#: Trees of kernel and device files: never read as a config or a mesh.
SPECIAL_TREES = (Path("/proc"), Path("/sys"), Path("/dev"))


@dataclass(frozen=True)
class ConfigRoot:
    """The folders (absolute, symlinks resolved) that config references must stay inside."""

    folders: tuple[Path, ...]

    def contains(self, path: Path) -> bool:
        """Whether the resolved ``path`` is one of the folders or below one."""
        return any(path == f or f in path.parents for f in self.folders)

    def __str__(self) -> str:
        # The package data is allowed everywhere; naming it in every message would only distract.
        return " or ".join(str(f) for f in self.folders if f != PACKAGE_DATA) or str(PACKAGE_DATA)

    @staticmethod
    def anywhere() -> "ConfigRoot":
        """No confinement (special files are still refused): for handpipe's own records,
        a run folder's experiment.yaml and a build's resolved.yaml, whose references
        were checked when the run or build was made."""
        return ConfigRoot((Path("/"),))


def config_root(top_file: Path | str) -> ConfigRoot:
    """The config root of a command that names ``top_file``: the parent of its folder,
    handpipe's package data, and the folders in :data:`ROOT_ENV`."""
    folder = Path(top_file).absolute().parent.resolve()
    folders = [folder.parent, PACKAGE_DATA]
    for extra in os.environ.get(ROOT_ENV, "").split(os.pathsep):
        if extra.strip():
            folders.append(Path(extra.strip()).expanduser().absolute().resolve())
    return ConfigRoot(tuple(dict.fromkeys(folders)))


def root_for(source: Optional[Path], base_dir: Optional[Path]) -> ConfigRoot:
    """The root of a config loaded on its own: from its file, or, made in Python, as if it were a file in ``base_dir``."""
    return config_root(source if source is not None else Path(base_dir or Path.cwd()) / "config.yaml")


def locate(base_dir: Path, value: str) -> Path:
    """Where a reference points: ``value`` relative to ``base_dir`` (or absolute), symlinks resolved."""
    return (Path(base_dir) / value).resolve()


def resolve_reference(base_dir: Path, value: str, marks: Marks, loc: Loc, *, kind: str, root: ConfigRoot) -> Path:
    """The file a config reference names, checked against the rule of this module.

    Args:
        base_dir: the folder of the file that writes the reference.
        value: the reference as written.
        marks, loc: where it is written, for the error's line.
        kind: what the file must be, for messages ("hand config", "STL file").
        root: the config root of the command (:func:`config_root` of the file it names).

    Raises:
        ConfigError: one issue at ``loc``: outside the root, a special file, missing, or not a regular file.
    """
    problem, path = reference_problem(base_dir, value, kind=kind, root=root)
    if problem:
        raise ConfigError([marks.issue(loc, problem)])
    return path


def reference_problem(base_dir: Path, value: str, *, kind: str, root: ConfigRoot) -> tuple[str, Path]:
    """The problem of a reference ("" if none) and where it points; see :func:`resolve_reference`."""
    try:
        path = locate(base_dir, value)
    except (OSError, RuntimeError):  # a symlink loop, a name too long
        return f"{value} cannot be resolved to a file (a symlink loop or an invalid name)", Path(value)
    special = next((t for t in SPECIAL_TREES if path == t or t in path.parents), None)
    if special is not None:
        return f"{value} resolves to {path}, a special file under {special}; a {kind} must be a regular file", path
    if not root.contains(path):
        return (
            f"{value} resolves to {path}, outside the config root {root}; keep referenced files inside it, "
            f"or allow it with --config-root / {ROOT_ENV}"
        ), path
    try:
        st = path.stat()
    except FileNotFoundError:
        return f"{kind} not found: {path}", path
    except OSError as e:
        return f"{value} resolves to {path}, which cannot be read ({e.strerror})", path
    if not stat.S_ISREG(st.st_mode):
        return f"{value} resolves to {path}, which is {_file_kind(st.st_mode)}, not a regular file ({kind} expected)", path
    return "", path


def _file_kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def mesh_problem(path: Path) -> str:
    """Why an STL file cannot be meshed or simulated ("" if it can): it does not parse,
    has no triangles, or has non-finite vertices.

    Checked at validate because PyBullet, handed a file it cannot parse, may
    crash the process instead of raising. The message never quotes the file.
    """
    st = Path(path).stat()
    return _mesh_problem(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=256)
def _mesh_problem(path: str, mtime_ns: int, size: int) -> str:  # keyed by version: a sweep parses each STL once
    import numpy as np
    import trimesh

    try:
        mesh = trimesh.load(path, file_type="stl", force="mesh")
    except Exception as e:  # noqa: BLE001 - trimesh raises parser-specific errors
        return f"it does not parse as an STL ({type(e).__name__})"
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:  # e.g. a point cloud
        return "it has no triangles"
    if not np.all(np.isfinite(mesh.vertices)):
        return "it has non-finite vertices"
    return ""
