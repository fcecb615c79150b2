"""`handpipe describe`: a hand's link frames in anatomical words and a picture of them.

For every finger link: which of its frame axes points along the finger (distal), toward the
palm (palmar) and across it (:mod:`handpipe.model.conventions`), the joint that moves it and what
that joint does; and a picture of the extended hand with every link's distal (blue) and palmar
(red) direction drawn at its origin, the palm side shaded.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from handpipe.model.resolve import FingerSpec, HandSpec


def describe(hand: HandSpec) -> list[dict[str, Any]]:
    """One row per finger link: finger, link, joint, motion, distal/palmar/across (axis names and vectors)."""
    axes = hand.link_axes()
    rows = []
    for f in hand.fingers:
        for k, link in enumerate(f.link_names):
            a = axes[link]
            motion = f.dh.motion[k] if isinstance(f, FingerSpec) else "joint"
            rows.append({
                "finger": f.name, "link": link, "joint": f.joint_names[k], "motion": motion,
                **{what: a.axis_name(getattr(a, what)) for what in ("distal", "palmar", "across")},
                "vectors": {what: [round(float(c), 6) for c in getattr(a, what)] for what in ("distal", "palmar", "across")},
            })
    return rows


def lines(hand: HandSpec) -> list[str]:
    """The rows of :func:`describe` as text."""
    axes = hand.link_axes()
    out = [f"hand {hand.name!r}: link frames (fingers extended), in each link's own axes; hand frame: z along the "
           "fingers, x across the palm, the palm facing -y. Via points may be given as "
           "{link, palmar, distal, across} instead of xyz."]
    for r in describe(hand):
        out.append(f"  {r['link']:<24} after {r['joint']} ({r['motion']}): {axes[r['link']].words()}")
    return out


def picture(hand: HandSpec) -> bytes:
    """PNG of the extended hand: link origins per finger, each link's distal (blue) and palmar (red) axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lim = hand.joint_limits
    q = np.clip(np.zeros(hand.n_joints), lim[:, 0], lim[:, 1])
    T = {hand.palm_link: np.eye(4), **hand.fk(q)}
    axes = hand.link_axes()
    pts = np.array([T[n][:3, 3] for n in T])
    scale = float(np.ptp(pts, axis=0).max()) or 0.1
    arrow = 0.08 * scale
    fig = plt.figure(figsize=(7.0, 6.0))
    ax = fig.add_subplot(projection="3d")
    for f in hand.fingers:
        chain = [T[n][:3, 3] for n in (*f.link_names, f.tip_name)]
        c = np.array(chain)
        ax.plot(c[:, 0], c[:, 1], c[:, 2], color="0.45", lw=2)
        for link in f.link_names:
            R, o = T[link][:3, :3], T[link][:3, 3]
            for what, colour in (("distal", "tab:blue"), ("palmar", "tab:red")):
                d = R @ getattr(axes[link], what) * arrow
                ax.quiver(o[0], o[1], o[2], d[0], d[1], d[2], color=colour, lw=1.5)
            name = axes[link].axis_name(axes[link].palmar)
            ax.text(*(o + R @ axes[link].palmar * arrow * 1.3), f"{link.split('_')[-1]} {name}", fontsize=6, color="tab:red")
    # The palm side: a translucent plate at the palm's surface (hand frame y < 0).
    x0, x1 = pts[:, 0].min(), pts[:, 0].max()
    z0, z1 = pts[:, 2].min(), pts[:, 2].max()
    y = pts[:, 1].min() - 0.02 * scale
    xx, zz = np.meshgrid([x0, x1], [z0, z1])
    ax.plot_surface(xx, np.full_like(xx, y), zz, color="tab:red", alpha=0.08)
    ax.set_xlabel("x [m] (across)")
    ax.set_ylabel("y [m] (palm at -y)")
    ax.set_zlabel("z [m] (along the fingers)")
    ax.set_title(f"{hand.name}: distal (blue) and palmar (red) axis of every link; label: link, palmar axis", fontsize=8)
    ax.view_init(elev=18, azim=-62)
    mid = (pts.max(axis=0) + pts.min(axis=0)) / 2
    for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
        setter(m - scale / 2, m + scale / 2)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def write_picture(hand: HandSpec, path: Path) -> Path:
    """:func:`picture` written atomically to ``path``."""
    from handpipe import atomic

    atomic.write_bytes(Path(path), picture(hand))
    return Path(path)
