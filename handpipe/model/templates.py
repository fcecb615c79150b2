"""Registries of finger types (the paper's FingerTemplate) and phalanx styles
(its PhalanxTemplate styles).

Both are data: the built-in finger types are Table I of the paper, stored in
``handpipe/data/finger_types.yaml``; STL styles are YAML entries found in
``handpipe/data/styles/`` or in a hand config's ``styles`` section. The
procedural styles (box, capsule, cylinder) are made by :mod:`handpipe.model.geometry`.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal, Optional

import numpy as np

from handpipe.config.paths import locate
from handpipe.config.hand import LENGTH_EXPR_PATTERN, DHRow, FingerType, Model, PhalanxStyle
from handpipe.config.hand import AngleUnit, LengthUnit, Name

DATA_DIR = Path(__file__).resolve().parent.parent / "data"

LENGTH_SCALE: dict[str, float] = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
ANGLE_SCALE: dict[str, float] = {"deg": math.pi / 180.0, "rad": 1.0}

#: Joint limits [rad] for a DH row that gives none, by the joint's motion.
DEFAULT_LIMITS: dict[str, tuple[float, float]] = {
    "flexion": (math.radians(-10), math.radians(90)),
    "abduction": (math.radians(-20), math.radians(20)),
    "rotation": (math.radians(-90), math.radians(90)),
}

#: Procedural phalanx styles, made with trimesh primitives.
BUILTIN_STYLES: tuple[str, ...] = ("box", "capsule", "cylinder")

#: Most phalanges a finger may have.
MAX_PHALANGES = 12


@dataclass(frozen=True)
class LengthTerm:
    """A DH length: ``constant`` [m] plus ``scale`` times a phalanx length.

    ``index`` is the 1-based phalanx, 0 for "this repeated row's phalanx",
    None when the term is a constant.
    """

    constant: float = 0.0
    scale: float = 0.0
    index: Optional[int] = None

    @staticmethod
    def parse(value: float | str, length_scale: float) -> "LengthTerm":
        """Parse a DH row's ``a``/``d`` entry; numbers are in the file's unit."""
        if not isinstance(value, str):
            return LengthTerm(constant=float(value) * length_scale)
        m = re.match(LENGTH_EXPR_PATTERN, value)
        assert m is not None, value  # checked by the config model
        scale = float(m["scale"]) if m["scale"] else 1.0
        return LengthTerm(scale=scale, index=int(m["index"]) if m["index"] else 0)

    def value(self, lengths: tuple[float, ...], own: Optional[int]) -> float:
        """The term's value [m] for the given phalanx lengths [m]."""
        if self.index is None:
            return self.constant
        k = own if self.index == 0 else self.index - 1
        assert k is not None
        return self.scale * lengths[k]


@dataclass(frozen=True)
class DHPattern:
    """One DH row of a finger type, in SI."""

    a: LengthTerm
    alpha: float
    d: LengthTerm
    theta: float
    motion: str
    limits: tuple[float, float]


@dataclass(frozen=True)
class DHTable:
    """A finger's expanded standard DH table, one row per joint, in SI.

    Attributes:
        a, alpha, d, theta: columns [m, rad, m, rad]; theta is the offset the joint adds to.
        motion: what each joint does (flexion, abduction, rotation).
        limits: default joint limits (n, 2) [rad].
        phalanx: for each row, the 0-based phalanx whose length it carries, or None.
    """

    a: np.ndarray
    alpha: np.ndarray
    d: np.ndarray
    theta: np.ndarray
    motion: tuple[str, ...]
    limits: np.ndarray
    phalanx: tuple[Optional[int], ...]

    @functools.cached_property
    def fixed(self) -> np.ndarray:
        """(n, 4, 4): the constant part Tz(d) Tx(a) Rx(alpha) of each row."""
        from handpipe.model.kinematics import dh_transform

        out = np.array([dh_transform(a, al, d, 0.0) for a, al, d in zip(self.a, self.alpha, self.d)]).reshape(-1, 4, 4)
        out.setflags(write=False)
        return out

    def as_array(self) -> np.ndarray:
        """The table as the paper prints it: columns a, alpha, d, theta offset."""
        out = np.stack([self.a, self.alpha, self.d, self.theta], axis=1)
        out.setflags(write=False)
        return out

    @property
    def n_joints(self) -> int:
        return len(self.a)


@dataclass(frozen=True)
class FingerTemplate:
    """A finger type: DH rows used once (head) and a row repeated per extra phalanx."""

    name: str
    description: str
    head: tuple[DHPattern, ...]
    repeat: Optional[DHPattern]

    @property
    def min_phalanges(self) -> int:
        """Fewest phalanx lengths this type accepts."""
        refs = [t.index for row in self.head for t in (row.a, row.d) if t.index]
        return max(refs, default=0) or (1 if self.repeat is not None else 0)

    @property
    def max_phalanges(self) -> int:
        """Most phalanx lengths this type accepts."""
        return MAX_PHALANGES if self.repeat is not None else self.min_phalanges

    def expand(self, lengths: tuple[float, ...]) -> DHTable:
        """The DH table for these phalanx lengths [m]."""
        n_head = max((t.index or 0 for row in self.head for t in (row.a, row.d)), default=0)
        rows: list[tuple[DHPattern, Optional[int]]] = []
        for row in self.head:
            refs = [t.index - 1 for t in (row.a, row.d) if t.index]
            rows.append((row, refs[0] if refs else None))
        if self.repeat is not None:
            rows += [(self.repeat, k) for k in range(n_head, len(lengths))]
        a = np.array([r.a.value(lengths, own) for r, own in rows], dtype=float)
        d = np.array([r.d.value(lengths, own) for r, own in rows], dtype=float)
        table = DHTable(
            a=a,
            alpha=np.array([r.alpha for r, _ in rows], dtype=float),
            d=d,
            theta=np.array([r.theta for r, _ in rows], dtype=float),
            motion=tuple(r.motion for r, _ in rows),
            limits=np.array([r.limits for r, _ in rows], dtype=float).reshape(-1, 2),
            phalanx=tuple(own for _, own in rows),
        )
        for arr in (table.a, table.alpha, table.d, table.theta, table.limits):
            arr.setflags(write=False)
        return table


def template_from_config(name: str, cfg: FingerType, length_unit: str, angle_unit: str) -> FingerTemplate:
    """Convert a finger type as written in YAML into SI."""
    ls, ang = LENGTH_SCALE[length_unit], ANGLE_SCALE[angle_unit]

    def row(r: DHRow) -> DHPattern:
        limits = (r.limits[0] * ang, r.limits[1] * ang) if r.limits else DEFAULT_LIMITS[r.motion]
        return DHPattern(
            a=LengthTerm.parse(r.a, ls),
            alpha=r.alpha * ang,
            d=LengthTerm.parse(r.d, ls),
            theta=r.theta * ang,
            motion=r.motion,
            limits=limits,
        )

    return FingerTemplate(
        name=name,
        description=cfg.description,
        head=tuple(row(r) for r in cfg.head),
        repeat=row(cfg.repeat) if cfg.repeat else None,
    )


class FingerTypeFile(Model):
    """A file of finger types (the built-in registry uses this format)."""

    units: LengthUnit = "m"
    angles: AngleUnit
    finger_types: dict[Name, FingerType]


@functools.cache
def builtin_finger_types() -> dict[str, FingerTemplate]:
    """The paper's Table I finger types, read from the package data."""
    from handpipe.config.load import load_model

    doc, _ = load_model(FingerTypeFile, DATA_DIR / "finger_types.yaml")
    return {n: template_from_config(n, ft, doc.units, doc.angles) for n, ft in doc.finger_types.items()}


def check_finger_type(cfg: FingerType) -> list[tuple[tuple[str | int, ...], str]]:
    """Problems in a user finger type that the field validators cannot see, as (sub-path, message)."""
    problems: list[tuple[tuple[str | int, ...], str]] = []
    for k, r in enumerate(cfg.head):
        for field in ("a", "d"):
            v = getattr(r, field)
            if isinstance(v, str) and re.match(LENGTH_EXPR_PATTERN, v)["index"] == "":  # type: ignore[index]
                problems.append((("head", k, field), "bare 'L' is only meaningful in 'repeat'; use 'L1', 'L2', ..."))
    if cfg.repeat is not None:
        for field in ("a", "d"):
            v = getattr(cfg.repeat, field)
            if isinstance(v, str) and re.match(LENGTH_EXPR_PATTERN, v)["index"]:  # type: ignore[index]
                problems.append((("repeat", field), f"the repeated row uses its own length 'L', not {v!r}"))
    if not cfg.head and cfg.repeat is None:
        problems.append(((), "a finger type needs 'head' rows, a 'repeat' row, or both"))
    return problems


@dataclass(frozen=True)
class StyleEntry:
    """A phalanx style from STL files, with paths resolved."""

    name: str
    files: dict[str, Path]  # phalanx type -> STL; key "*" for the fallback
    axis: Literal["x", "y", "z"]  # the STL axis the phalanx length runs along

    def file_for(self, phalanx_type: str) -> Optional[Path]:
        """The STL for a phalanx type, or None if the style has none for it."""
        return self.files.get(phalanx_type) or self.files.get("*")


#: A style's STL fields: (key in StyleEntry.files, field name); "*" serves every phalanx type without a file of its own.
STYLE_FILE_FIELDS: tuple[tuple[str, str], ...] = (
    ("*", "stl"), ("base", "base"), ("proximal", "proximal"), ("middle", "middle"), ("distal", "distal"),
)


def style_from_config(
    name: str, cfg: PhalanxStyle, base_dir: Path, *, resolve: Optional[Callable[[str, str], Optional[Path]]] = None
) -> StyleEntry:
    """Resolve a style's STL paths relative to the YAML that defined it.

    ``resolve(field, value)``, when given, turns each reference into a checked
    path (None: refused, left out; see :func:`handpipe.config.paths.resolve_reference`);
    without it the paths are only located (handpipe's own package data).
    """
    files = {}
    for key, attr in STYLE_FILE_FIELDS:
        value = getattr(cfg, attr)
        if value:
            path = resolve(attr, value) if resolve is not None else locate(base_dir, value)
            if path is not None:
                files[key] = path
    return StyleEntry(name=name, files=files, axis=cfg.axis)


@functools.cache
def shipped_styles() -> dict[str, StyleEntry]:
    """STL styles shipped with handpipe (``handpipe/data/styles/*.yaml``)."""
    from handpipe.config.load import load_model

    out = {}
    for path in sorted((DATA_DIR / "styles").glob("*.yaml")):
        cfg, _ = load_model(PhalanxStyle, path)
        out[path.stem] = style_from_config(path.stem, cfg, path.parent)
    return out


def default_mount_rotation(table: DHTable) -> np.ndarray:
    """Rotation hand_R_dh0 that mounts a finger upright on the palm.

    The finger's rest direction (DH x0) goes to the hand's +z and its first
    flexion axis to the hand's +x, so that positive flexion curls the finger
    toward the palm side (-y). Types whose first flexion axis is z0 (index1,
    index2) and y0 (index3, thumb1) are both mounted upright this way.
    """
    from handpipe.model.kinematics import dh_chain, snap

    frames = dh_chain(table, np.zeros(table.n_joints))
    axis = np.array([0.0, 0.0, 1.0])
    for k, motion in enumerate(table.motion):
        if motion == "flexion":
            axis = (frames[k - 1][:3, 2] if k > 0 else np.array([0.0, 0.0, 1.0])).copy()
            break
    x0 = np.array([1.0, 0.0, 0.0])
    axis = axis - axis.dot(x0) * x0
    if np.linalg.norm(axis) < 1e-9:
        axis = np.array([0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    dh0 = np.stack([x0, axis, np.cross(axis, x0)], axis=1)
    hand = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # columns e_z, e_x, -e_y
    return snap(hand @ dh0.T)
