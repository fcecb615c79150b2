"""``manifest.json``: what a run folder holds, how it was made, and which stages are done.

A stage's folder counts only while the manifest has an entry for it whose
recorded output hashes match the files on disk. The manifest is rewritten
atomically after every change, so at any moment (SIGKILL included) it
describes a state the folder really was in: an entry is dropped before its
stage is redone and added only after the stage's folder is complete.

``outcome`` and ``error`` are those of the last invocation that finished
("passed", "criteria_failed", "failed", "interrupted"); never "running". An
invocation in progress is ``in_progress`` (when it started, its pid, the
stages asked for and its events so far); it moves to ``history`` with its
outcome in the same write that sets ``outcome``. So a manifest that still has
``in_progress`` when no process holds the run folder's lock tells of an
invocation that did not finish (killed, or its last write failed on a full
disk), and the next invocation records it in ``history`` as "unfinished".
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from pathlib import Path
from typing import Any, Optional

from handpipe import atomic

MANIFEST = "manifest.json"
FORMAT = 1
#: Invocations kept in the manifest's history.
HISTORY = 50
#: History outcome of an invocation that never finished (found in ``in_progress`` by the next one).
UNFINISHED = "unfinished"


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


def close_unfinished(doc: dict[str, Any]) -> None:
    """Move an ``in_progress`` left by an invocation that did not finish into the history, as "unfinished"."""
    left = doc.pop("in_progress", None)
    if isinstance(left, dict):
        doc["history"].append({**left, "outcome": UNFINISHED})


def start(doc: dict[str, Any], stages: list[str]) -> dict[str, Any]:
    """Mark an invocation in progress; the returned dict (its events go in ``["events"]``) is in the manifest."""
    invocation: dict[str, Any] = {"started": now_iso(), "pid": os.getpid(), "stages": list(stages), "events": []}
    doc["in_progress"] = invocation
    return invocation


def finish(doc: dict[str, Any], outcome: str, seconds: float, error: Optional[str] = None) -> None:
    """End the invocation in progress: its outcome becomes the manifest's and it joins the history."""
    invocation = doc.pop("in_progress")
    invocation.update(outcome=outcome, seconds=seconds)
    if error is not None:
        invocation["error"] = error
    doc["history"].append(invocation)
    doc["outcome"], doc["error"] = outcome, error
