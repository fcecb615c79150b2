"""Friction along a tendon's route, in one place: the capstan law at every contact and Dahl's
law for the direction friction acts in. The statics and the engine both use it.

**Capstan.** Where a tendon turns by an angle ``theta`` [rad] over a contact with friction
coefficient ``mu`` (a pulley, an eyelet, a wrap surface, a Bowden sheath of total bend
``theta``), the tension on the far side is ``T_near exp(-s mu theta)``: it falls away from the
motor when the tendon slides toward the motor (``s = +1``, pulling) and rises when it slides
toward the insertion (``s = -1``, releasing). Along a route the exponents add, so the piece of
tendon after contacts ``1..k`` carries ``T_motor exp(-s sum_k mu_k theta_k)`` and the insertion
``T_motor exp(-s Theta)``, ``Theta`` the sum over the whole route. The angles come from the
geometry at the current posture (:class:`handpipe.model.tendons.TendonKinematics`); joint torques
use the local tension of each piece (``R_eff``). The tension law
(:mod:`handpipe.model.tension_law`) gives the motor-side tension: the stretch is not redistributed
along the tendon (the tensions of its pieces differ by at most the route's loss factor).

**Stick band (Dahl).** The sign ``s`` is a friction state ``sigma`` in [-1, 1] per tendon,
driven by the tendon's sliding displacement ``x`` (positive toward the motor) through Dahl's
law ``d sigma / dx = (sign(dx) - sigma) / delta``, ``delta`` the presliding displacement:
friction that has turned round after a reversal needs a few ``delta`` of sliding (63 % of the
way after ``delta``, 99 % after 2.6 ``delta``... from -1, after ``delta ln(2/0.01)``). While
``|sigma| < 1`` the tendon sticks in between: a motor that reverses moves through a dead band
before the finger follows, and a motor that stops holds its friction (the state does not decay
at rest, unlike a velocity-regularised law). Dahl's law is rate independent, so the statics and
the dynamics share it. The sliding displacement is the mean of the motor's pull-in and the
route's shortening, ``dx = (du - dl) / 2``: both equal it for a taut inextensible tendon, and
the mean keeps the sign right when only one end moves (a motor pulling on a blocked finger, or a
finger pushed open against a stopped motor).

Typical coefficients (for choosing values; measure your own pair): a flexor tendon on its
pulley 0.01-0.07 sliding, 0.03-0.11 at the start of sliding (rabbit flexor tendon and pulley,
"A new friction tester of the flexor tendon", J Biomech 32(10):1131-4, 1999); PTFE on steel
about 0.05-0.1 and a steel cable in an unlined steel sheath 0.15-0.3 (engineering friction
tables). The tendon-sheath model with a capstan loss over the total bend follows Kaneko et al.
(the tendon-sheath transmission of robot fingers, IEEE Trans. Ind. Electron. 39(2), 1992) and
Palli and Melchiorri ("Model and control of tendon-sheath transmission systems", ICRA 2006).
"""

from __future__ import annotations

from typing import overload

import numpy as np
import numpy.typing as npt


def dahl_update(sigma: np.ndarray, dx: np.ndarray, presliding: np.ndarray) -> np.ndarray:
    """Friction states after sliding ``dx`` [m] (positive toward the motor), by Dahl's law with
    presliding displacements ``presliding`` [m], integrated exactly over the displacement:
    ``sigma' = s + (sigma - s) exp(-|dx| / delta)``, ``s = sign(dx)``."""
    s = np.sign(dx)
    return s + (np.asarray(sigma, dtype=float) - s) * np.exp(-np.abs(dx) / presliding)


def sliding(d_pull: np.ndarray, d_length: np.ndarray) -> np.ndarray:
    """A tendon's sliding displacement [m] toward the motor when its own pull-in changes by
    ``d_pull`` [m] and its route length by ``d_length`` [m]: ``(d_pull - d_length) / 2``."""
    return 0.5 * (np.asarray(d_pull, dtype=float) - np.asarray(d_length, dtype=float))


@overload
def capstan(sigma: float, exponent: float) -> float: ...
@overload
def capstan(sigma: np.ndarray, exponent: npt.ArrayLike) -> np.ndarray: ...
@overload
def capstan(sigma: npt.ArrayLike, exponent: np.ndarray) -> np.ndarray: ...
@overload
def capstan(sigma: npt.ArrayLike, exponent: npt.ArrayLike) -> np.ndarray | float: ...
def capstan(sigma: npt.ArrayLike, exponent: npt.ArrayLike) -> np.ndarray | float:
    """Far-side over near-side tension of contacts with capstan exponents ``exponent`` (sum of
    mu theta) in friction states ``sigma``: ``exp(-sigma exponent)``; a number (a numpy float)
    for two numbers, else an array."""
    return np.exp(-np.asarray(sigma, dtype=float) * np.asarray(exponent, dtype=float))


def dissipation(motor: np.ndarray, R: np.ndarray, R_eff: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Power [W] each tendon's friction takes at joint velocities ``qd`` [rad/s] with motor
    tensions ``motor`` [N], moment arms ``R`` and tension-weighted ``R_eff`` (m, n) [m]:
    ``T_motor (R - R_eff) qd``, the sum over the route's pieces of the tension each lost before
    it times its shortening rate. What the motor puts in (``T_motor du/dt``) is this, the
    tendon's elastic power and the work on the joints (``qd . R_eff^T T_motor``) exactly, so
    the run's energy balance closes with it."""
    return np.asarray(motor) * ((np.asarray(R) - np.asarray(R_eff)) @ np.asarray(qd))


def branch_sigma(branch: str | None) -> float:
    """The friction state of a statics branch: "pull" +1, "release" -1, None 0 (no friction)."""
    if branch is None:
        return 0.0
    if branch == "pull":
        return 1.0
    if branch == "release":
        return -1.0
    raise ValueError(f"unknown branch {branch!r}; branches: pull, release")
