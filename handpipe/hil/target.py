"""What ``handpipe hil HARDWARE TARGET`` replays, and whether the hardware is for the hand that made it.

TARGET is one of (:func:`resolve_target`, looked for in this order):

* a pipeline run folder (``handpipe run``): ``<run>/sim/trajectory.parquet``;
* a simulate folder (``handpipe simulate``, or a run's ``sim/``): ``trajectory.parquet`` in it;
* a trajectory file: ``.parquet`` or ``.csv``.

Anything else is one :class:`~handpipe.errors.ConfigError` (exit 2) at the
argument ``TARGET``, naming what was looked for.

Which hand a trajectory is of (:func:`check_identity`): the build it was
simulated with, ``build/build.json`` beside the trajectory (a run folder's
``sim/build``, else the run's ``build/``), whose ``hand`` and
``input_sha256`` name the hand and that build of it; without one, the
trajectory's own ``hand`` metadata (simulations write it); a file with
neither (a hand-made CSV) is not checked. A run of another hand than the
hardware config's (its ``hand_name``, by default the name of its hand config)
is refused, and so is a build other than the one a ``build_sha256`` pins.

Every message names a file and a field: a trajectory problem reported for the
whole file gets the field ``TARGET`` (:func:`name_whole_file_issues`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Optional

from handpipe.errors import ConfigError, Issue

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

    from handpipe.config.hardware import Hardware
    from handpipe.trajectory import Trajectory

TRAJECTORY = "trajectory.parquet"
BUILD_JSON = "build.json"
#: Trajectory file suffixes a TARGET may have.
SUFFIXES = (".parquet", ".csv")
#: The argument's name in messages.
FIELD = "TARGET"

Kind = Literal["run", "simulate", "file"]
_KIND_WORDS = {"run": "run folder", "simulate": "simulate folder", "file": "trajectory file"}


@dataclass(frozen=True)
class Target:
    """A resolved TARGET.

    Attributes:
        given: the path as given.
        kind: ``run`` (a pipeline run folder), ``simulate`` (a simulate folder) or ``file``.
        trajectory: the trajectory file replayed.
        builds: the build.json files that may say which build the trajectory is of, first found first.
    """

    given: Path
    kind: Kind
    trajectory: Path
    builds: tuple[Path, ...]

    def describe(self) -> str:
        """E.g. ``run folder outputs/power_grasp/default``."""
        return f"{_KIND_WORDS[self.kind]} {self.given}"


def _unusable(path: Path, message: str) -> ConfigError:
    return ConfigError([Issue((FIELD,), message, file=path)])


def _looked_for(path: Path) -> str:
    return (f"looked for {path / 'sim' / TRAJECTORY} (a run folder of handpipe run) and {path / TRAJECTORY} "
            "(a folder of handpipe simulate)")


def resolve_target(path: Path | str) -> Target:
    """The trajectory ``path`` names: a run folder, a simulate folder or a trajectory file.

    Raises:
        ConfigError: nothing to replay there; the one issue (at ``TARGET``) says what was looked for.
    """
    path = Path(path)
    if path.is_dir():
        run_traj, sim_traj = path / "sim" / TRAJECTORY, path / TRAJECTORY
        if run_traj.is_file():
            builds = (path / "sim" / "build" / BUILD_JSON, path / "build" / BUILD_JSON)
            return Target(path, "run", run_traj, tuple(b for b in builds if b.is_file()))
        if sim_traj.is_file():
            b = path / "build" / BUILD_JSON
            return Target(path, "simulate", sim_traj, (b,) if b.is_file() else ())
        extra = ""
        if (path / "sim").is_dir() or (path / "manifest.json").is_file():
            extra = " (a run folder without a finished simulation: handpipe run --stages simulate makes it)"
        raise _unusable(path, f"holds no trajectory to replay{extra}: {_looked_for(path)}")
    if path.is_file():
        if path.suffix.lower() not in SUFFIXES:
            raise _unusable(path, f"is a {path.suffix or 'suffix-less'} file; TARGET is a trajectory file "
                                  f"({', '.join(SUFFIXES)}), a run folder of handpipe run or a folder of handpipe simulate")
        b = path.parent / "build" / BUILD_JSON
        return Target(path, "file", path, (b,) if b.is_file() else ())
    raise _unusable(path, "no such file or folder; TARGET is a run folder of handpipe run (<run>/sim/trajectory.parquet), "
                          "a folder of handpipe simulate (trajectory.parquet in it) or a trajectory file (.parquet, .csv)")


def name_whole_file_issues(error: ConfigError, field: str) -> ConfigError:
    """``error`` with every issue that names no field (the whole file) at ``field``: no message without a field."""
    issues = [i if i.path else dataclasses.replace(i, path=(field,)) for i in error.issues]
    return ConfigError(issues, error.more)


def read_target(target: Target) -> "Trajectory":
    """The target's trajectory (Parquet or CSV by suffix).

    Raises:
        ConfigError: it cannot be read; issues name the file and a column, or ``TARGET``.
    """
    from handpipe.trajectory import read_csv, read_parquet

    path = target.trajectory
    try:
        return read_parquet(path) if path.suffix.lower() == ".parquet" else read_csv(path)
    except ConfigError as e:
        raise name_whole_file_issues(e, FIELD) from None


@dataclass(frozen=True)
class _Build:
    file: Path
    hand: Optional[str]
    input_sha256: Optional[str]


def _read_build(path: Path) -> _Build:
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ConfigError([Issue(("hand",), f"not a readable build.json of handpipe build ({type(e).__name__})", file=path)]) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("hand"), str):
        raise ConfigError([Issue(("hand",), "a build.json names its hand ('hand': a name); this one does not", file=path)])
    sha = doc.get("input_sha256")
    return _Build(path, doc["hand"], sha if isinstance(sha, str) else None)


def check_identity(hw: "Hardware", target: Target, traj: "Trajectory") -> dict[str, Any]:
    """Refuse a trajectory of another hand (or another build than a pinned one); hil.json's "target" if it fits.

    Raises:
        ConfigError: the run's build (or the trajectory's metadata) is of another hand than ``hw``'s,
            the run's build is not the one ``hw.config.build_sha256`` pins, or the config pins a build
            and the target names none. The issue sits in the file that says which hand the run is of.
    """
    hw_hand = hw.hand.name
    pin = hw.config.build_sha256
    builds = [_read_build(b) for b in target.builds]
    meta_hand = traj.meta.get("hand")
    build = builds[0] if builds else None
    refused = f"refused, nothing was sent (hardware config {hw.source} is for hand {hw_hand!r})"
    if build is not None:
        if meta_hand is not None and meta_hand != build.hand:
            raise ConfigError([Issue(("metadata", "hand"), f"is of hand {meta_hand!r}, but the build beside it "
                                     f"({build.file}) is of hand {build.hand!r}: a folder put together from two runs; {refused}",
                                     file=target.trajectory)])
        if build.hand != hw_hand:
            raise ConfigError([Issue(("hand",), f"{target.describe()} is a run of hand {build.hand!r}, not {hw_hand!r}: "
                                     f"the hardware config {hw.source} is for hand {hw_hand!r}; refused, nothing was sent",
                                     file=build.file)])
        if pin is not None and build.input_sha256 != pin:
            raise ConfigError([Issue(("input_sha256",), f"{target.describe()} was simulated with build "
                                     f"{(build.input_sha256 or 'none')[:12]} of hand {hw_hand!r}; the hardware config {hw.source} "
                                     f"pins build_sha256 {pin[:12]} (the hand config changed since, or another variant of it): "
                                     "refused, nothing was sent", file=build.file)])
        hand, sha, source = build.hand, build.input_sha256, str(build.file)
    elif meta_hand is not None:
        if meta_hand != hw_hand:
            raise ConfigError([Issue(("metadata", "hand"), f"is a trajectory of hand {meta_hand!r}, not {hw_hand!r}: "
                                     f"the hardware config {hw.source} is for hand {hw_hand!r}; refused, nothing was sent",
                                     file=target.trajectory)])
        hand, sha, source = meta_hand, None, f"{target.trajectory} (metadata 'hand')"
    else:
        hand, sha, source = None, None, None
    if pin is not None and sha is None:
        raise ConfigError([Issue((FIELD,), f"names no build of its hand (no build/build.json beside {target.trajectory.name}); "
                                 f"the hardware config {hw.source} pins build_sha256 {pin[:12]}: replay a run or simulate "
                                 "folder of that build; refused, nothing was sent", file=target.given)])
    return {
        "given": str(target.given),
        "kind": target.kind,
        "trajectory": str(target.trajectory),
        "hand": hand,
        "build_sha256": sha,
        "identity_from": source,
        "hardware_hand": hw_hand,
        "hand_checked": hand is not None,
        "build_pinned": pin,
    }


def describe_check(record: dict[str, Any]) -> str:
    """One line for the terminal: what is replayed, of which hand, and whether that was checked."""
    what = f"replaying {record['trajectory']}"
    if record["kind"] != "file":
        what += f" ({_KIND_WORDS[record['kind']]} {record['given']})"
    if record["hand"] is None:
        return (f"{what}: it names no hand (no build/build.json beside it, no 'hand' in its metadata), so it is not "
                f"checked against the hardware's hand {record['hardware_hand']!r}")
    build = f", build {record['build_sha256'][:12]}" if record["build_sha256"] else ""
    pinned = " (the pinned build)" if record["build_pinned"] else ""
    return f"{what}: a run of hand {record['hand']!r}{build}{pinned}, the hardware's hand"


def replay_inputs(hw: "Hardware", path: Path | str) -> tuple["np.ndarray", dict[str, "np.ndarray"], dict[str, Any]]:
    """(times [s], drive -> targets [SI], hil.json's "target") of the TARGET ``path`` for ``hw``: resolved,
    read, and checked to be a run of ``hw``'s hand (:func:`resolve_target`, :func:`read_target`, :func:`check_identity`).

    Raises:
        ConfigError: nothing to replay at ``path``, an unreadable trajectory, a run of another hand or build.
        HardwareError: the trajectory lacks a drive's column (q/<joint>, u/<actuator>).
    """
    from handpipe.hil.replay import targets_from_trajectory

    target = resolve_target(path)
    traj = read_target(target)
    record = check_identity(hw, target, traj)
    times, targets = targets_from_trajectory(traj, hw)
    return times, targets, record
