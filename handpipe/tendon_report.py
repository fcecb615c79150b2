"""``handpipe tendons``: the tendon table, excursion map, structure report and plots of one hand.

Output folder:

* ``tendons.csv``, ``tendons.json``: as in the build (moment arms at the reference posture).
* ``excursions.csv``: pull-in [m] each tendon needs to be just taut at each named posture,
  one row per posture, columns ``pull/<tendon>``; and ``actuator/<actuator>`` (its first
  tendon to go taut, divided by the gain).
* ``sweeps.csv``: forward statics while each actuator alone pulls from 0 to its range, the
  other tendons slack (their actuators paying out):
  ``actuator, pull_m, q/<joint>..., tension/<tendon>...``.
* ``plots/moment_arms_<finger>.png``: moment arm vs joint angle, per tendon and joint it crosses.
* ``plots/sweep_<actuator>.png``: joint angles vs pull-in (the characterisation curve of a
  tendon-driven finger) and tensions vs pull-in.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handpipe import atomic
from handpipe.compile.tendon_table import CSV_NAME, JSON_NAME, tendon_csv, tendon_json
from handpipe.resolve import HandSpec
from handpipe.statics import Statics
from handpipe.tendons import TendonKinematics

#: Pull range [m] swept for an actuator without a max_pull.
DEFAULT_SWEEP_M = 0.02
MARKER = "excursions.csv"


@dataclass(frozen=True)
class TendonReport:
    """Where ``handpipe tendons`` put its files."""

    out_dir: Path
    files: tuple[Path, ...]
    structure: list


def _csv(rows: list[list[object]]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def sweep_range(statics: Statics, actuator: str) -> float:
    """Pull-in range [m] to sweep: the actuator's max_pull, else the largest posture excursion, else 2 cm."""
    a = statics.hand.tendon_set.actuators[actuator]
    if math.isfinite(a.max_pull):
        return a.max_pull
    ex = [v[actuator] for v in statics.actuator_excursions().values()]
    best = max([e for e in ex if e > 0], default=0.0)
    return best if best > 0 else DEFAULT_SWEEP_M


def sweep(statics: Statics, actuator: str, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward statics while ``actuator`` alone pulls from 0 to its range, every other tendon slack.

    Returns pulls (s,) [m], postures (s, n) [rad], tensions (s, m) [N].
    """
    pulls = np.linspace(0.0, sweep_range(statics, actuator), steps)
    slack = [t.name for t in statics.hand.tendons if t.actuator != actuator]
    qs, fs = [], []
    q0 = None
    for u in pulls:
        res = statics.forward({actuator: float(u)}, q0=q0, slack=slack)
        q0 = res.q  # continuation: start each solve from the last posture
        qs.append(res.q)
        fs.append(res.tensions)
    return pulls, np.array(qs), np.array(fs)


def write_report(hand: HandSpec, out_dir: Path, steps: int = 21) -> TendonReport:
    """Compute and write everything listed in the module docstring (folder replaced atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kin = TendonKinematics(hand)
    statics = Statics(kin)
    lengths, R = kin.evaluate(hand.tendon_set.reference)
    structure = statics.structure()
    files: dict[str, bytes] = {
        CSV_NAME: tendon_csv(hand, lengths, R).encode(),  # type: ignore[arg-type]
        JSON_NAME: tendon_json(hand, lengths, R, structure).encode(),  # type: ignore[arg-type]
    }
    ex = statics.excursions()
    act = statics.actuator_excursions()
    rows: list[list[object]] = [["posture", *(f"pull/{t}" for t in hand.tendon_names), *(f"actuator/{a}" for a in hand.actuator_names)]]
    for name in hand.postures:
        rows.append([name, *(repr(float(v)) for v in ex[name]), *(repr(act[name][a]) for a in hand.actuator_names)])
    files[MARKER] = _csv(rows).encode()

    sweep_rows: list[list[object]] = [
        ["actuator", "pull_m", *(f"q/{j}" for j in hand.joint_names), *(f"tension/{t}" for t in hand.tendon_names)]
    ]
    for a in hand.actuator_names:
        pulls, qs, fs = sweep(statics, a, steps)
        for u, q, f in zip(pulls, qs, fs):
            sweep_rows.append([a, repr(float(u)), *(repr(float(v)) for v in q), *(repr(float(v)) for v in f)])
        files[f"plots/sweep_{a}.png"] = _sweep_plot(plt, hand, a, pulls, qs, fs)
    files["sweeps.csv"] = _csv(sweep_rows).encode()

    for f in hand.fingers:
        png = _moment_arm_plot(plt, hand, kin, f.name)
        if png is not None:
            files[f"plots/moment_arms_{f.name}.png"] = png

    with atomic.staged_dir(out_dir, MARKER) as tmp:
        for rel, data in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
    return TendonReport(out_dir=out_dir, files=tuple(sorted(out_dir / r for r in files)), structure=structure)


def _png(fig) -> bytes:  # type: ignore[no-untyped-def]
    buf = io.BytesIO()
    # No timestamps in the PNG, so the same hand gives the same bytes.
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _sweep_plot(plt, hand: HandSpec, actuator: str, pulls, qs, fs) -> bytes:  # type: ignore[no-untyped-def]
    tendons = [i for i, t in enumerate(hand.tendons) if t.actuator == actuator]
    moved = [j for j in range(hand.n_joints) if np.ptp(qs[:, j]) > 1e-6]
    carrying = [i for i in range(len(hand.tendons)) if fs[:, i].max() > 1e-9]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True)
    for j in moved:
        ax1.plot(pulls * 1e3, np.degrees(qs[:, j]), label=hand.joint_names[j])
    ax1.set_ylabel("joint angle [deg]")
    ax1.set_title(f"{hand.name}: actuator {actuator} pulls ({', '.join(hand.tendons[i].name for i in tendons)})")
    if moved:
        ax1.legend(fontsize=7, ncol=2)
    for i in carrying:
        ax2.plot(pulls * 1e3, fs[:, i], label=hand.tendons[i].name)
    ax2.set_xlabel("pull-in [mm]")
    ax2.set_ylabel("tension [N]")
    if carrying:
        ax2.legend(fontsize=7, ncol=2)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def _moment_arm_plot(plt, hand: HandSpec, kin: TendonKinematics, finger: str) -> bytes | None:  # type: ignore[no-untyped-def]
    f = hand.finger(finger)
    joints = [hand.joint_names.index(j) for j in f.joint_names]
    R0 = kin.moment_arms(hand.tendon_set.reference)
    tendons = [i for i in range(len(hand.tendons)) if np.abs(R0[i, joints]).max() > 0]
    if not tendons:
        return None
    cols = min(len(tendons), 3)
    rows = math.ceil(len(tendons) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.6 * rows), squeeze=False)
    for ax, i in zip(axes.flat, tendons):
        for j in joints:
            if R0[i, j] == 0 and hand.tendons[i].kind == "pulley":
                continue
            lo, hi = hand.joint_limits[j]
            angles = np.linspace(lo, hi, 25)
            Q = np.repeat(hand.tendon_set.reference[None, :], len(angles), axis=0)
            Q[:, j] = angles
            _, R = kin.batch(Q)
            ax.plot(np.degrees(angles), R[:, i, j] * 1e3, label=hand.joint_names[j])
        ax.set_title(hand.tendons[i].name, fontsize=9)
        ax.set_xlabel("joint angle [deg]", fontsize=8)
        ax.set_ylabel("moment arm [mm]", fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(tendons):]:
        ax.set_visible(False)
    fig.tight_layout()
    return _png(fig)
