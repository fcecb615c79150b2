"""Hand config: the YAML a researcher writes, as strict pydantic models.

Values are in the units the file declares (``units`` for lengths, ``angles``
for angles); :mod:`handpipe.model.resolve` converts them to SI once. Cross-field
checks that need the registries (finger types, styles) also live there, so
that this module stays a plain description of the file format.
"""

from __future__ import annotations

from typing import Annotated, Literal, Optional

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from handpipe.config import bounds as B
from handpipe.config.base import NAME_PATTERN, Model, Name, Range  # noqa: F401  (re-exported)
from handpipe.config.tendon import Actuator, Coupling, JointProps, Tendon

LengthUnit = Literal["mm", "cm", "m"]
AngleUnit = Literal["deg", "rad"]
Motion = Literal["flexion", "abduction", "rotation"]
PhalanxType = Literal["base", "proximal", "middle", "distal"]

#: Ranges of lengths and angles in SI, checked in the file's units by :mod:`handpipe.config.bounds`.
Coord = Annotated[float, B.COORD]
Angle = Annotated[float, B.ANGLE]
Size = Annotated[float, Field(gt=0), B.SIZE]
AngleRange = Annotated[Range, B.ANGLE]

#: A DH length entry: a number (in the file's length unit), ``"Lk"`` (the k-th
#: phalanx length, 1-based), ``"L"`` (the phalanx this repeated row builds),
#: optionally scaled, e.g. ``"0.5*L2"``.
LENGTH_EXPR_PATTERN = r"^\s*(?:(?P<scale>[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*\*\s*)?L(?P<index>\d*)\s*$"


class Pose(Model):
    """A rigid transform, as ``xyz`` + ``rpy`` or as a 4x4 ``matrix``."""

    xyz: Optional[tuple[Coord, Coord, Coord]] = None
    """Translation [length unit]. Default: origin."""
    rpy: Optional[tuple[Angle, Angle, Angle]] = None
    """Roll, pitch, yaw about fixed x, y, z (URDF convention) [angle unit].
    For a finger base the default points the finger along the hand's +z."""
    matrix: Optional[tuple[tuple[float, float, float, Coord], ...]] = None
    """Homogeneous 4x4 transform, rows; translation in the length unit."""

    @field_validator("matrix")
    @classmethod
    def _rigid(cls, m: Optional[tuple[tuple[float, ...], ...]]) -> Optional[tuple[tuple[float, ...], ...]]:
        if m is None:
            return m
        if len(m) != 4:
            raise ValueError(f"expected 4 rows of 4 numbers, got {len(m)} rows")
        a = np.asarray(m, dtype=float)
        if not np.allclose(a[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
            raise ValueError(f"last row must be [0, 0, 0, 1], got {a[3].tolist()}")
        rot = a[:3, :3]
        ortho = float(np.abs(rot.T @ rot - np.eye(3)).max())
        if ortho > 1e-6:
            raise ValueError(f"rotation part is not orthonormal (max |R^T R - I| = {ortho:.3g}, allowed 1e-6)")
        det = float(np.linalg.det(rot))
        if det < 0:
            raise ValueError("rotation part has determinant -1 (a reflection), expected a proper rotation")
        return m

    @model_validator(mode="after")
    def _one_form(self) -> "Pose":
        if self.matrix is not None and (self.xyz is not None or self.rpy is not None):
            raise ValueError("give either 'matrix' or 'xyz'/'rpy', not both")
        return self


class DHRow(Model):
    """One row of a finger type's standard DH table, eq. (1) of the paper."""

    a: Coord | str = 0.0
    """Link length along x_i: a number [length unit], 'Lk', 'L' or 'c*Lk'."""
    alpha: Angle = 0.0
    """Link twist about x_i [angle unit]."""
    d: Coord | str = 0.0
    """Link offset along z_{i-1}: a number [length unit], 'Lk', 'L' or 'c*Lk'."""
    theta: Angle = 0.0
    """Joint angle offset about z_{i-1} [angle unit]; the joint variable adds to it."""
    motion: Motion = "flexion"
    """What the joint does; chooses default limits and labels."""
    limits: Optional[AngleRange] = None
    """Default joint limits [angle unit] for fingers of this type."""

    @field_validator("a", "d")
    @classmethod
    def _length_expr(cls, v: float | str) -> float | str:
        import re

        if isinstance(v, str) and not re.match(LENGTH_EXPR_PATTERN, v):
            raise ValueError(f"expected a number or a phalanx length reference such as 'L1', 'L' or '0.5*L2', got {v!r}")
        return v



class FingerType(Model):
    """A kinematic pattern (the paper's FingerTemplate).

    ``head`` rows are used as written; ``repeat`` is appended once for every
    phalanx length that the head does not reference, which is how one type
    extends to any number of phalanges.
    """

    description: str = ""
    """One line shown by ``handpipe list finger-types``."""
    head: tuple[DHRow, ...] = ()
    """Rows used once, in order; they reference lengths as 'L1', 'L2', ..."""
    repeat: Optional[DHRow] = None
    """Row appended for each remaining phalanx; references its length as 'L'."""


class PhalanxStyle(Model):
    """A phalanx style from CAD files (the paper's PhalanxTemplate style).

    Each STL is modelled with its length along ``axis``; it is scaled so that
    its bounding box matches the phalanx length, height and width.
    """

    stl: Optional[str] = None
    """STL used for every phalanx type that has no file of its own (path relative to the YAML)."""
    base: Optional[str] = None
    proximal: Optional[str] = None
    middle: Optional[str] = None
    distal: Optional[str] = None
    axis: Literal["x", "y", "z"] = "x"
    """Axis of the STL along which the phalanx length runs."""

    @model_validator(mode="after")
    def _some_file(self) -> "PhalanxStyle":
        if not any((self.stl, self.base, self.proximal, self.middle, self.distal)):
            raise ValueError("a style needs 'stl' or at least one of base, proximal, middle, distal")
        return self


class FingerConfig(Model):
    """One finger: a serial DH chain of phalanges (the paper's Finger)."""

    name: Name
    """Finger name; joints are '<name>_j<k>', links '<name>_l<k>', tip '<name>_tip'."""
    type: Name = "index1"
    """Finger type (kinematic model); built-in: index1, index2, index3, thumb1."""
    lengths: Annotated[tuple[Size, ...], Field(min_length=1, max_length=12)]
    """Phalanx lengths, proximal to distal [length unit]; their number is the number of phalanges."""
    width: Optional[Size] = None
    """Phalanx width along the flexion axis [length unit]. Default: total length / 8 (paper Fig. 4)."""
    height: Optional[Size] = None
    """Phalanx height in the flexion plane [length unit]. Default: total length / 6 (paper Fig. 4)."""
    base: Pose = Pose()
    """Pose of the finger's DH frame 0 in the hand frame."""
    joint_offset: Optional[tuple[Angle, ...]] = None
    """Added to each joint's DH theta [angle unit]. Default: zeros."""
    joint_limits: Optional[tuple[AngleRange, ...]] = None
    """[lower, upper] per joint [angle unit]. Default: the finger type's."""
    style: Name = "capsule"
    """Phalanx style; built-in: box, capsule, cylinder, or one from 'styles'."""


class PalmConfig(Model):
    """Options of the generated palm; it adapts to the fingers' bases and sizes."""

    margin: Annotated[float, Field(ge=0), B.COORD] = 0.0
    """Extra border around the finger base footprints [length unit]."""
    length: Optional[Annotated[float, Field(ge=0), B.COORD]] = None
    """How far the palm reaches below the lowest base of the fingers in ``length_from``, along -z
    [length unit]. Default: the longest finger's length."""
    length_from: Optional[tuple[Name, ...]] = None
    """The fingers whose lowest base ``length`` is measured from. Default: every finger that is not a
    thumb (type thumb1 or a type named thumb...): a thumb mounted low on the palm's side would
    otherwise carry the palm ``length`` below itself and bury it. The palm still spans every
    finger's base."""
    thickness: Optional[Size] = None
    """Palm thickness along y [length unit]. Default: the largest finger height."""
    rpy: tuple[Angle, Angle, Angle] = (0.0, 0.0, 0.0)
    """Orientation of the palm plate in the hand frame [angle unit]: its outline
    lies in the rotated x-z plane, its thickness along the rotated y."""


class ModelSource(Model):
    """A published hand model to import (URDF or MJCF), and what of it makes the hand.

    Names are handpipe names: the file's, lower case, with '_' for any character that is not a
    letter, digit or '_' (``robot0:FFJ3`` is ``robot0_ffj3``); ``handpipe describe`` lists them.
    """

    urdf: Optional[str] = None
    """A URDF file, relative to this YAML."""
    mjcf: Optional[str] = None
    """An MJCF file, relative to this YAML (its includes and meshes are found as MuJoCo finds them)."""
    palm: Optional[Name] = None
    """The link that is the palm: the hand frame, the root of the hand (what is above it, e.g. a
    wrist or a mount, is left out with its joints). Default: the file's root link."""
    fingers: dict[Name, Name] = {}
    """Finger name -> the link or site at its tip; each finger is the chain of joints from the palm
    to its tip. Default: one finger per leaf link below the palm, named after the leaf."""
    drop: tuple[Name, ...] = ()
    """Imported tendons, actuators or couplings (by the follower joint's name) to leave out."""
    balance_inertia: bool = False
    """Make link inertias that no real body has (a principal moment above the sum of the other two)
    physical as MuJoCo's ``balanceinertia`` does (moments set to their mean), each with a note;
    without it such a model is refused (MuJoCo, and so the MJCF build, cannot use it)."""

    @model_validator(mode="after")
    def _one_file(self) -> "ModelSource":
        if (self.urdf is None) == (self.mjcf is None):
            raise ValueError("give exactly one of 'urdf' or 'mjcf'")
        return self


class HandConfig(Model):
    """A hand: fingers on a generated palm (the paper's Hand), or an imported model (``model``)."""

    name: Name
    """Hand name; the URDF robot name."""
    units: LengthUnit
    """Length unit of every length in this file."""
    angles: AngleUnit
    """Angle unit of every angle in this file."""
    density: Annotated[float, Field(gt=0), B.DENSITY] = 1200.0
    """Material density for inertias [kg/m^3]. Default: printed plastic."""
    frame: Pose = Pose()
    """Pose of the hand frame in the world (hand z along the fingers, palm facing -y)."""
    palm: PalmConfig = PalmConfig()
    model: Optional[ModelSource] = None
    """Import a published URDF or MJCF hand instead of building one from DH fingers; the
    sections below (postures, joints, couplings, actuators, tendons) then add to or replace
    what the file has."""
    fingers: Annotated[tuple[FingerConfig, ...], Field(validate_default=True)] = ()
    """The fingers (DH chains), in order; a hand without ``model`` needs at least one."""
    postures: dict[Name, dict[Name, tuple[Angle, ...]]] = {}
    """Named postures: posture -> finger -> joint angles [angle unit]; fingers left out stay at 0."""
    finger_types: dict[Name, FingerType] = {}
    """Finger types defined by this file, in addition to the built-in ones."""
    styles: dict[Name, PhalanxStyle] = {}
    """Phalanx styles from STL files defined by this file."""
    reference_posture: Optional[Name] = None
    """Posture at which tendons without rest_length/taut_at are just taut, and at which the
    tendon table reports moment arms. Default: all joints at 0 (clipped into their limits)."""
    joint_defaults: JointProps = JointProps()
    """Passive spring and damping of every joint not listed in 'joints'."""
    joints: dict[Name, JointProps] = {}
    """Passive spring and damping per joint, by joint name (e.g. index_j3)."""
    couplings: tuple[Coupling, ...] = ()
    """Joints that follow others (URDF <mimic>), e.g. DIP = 0.8 PIP."""
    actuators: dict[Name, Actuator] = {}
    """Motors; a tendon names its actuator, several tendons may share one."""
    tendons: tuple[Tendon, ...] = ()
    """Tendons and their routing."""

    @field_validator("fingers")
    @classmethod
    def _fingers_or_model(cls, v: tuple[FingerConfig, ...], info: ValidationInfo) -> tuple[FingerConfig, ...]:
        has_model = info.data.get("model") is not None
        if not has_model and not v:
            raise ValueError(f"expected at least 1 finger (a DH chain), got {len(v)}; or give a 'model' to import (urdf or mjcf)")
        if has_model and v:
            raise ValueError("give 'fingers' (a DH hand) or 'model' (an imported one), not both")
        return v
