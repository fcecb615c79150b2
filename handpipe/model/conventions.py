"""Which way a link's frame points, in anatomical words: distal, palmar, across.

A via point is written in its link's frame, and which axis of that frame points toward the palm
differs from link to link (on an index1 finger the abduction link's palmar side is -z, the
phalanges' is +y), which is where a first routing goes wrong without a warning. Here, for every
finger link at the reference posture:

* **distal**: along the finger, from the link's origin toward the fingertip (the tip frame's
  origin; for a link whose origin is the tip's, the last phalanx's direction);
* **palmar**: the direction the fingertip moves when the first flexion joint at or after the link
  flexes (positive flexion curls toward the palm), made perpendicular to distal;
* **across**: distal x palmar (completing a right-handed triad: the radial side of a right hand's
  finger at the hand's default mount).

Each is a unit vector in the link's frame, and named by the frame axis it is closest to
(``+y``, ``-z``). The same directions let a via point be given as ``{link, palmar, distal,
across}`` instead of ``xyz``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Mapping, Sequence, TypeVar

import numpy as np

if TYPE_CHECKING:
    from handpipe.model.resolve_tendons import FingerLike

_AXES = ("x", "y", "z")
#: A finger of either kind (a DH finger or an imported chain).
F = TypeVar("F", bound="FingerLike")


@dataclass(frozen=True)
class LinkAxes:
    """A link's anatomical directions, unit vectors in its own frame."""

    link: str
    distal: np.ndarray
    palmar: np.ndarray
    across: np.ndarray

    def point(self, distal: float, palmar: float, across: float) -> np.ndarray:
        """The link-frame coordinates [m] of a point given by its anatomical offsets [m]."""
        return distal * self.distal + palmar * self.palmar + across * self.across

    @staticmethod
    def axis_name(v: np.ndarray) -> str:
        """The frame axis closest to ``v``: ``+x``, ``-z``, ..."""
        k = int(np.argmax(np.abs(v)))
        return f"{'+' if v[k] >= 0 else '-'}{_AXES[k]}"

    def words(self) -> str:
        """``distal +x, palmar +y, across +z`` (with the exact vector where it is not an axis)."""
        parts = []
        for what in ("distal", "palmar", "across"):
            v = getattr(self, what)
            name = self.axis_name(v)
            exact = np.abs(np.abs(v).max() - 1.0) < 1e-6
            parts.append(f"{what} {name}" + ("" if exact else f" ({' '.join(f'{c:+.2f}' for c in v)})"))
        return ", ".join(parts)


def finger_link_axes(
    fingers: Sequence[F], frames: Callable[[np.ndarray], Mapping[str, np.ndarray]], q: np.ndarray,
    flexion: Callable[[F, int], bool],
) -> dict[str, LinkAxes]:
    """Anatomical directions of every finger link at posture ``q``.

    ``frames(q)``: every link frame (4x4, hand frame); ``flexion(finger, k)``: whether the
    finger's joint k flexes (a DH row's ``motion``; an imported finger: every joint).
    """
    T = frames(q)
    out: dict[str, LinkAxes] = {}
    for f in fingers:
        tip = T[f.tip_name][:3, 3]
        for k, link in enumerate(f.link_names):
            R, o = T[link][:3, :3], T[link][:3, 3]
            distal_w = tip - o
            if np.linalg.norm(distal_w) < 1e-9:  # at the tip: the last phalanx's direction
                distal_w = tip - T[f.link_names[k - 1]][:3, 3] if k else np.array([0.0, 0.0, 1.0])
            distal_w = distal_w / np.linalg.norm(distal_w)
            flex = next((j for j in range(k, f.n_joints) if flexion(f, j)), None)
            palmar_w = np.zeros(3)
            if flex is not None:
                # joint `flex` turns about its link's z (DH and tree convention of handpipe's links: the
                # joint's axis is the child link frame's axis of motion, here read from the frames)
                Tj = T[f.link_names[flex]]
                axis = Tj[:3, :3] @ _joint_axis(f, flex)
                palmar_w = np.cross(axis, tip - Tj[:3, 3])
            palmar_w = palmar_w - (palmar_w @ distal_w) * distal_w
            if np.linalg.norm(palmar_w) < 1e-9:  # no flexion beyond this link: the hand's palm side (-y)
                palmar_w = np.array([0.0, -1.0, 0.0]) - (-distal_w[1]) * distal_w
            palmar_w = palmar_w / np.linalg.norm(palmar_w)
            across_w = np.cross(distal_w, palmar_w)
            out[link] = LinkAxes(link, R.T @ distal_w, R.T @ palmar_w, R.T @ across_w)
    return out


def _joint_axis(f: "FingerLike", k: int) -> np.ndarray:
    """The axis of finger joint k in its child link's frame: z for a DH finger's joints, the
    imported joint's own axis otherwise."""
    axes = getattr(f, "joint_axes", None)
    return np.asarray(axes[k], dtype=float) if axes is not None and len(axes) > k else np.array([0.0, 0.0, 1.0])
