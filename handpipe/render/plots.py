"""Plots of a simulated run: joints, tendons, contacts, tracking error and friction hysteresis, as PNGs.

:func:`run_plots` writes, each file atomically, into ``out_dir``:

=================== ==================================================================================
file                what, and when it is written
=================== ==================================================================================
``joints.png``      joint angle q [deg] vs time, one subplot per finger; the commanded angle q_ref
                    dashed in the same colour. Written when the trajectory has ``q/`` columns. In a
                    tendon-drive run (``mode == "tendon"``) q_ref is not a command (the engine
                    holds it at the start posture), so no dashed line is drawn.
``tendons.png``     tendon tensions [N] vs time (top); actuator pull-ins u [mm], solid, and their
                    commands u_ref [mm], dashed (bottom). Written when the trajectory has any
                    ``tension/`` or ``u/`` column, also when every tension stays 0 (a joint-drive
                    run: the plot then says so); absent for a trajectory without tendon columns.
``contacts.png``    normal contact force [N] vs time of every link whose ``contact/<link>/force``
                    is ever above 0, and their total (black). Written when at least one link ever
                    touches; absent otherwise (no contact columns, or all forces 0). An impact
                    spike far above the rest is clipped off the y range (the peak is annotated);
                    the hold window of the metrics' objects is shaded.
``tracking.png``    tracking error vs time: joint drive, q - q_ref [deg] per joint, one subplot per
                    finger; tendon drive, u - u_ref [mm] per actuator (what a tendon run tracks,
                    as in metrics.json). Absent when the needed columns are missing.
``hysteresis.png``  hands with tendon friction (the trajectory has ``tension_insertion/`` columns):
                    one row per actuator whose pull-in moves, against that pull-in u [mm]: the
                    joint angles [deg] (left; one line style per joint) and, per tendon, the motor
                    (solid) and insertion (dashed) tensions [N]. Red where the actuator pulls in
                    (du/dt > 0), blue where it pays out, the whole trace thin grey underneath
                    (holds, the dead band at a reversal). The tendons of a row are the ones whose
                    tension changes most while its actuator moves (at most
                    :data:`HYSTERESIS_TENDONS`; the trajectory does not say which actuator pulls
                    which tendon; :func:`hysteresis_figure` takes that mapping when it is known).
                    Absent without friction columns or when no actuator moves.
=================== ==================================================================================

Figure titles name the experiment and the hand (``traj.meta``, else ``metrics``).
The same trajectory and metrics give the same bytes: PNGs are saved with
:func:`handpipe.tendon_report._png` (fixed dpi, no timestamp metadata) and the
plots draw nothing that depends on the clock or on the process.

For inspection, ``*_figure`` functions return the matplotlib
:class:`~matplotlib.figure.Figure` before it is saved. Every data line's
``gid`` is the trajectory column it draws (``q/<joint>``, ``q_ref/<joint>``,
``tension/<tendon>``, ``u/<actuator>``, ``u_ref/<actuator>``,
``contact/<link>/force``), or ``contact/total``, ``q-q_ref/<joint>``,
``u-u_ref/<actuator>`` for derived lines; in the hysteresis plot
``hysteresis/<actuator>/<column>/<part>`` with ``<column>`` ``q/<joint>``,
``tension_motor/<tendon>`` or ``tension_insertion/<tendon>`` and ``<part>`` ``pull``,
``release`` or ``trace`` (its x data are then the pull-in [mm], NaN between runs); its y data are in the plotted unit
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
HYSTERESIS = "hysteresis.png"
#: The plots of every run, in the order :func:`run_plots` writes them.
PLOT_NAMES: tuple[str, ...] = (JOINTS, TENDONS, CONTACTS, TRACKING)
#: The plots only a run of a hand with tendon friction gets, written after :data:`PLOT_NAMES`.
FRICTION_PLOT_NAMES: tuple[str, ...] = (HYSTERESIS,)
#: Every plot :func:`run_plots` may write, in the order it writes them.
ALL_PLOT_NAMES: tuple[str, ...] = PLOT_NAMES + FRICTION_PLOT_NAMES
#: The dpi :func:`handpipe.tendon_report._png` saves at; figures are made at it too.
DPI = 110
#: A total contact force peak above this many times its 95th percentile is clipped off the y range.
CLIP_FACTOR = 3.0
#: Hysteresis plot: an actuator whose pull-in spans less than this [m] does not move; at most
#: this many tendons per actuator; the colours of pulling in, paying out and the whole trace.
MOVE_TOL_M = 1e-6
HYSTERESIS_TENDONS = 3
PULL_COLOR = "tab:red"
RELEASE_COLOR = "tab:blue"
TRACE_COLOR = "0.7"
_JOINT_STYLES = ("-", "--", ":", "-.")

_JOINT_NUMBER = re.compile(r"^(.+)_j\d+$")


# ------------------------------------------------------------------- helpers
def _figure(rows: int, cols: int, width: float, height: float, sharex: bool = True):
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


def _note(ax, text: str) -> None:
    ax.text(0.5, 0.75, text, transform=ax.transAxes, ha="center", va="center", fontsize=9,
            bbox={"facecolor": "white", "edgecolor": "0.6", "boxstyle": "round"})


def _grid(n: int) -> tuple[int, int]:
    cols = 1 if n == 1 else 2 if n in (2, 4) else 3
    return math.ceil(n / cols), cols


def _hide_unused(axes, used: int) -> None:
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


def _finger_figure(traj: Trajectory, title: str, ylabel: str, draw) -> Any:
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
def joints_figure(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None, mode: Optional[str] = None):
    """Joint angles [deg] vs time, one subplot per finger, q_ref dashed (not in tendon mode); None without joints."""
    if not traj.joint_names():
        return None
    tendon = _mode(traj, metrics, mode) == "tendon"
    t = traj.time

    def draw(ax, j, color):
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


def tendons_figure(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None):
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


def contacts_figure(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None):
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


def tracking_figure(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None, mode: Optional[str] = None):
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

    def draw(ax, j, color):
        if j in joints:
            err = np.degrees(traj.columns[f"q/{j}"] - traj.columns[f"q_ref/{j}"])
            ax.plot(t, err, color=color, lw=1.1, label=j, gid=f"q-q_ref/{j}")

    err = traj.matrix("q", joints) - traj.matrix("q_ref", joints)
    rms = tracking.get("rms_rad", float(np.sqrt(np.mean(err**2))))
    what = "joint tracking error q - q_ref" + (f", RMS {math.degrees(rms):.3g} deg" if rms is not None else "")
    return _finger_figure(traj, _title(traj, metrics, what), "error [deg]", draw)


def _directions(u: np.ndarray) -> np.ndarray:
    """Per segment between consecutive samples: +1 pulling in, -1 paying out, 0 holding
    (a change below 1e-3 of the largest step counts as holding)."""
    du = np.diff(np.asarray(u, dtype=float))
    if not du.size:
        return np.zeros(0, dtype=int)
    tol = max(1e-3 * float(np.max(np.abs(du))), 1e-15)
    return np.where(du > tol, 1, np.where(du < -tol, -1, 0))


def _branch(x: np.ndarray, y: np.ndarray, d: np.ndarray, sign: int) -> tuple[np.ndarray, np.ndarray]:
    """The samples of the runs of segments in direction ``sign``, runs separated by NaN."""
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    k, n = 0, len(d)
    while k < n:
        if d[k] != sign:
            k += 1
            continue
        start = k
        while k < n and d[k] == sign:
            k += 1
        xs += [x[start : k + 1], np.array([np.nan])]
        ys += [y[start : k + 1], np.array([np.nan])]
    if not xs:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(xs)[:-1], np.concatenate(ys)[:-1]


def _loop(ax, x: np.ndarray, y: np.ndarray, d: np.ndarray, gid: str, ls: str = "-", lw: float = 1.4) -> None:
    """One quantity against the pull-in: the whole trace thin grey, pulling red, paying out blue."""
    ax.plot(x, y, color=TRACE_COLOR, lw=0.8, ls=ls, gid=f"{gid}/trace", zorder=1)
    for sign, color, part in ((1, PULL_COLOR, "pull"), (-1, RELEASE_COLOR, "release")):
        bx, by = _branch(x, y, d, sign)
        if bx.size:
            ax.plot(bx, by, color=color, lw=lw, ls=ls, gid=f"{gid}/{part}", zorder=2)


def _moving_actuators(traj: Trajectory) -> list[str]:
    return [a for a in traj.actuator_names() if np.ptp(traj.columns[f"u/{a}"]) > MOVE_TOL_M]


def _friction_tendons(traj: Trajectory) -> list[str]:
    """Tendons with a ``tension_insertion/`` column, in column order."""
    return [c.split("/", 1)[1] for c in traj.columns if c.startswith("tension_insertion/") and c.count("/") == 1]


def _motor_column(traj: Trajectory, tendon: str) -> str:
    key = f"tension_motor/{tendon}"
    return key if key in traj.columns else f"tension/{tendon}"


def hysteresis_figure(
    traj: Trajectory,
    metrics: Optional[Mapping[str, Any]] = None,
    tendons_of: Optional[Mapping[str, Sequence[str]]] = None,
):
    """Joint angles and motor / insertion tensions vs each moving actuator's pull-in (the
    friction loop; see the module docstring); None without ``tension_insertion/`` columns or
    when no actuator moves.

    ``tendons_of`` maps an actuator to the tendons it pulls (from the hand); without it a row
    shows the tendons whose tension changes most while its actuator moves.
    """
    friction = _friction_tendons(traj)
    acts = _moving_actuators(traj)
    if not friction or not acts:
        return None
    rows: list[tuple[str, list[str]]] = []
    for a in acts:
        u = traj.columns[f"u/{a}"]
        if tendons_of is not None and a in tendons_of:
            chosen = [t for t in tendons_of[a] if t in friction]
        else:
            d = _directions(u)
            moving = np.zeros(len(u), dtype=bool)
            moving[:-1] |= d != 0
            moving[1:] |= d != 0
            spans = {t: float(np.ptp(traj.columns[_motor_column(traj, t)][moving])) for t in friction}
            chosen = [t for t in sorted(friction, key=lambda t: -spans[t]) if spans[t] > 0][:HYSTERESIS_TENDONS]
            chosen = [t for t in friction if t in chosen]  # column order
        rows.append((a, chosen))
    cols = 1 + max(len(c) for _, c in rows)
    from matplotlib.lines import Line2D

    fig, axes = _figure(len(rows), cols, max(3.6 * cols, 7.2), 3.0 * len(rows) + 0.8, sharex=False)
    for r, (a, tendons) in enumerate(rows):
        x = 1e3 * traj.columns[f"u/{a}"]
        d = _directions(x)
        ax = axes[r, 0]
        joints = [j for j in traj.joint_names() if np.ptp(traj.columns[f"q/{j}"]) > 1e-6]
        for k, j in enumerate(joints):
            _loop(ax, x, np.degrees(traj.columns[f"q/{j}"]), d, f"hysteresis/{a}/q/{j}", ls=_JOINT_STYLES[k % len(_JOINT_STYLES)])
        handles = [Line2D([], [], color="0.2", ls=_JOINT_STYLES[k % len(_JOINT_STYLES)], label=j) for k, j in enumerate(joints)]
        handles += [Line2D([], [], color=PULL_COLOR, label="pulling in"), Line2D([], [], color=RELEASE_COLOR, label="paying out")]
        ax.legend(handles=handles, fontsize=6, loc="best")
        if not joints:
            _note(ax, "no joint moves")
        ax.set_title(f"actuator {a}: joint angles", fontsize=9)
        ax.set_ylabel("angle [deg]", fontsize=8)
        for c, t in enumerate(tendons, start=1):
            ax = axes[r, c]
            _loop(ax, x, traj.columns[_motor_column(traj, t)], d, f"hysteresis/{a}/tension_motor/{t}")
            _loop(ax, x, traj.columns[f"tension_insertion/{t}"], d, f"hysteresis/{a}/tension_insertion/{t}", ls="--", lw=1.2)
            ax.legend(handles=[Line2D([], [], color="0.2", label="motor"), Line2D([], [], color="0.2", ls="--", label="insertion")],
                      fontsize=6, loc="best")
            ax.set_title(f"tendon {t}: tension", fontsize=9)
            ax.set_ylabel("tension [N]", fontsize=8)
        for c in range(1 + len(tendons), cols):
            axes[r, c].set_visible(False)
        for c in range(1 + len(tendons)):
            axes[r, c].set_xlabel(f"pull-in u/{a} [mm]", fontsize=8)
            axes[r, c].grid(alpha=0.3)
            axes[r, c].tick_params(labelsize=7)
    fig.suptitle(_title(traj, metrics, "friction hysteresis vs pull-in (red: pulling in, blue: paying out)"), fontsize=10)
    fig.tight_layout()
    return fig


def figure(name: str, traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None):
    """The Figure of plot ``name`` (one of :data:`ALL_PLOT_NAMES`), or None when this run does not get it."""
    makers = {JOINTS: joints_figure, TENDONS: tendons_figure, CONTACTS: contacts_figure, TRACKING: tracking_figure,
              HYSTERESIS: hysteresis_figure}
    if name not in makers:
        raise ValueError(f"unknown plot {name!r}; plots: {', '.join(ALL_PLOT_NAMES)}")
    return makers[name](traj, metrics)


def figures(traj: Trajectory, metrics: Optional[Mapping[str, Any]] = None) -> dict[str, Any]:
    """File name -> Figure of every plot this run gets (the rules of the module docstring)."""
    made = {name: figure(name, traj, metrics) for name in ALL_PLOT_NAMES}
    return {name: fig for name, fig in made.items() if fig is not None}


def render_png(fig) -> bytes:
    """The PNG bytes of ``fig`` (deterministic: see :func:`handpipe.tendon_report._png`)."""
    return _png(fig)


def run_plots(
    traj: Trajectory, metrics: Mapping[str, Any], out_dir: Path, tendons_of: Optional[Mapping[str, Sequence[str]]] = None
) -> list[Path]:
    """Write the plots of the module docstring into ``out_dir``; returns their paths, in :data:`ALL_PLOT_NAMES` order.

    Each PNG is written atomically. A plot of :data:`ALL_PLOT_NAMES` that this run
    does not get is removed from ``out_dir`` if an earlier run left it there,
    so the folder never shows a stale plot next to fresh ones. ``tendons_of`` (actuator ->
    the tendons it pulls, from the hand) picks the tendons of the hysteresis plot's rows.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name in ALL_PLOT_NAMES:
        path = out_dir / name
        fig = hysteresis_figure(traj, metrics, tendons_of) if name == HYSTERESIS else figure(name, traj, metrics)
        if fig is None:
            path.unlink(missing_ok=True)
            continue
        atomic.write_bytes(path, render_png(fig))
        written.append(path)
    return written
