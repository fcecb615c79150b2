"""Content hashes for cache keys and manifests: files, folders, configs and the code itself."""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path
from typing import Any

_CHUNK = 1 << 20


def sha256_file(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def tree_hashes(root: Path) -> dict[str, str]:
    """SHA-256 of every file under ``root``, by POSIX path relative to it.

    Names starting with a dot are skipped: they are temporaries of an atomic
    write (``.x.tmp``) or a lock, never an artifact.
    """
    root = Path(root)
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if any(part.startswith(".") for part in rel.parts) or not p.is_file():
            continue
        out[rel.as_posix()] = sha256_file(p)
    return out


def digest(obj: Any) -> str:
    """SHA-256 of a JSON-able object in canonical form (sorted keys, no spaces)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


@lru_cache(maxsize=1)
def code_version() -> dict[str, str]:
    """handpipe's version and a hash of its installed source and data files.

    Part of every cache key: editing handpipe's code (not only bumping its
    version) invalidates results made by the old code.
    """
    import handpipe

    pkg = Path(handpipe.__file__).parent
    h = hashlib.sha256()
    for p in sorted(pkg.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".pyo"):
            h.update(p.relative_to(pkg).as_posix().encode())
            h.update(p.read_bytes())
    return {"handpipe": handpipe.__version__, "code_sha256": h.hexdigest()}


@lru_cache(maxsize=1)
def library_versions() -> dict[str, str]:
    """Versions of Python and of the libraries whose results a run depends on."""
    import platform
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in ("numpy", "scipy", "pin", "pybullet", "mujoco", "trimesh", "pyarrow", "rerun-sdk", "python-can", "canopen", "cantools"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out
