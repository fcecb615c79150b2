"""Every problem of a hand file at once: the checks that need a resolved hand also run when the
file's schema check found errors elsewhere.

Validation has two passes: the schema (pydantic: types, ranges, unknown keys) and the
resolution (names that must exist: joints of couplings and pulleys, actuators of tendons,
links of via points, postures). When the first fails, the second used to be skipped, so a
mistyped actuator hid a self-coupling and a pulley on a missing joint until it was fixed.
Here the entries the schema refused are set aside (an actuator, joint or joint default
replaced by its defaults, so that names referring to it still resolve; a tendon, coupling or
posture left out) and the rest is resolved; its issues are added to the schema's, at their
own lines. Structural errors (fingers, units, the palm, the model, the name) stop there: a
resolution of a hand whose fingers are unknown would only report consequences.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from handpipe.config.load import Marks
from handpipe.errors import ConfigError, Issue

#: Sections whose erroneous entries are replaced by an empty mapping (their defaults).
_DEFAULTED = ("actuators", "joints")
#: Sections whose erroneous entries are left out.
_DROPPED = ("tendons", "couplings", "postures")
#: A message the second pass would give only because an entry was left out.
_CONSEQUENCE = "drives no tendon"


class _ShiftedMarks(Marks):
    """Marks of the original file for a document with list items removed: a location in the
    reduced document is moved back to the item's index in the file."""

    def __init__(self, marks: Marks, removed: dict[str, list[int]]):
        super().__init__(marks.file)
        self.values, self.keys, self.collections = marks.values, marks.keys, marks.collections
        self.removed = removed

    def issue(self, loc: tuple[Any, ...], message: str, *, at_key: bool = False) -> Issue:
        if len(loc) >= 2 and isinstance(loc[1], int) and loc[0] in self.removed:
            i = loc[1]
            for r in sorted(self.removed[str(loc[0])]):
                if r <= i:
                    i += 1
            loc = (loc[0], i, *loc[2:])
        return super().issue(loc, message, at_key=at_key)


def second_pass_issues(data: Any, marks: Marks, first: ConfigError, path: Path, root: Any) -> list[Issue]:
    """The resolution's issues for ``data`` with the entries ``first`` refused set aside
    (nothing when a refused entry is structural, or what is left does not validate)."""
    from handpipe.config.hand import HandConfig
    from handpipe.config.load import validate
    from handpipe.model.resolve import resolve_hand

    if not isinstance(data, dict):
        return []
    doc = copy.deepcopy(data)
    removed: dict[str, list[int]] = {}
    for issue in first.issues:
        loc = issue.path
        if len(loc) < 2 or loc[0] not in _DEFAULTED + _DROPPED + ("joint_defaults",):
            if loc and loc[0] == "joint_defaults":
                doc["joint_defaults"] = {}
                continue
            return []
        section, key = str(loc[0]), loc[1]
        holder = doc.get(section)
        if section in _DEFAULTED and isinstance(holder, dict) and key in holder:
            holder[key] = {}
        elif section == "postures" and isinstance(holder, dict) and key in holder:
            del holder[key]
        elif section in ("tendons", "couplings") and isinstance(holder, list) and isinstance(key, int):
            removed.setdefault(section, []).append(key)
        else:
            return []
    for section, idx in removed.items():
        doc[section] = [item for i, item in enumerate(doc[section]) if i not in set(idx)]
    shifted = _ShiftedMarks(marks, removed)
    try:
        cfg = validate(HandConfig, doc, shifted)
    except ConfigError:
        return []
    try:
        resolve_hand(cfg, marks=shifted, base_dir=path.parent, source=path, root=root)
    except ConfigError as second:
        seen = {(i.path, i.message) for i in first.issues}
        dropped_tendons = bool(removed.get("tendons"))
        return [
            i for i in second.issues
            if (i.path, i.message) not in seen and not (dropped_tendons and _CONSEQUENCE in i.message)
        ]
    return []
