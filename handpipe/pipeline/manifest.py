"""``manifest.json``: what a run folder holds, how it was made, and which stages are done.

A stage's folder counts only while the manifest has an entry for it whose
recorded output hashes match the files on disk. The manifest is rewritten
atomically after every change, so at any moment (SIGKILL included) it
describes a state the folder really was in: an entry is dropped before its
stage is redone and added only after the stage's folder is complete.
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path
from typing import Any, Optional

from handpipe import atomic

MANIFEST = "manifest.json"
FORMAT = 1
#: Invocations kept in the manifest's history.
HISTORY = 50


def now_iso() -> str:
    """The current UTC time, ISO 8601 to the millisecond."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def load(run_dir: Path) -> dict[str, Any]:
    """The run folder's manifest, or a fresh one when there is none (or it is unreadable)."""
    path = Path(run_dir) / MANIFEST
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return {"format": FORMAT, "stages": {}, "history": []}
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("stages"), dict):
        return {"format": FORMAT, "stages": {}, "history": []}
    doc.setdefault("history", [])
    return doc


def save(run_dir: Path, doc: dict[str, Any]) -> None:
    """Write the manifest atomically."""
    doc["history"] = doc.get("history", [])[-HISTORY:]
    atomic.write_text(Path(run_dir) / MANIFEST, json.dumps(doc, indent=2, sort_keys=False, default=str) + "\n")


def stage_entry(doc: dict[str, Any], stage: str) -> Optional[dict[str, Any]]:
    """The manifest entry of ``stage``, if it is there."""
    entry = doc["stages"].get(stage)
    return entry if isinstance(entry, dict) else None
