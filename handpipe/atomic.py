"""Atomic writes: an artifact is either absent, the old one, or complete.

Files are written to a temporary name in the same folder, flushed, then
renamed over the target. A folder of artifacts is assembled under a
temporary name and swapped into place as a whole. Renaming over a target
replaces it, a symlink included: a write never follows a link out of the
folder.

Temporaries are named ``.<name>.<pid>-<random>.tmp`` (``.old`` for a folder
on its way out): dot-named so that they do not look like outputs, with the
owner's pid so that :func:`remove_leftovers` can tell a killed process's
leftovers from the work of one still running.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

#: A temporary of this module: ``.<name>.<pid>-<random>.tmp|.old``; the pid is absent in names of older versions.
LEFTOVER = re.compile(r"^\..+\.(?:(?P<pid>\d+)-)?[^.]*\.(?:tmp|old)$")


def temp_prefix(name: str) -> str:
    """The prefix of a temporary for ``name`` owned by this process (suffix ``.tmp`` or ``.old``)."""
    return f".{name}.{os.getpid()}-"


def temp_dir(near: Path, name: str) -> Path:
    """A fresh dot-named temporary folder for ``name`` inside the folder ``near`` (the caller removes it)."""
    Path(near).mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=temp_prefix(name), suffix=".tmp", dir=near))


def remove_leftovers(folder: Path, *, untagged: bool) -> list[Path]:
    """Delete the temporaries in ``folder`` whose owner process is gone; the paths removed.

    ``untagged``: also remove temporaries without an owner pid (names from older
    versions); only where the folder is known to be handpipe's, e.g. under a run
    folder's lock. A symlink is removed as a link, never followed.
    """
    from handpipe.lifetime import pid_alive

    removed: list[Path] = []
    try:
        entries = list(Path(folder).iterdir())
    except FileNotFoundError:
        return removed
    for p in entries:
        m = LEFTOVER.match(p.name)
        if m is None or (m["pid"] is None and not untagged) or (m["pid"] is not None and pid_alive(int(m["pid"]))):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file + fsync + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.name), suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; an artifact should look like any file
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def write_text(path: Path, text: str) -> None:
    """Write UTF-8 text to ``path`` atomically."""
    write_bytes(path, text.encode("utf-8"))


@contextmanager
def staged_dir(final: Path, marker: str) -> Iterator[Path]:
    """Yield a fresh temporary folder that replaces ``final`` when the block succeeds.

    ``final`` may be absent, empty, or an earlier output that holds ``marker``
    (e.g. ``build.json``); anything else is refused rather than overwritten.
    On failure the temporary folder is removed and ``final`` is untouched.
    """
    final = Path(final)
    check_replaceable(final, marker)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(final.name), suffix=".tmp", dir=final.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; the output should look like any folder
    try:
        yield tmp
        old = None
        if final.exists():
            old = Path(tempfile.mkdtemp(prefix=temp_prefix(final.name), suffix=".old", dir=final.parent))
            os.replace(final, old / "x")
        os.replace(tmp, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def check_replaceable(final: Path, marker: str) -> None:
    """FileExistsError unless ``final`` is absent, an empty folder, or an earlier output that holds ``marker``."""
    final = Path(final)
    if final.exists() and (not final.is_dir() or (any(final.iterdir()) and not (final / marker).exists())):
        raise FileExistsError(f"{final} exists and is not an earlier handpipe output (no {marker}); refusing to overwrite it")


def link_tree(src: Path, dst: Path) -> None:
    """Copy the folder ``src`` to ``dst`` as hard links (plain copies across file systems).

    Safe because handpipe never writes into a finished artifact: files are only
    ever replaced by rename, which leaves the other link untouched.
    """

    def link(a: str, b: str) -> None:
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src, dst, copy_function=link)
