"""Time plots of a simulated run: joints, tendons, contacts and tracking error, as PNGs.

:func:`run_plots` writes, each file atomically, into ``out_dir``:

================= ==================================================================================
file              what, and when it is written
================= ==================================================================================
``joints.png``    joint angle q [deg] vs time, one subplot per finger; the commanded angle q_ref
                  dashed in the same colour. Written when the trajectory has ``q/`` columns. In a
                  tendon-drive run (``mode == "tendon"``) q_ref is not a command (the engine
                  holds it at the start posture), so no dashed line is drawn.
``tendons.png``   tendon tensions [N] vs time (top); actuator pull-ins u [mm], solid, and their
                  commands u_ref [mm], dashed (bottom). Written when the trajectory has any
                  ``tension/`` or ``u/`` column, also when every tension stays 0 (a joint-drive
                  run: the plot then says so); absent for a trajectory without tendon columns.
``contacts.png``  normal contact force [N] vs time of every link whose ``contact/<link>/force``
                  is ever above 0, and their total (black). Written when at least one link ever
                  touches; absent otherwise (no contact columns, or all forces 0). An impact
                  spike far above the rest is clipped off the y range (the peak is annotated);
                  the hold window of the metrics' objects is shaded.
``tracking.png``  tracking error vs time: joint drive, q - q_ref [deg] per joint, one subplot per
                  finger; tendon drive, u - u_ref [mm] per actuator (what a tendon run tracks,
                  as in metrics.json). Absent when the needed columns are missing.
================= ==================================================================================

Figure titles name the experiment and the hand (``traj.meta``, else ``metrics``).
The same trajectory and metrics give the same bytes: PNGs are saved with
:func:`handpipe.tendon_report._png` (fixed dpi, no timestamp metadata) and the
plots draw nothing that depends on the clock or on the process.

For inspection, ``*_figure`` functions return the matplotlib
:class:`~matplotlib.figure.Figure` before it is saved. Every data line's
``gid`` is the trajectory column it draws (``q/<joint>``, ``q_ref/<joint>``,
``tension/<tendon>``, ``u/<actuator>``, ``u_ref/<actuator>``,
``contact/<link>/force``), or ``contact/total``, ``q-q_ref/<joint>``,
``u-u_ref/<actuator>`` for derived lines; its y data are in the plotted unit
(deg, N, mm) and its x data are ``traj.time``. Figures are made at the dpi
they are saved at (:data:`DPI`), so after layout a Figure's display
coordinates are the pixel coordinates of its PNG (with y counted from the bottom).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from handpipe import atomic
from handpipe.tendon_report import _png
from handpipe.trajectory import Trajectory

JOINTS = "joints.png"
TENDONS = "tendons.png"
CONTACTS = "contacts.png"
TRACKING = "tracking.png"
#: Every plot :func:`run_plots` may write, in the order it writes them.
PLOT_NAMES: tuple[str, ...] = (JOINTS, TENDONS, CONTACTS, TRACKING)
#: The dpi :func:`handpipe.tendon_report._png` saves at; figures are made at it too.
DPI = 110
#: A total contact force peak above this many times its 95th percentile is clipped off the y range.
CLIP_FACTOR = 3.0

_JOINT_NUMBER = re.compile(r"^(.+)_j\d+$")


# ------------------------------------------------------------------- helpers
def _figure(rows: int, cols: int, width: float, height: float, sharex: bool = True):  # type: ignore[no-untyped-def]
    """A pyplot-free Figure (no global state, no display) and its (rows, cols) axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=sharex)
    return fig, axes


def _names(traj: Trajectory, metrics: Optional[Mapping[str, Any]]) -> tuple[str, str]:
    m = metrics or {}
    return (
        str(traj.meta.get("experiment") or m.get("experiment") or "run"),
        str(traj.meta.get("hand") or m.get("hand") or "hand"),
    )


def _mode(traj: Trajectory, metrics: Optional[Mapping[str, Any]], mode: Optional[str]) -> Optional[str]:
    if mode is not None:
        return mode
    return traj.meta.get("mode") or (metrics or {}).get("mode")


def _title(traj: Trajectory, metrics: Optional[Mapping[str, Any]], what: str) -> str:
    exp, hand = _names(traj, metrics)
    return f"{exp} (hand {hand}): {what}"


def finger_groups(joints: Sequence[str], fingers: Sequence[str] = ()) -> dict[str, list[str]]:
    """Joints grouped by finger, groups in order of their first joint.

    A joint belongs to the longest finger name ``f`` in ``fingers`` with the
    joint named ``f_...`` (handpipe names joints ``<finger>_j<k>``); else to
    ``<x>`` when it is named ``<x>_j<k>``; else to the group ``"joints"``.
    """
    by_len = sorted(fingers, key=len, reverse=True)
    out: dict[str, list[str]] = {}
    for j in joints:
        group = next((f for f in by_len if j.startswith(f + "_")), None)
        if group is None:
            m = _JOINT_NUMBER.match(j)
            group = m.group(1) if m else "joints"
        out.setdefault(group, []).append(j)
    return out


def _note(ax, text: str) -> None:  # type: ignore[no-untyped-def]
    ax.text(0.5, 0.75, text, transform=ax.transAxes, ha="center", va="center", fontsize=9,
            bbox={"facecolor": "white", "edgecolor": "0.6", "boxstyle": "round"})


def _grid(n: int) -> tuple[int, int]:
    cols = 1 if n == 1 else 2 if n in (2, 4) else 3
    return math.ceil(n / cols), cols


def _hide_unused(axes, used: int) -> None:  # type: ignore[no-untyped-def]
    flat = list(axes.flat)
    for ax in flat[used:]:
        ax.set_visible(False)
    # The lowest visible subplot of each column gets the time label.
    rows, cols = axes.shape
    for c in range(cols):
        col = [axes[r, c] for r in range(rows) if r * cols + c < used]
        if col:
            col[-1].set_xlabel("time [s]")
            col[-1].xaxis.set_tick_params(labelbottom=True)


def _finger_figure(traj: Trajectory, title: str, ylabel: str, draw) -> Any:  # type: ignore[no-untyped-def]
    groups = finger_groups(traj.joint_names(), traj.finger_tips())
    rows, cols = _grid(len(groups))
    fig, axes = _figure(rows, cols, max(4.4 * cols, 7.2), 2.9 * rows + 0.6)
    for ax, (finger, joints) in zip(axes.flat, groups.items()):
        for k, j in enumerate(joints):
            draw(ax, j, f"C{k % 10}")
        ax.set_title(finger, fontsize=9)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=2 if len(joints) > 3 else 1, loc="best")
    _hide_unused(axes, len(groups))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------- figures
def joints_figure(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None, mode: Optional[str] = None):  # type: ignore[no-untyped-def]
    """Joint angles [deg] vs time, one subplot per finger, q_ref dashed (not in tendon mode); None without joints."""
    if not traj.joint_names():
        return None
    tendon = _mode(traj, metrics, mode) == "tendon"
    t = traj.time

    def draw(ax, j, color):  # type: ignore[no-untyped-def]
        ax.plot(t, np.degrees(traj.columns[f"q/{j}"]), color=color, lw=1.3, label=j, gid=f"q/{j}")
        ref = f"q_ref/{j}"
        if not tendon and ref in traj.columns:
            ax.plot(t, np.degrees(traj.columns[ref]), color=color, lw=1.0, ls="--", label="_" + ref, gid=ref)

    if tendon:
        what = "joint angles (tendon drive: no joint commands)"
    elif any(f"q_ref/{j}" in traj.columns for j in traj.joint_names()):
        what = "joint angles (solid q, dashed commanded q_ref)"
    else:
        what = "joint angles"
    return _finger_figure(traj, _title(traj, metrics, what), "angle [deg]", draw)


def tendons_figure(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None):  # type: ignore[no-untyped-def]
    """Tensions [N] and actuator pull-ins u / commands u_ref [mm] vs time; None without tendon columns."""
    tendons, actuators = traj.tendon_names(), traj.actuator_names()
    if not tendons and not actuators:
        return None
    t = traj.time
    fig, axes = _figure(2, 1, 7.2, 6.2)
    ax1, ax2 = axes[0, 0], axes[1, 0]
    ncol = 1 if max(len(tendons), len(actuators)) <= 6 else 2 if max(len(tendons), len(actuators)) <= 14 else 3
    for k, name in enumerate(tendons):
        ax1.plot(t, traj.columns[f"tension/{name}"], color=f"C{k % 10}", lw=1.2, label=name, gid=f"tension/{name}")
    ax1.set_ylabel("tension [N]")
    if tendons:
        f = traj.matrix("tension", tendons)
        if not np.any(f != 0):
            _note(ax1, "every tension 0 N over the run")
        ax1.legend(fontsize=6, ncol=ncol, loc="upper left")
    else:
        _note(ax1, "no tension columns")
    ax1.set_title("tendon tensions", fontsize=9)
    for k, name in enumerate(actuators):
        color = f"C{k % 10}"
        ax2.plot(t, 1e3 * traj.columns[f"u/{name}"], color=color, lw=1.3, label=name, gid=f"u/{name}")
        ref = f"u_ref/{name}"
        if ref in traj.columns:
            ax2.plot(t, 1e3 * traj.columns[ref], color=color, lw=1.0, ls="--", label="_" + ref, gid=ref)
    ax2.set_ylabel("pull-in [mm]")
    ax2.set_xlabel("time [s]")
    ax2.set_title("actuator pull-in u (solid), command u_ref (dashed)", fontsize=9)
    if actuators:
        ax2.legend(fontsize=6, ncol=ncol, loc="upper left")
        if not np.any(traj.matrix("u", actuators) != 0):
            _note(ax2, "every pull-in 0 mm over the run")
    else:
        _note(ax2, "no actuator columns")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    fig.suptitle(_title(traj, metrics, "tendons"), fontsize=10)
    fig.tight_layout()
    return fig


def touching_links(traj: Trajectory) -> tuple[str, ...]:
    """Links whose normal contact force is above 0 at some sample, in column order."""
    return tuple(l for l in traj.contact_links() if np.any(traj.columns[f"contact/{l}/force"] > 0))


def contacts_figure(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None):  # type: ignore[no-untyped-def]
    """Normal force [N] of every link that ever touches and their total vs time; None if nothing touches."""
    links = touching_links(traj)
    if not links:
        return None
    t = traj.time
    fig, axes = _figure(1, 1, 7.2, 4.2)
    ax = axes[0, 0]
    windows = sorted(
        {
            tuple(o["hold_window_s"])
            for o in ((metrics or {}).get("objects") or {}).values()
            if isinstance(o, Mapping) and o.get("hold_window_s") and len(o["hold_window_s"]) == 2
        }
    )
    for k, (w0, w1) in enumerate(windows):
        ax.axvspan(w0, w1, color="0.85", alpha=0.6, lw=0, label="hold window" if k == 0 else None)
    for k, link in enumerate(links):
        ax.plot(t, traj.columns[f"contact/{link}/force"], color=f"C{k % 10}", lw=1.1, label=link, gid=f"contact/{link}/force")
    total = traj.matrix("contact", [f"{l}/force" for l in traj.contact_links()]).sum(axis=1)
    ax.plot(t, total, color="black", lw=1.6, label="total", gid="contact/total")
    peak_i = int(np.argmax(total))
    peak = float(total[peak_i])
    p95 = float(np.percentile(total, 95))
    if p95 > 0 and peak > CLIP_FACTOR * p95:
        top = 1.5 * p95
        ax.set_ylim(bottom=min(0.0, float(total.min())), top=top)
        ax.annotate(
            f"peak {peak:.4g} N at {t[peak_i]:.3g} s (off scale)",
            xy=(t[peak_i], top), xytext=(6, -14), textcoords="offset points", fontsize=7,
            arrowprops={"arrowstyle": "->", "lw": 0.8},
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("normal force [N]")
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6, ncol=2 if len(links) > 5 else 1, loc="upper right")
    ax.set_title(_title(traj, metrics, "contact normal forces"), fontsize=10)
    fig.tight_layout()
    return fig


def tracking_figure(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None, mode: Optional[str] = None):  # type: ignore[no-untyped-def]
    """Tracking error vs time: q - q_ref [deg] per joint (joint drive) or u - u_ref [mm] (tendon drive); None without the columns."""
    tracking = (metrics or {}).get("tracking") or {}
    t = traj.time
    if _mode(traj, metrics, mode) == "tendon":
        acts = [a for a in traj.actuator_names() if f"u_ref/{a}" in traj.columns]
        if not acts:
            return None
        fig, axes = _figure(1, 1, 7.2, 4.0)
        ax = axes[0, 0]
        for k, a in enumerate(acts):
            err = 1e3 * (traj.columns[f"u/{a}"] - traj.columns[f"u_ref/{a}"])
            ax.plot(t, err, color=f"C{k % 10}", lw=1.2, label=a, gid=f"u-u_ref/{a}")
        ax.axhline(0.0, color="0.4", lw=0.8)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("u - u_ref [mm]")
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6, ncol=2 if len(acts) > 6 else 1, loc="best")
        du = traj.matrix("u", acts) - traj.matrix("u_ref", acts)
        rms = tracking.get("actuator_rms_m", float(np.sqrt(np.mean(du**2))))
        what = "actuator tracking error (tendon drive)" + (f", RMS {1e3 * rms:.3g} mm" if rms is not None else "")
        ax.set_title(_title(traj, metrics, what), fontsize=10)
        fig.tight_layout()
        return fig
    joints = [j for j in traj.joint_names() if f"q_ref/{j}" in traj.columns]
    if not joints:
        return None

    def draw(ax, j, color):  # type: ignore[no-untyped-def]
        if j in joints:
            err = np.degrees(traj.columns[f"q/{j}"] - traj.columns[f"q_ref/{j}"])
            ax.plot(t, err, color=color, lw=1.1, label=j, gid=f"q-q_ref/{j}")

    err = traj.matrix("q", joints) - traj.matrix("q_ref", joints)
    rms = tracking.get("rms_rad", float(np.sqrt(np.mean(err**2))))
    what = "joint tracking error q - q_ref" + (f", RMS {math.degrees(rms):.3g} deg" if rms is not None else "")
    return _finger_figure(traj, _title(traj, metrics, what), "error [deg]", draw)


def figure(name: str, traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None):  # type: ignore[no-untyped-def]
    """The Figure of plot ``name`` (one of :data:`PLOT_NAMES`), or None when this run does not get it."""
    makers = {JOINTS: joints_figure, TENDONS: tendons_figure, CONTACTS: contacts_figure, TRACKING: tracking_figure}
    if name not in makers:
        raise ValueError(f"unknown plot {name!r}; plots: {', '.join(PLOT_NAMES)}")
    return makers[name](traj, metrics)


def figures(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None) -> dict[str, Any]:
    """File name -> Figure of every plot this run gets (the rules of the module docstring)."""
    made = {name: figure(name, traj, metrics) for name in PLOT_NAMES}
    return {name: fig for name, fig in made.items() if fig is not None}


def render_png(fig) -> bytes:  # type: ignore[no-untyped-def]
    """The PNG bytes of ``fig`` (deterministic: see :func:`handpipe.tendon_report._png`)."""
    return _png(fig)


def run_plots(traj: Trajectory, metrics: Mapping[str, Any], out_dir: Path) -> list[Path]:
    """Write the plots of the module docstring into ``out_dir``; returns their paths, in :data:`PLOT_NAMES` order.

    Each PNG is written atomically. A plot of :data:`PLOT_NAMES` that this run
    does not get is removed from ``out_dir`` if an earlier run left it there,
    so the folder never shows a stale plot next to fresh ones.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name in PLOT_NAMES:
        path = out_dir / name
        fig = figure(name, traj, metrics)
        if fig is None:
            path.unlink(missing_ok=True)
            continue
        atomic.write_bytes(path, render_png(fig))
        written.append(path)
    return written
