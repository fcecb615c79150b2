"""Trajectories: the sampled runs that the simulate, render and hil stages exchange.

A :class:`Trajectory` is a time axis and an ordered set of named float64
columns of the same length. The column name says what a column holds and in
which unit; all values are SI.

COLUMN GROUPS

=============================== ============== ==========================================================
column                          unit           meaning
=============================== ============== ==========================================================
``time``                        s              sample times, strictly increasing (not in ``columns``)
``q/<joint>``                   rad            joint angle, e.g. ``q/index_j1``
``qd/<joint>``                  rad/s          joint velocity
``q_ref/<joint>``               rad            commanded joint angle
``tau/<joint>``                 N m            applied joint torque
``tension/<tendon>``            N              tendon tension (at the motor), e.g. ``tension/index_fdp``
``tension_motor/<tendon>``      N              hands with tendon friction: tension at the motor (= ``tension``)
``tension_insertion/<tendon>``  N              hands with tendon friction: tension at the insertion
``friction_state/<tendon>``     1              hands with tendon friction: Dahl state, +1 pulling, -1 releasing
``length/<tendon>``             m              tendon path length
``u/<actuator>``                m              actuator pull-in, e.g. ``u/close``
``u_ref/<actuator>``            m              commanded actuator pull-in
``object/<name>/{x,y,z}``       m              object position in the world
``object/<name>/{qx,qy,qz,qw}`` 1              object orientation, unit quaternion (x, y, z, w), world
``base/<link>/{x,y,z,qx..qw}``  m, 1           pose of the hand's root link (palm) frame in the world
``contact/<link>/force``        N              total normal contact force on the link, e.g. ``index_l2``
``contact/<link>/{x,y,z}``      m              force-weighted mean contact point, world; NaN when no contact
``tip/<finger>/{x,y,z}``        m              fingertip position in the world, e.g. ``tip/index/x``
=============================== ============== ==========================================================

Rules, checked whenever a :class:`Trajectory` is made (``ValueError`` lists
every problem): at least one sample; ``time`` finite and strictly
increasing; every column 1-D with one value per sample; every value finite
except the contact point columns ``contact/<link>/{x,y,z}``, which may be NaN
(never infinite); names follow the table (``<name>`` non-empty, without
``/``); an object has all seven pose columns (position and a complete
quaternion) and its quaternions have unit norm (within 1e-6); ``x, y, z``
of a contact point or a tip come together, and a contact point needs its
``contact/<link>/force`` column. ``meta`` maps ``str`` to ``str`` (hand name,
experiment, handpipe version, units JSON, seed, ...).

Files:

* Parquet (:func:`write_parquet`, :func:`read_parquet`): one float64 column
  per name, ``time`` first, then ``columns`` in order; ``meta`` is the
  schema's key/value metadata, plus ``handpipe.trajectory = "1"`` (the file
  format version, removed again on read). Any Parquet reader sees the same
  columns and metadata (``pyarrow.parquet.read_table(path).schema.metadata``).
  The bytes depend only on the trajectory and the pyarrow version: no
  timestamps, zstd level 3, fixed row group and page sizes, page checksums.
* CSV (:func:`write_csv`, :func:`read_csv`): the first line is
  ``# handpipe trajectory v1, meta: {JSON}``, then a header row (``time``
  first) and one row per sample; numbers are written as the shortest text
  that reads back to the same float64, NaN as ``NaN``. Other tools skip the
  first line (``pyarrow.csv.ReadOptions(skip_rows=1)``,
  ``pandas.read_csv(path, comment="#")``). :func:`read_csv` also takes
  hand-written files without that line; an empty cell in a contact point
  column reads as NaN.

Both readers raise :class:`~handpipe.errors.ConfigError` naming the file (and
``file:line`` for CSV) and what is wrong.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterable, Mapping, Optional, Sequence

import numpy as np

from handpipe import atomic
from handpipe.errors import ConfigError, Issue

#: Groups whose columns are ``<group>/<name>``, with their units.
SCALAR_GROUPS: Mapping[str, str] = MappingProxyType(
    {
        "q": "rad",
        "qd": "rad/s",
        "q_ref": "rad",
        "tau": "N m",
        "tension": "N",
        "tension_motor": "N",
        "tension_insertion": "N",
        "friction_state": "1",
        "length": "m",
        "u": "m",
        "u_ref": "m",
    }
)
#: Groups whose columns are ``<group>/<name>/<field>``: field -> unit.
FIELD_GROUPS: Mapping[str, Mapping[str, str]] = MappingProxyType(
    {
        "object": MappingProxyType({"x": "m", "y": "m", "z": "m", "qx": "1", "qy": "1", "qz": "1", "qw": "1"}),
        "base": MappingProxyType({"x": "m", "y": "m", "z": "m", "qx": "1", "qy": "1", "qz": "1", "qw": "1"}),
        "contact": MappingProxyType({"force": "N", "x": "m", "y": "m", "z": "m"}),
        "tip": MappingProxyType({"x": "m", "y": "m", "z": "m"}),
    }
)
#: Groups that hold rigid poses (position + unit quaternion).
POSE_GROUPS: tuple[str, ...] = ("object", "base")
#: Every group prefix a column name may start with.
PREFIXES: tuple[str, ...] = (*SCALAR_GROUPS, *FIELD_GROUPS)
#: Unit of the ``time`` column.
TIME_UNIT = "s"

_XYZ = ("x", "y", "z")
_QUAT = ("qx", "qy", "qz", "qw")
_QUAT_TOL = 1e-6
#: Parquet metadata key holding the file format version.
FORMAT_KEY = "handpipe.trajectory"
FORMAT_VERSION = "1"
_CSV_FIRST_LINE = re.compile(r"^# handpipe trajectory v(\d+), meta: (.*)$")
_PARQUET_ROW_GROUP = 65536
_PARQUET_PAGE = 1 << 20
_PARQUET_BATCH = 1024
_ZSTD_LEVEL = 3


def valid_names_text() -> str:
    """The valid column name patterns, for error messages."""
    scalar = [f"{g}/<name>" for g in SCALAR_GROUPS]
    fields = [f"{g}/<name>/{{{','.join(f)}}}" for g, f in FIELD_GROUPS.items()]
    return ", ".join(scalar + fields)


def units() -> dict[str, str]:
    """Column pattern -> unit, e.g. for a ``units`` entry of ``meta`` (``json.dumps(units())``)."""
    out = {"time": TIME_UNIT}
    out.update({f"{g}/<name>": u for g, u in SCALAR_GROUPS.items()})
    for g, fields in FIELD_GROUPS.items():
        for f, u in fields.items():
            out[f"{g}/<name>/{f}"] = u
    return out


@dataclass(frozen=True)
class _Problem:
    message: str
    column: Optional[str] = None  # None: the whole trajectory; "time" for the time axis
    row: Optional[int] = None  # 0-based sample index, when one sample is at fault


class TrajectoryError(ValueError):
    """A trajectory breaks the rules of the module docstring; ``problems`` lists each one."""

    def __init__(self, problems: Sequence[_Problem]):
        self.problems = tuple(problems)
        lines = []
        for p in self.problems:
            where = p.column or "<trajectory>"
            if p.row is not None:
                where += f"[{p.row}]"
            lines.append(f"  {where}: {p.message}")
        super().__init__("invalid trajectory:\n" + "\n".join(lines))


def _is_point_column(name: str) -> bool:
    parts = name.split("/")
    return len(parts) == 3 and parts[0] == "contact" and parts[2] in _XYZ


def _check_name(name: str) -> Optional[str]:
    """None if ``name`` is a valid column name, else why not."""
    if name == "time":
        return "'time' is the time axis, pass it as time, not as a column"
    parts = name.split("/")
    head = parts[0]

    def bad_part(part: str) -> bool:
        return not part or part != part.strip() or any(ord(c) < 32 for c in part)

    if head in SCALAR_GROUPS and len(parts) == 2 and not bad_part(parts[1]):
        return None
    if head in FIELD_GROUPS and len(parts) == 3 and not bad_part(parts[1]):
        if parts[2] in FIELD_GROUPS[head]:
            return None
        return f"unknown field {parts[2]!r} of group {head!r}; valid fields: {', '.join(FIELD_GROUPS[head])}"
    return (
        f"unknown column name {name!r}; valid prefixes: {', '.join(PREFIXES)} "
        f"(columns {valid_names_text()}; <name> non-empty, without '/' or surrounding spaces)"
    )


def _check(time: np.ndarray, columns: Mapping[str, np.ndarray]) -> list[_Problem]:
    """Every rule the trajectory breaks (arrays already float64)."""
    probs: list[_Problem] = []
    if time.ndim != 1:
        probs.append(_Problem(f"must be 1-D, got shape {time.shape}", "time"))
        return probs
    n = len(time)
    if n == 0:
        probs.append(_Problem("a trajectory needs at least one sample", "time"))
    bad = np.flatnonzero(~np.isfinite(time))
    if bad.size:
        probs.append(_Problem(f"time must be finite, got {float(time[bad[0]])!r}", "time", int(bad[0])))
    else:
        dec = np.flatnonzero(np.diff(time) <= 0)
        if dec.size:
            i = int(dec[0]) + 1
            probs.append(
                _Problem(
                    f"time must be strictly increasing: time[{i}] = {float(time[i])!r} <= time[{i - 1}] = {float(time[i - 1])!r}"
                    + (f" ({dec.size} such steps)" if dec.size > 1 else ""),
                    "time",
                    i,
                )
            )
    groups: dict[tuple[str, str], set[str]] = {}
    for name, arr in columns.items():
        why = _check_name(name)
        if why is not None:
            probs.append(_Problem(why, name))
            continue
        parts = name.split("/")
        if len(parts) == 3:
            groups.setdefault((parts[0], parts[1]), set()).add(parts[2])
        if arr.ndim != 1 or len(arr) != n:
            probs.append(_Problem(f"has shape {arr.shape}, expected ({n},): one value per time sample", name))
            continue
        if _is_point_column(name):
            bad = np.flatnonzero(np.isinf(arr))
            if bad.size:
                probs.append(_Problem(f"contact point must be finite or NaN, got {float(arr[bad[0]])!r}", name, int(bad[0])))
        else:
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                probs.append(
                    _Problem(
                        f"value {float(arr[bad[0]])!r} is not finite ({bad.size} such values); "
                        "only contact point columns contact/<link>/{x,y,z} may be NaN",
                        name,
                        int(bad[0]),
                    )
                )
    for (group, obj), have in groups.items():
        if group in POSE_GROUPS:
            missing = [f for f in (*_XYZ, *_QUAT) if f not in have]
            if missing:
                probs.append(
                    _Problem(
                        f"{group} {obj!r} lacks {', '.join(f'{group}/{obj}/{f}' for f in missing)}; "
                        f"a {group} pose needs x, y, z, qx, qy, qz, qw",
                        f"{group}/{obj}",
                    )
                )
                continue
            cols = [columns[f"{group}/{obj}/{f}"] for f in _QUAT]
            if all(c.ndim == 1 and len(c) == n and np.all(np.isfinite(c)) for c in cols):
                norm = np.sqrt(sum(c * c for c in cols))
                off = np.flatnonzero(np.abs(norm - 1.0) > _QUAT_TOL)
                if off.size:
                    probs.append(
                        _Problem(
                            f"quaternion (qx, qy, qz, qw) has norm {float(norm[off[0]])!r}, expected 1 "
                            f"(within {_QUAT_TOL:g}; {off.size} such samples)",
                            f"{group}/{obj}",
                            int(off[0]),
                        )
                    )
        else:
            xyz = [f for f in _XYZ if f in have]
            if xyz and len(xyz) != 3:
                missing = [f"{group}/{obj}/{f}" for f in _XYZ if f not in have]
                probs.append(_Problem(f"incomplete position, lacks {', '.join(missing)}", f"{group}/{obj}"))
            if group == "contact" and xyz and "force" not in have:
                probs.append(
                    _Problem(f"contact point without its force column contact/{obj}/force", f"contact/{obj}")
                )
    return probs


def _as_float_1d(value: Any, what: str) -> np.ndarray:
    if np.iscomplexobj(value):
        raise TrajectoryError([_Problem("values are complex, expected real numbers", what)])
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError([_Problem(f"values are not numbers ({exc})", what)]) from None
    return np.ascontiguousarray(arr)


def _lerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """a + w (b - a), exactly a at w = 0 and exactly b at w = 1 (also when the other end is NaN)."""
    with np.errstate(invalid="ignore"):
        mid = a + w * (b - a)
    return np.where(w == 0.0, a, np.where(w == 1.0, b, mid))


@dataclass(frozen=True, eq=False, repr=False)
class Trajectory:
    """A sampled run: ``time`` [s] (T,) and named float64 columns (T,) each.

    The arrays are read-only copies; ``columns`` and ``meta`` are read-only
    mappings that keep their order (use ``dict(traj.meta)`` for a plain dict).
    Column names and units: see the module docstring. Making one checks
    every rule and raises :class:`TrajectoryError` (a ``ValueError``) listing
    each broken one.
    """

    time: np.ndarray
    columns: Mapping[str, np.ndarray]
    meta: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        time = _as_float_1d(self.time, "time")
        if not isinstance(self.columns, Mapping):
            raise TypeError(f"columns must be a mapping name -> array, got {type(self.columns).__name__}")
        if not isinstance(self.meta, Mapping):
            raise TypeError(f"meta must be a mapping str -> str, got {type(self.meta).__name__}")
        probs: list[_Problem] = []
        cols: dict[str, np.ndarray] = {}
        for name, value in self.columns.items():
            if not isinstance(name, str):
                probs.append(_Problem(f"column names must be str, got {name!r}"))
                continue
            try:
                cols[name] = _as_float_1d(value, name)
            except TrajectoryError as exc:
                probs.extend(exc.problems)
        meta: dict[str, str] = {}
        for k, v in self.meta.items():
            if not isinstance(k, str) or not k:
                probs.append(_Problem(f"meta keys must be non-empty str, got {k!r}", "meta"))
            elif k == FORMAT_KEY:
                probs.append(_Problem(f"meta key {FORMAT_KEY!r} is reserved for the file format version", "meta"))
            elif not isinstance(v, str):
                probs.append(_Problem(f"meta[{k!r}] must be a str, got {type(v).__name__} {v!r}", "meta"))
            else:
                meta[k] = v
        probs.extend(_check(time, cols))
        if probs:
            raise TrajectoryError(probs)
        time.setflags(write=False)
        for arr in cols.values():
            arr.setflags(write=False)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "columns", MappingProxyType(cols))
        object.__setattr__(self, "meta", MappingProxyType(meta))

    # ----------------------------------------------------------------- names
    def _names(self, group: str, field_: Optional[str] = None) -> tuple[str, ...]:
        out = []
        for name in self.columns:
            parts = name.split("/")
            if parts[0] != group:
                continue
            if field_ is None and len(parts) == 2:
                out.append(parts[1])
            elif field_ is not None and len(parts) == 3 and parts[2] == field_:
                out.append(parts[1])
        return tuple(out)

    def joint_names(self) -> tuple[str, ...]:
        """Joints with a ``q/<joint>`` column, in column order."""
        return self._names("q")

    def tendon_names(self) -> tuple[str, ...]:
        """Tendons with a ``tension/<tendon>`` column, in column order."""
        return self._names("tension")

    def actuator_names(self) -> tuple[str, ...]:
        """Actuators with a ``u/<actuator>`` column, in column order."""
        return self._names("u")

    def object_names(self) -> tuple[str, ...]:
        """Objects with an ``object/<name>/x`` column, in column order."""
        return self._names("object", "x")

    def contact_links(self) -> tuple[str, ...]:
        """Links with a ``contact/<link>/force`` column, in column order."""
        return self._names("contact", "force")

    def finger_tips(self) -> tuple[str, ...]:
        """Fingers with a ``tip/<finger>/x`` column, in column order."""
        return self._names("tip", "x")

    # ----------------------------------------------------------------- access
    def matrix(self, prefix: str, names: Optional[Iterable[str]] = None) -> np.ndarray:
        """(T, k) float64 array of the columns ``<prefix>/<name>`` (a new, writable array).

        ``prefix`` is a group (``"q"``, ``"tension"``) or a group and a name
        (``"object/cube"``, with names ``["x", "y", "z"]``). Without
        ``names``: every column directly under ``prefix``, in column order
        (``matrix("q")`` is (T, n_joints); ``matrix("tau")`` is (T, 0) when
        there is no torque column). A named column that is absent raises
        ``KeyError``.
        """
        prefix = prefix.rstrip("/")
        if prefix.split("/")[0] not in PREFIXES:
            raise ValueError(f"unknown column group {prefix!r}; valid prefixes: {', '.join(PREFIXES)}")
        if names is None:
            start = prefix + "/"
            names = [c[len(start):] for c in self.columns if c.startswith(start) and "/" not in c[len(start):]]
        cols = []
        for n in names:
            key = f"{prefix}/{n}"
            if key not in self.columns:
                have = [c for c in self.columns if c.startswith(prefix + "/")]
                raise KeyError(f"no column {key!r}; columns under {prefix!r}: {', '.join(have) or 'none'}")
            cols.append(self.columns[key])
        if not cols:
            return np.zeros((len(self), 0))
        return np.stack(cols, axis=1)

    def _interpolate(self, times: np.ndarray) -> dict[str, np.ndarray]:
        """Every column at ``times`` (1-D), linear, clamped to the ends; quaternions normalised."""
        t = self.time
        if len(t) == 1:
            return {k: np.full(times.shape, v[0]) for k, v in self.columns.items()}
        j = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
        w = np.clip((times - t[j]) / (t[j + 1] - t[j]), 0.0, 1.0)
        out = {k: _lerp(v[j], v[j + 1], w) for k, v in self.columns.items()}
        poses = [(g, n) for g in POSE_GROUPS for n in self._names(g, "x")]
        for group, obj in poses:
            keys = [f"{group}/{obj}/{f}" for f in _QUAT]
            a = np.stack([self.columns[k][j] for k in keys], axis=1)
            b = np.stack([self.columns[k][j + 1] for k in keys], axis=1)
            # q and -q are the same rotation: interpolate along the shorter arc.
            sign = np.where(np.sum(a * b, axis=1) < 0.0, -1.0, 1.0)[:, None]
            mid = a + w[:, None] * (sign * b - a)
            norm = np.linalg.norm(mid, axis=1, keepdims=True)
            mid = np.divide(mid, norm, out=a.copy(), where=norm > 0)
            q = np.where(w[:, None] == 0.0, a, np.where(w[:, None] == 1.0, b, mid))
            for i, k in enumerate(keys):
                out[k] = q[:, i]
        return out

    def at(self, t: float) -> dict[str, float]:
        """Every column at time ``t`` [s]: linear interpolation between the neighbouring samples.

        Times before the first or after the last sample give the first or
        last values. At a sample time the values are exactly that sample's.
        Object quaternions are interpolated linearly and renormalised (along
        the shorter arc); a contact point next to a NaN sample is NaN.
        ``time`` itself is not in the result.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        return {k: float(v[0]) for k, v in self._interpolate(np.array([t])).items()}

    def sample(self, times: Any) -> "Trajectory":
        """This trajectory at ``times`` (finite, strictly increasing), interpolated as :meth:`at` does."""
        times = _as_float_1d(times, "times")
        return Trajectory(times, self._interpolate(times), dict(self.meta))

    def __len__(self) -> int:
        return len(self.time)

    def __eq__(self, other: object) -> bool:
        """Exact equality: same times, column names in the same order, values (NaN equal to NaN), meta."""
        if not isinstance(other, Trajectory):
            return NotImplemented
        return (
            np.array_equal(self.time, other.time)
            and list(self.columns) == list(other.columns)
            and all(np.array_equal(v, other.columns[k], equal_nan=True) for k, v in self.columns.items())
            and dict(self.meta) == dict(other.meta)
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        span = f"{self.time[0]:g}..{self.time[-1]:g} s" if len(self) else "empty"
        return f"Trajectory({len(self)} samples, {span}, {len(self.columns)} columns, meta keys {list(self.meta)})"


def build_trajectory(
    time: Any,
    groups: Mapping[str, Mapping[str, Any]],
    meta: Optional[Mapping[str, str]] = None,
) -> Trajectory:
    """A :class:`Trajectory` from columns grouped by prefix.

    ``groups`` maps a group prefix to ``{name: array}``, e.g.
    ``{"q": {"index_j1": a, ...}, "tension": {"index_fdp": b}}`` gives the
    columns ``q/index_j1``, ..., ``tension/index_fdp``. For ``object``,
    ``contact`` and ``tip`` the value of a name is ``{field: array}``
    (``{"object": {"cube": {"x": ..., "qw": ...}}}``), or the keys are
    ``"<name>/<field>"``. Column order follows the order of ``groups``.
    Raises ``ValueError`` (:class:`TrajectoryError`) for an unknown prefix,
    listing the valid ones, and for every rule the data breaks.
    """
    columns: dict[str, Any] = {}
    probs: list[_Problem] = []
    for group, entries in groups.items():
        if group not in PREFIXES:
            hint = " ('time' is the time argument)" if group == "time" else ""
            probs.append(
                _Problem(f"unknown column group {group!r}{hint}; valid prefixes: {', '.join(PREFIXES)}", str(group))
            )
            continue
        if not isinstance(entries, Mapping):
            probs.append(_Problem(f"must map names to arrays, got {type(entries).__name__}", group))
            continue
        for name, value in entries.items():
            if group in FIELD_GROUPS and isinstance(value, Mapping):
                for f, arr in value.items():
                    columns[f"{group}/{name}/{f}"] = arr
            else:
                columns[f"{group}/{name}"] = value
    if probs:
        raise TrajectoryError(probs)
    return Trajectory(time, columns, dict(meta or {}))


# ---------------------------------------------------------------------- Parquet


def _parquet_bytes(traj: Trajectory) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    names = ["time", *traj.columns]
    arrays = [pa.array(traj.time, type=pa.float64())] + [pa.array(v, type=pa.float64()) for v in traj.columns.values()]
    metadata = {FORMAT_KEY: FORMAT_VERSION, **traj.meta}
    table = pa.Table.from_arrays(arrays, names=names, metadata={k.encode(): v.encode() for k, v in metadata.items()})
    sink = pa.BufferOutputStream()
    pq.write_table(
        table,
        sink,
        row_group_size=_PARQUET_ROW_GROUP,
        version="2.6",
        use_dictionary=False,
        compression="zstd",
        compression_level=_ZSTD_LEVEL,
        write_statistics=True,
        data_page_size=_PARQUET_PAGE,
        data_page_version="1.0",
        write_batch_size=_PARQUET_BATCH,
        store_schema=True,  # also keeps the key/value metadata visible to Arrow readers
        write_page_index=False,
        write_page_checksum=True,
    )
    return sink.getvalue().to_pybytes()


def write_parquet(traj: Trajectory, path: Path) -> None:
    """Write ``traj`` to ``path`` as Parquet, atomically (the old file or the complete new one).

    The same trajectory gives the same bytes in every process (for one
    pyarrow version, which the file records in ``created_by``).
    """
    data = _parquet_bytes(traj)
    atomic.write_bytes(Path(path), data)


def _file_error(path: Path, message: str, column: Optional[str] = None, line: Optional[int] = None) -> ConfigError:
    return ConfigError([Issue((column,) if column else (), message, file=path, line=line)])


def _parquet_issues(path: Path, exc: TrajectoryError) -> list[Issue]:
    out = []
    for p in exc.problems:
        msg = p.message if p.row is None else f"row {p.row}: {p.message}"
        out.append(Issue((p.column,) if p.column else (), msg, file=path))
    return out


def read_parquet(path: Path) -> Trajectory:
    """Read a trajectory written by :func:`write_parquet` (or any Parquet file with the same columns).

    Integer and float columns are read as float64; nulls are accepted only in
    contact point columns (as NaN). A missing, unreadable or corrupt file, a
    missing ``time`` column, a non-numeric column or data that breaks the
    trajectory rules raise :class:`ConfigError` naming the file.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.exists():
        raise _file_error(path, "no such trajectory file")
    if not path.is_file():
        raise _file_error(path, "is not a file (expected a Parquet trajectory file)")
    try:
        pf = pq.ParquetFile(str(path), page_checksum_verification=True)
        table = pf.read(use_threads=False)
    except (pa.ArrowException, OSError, ValueError) as exc:
        detail = " ".join(str(exc).split())
        raise _file_error(path, f"not a readable Parquet file ({type(exc).__name__}: {detail})") from None
    raw_meta = table.schema.metadata or {}
    meta: dict[str, str] = {}
    issues: list[Issue] = []
    for k, v in raw_meta.items():
        try:
            key, value = k.decode("utf-8"), v.decode("utf-8")
        except UnicodeDecodeError:
            issues.append(Issue(("metadata",), f"metadata key {k[:40]!r} or its value is not UTF-8 text", file=path))
            continue
        if key.startswith("ARROW:") or key == "pandas":
            continue  # written by Arrow / pandas themselves, not trajectory meta
        meta[key] = value
    version = meta.pop(FORMAT_KEY, FORMAT_VERSION)
    if version != FORMAT_VERSION:
        issues.append(
            Issue(("metadata", FORMAT_KEY), f"trajectory format {version!r} is not supported (expected {FORMAT_VERSION!r})", file=path)
        )
    names = table.column_names
    if "time" not in names:
        issues.append(
            Issue((), f"has no 'time' column; columns: {', '.join(names) or 'none'}", file=path)
        )
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        issues.append(Issue((), f"duplicate columns: {', '.join(dupes)}", file=path))
    if issues:
        raise ConfigError(issues)
    values: dict[str, np.ndarray] = {}
    for i, name in enumerate(names):
        col = table.column(i)
        if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
            issues.append(Issue((name,), f"has type {col.type}, expected float64 numbers", file=path))
            continue
        if col.null_count and not _is_point_column(name):
            issues.append(Issue((name,), f"has {col.null_count} null values; only contact point columns may be empty (NaN)", file=path))
            continue
        values[name] = col.cast(pa.float64()).to_numpy(zero_copy_only=False).astype(np.float64)
    if issues:
        raise ConfigError(issues)
    time = values.pop("time")
    try:
        return Trajectory(time, values, meta)
    except TrajectoryError as exc:
        raise ConfigError(_parquet_issues(path, exc)) from None


# -------------------------------------------------------------------------- CSV


def _fmt(x: float) -> str:
    return "NaN" if x != x else repr(float(x))


def write_csv(traj: Trajectory, path: Path) -> None:
    """Write ``traj`` to ``path`` as CSV, atomically; the values read back bit for bit."""
    buf = io.StringIO()
    buf.write(f"# handpipe trajectory v{FORMAT_VERSION}, meta: {json.dumps(dict(traj.meta), ensure_ascii=False)}\n")
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["time", *traj.columns])
    cols = [traj.time, *traj.columns.values()]
    for i in range(len(traj)):
        writer.writerow([_fmt(c[i]) for c in cols])
    atomic.write_text(Path(path), buf.getvalue())


_NUMBER = re.compile(r"^[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf|infinity)$", re.IGNORECASE)
_MAX_ISSUES = 20


def read_csv(path: Path) -> Trajectory:
    """Read a CSV trajectory: an optional ``# handpipe trajectory v1, meta: {...}`` first line,
    a header row with ``time`` and valid column names, then one row of numbers per sample.

    Problems raise :class:`ConfigError` with one issue per problem, each
    naming ``file:line`` (non-numeric cells, wrong cell counts, time not
    increasing, ...).
    """
    path = Path(path)
    if not path.exists():
        raise _file_error(path, "no such trajectory file")
    if not path.is_file():
        raise _file_error(path, "is not a file (expected a CSV trajectory file)")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _file_error(path, f"is not UTF-8 text ({exc})") from None
    except OSError as exc:
        raise _file_error(path, f"cannot be read ({exc})") from None

    lines = text.splitlines(keepends=True)
    meta: dict[str, str] = {}
    first = 0
    while first < len(lines) and lines[first].startswith("#"):
        m = _CSV_FIRST_LINE.match(lines[first].rstrip("\r\n"))
        if m and first == 0:
            if m.group(1) != FORMAT_VERSION:
                raise _file_error(path, f"trajectory format v{m.group(1)} is not supported (expected v{FORMAT_VERSION})", line=1)
            try:
                loaded = json.loads(m.group(2))
            except json.JSONDecodeError as exc:
                raise _file_error(path, f"meta is not valid JSON ({exc})", line=1) from None
            if not isinstance(loaded, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in loaded.items()):
                raise _file_error(path, "meta must be a JSON object of strings", line=1)
            meta = loaded
        first += 1

    reader = csv.reader(io.StringIO("".join(lines[first:]), newline=""))
    header: Optional[list[str]] = None
    header_line = 0
    rows: list[list[str]] = []
    row_lines: list[int] = []
    issues: list[Issue] = []
    n_issues = 0

    def add(message: str, line: int, column: Optional[str] = None) -> None:
        nonlocal n_issues
        n_issues += 1
        if len(issues) < _MAX_ISSUES:
            issues.append(Issue((column,) if column else (), message, file=path, line=line))

    try:
        start = 1
        for cells in reader:
            line = first + start  # first physical line of this record
            start = reader.line_num + 1
            if not cells or all(not c.strip() for c in cells):
                continue
            if header is None:
                header, header_line = [c.strip() for c in cells], line
                continue
            rows.append(cells)
            row_lines.append(line)
    except csv.Error as exc:
        raise _file_error(path, f"is not valid CSV ({exc})", line=first + reader.line_num) from None

    if header is None:
        raise _file_error(path, "has no header row (expected 'time,<columns>...')", line=first + 1)
    if "time" not in header:
        raise _file_error(path, f"header has no 'time' column; columns: {', '.join(header)}", line=header_line)
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise _file_error(path, f"duplicate columns in the header: {', '.join(dupes)}", line=header_line)
    for h in header:
        why = _check_name(h) if h != "time" else None
        if why is not None:
            add(why, header_line, h)
    if issues:
        raise ConfigError(issues)

    k = len(header)
    data = np.full((len(rows), k), np.nan)
    point = [_is_point_column(h) for h in header]
    for r, (cells, line) in enumerate(zip(rows, row_lines)):
        if len(cells) != k:
            add(f"row has {len(cells)} cells, the header has {k}", line)
            continue
        for c, cell in enumerate(cells):
            s = cell.strip()
            if not s and point[c]:
                continue  # no contact: NaN
            if not _NUMBER.match(s):
                add(f"column {header[c]!r}: {cell!r} is not a number", line, header[c])
                continue
            data[r, c] = float(s)
    if issues:
        if n_issues > len(issues):
            issues.append(Issue((), f"... and {n_issues - len(issues)} more problems", file=path))
        raise ConfigError(issues)

    ti = header.index("time")
    columns = {h: data[:, c] for c, h in enumerate(header) if c != ti}
    try:
        return Trajectory(data[:, ti], columns, meta)
    except TrajectoryError as exc:
        out = []
        for p in exc.problems:
            line = row_lines[p.row] if p.row is not None and p.row < len(row_lines) else header_line
            out.append(Issue((p.column,) if p.column else (), p.message, file=path, line=line))
        raise ConfigError(out) from None
