"""Tendon wrapping (handpipe.model.wrapping.wrap) per call and per row, against baselines timed in the same run.

    .venv/bin/python benchmarks/bench_wrapping.py                      # 200 segments x 15 repeats
    .venv/bin/python benchmarks/bench_wrapping.py --quick              # smoke run
    .venv/bin/python benchmarks/bench_wrapping.py --against e59bdb3    # also time wrapping.py at a git revision

Cases (segments around a radius-20 mm surface, in its frame; the N = 1 cases only ones that wrap):
  (a)-(d) wrap() at N = 1, per call: cylinder / sphere, with a side point / without; what the
          tendon kinematics pay per wrap and posture
  (a0)-(d0) baseline: MuJoCo's mj_tendon on a model with that one tendon (site, wrap geom with or
          without a side site, site), per call, after mj_kinematics + mj_comPos (not timed): the
          compiled engine's wrap, with its tendon Jacobian
  (n1)    baseline: np.linalg.norm of the (1, 3) segment p1 - p0, per call (a straight tendon)
  (e), (f) wrap() at N = 1000, per row: one call holding 1000 different wraps (three radii, a third
          with a side point, random endpoints, about half of them wrapping), cylinder / sphere
  (n1000) baseline: np.linalg.norm of the (1000, 3) segments, per row
  (a*)... with --against REV: the same cases with handpipe/model/wrapping.py as of REV (from git)
"""

from __future__ import annotations

import argparse
import importlib.util
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402

R = 0.02  # the wrap radius of the N = 1 cases [m]
SIDE = (0.0, 2.5 * R, 0.004)  # the side point (site) of the side-point cases, in the wrap frame


def wrapping_segments(wrap, kind: str, side, count: int, rng) -> list[tuple[np.ndarray, np.ndarray]]:  # type: ignore[no-untyped-def]
    """`count` random (1, 3) segment end points in a box around the surface that wrap."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    while len(out) < count:
        p0, p1 = rng.uniform(-3 * R, 3 * R, (2, 256, 3))
        act = wrap(kind, p0, p1, R, side).active
        out += [(p0[i : i + 1], p1[i : i + 1]) for i in np.flatnonzero(act)]
    return out[:count]


def mixed_batch(kind: str, n: int, rng):  # type: ignore[no-untyped-def]
    """n different wraps for one call: radii 12, 20, 34 mm, a third with a side point."""
    radius = rng.choice([0.6 * R, R, 1.7 * R], n)
    p0 = rng.uniform(-3, 3, (n, 3)) * radius[:, None]
    p1 = rng.uniform(-3, 3, (n, 3)) * radius[:, None]
    side = rng.normal(size=(n, 3))
    side *= (rng.uniform(1.05, 3.0, n) * radius / np.linalg.norm(side, axis=1))[:, None]
    side[rng.uniform(size=n) < 2 / 3] = np.nan
    return p0, p1, radius, side


def mujoco_one_wrap(kind: str, with_side: bool):  # type: ignore[no-untyped-def]
    """(mj_tendon call, set endpoints) for a model with one tendon site - geom (- sidesite) - site."""
    import mujoco

    size = f"{R} 0.05" if kind == "cylinder" else f"{R}"
    slide = "".join(f'<joint type="slide" axis="{a}"/>' for a in ("1 0 0", "0 1 0", "0 0 1"))
    mover = '<geom size="0.001" contype="0" conaffinity="0"/>'
    sidesite = ' sidesite="side"' if with_side else ""
    xml = f"""
<mujoco>
  <worldbody>
    <geom name="wrap" type="{kind}" size="{size}" contype="0" conaffinity="0"/>
    <site name="side" pos="{' '.join(map(str, SIDE))}"/>
    <body>{slide}{mover}<site name="s0"/></body>
    <body>{slide}{mover}<site name="s1"/></body>
  </worldbody>
  <tendon><spatial><site site="s0"/><geom geom="wrap"{sidesite}/><site site="s1"/></spatial></tendon>
</mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)

    def place(p0, p1):  # type: ignore[no-untyped-def]
        d.qpos[:] = np.concatenate([p0[0], p1[0]])
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)

    def tendon():  # type: ignore[no-untyped-def]
        mujoco.mj_tendon(m, d)

    return m, d, place, tendon


def mujoco_per_call_us(place, tendon, segments, repeats: int) -> list[float]:  # type: ignore[no-untyped-def]
    """Per-call times [us] of mj_tendon alone, the placement of the sites not timed."""
    out = []
    for _ in range(repeats):
        total = 0
        with C.no_gc():
            for p0, p1 in segments:
                place(p0, p1)
                t0 = C.now_ns()
                tendon()
                total += C.now_ns() - t0
        out.append(total / 1e3 / len(segments))
    return out


def load_at(rev: str):  # type: ignore[no-untyped-def]
    """handpipe/model/wrapping.py as of git revision `rev`, as a module."""
    src = subprocess.run(
        ["git", "show", f"{rev}:handpipe/model/wrapping.py"], cwd=C.ROOT, capture_output=True, text=True, check=True
    ).stdout
    path = Path(tempfile.mkdtemp(prefix="handpipe-bench-wrapping-")) / "wrapping_at_rev.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("wrapping_at_rev", path)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--segments", type=int, default=200, help="segments per N = 1 case (default 200)")
    p.add_argument("--rows", type=int, default=1000, help="rows of the batched cases (default 1000)")
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--against", metavar="REV", help="also time handpipe/model/wrapping.py as of this git revision")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", metavar="PATH")
    a = p.parse_args(argv)
    if a.quick:
        a.segments, a.repeats = 30, 3

    from handpipe.model import wrapping

    impls = [("", wrapping)] + ([(f" at {a.against}", load_at(a.against))] if a.against else [])
    rng = np.random.default_rng(0)
    side = np.array(SIDE)
    single = [("a", "cylinder", True), ("b", "cylinder", False), ("c", "sphere", True), ("d", "sphere", False)]
    segs = {key: wrapping_segments(wrapping.wrap, kind, side if s else None, a.segments, rng) for key, kind, s in single}
    batch = {kind: mixed_batch(kind, a.rows, rng) for kind in ("cylinder", "sphere")}

    # Warm up (imports, first-call caches), then time each case.
    rows = []
    t_mj = {}
    for key, kind, s in single:
        _, _, place, tendon = mujoco_one_wrap(kind, s)
        t_mj[key] = C.median(mujoco_per_call_us(place, tendon, segs[key], a.repeats))
    t_n1 = C.median(C.per_call_us(lambda p0, p1: np.linalg.norm(p1 - p0, axis=-1), segs["a"], a.repeats, star=True))
    p0b, p1b = batch["cylinder"][:2]
    t_n1000 = C.median(C.per_call_us(lambda: np.linalg.norm(p1b - p0b, axis=-1), [()] * 20, a.repeats, star=True)) / a.rows

    for suffix, mod in impls:
        star = "*" if suffix else ""
        for key, kind, s in single:
            sd = side if s else None
            args = [(kind, p0, p1, R, sd) for p0, p1 in segs[key]]
            mod.wrap(*args[0])
            t = C.per_call_us(mod.wrap, args, a.repeats, star=True)
            label = f"({key}{star}) {kind}, {'side point' if s else 'no side point'}, N = 1{suffix}"
            rows.append([label, C.median(t), "us/call", C.median(t) / t_mj[key], f"vs ({key}0); {C.spread(t)}"])
        for key, kind in (("e", "cylinder"), ("f", "sphere")):
            bp0, bp1, brad, bside = batch[kind]
            if suffix:  # an API with one radius per call, side points for all rows or none
                groups = []
                for r in np.unique(brad):
                    for has in (True, False):
                        sel = (brad == r) & (~np.isnan(bside[:, 0]) == has)
                        groups.append((kind, bp0[sel], bp1[sel], float(r), bside[sel] if has else None))

                def run(groups=groups, mod=mod):  # type: ignore[no-untyped-def]
                    for g in groups:
                        mod.wrap(*g)

                note = f"({len(groups)} calls: per radius, with / without side points)"
                t = [x / a.rows for x in C.per_call_us(run, [()], a.repeats, star=True)]
            else:
                mod.wrap(kind, bp0, bp1, brad, bside)
                t = [x / a.rows for x in C.per_call_us(mod.wrap, [(kind, bp0, bp1, brad, bside)] * 5, a.repeats, star=True)]
                note = ""
            active = wrapping.wrap(kind, bp0, bp1, brad, bside).active.mean()
            label = f"({key}{star}) {kind}, {a.rows} mixed wraps in one call, per row{suffix}"
            rows.append([label, C.median(t), "us/row", C.median(t) / t_n1000, f"vs (n1000); {active:.0%} wrap {note}".rstrip()])
    for key, kind, s in single:
        rows.append([f"({key}0) MuJoCo mj_tendon, one {kind} wrap{', side site' if s else ''}", t_mj[key], "us/call", 1.0, ""])
    rows.append(["(n1) np.linalg.norm(p1 - p0), N = 1", t_n1, "us/call", None, "straight segment"])
    rows.append([f"(n1000) np.linalg.norm(p1 - p0), N = {a.rows}", t_n1000, "us/row", 1.0, "straight segments"])

    env = C.environment()
    cmd = shlex.join([".venv/bin/python", "benchmarks/bench_wrapping.py", *(sys.argv[1:] if argv is None else argv)])
    print(f"$ {cmd}")
    print(C.format_environment(env))
    print(f"{a.segments} segments per N = 1 case, {a.rows} rows per batch, {a.repeats} repeats; medians\n")
    print(C.table(
        ["case", "median", "unit", "ratio", "note"],
        [[r[0], f"{r[1]:.3f}", r[2], f"{r[3]:.1f}x" if r[3] is not None else "", r[4]] for r in rows],
        align="lrlrl",
    ))
    C.write_json(a.json, {"command": cmd, "environment": env, "rows": [dict(zip(["case", "value", "unit", "ratio", "note"], r)) for r in rows]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
