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

import xml.parsers.expat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from handpipe.config.tendon import Actuator, Coupling, JointProps, Tendon
from handpipe.errors import Issue
from handpipe.model.tree import KinematicTree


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
