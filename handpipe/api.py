"""The paper's toolbox in Python: ``Finger``, ``Hand`` and ``drive``.

    >>> f = Finger([3, 3, 2])          # Figure 2: type defaults to index1
    >>> f.dh                            # Figure 4: a, alpha, d, theta offset
    >>> f.size                          # [8, 1, 1.3333]
    >>> f.base = translation("x", -2) @ f.base      # Figure 5
    >>> f.current_joints = [pi/6, 0, pi/6, pi/6]

Lengths are in metres unless ``units`` says otherwise, angles in radians
unless ``angles`` says otherwise; everything read back is SI. A Finger and a
Hand resolve through exactly the code that loads YAML configs, so they obey
the same rules and give the same errors.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional, Sequence, Union

import numpy as np

from handpipe.config.hand import AngleUnit, FingerConfig, HandConfig, LengthUnit, PalmConfig, Pose
from handpipe.errors import ConfigError
from handpipe.model.resolve import FingerSpec, HandSpec, resolve_hand
from handpipe.model.templates import LENGTH_SCALE

Posture = Union[str, Sequence[float], np.ndarray]


@dataclass(frozen=True)
class FrameTrajectory:
    """Frames along a posture sequence (what ``drive`` returns).

    Attributes:
        q: (T, n) joint values [rad].
        frames: frame name -> (T, 4, 4) poses in the hand frame.
    """

    q: np.ndarray
    frames: dict[str, np.ndarray]


def _validated(model, build):
    """Run ``build`` (which validates a ``model``); pydantic errors become a ConfigError."""
    from pydantic import ValidationError

    from handpipe.config.load import Marks, _to_issues

    try:
        return build()
    except ValidationError as e:
        raise ConfigError(_to_issues(model, e.errors(), Marks(None))) from None


class Finger:
    """A finger: a DH chain of phalanges built from a finger type (the paper's Finger).

    Args:
        lengths: phalanx lengths, proximal to distal [units].
        type: finger type; ``index1`` (default), ``index2``, ``index3``, ``thumb1``.
        name: finger name; a Hand names unnamed fingers ``finger1``, ``finger2``, ...
        base: hand_T_dh0, the DH frame 0 in the hand frame (4x4). Default: upright.
        joint_offset: added to each joint's theta [angles].
        joint_limits: (n, 2) [angles]; default: the type's.
        width, height: phalanx cross-section [units]; default length/8, length/6.
        style: phalanx style (box, capsule, cylinder, or an STL style).
        units, angles: units of the arguments ("mm", "cm", "m"; "deg", "rad").
    """

    def __init__(
        self,
        lengths: Sequence[float],
        type: str = "index1",
        *,
        name: Optional[str] = None,
        base: Optional[np.ndarray] = None,
        joint_offset: Optional[Sequence[float]] = None,
        joint_limits: Optional[Sequence[Sequence[float]]] = None,
        width: Optional[float] = None,
        height: Optional[float] = None,
        style: str = "capsule",
        units: LengthUnit = "m",
        angles: AngleUnit = "rad",
    ):
        self._named = name is not None
        self._units, self._angles = units, angles
        self._config = _validated(
            FingerConfig,
            # model_validate: the limits' pairs are checked there (two numbers each), not assumed here.
            lambda: FingerConfig.model_validate(
                {
                    "name": name or "finger",
                    "type": type,
                    "lengths": tuple(lengths),
                    "width": width,
                    "height": height,
                    "joint_offset": tuple(joint_offset) if joint_offset is not None else None,
                    "joint_limits": tuple(tuple(p) for p in joint_limits) if joint_limits is not None else None,
                    "style": style,
                }
            )
        )
        self._spec = self._resolve(self._config)
        if base is not None:
            self.base = base
        self._q = np.clip(np.zeros(self.n_joints), self._spec.joint_limits[:, 0], self._spec.joint_limits[:, 1])

    def _resolve(self, cfg: FingerConfig) -> FingerSpec:
        hand = _validated(HandConfig, lambda: HandConfig(name="hand", units=self._units, angles=self._angles, fingers=(cfg,)))
        spec = resolve_hand(hand).fingers[0]
        if not isinstance(spec, FingerSpec):  # a DH finger config resolves to a FingerSpec
            raise TypeError(f"finger {cfg.name!r} resolved to {type(spec).__name__}, not a DH finger")
        return spec

    @property
    def config(self) -> FingerConfig:
        """The finger as a config entry (in the units it was given)."""
        return self._config

    @property
    def spec(self) -> FingerSpec:
        """The resolved finger, SI."""
        return self._spec

    @property
    def name(self) -> str:
        return self._config.name

    @property
    def type(self) -> str:
        return self._config.type

    @property
    def dh(self) -> np.ndarray:
        """DH table, one row per joint: a [m], alpha [rad], d [m], theta offset [rad]."""
        return self._spec.dh.as_array()

    @property
    def size(self) -> np.ndarray:
        """[length fully extended, width, height] [m]."""
        return self._spec.size

    @property
    def n_joints(self) -> int:
        return self._spec.n_joints

    @property
    def joint_limits(self) -> np.ndarray:
        """(n, 2) joint limits [rad]."""
        return self._spec.joint_limits

    @property
    def base(self) -> np.ndarray:
        """hand_T_dh0: the finger's DH frame 0 in the hand frame (4x4, m)."""
        return self._spec.base.copy()

    @base.setter
    def base(self, value: np.ndarray) -> None:
        value = np.asarray(value, dtype=float)
        mount = value.copy()
        # The config stores the mount; the type's upright rotation is applied on top of it.
        mount[:3, :3] = value[:3, :3] @ (self._spec.mount[:3, :3].T @ self._spec.base[:3, :3]).T
        mount[:3, 3] = value[:3, 3] / LENGTH_SCALE[self._units]
        cfg = _validated(FingerConfig, lambda: self._config.model_copy(update={"base": Pose(matrix=tuple(map(tuple, mount.tolist())))}))
        cfg = _validated(FingerConfig, lambda: FingerConfig.model_validate(cfg.model_dump()))
        self._config, self._spec = cfg, self._resolve(cfg)

    @property
    def current_joints(self) -> np.ndarray:
        """Current joint values [rad]."""
        return self._q.copy()

    @current_joints.setter
    def current_joints(self, q: Sequence[float]) -> None:
        self._q = _check_q(np.asarray(q, dtype=float), self._spec.joint_limits, self._spec.joint_names)

    def fk(self, q: Optional[Sequence[float]] = None) -> dict[str, np.ndarray]:
        """Link and tip frames in the hand frame (4x4) at ``q`` [rad] (default: current joints)."""
        return self._spec.frames(self._q if q is None else np.asarray(q, dtype=float))

    def dh_frames(self, q: Optional[Sequence[float]] = None) -> list[np.ndarray]:
        """The paper's DH frames T(0)..T(n) in the hand frame at ``q`` [rad]."""
        from handpipe.model.kinematics import dh_chain

        qq = self._q if q is None else np.asarray(q, dtype=float)
        return [self._spec.base.copy(), *dh_chain(self._spec.dh, qq, self._spec.base)]

    def drive(self, postures: Sequence[Sequence[float]], steps: int = 10) -> FrameTrajectory:
        """Frames along joint vectors [rad], linearly interpolated with ``steps`` samples per segment.

        Leaves the finger at the last posture, as the paper's animation does.
        """
        qs = [_check_q(np.asarray(p, dtype=float), self._spec.joint_limits, self._spec.joint_names) for p in postures]
        out = _drive(qs, steps, self.fk)
        self._q = qs[-1]
        return out

    def __repr__(self) -> str:
        return f"Finger({list(self._config.lengths)}, {self.type!r}, name={self.name!r}, joints={self.n_joints})"


class Hand:
    """A hand: fingers on a palm that adapts to them (the paper's Hand).

    Args:
        fingers: Finger objects; copies are stored.
        name: hand name.
        palm: palm options (:class:`PalmConfig` fields), lengths in metres, angles in radians.
        frame: world_T_hand (4x4, m). Default: identity.
        postures: named postures: name -> hand joint vector [rad].
        density: material density [kg/m^3].
    """

    def __init__(
        self,
        fingers: Sequence[Finger],
        *,
        name: str = "hand",
        palm: Optional[Mapping[str, object]] = None,
        frame: Optional[np.ndarray] = None,
        postures: Optional[Mapping[str, Sequence[float]]] = None,
        density: float = 1200.0,
    ):
        cfgs = []
        for i, f in enumerate(fingers):
            # Configs are in SI here; the fingers' own units were applied at their creation.
            c = FingerConfig.model_validate(
                {
                    **f.config.model_dump(exclude_none=True),
                    "name": f.name if f._named else f"finger{i + 1}",
                    "lengths": f.spec.lengths,
                    "width": f.spec.width,
                    "height": f.spec.height,
                    "base": _mount_pose(f.spec),
                    "joint_offset": tuple(f.spec.joint_offset),
                    "joint_limits": tuple(map(tuple, f.spec.joint_limits)),
                }
            )
            cfgs.append(c)
        frame_pose = Pose(matrix=tuple(map(tuple, np.asarray(frame, dtype=float).tolist()))) if frame is not None else Pose()
        bare = _validated(
            HandConfig,
            lambda: HandConfig(
                name=name, units="m", angles="rad", density=density, frame=frame_pose,
                palm=PalmConfig.model_validate(dict(palm or {})), fingers=tuple(cfgs),
            )
        )
        spec0 = resolve_hand(bare)
        split = {}
        for pname, q in (postures or {}).items():
            split[pname] = {k: tuple(v) for k, v in spec0.split(np.asarray(q, dtype=float)).items()}
        self._spec = resolve_hand(_validated(HandConfig, lambda: bare.model_copy(update={"postures": split})))
        self._fingers = tuple(_copy_finger(f, c) for f, c in zip(fingers, cfgs))
        self._q = np.concatenate([f.current_joints for f in fingers])

    @classmethod
    def from_spec(cls, spec: HandSpec) -> "Hand":
        """A Hand object around an already resolved hand (e.g. from :func:`handpipe.load_hand`)."""
        self = cls.__new__(cls)
        dh = [f for f in spec.fingers if isinstance(f, FingerSpec)]
        if len(dh) != len(spec.fingers):  # Finger objects are DH fingers
            raise ValueError(f"hand {spec.name!r} is imported (URDF/MJCF): its fingers have no DH parameters for Finger objects")
        self._spec = spec
        self._fingers = tuple(_finger_from_spec(f) for f in dh)
        self._q = np.concatenate([np.clip(np.zeros(f.n_joints), *f.joint_limits.T) for f in spec.fingers])
        return self

    @property
    def spec(self) -> HandSpec:
        """The resolved hand, SI."""
        return self._spec

    @property
    def fingers(self) -> tuple[Finger, ...]:
        """Copies of the fingers, as the hand stores them."""
        return self._fingers

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._spec.joint_names

    @property
    def current_joints(self) -> np.ndarray:
        """Hand joint vector [rad], finger by finger."""
        return self._q.copy()

    @current_joints.setter
    def current_joints(self, q: Sequence[float]) -> None:
        self._q = _check_q(np.asarray(q, dtype=float), self._spec.joint_limits, self._spec.joint_names)

    def posture(self, name: str) -> np.ndarray:
        """The joint vector of a named posture [rad]."""
        if name not in self._spec.postures:
            valid = ", ".join(self._spec.postures) or "(none)"
            raise KeyError(f"no posture {name!r}; postures: {valid}")
        return self._spec.postures[name].copy()

    def fk(self, q: Optional[Sequence[float]] = None) -> dict[str, np.ndarray]:
        """Every link and tip frame in the hand frame at ``q`` [rad] (default: current joints)."""
        return self._spec.fk(self._q if q is None else np.asarray(q, dtype=float))

    def drive(self, postures: Sequence[Posture], steps: int = 10) -> FrameTrajectory:
        """Frames along a sequence of named postures or joint vectors [rad] (the paper's ``drive``)."""
        qs = [
            self.posture(p) if isinstance(p, str)
            else _check_q(np.asarray(p, dtype=float), self._spec.joint_limits, self._spec.joint_names)
            for p in postures
        ]
        out = _drive(qs, steps, self.fk)
        self._q = qs[-1]
        return out

    def build(self, out_dir: Path | str):
        """Compile the hand (URDF, meshes, resolved.yaml, build.json) into ``out_dir``."""
        from handpipe.compile.build import build

        return build(self._spec, Path(out_dir))

    def __repr__(self) -> str:
        return f"Hand({self._spec.name!r}, fingers={[f.name for f in self._spec.fingers]}, joints={self._spec.n_joints})"


def _mount_pose(f: FingerSpec) -> Pose:
    return Pose(matrix=tuple(map(tuple, f.mount.tolist())))


def _copy_finger(f: Finger, cfg: FingerConfig) -> Finger:
    g = Finger.__new__(Finger)
    g.__dict__.update(f.__dict__)
    g._named, g._units, g._angles = True, "m", "rad"
    g._config = cfg
    return g


def _finger_from_spec(spec: FingerSpec) -> Finger:
    g = Finger.__new__(Finger)
    g._named, g._units, g._angles = True, "m", "rad"
    g._config = FingerConfig(
        name=spec.name, type=spec.type, lengths=spec.lengths, width=spec.width, height=spec.height,
        base=_mount_pose(spec), joint_offset=tuple(spec.joint_offset),
        joint_limits=tuple(map(tuple, spec.joint_limits)), style=spec.style,
    )
    g._spec = spec
    g._q = np.clip(np.zeros(spec.n_joints), *spec.joint_limits.T)
    return g


def _check_q(q: np.ndarray, limits: np.ndarray, names: Sequence[str]) -> np.ndarray:
    if q.shape != (len(limits),):
        raise ValueError(f"expected {len(limits)} joint values ({', '.join(names)}), got shape {q.shape}")
    bad = [
        f"{n} = {v:.4g} rad outside [{lo:.4g}, {hi:.4g}]"
        for n, v, (lo, hi) in zip(names, q, limits)
        if not lo - 1e-12 <= v <= hi + 1e-12
    ]
    if bad:
        raise ValueError("joint values outside their limits: " + "; ".join(bad))
    return q.copy()


def _drive(qs: list[np.ndarray], steps: int, fk) -> FrameTrajectory:
    if not qs:
        raise ValueError("drive needs at least one posture")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    path = [qs[0]]
    for q0, q1 in zip(qs[:-1], qs[1:]):
        for s in range(1, steps + 1):
            path.append(q0 + (q1 - q0) * (s / steps))
    q = np.array(path)
    per = [fk(qq) for qq in q]
    frames = {name: np.array([p[name] for p in per]) for name in per[0]}
    return FrameTrajectory(q=q, frames=frames)
