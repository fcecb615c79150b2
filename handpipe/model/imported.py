"""What an import of a published hand model (URDF, MJCF) yields, before the hand config adds to it.

Both importers (:mod:`handpipe.model.import_urdf`, :mod:`handpipe.model.import_mjcf`)
return an :class:`ImportedModel`: the file's kinematic tree (rooted at its own root;
the hand config's ``palm`` re-roots it later) and, in SI units (m, rad, N, N/m),
what handpipe models beyond the tree, as the hand config's own sections would say
it (tendons, actuators, couplings, joint springs). Everything the file has that
handpipe does not represent is an :class:`ImportNote` at its XML line (warnings),
or a :class:`~handpipe.errors.ConfigError` with one issue per element (refusals):
never dropped silently.
"""

from __future__ import annotations

import re
import xml.parsers.expat
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional

from handpipe.config.tendon import Actuator, Coupling, JointProps, Tendon
from handpipe.errors import ConfigError, Issue
from handpipe.model.tree import KinematicTree


def handpipe_name(name: str) -> str:
    """A name from a model file as a handpipe name: lower case, digits and '_' (any other
    character becomes '_'), starting with a letter (``robot0:FFJ3`` -> ``robot0_ffj3``,
    ``joint_0.0`` -> ``joint_0_0``)."""
    out = re.sub(r"[^a-z0-9_]", "_", name.lower())
    return out if re.match(r"^[a-z]", out) else f"m_{out}"


@dataclass(frozen=True)
class XmlPlace:
    """Where an element is: file and 1-based line."""

    file: Path
    line: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}"


@dataclass(frozen=True)
class ImportNote:
    """Something of the file that handpipe changes or leaves out, and why (a warning)."""

    where: Optional[XmlPlace]
    message: str

    def __str__(self) -> str:
        return f"{self.where or '<model>'}: {self.message}"


@dataclass(frozen=True)
class ImportedModel:
    """A hand model as read from a URDF or MJCF file (SI units).

    Attributes:
        tree: every link, joint, shape, inertia and site of the file, from its root.
        format: "urdf" or "mjcf".
        source: the file named in the hand config.
        files: every file read (the source, its includes, its meshes): what the import depends on.
        places: where each named element is, keyed ``(kind, name)``: kinds body/link, joint,
            geom, site, tendon, actuator, equality (name: the element's name or its index).
        couplings: joint couplings (URDF ``<mimic>``, MJCF joint equalities, fixed tendons
            held at constant length), follower first.
        joints: passive joint properties (springs, springref as ``rest``, damping).
        tendons: tendons handpipe models (spatial tendons, fixed tendons used as tendons).
        actuators: tendon actuators, by name (each named in one tendon's ``actuator``).
        excludes: pairs of links that must not collide with each other (MJCF ``<exclude>``).
        notes: warnings: what was changed, approximated or left out.
    """

    tree: KinematicTree
    format: str
    source: Path
    files: tuple[Path, ...] = ()
    places: dict[tuple[str, str], XmlPlace] = field(default_factory=dict)
    couplings: tuple[Coupling, ...] = ()
    joints: dict[str, JointProps] = field(default_factory=dict)
    tendons: tuple[Tendon, ...] = ()
    actuators: dict[str, Actuator] = field(default_factory=dict)
    excludes: tuple[tuple[str, str], ...] = ()
    notes: tuple[ImportNote, ...] = ()

    def place(self, kind: str, name: str) -> Optional[XmlPlace]:
        """Where the element ``kind`` called ``name`` is, if known."""
        return self.places.get((kind, name))


def xml_issue(where: Optional[XmlPlace], message: str, source: Path) -> Issue:
    """A :class:`~handpipe.errors.Issue` at an XML element (or at the file when unknown)."""
    if where is None:
        return Issue(("model",), message, file=source)
    return Issue(("model",), message, file=where.file, line=where.line)


def element_lines(path: Path) -> list[tuple[str, dict[str, str], int]]:
    """(tag, attributes, line) of every element of an XML file, in document order (expat,
    so that every refusal and warning can name its line)."""
    out: list[tuple[str, dict[str, str], int]] = []
    parser = xml.parsers.expat.ParserCreate()

    def start(tag: str, attrs: dict[str, str]) -> None:
        out.append((tag, attrs, parser.CurrentLineNumber))

    parser.StartElementHandler = start
    parser.Parse(Path(path).read_bytes(), True)
    return out


def with_handpipe_names(model: ImportedModel) -> ImportedModel:
    """``model`` with every link, joint and site named by :func:`handpipe_name` (couplings and
    places follow); two names that become one are refused at the second's line."""
    kinds = {"link": [l.name for l in model.tree.links], "joint": [j.name for j in model.tree.joints], "site": [s.name for s in model.tree.sites]}
    issues, renamed = [], 0
    maps: dict[str, dict[str, str]] = {}
    for kind, names in kinds.items():
        seen: dict[str, str] = {}
        maps[kind] = {}
        for n in names:
            new = handpipe_name(n)
            if new in seen and seen[new] != n:
                issues.append(xml_issue(model.place(kind, n), f"{kind}s {seen[new]!r} and {n!r} both become {new!r} as handpipe names; rename one", model.source))
            seen.setdefault(new, n)
            maps[kind][n] = new
            renamed += new != n
    if issues:
        raise ConfigError(issues)
    if not renamed:
        return model
    L, J = maps["link"], maps["joint"]
    tree = model.tree
    joints = tuple(
        replace(j, name=J[j.name], parent=L[j.parent], child=L[j.child],
                mimic=(J[j.mimic[0]], j.mimic[1], j.mimic[2]) if j.mimic is not None else None)
        for j in tree.joints
    )
    tree = replace(
        tree, root=L[tree.root], links=tuple(replace(l, name=L[l.name]) for l in tree.links), joints=joints,
        sites=tuple(replace(s, name=maps["site"][s.name], link=L[s.link]) for s in tree.sites),
    )
    couplings = tuple(c.model_construct(**{**c.__dict__, "joint": J.get(c.joint, c.joint), "follows": J.get(c.follows, c.follows)}) for c in model.couplings)
    places = {(k, maps.get(k, {}).get(n, handpipe_name(n))): p for (k, n), p in model.places.items()}
    examples = [f"{a} -> {b}" for m in maps.values() for a, b in m.items() if a != b][:3]
    note = ImportNote(None, f"{renamed} names made handpipe names (lower case, '_' for other characters), e.g. {', '.join(examples)}")
    return replace(model, tree=tree, couplings=couplings, places=places, notes=(note, *model.notes))
