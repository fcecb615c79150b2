"""Trajectory contract: validation, interpolation, Parquet/CSV round trips, other readers, determinism, atomicity."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from handpipe.errors import ConfigError
from handpipe.trajectory import (
    Trajectory,
    TrajectoryError,
    build_trajectory,
    read_csv,
    read_parquet,
    write_csv,
    write_parquet,
)

ROOT = Path(__file__).resolve().parent.parent

# The same construction runs in this process and in the subprocesses of the determinism test.
MAKE_SOURCE = textwrap.dedent(
    '''
    import numpy as np
    from handpipe.trajectory import build_trajectory

    def make(n=50):
        t = np.linspace(0.0, 0.98, n)
        half = np.pi * t / 4  # half angle of a rotation about z
        force = np.where(np.sin(7 * t) > 0, 2.0 + np.cos(3 * t), 0.0)
        point = np.where(force > 0, 0.01 * np.sin(5 * t), np.nan)
        return build_trajectory(
            t,
            {
                "q": {"index_j1": 0.3 * np.sin(2 * t), "index_j2": 0.1 + 0.2 * t, "thumb_j1": -0.5 * t**2},
                "qd": {"index_j1": 0.6 * np.cos(2 * t), "index_j2": np.full(n, 0.2), "thumb_j1": -t},
                "q_ref": {"index_j1": 0.3 * np.sin(2 * t + 0.1)},
                "tau": {"index_j1": 0.01 * t},
                "tension": {"index_fdp": 5.0 + t, "index_ext": 1.0 + 0.5 * t},
                "length": {"index_fdp": 0.2 - 0.01 * t},
                "u": {"close": 0.004 * t},
                "u_ref": {"close": 0.005 * t},
                "object": {"cube": {"x": 0.1 + 0 * t, "y": 0.02 * t, "z": 0.05 - 0.01 * t,
                                    "qx": 0 * t, "qy": 0 * t, "qz": np.sin(half), "qw": np.cos(half)}},
                "contact": {"index_l2": {"force": force, "x": point, "y": 0.5 * point, "z": 0.2 * point}},
                "tip": {"index": {"x": 0.09 + 0.001 * t, "y": 0 * t, "z": 0.1 - 0.002 * t}},
            },
            {"hand": "human_hand", "experiment": "grasp cube", "handpipe_version": "0.1.0",
             "units": '{"q": "rad", "tension": "N"}', "seed": "7", "note": "Müller, commas, \\"quotes\\"\\nnew line"},
        )
    '''
)
_ns: dict = {}
exec(MAKE_SOURCE, _ns)
make = _ns["make"]


@pytest.fixture()
def traj() -> Trajectory:
    return make()


def assert_same(a: Trajectory, b: Trajectory) -> None:
    """Exact equality, bit for bit (NaN in the same places), column order and meta included."""
    assert list(a.columns) == list(b.columns)
    assert a.time.tobytes() == b.time.tobytes()
    for k in a.columns:
        assert a.columns[k].dtype == b.columns[k].dtype == np.float64, k
        assert a.columns[k].tobytes() == b.columns[k].tobytes(), k
    assert dict(a.meta) == dict(b.meta)
    assert a == b


# ------------------------------------------------------------------ structure


def test_helpers_names_and_matrix(traj):
    assert len(traj) == 50
    assert traj.joint_names() == ("index_j1", "index_j2", "thumb_j1")
    assert traj.tendon_names() == ("index_fdp", "index_ext")
    assert traj.actuator_names() == ("close",)
    assert traj.object_names() == ("cube",)
    assert traj.contact_links() == ("index_l2",)
    assert traj.finger_tips() == ("index",)
    q = traj.matrix("q")
    assert q.shape == (50, 3)
    np.testing.assert_array_equal(q[:, 1], 0.1 + 0.2 * traj.time)
    np.testing.assert_array_equal(traj.matrix("q", ["thumb_j1", "index_j1"])[:, 0], -0.5 * traj.time**2)
    assert traj.matrix("object/cube", ["x", "y", "z"]).shape == (50, 3)
    assert traj.matrix("tip/index").shape == (50, 3)
    with pytest.raises(KeyError, match="q/ring_j1"):
        traj.matrix("q", ["ring_j1"])
    with pytest.raises(ValueError, match="valid prefixes"):
        traj.matrix("qq")
    assert list(traj.columns)[:4] == ["q/index_j1", "q/index_j2", "q/thumb_j1", "qd/index_j1"]


def test_arrays_are_read_only_copies():
    src = np.array([0.0, 1.0, 2.0])
    tr = Trajectory(np.array([0.0, 1.0, 2.0]), {"q/a": src}, {"k": "v"})
    src[0] = 99.0
    assert tr.columns["q/a"][0] == 0.0
    with pytest.raises(ValueError):
        tr.columns["q/a"][0] = 5.0
    with pytest.raises(ValueError):
        tr.time[0] = 5.0
    with pytest.raises(TypeError):
        tr.columns["q/b"] = src  # type: ignore[index]


# ------------------------------------------------------------------ validation


def test_time_must_increase_strictly():
    with pytest.raises(ValueError, match=r"strictly increasing: time\[2\] = 1.0 <= time\[1\] = 1.0"):
        Trajectory([0.0, 1.0, 1.0], {"q/a": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="strictly increasing"):
        build_trajectory([0.0, 2.0, 1.0], {"q": {"a": [0.0, 0.0, 0.0]}})


def test_ragged_columns_are_refused():
    with pytest.raises(ValueError, match=r"q/b: has shape \(2,\), expected \(3,\)"):
        build_trajectory([0.0, 1.0, 2.0], {"q": {"a": [0.0, 1.0, 2.0], "b": [0.0, 1.0]}})


def test_unknown_prefix_lists_the_valid_ones():
    with pytest.raises(ValueError) as err:
        build_trajectory([0.0, 1.0], {"angle": {"index_j1": [0.0, 1.0]}})
    assert "unknown column group 'angle'; valid prefixes: q, qd, q_ref, tau, tension, tension_motor, tension_insertion, friction_state, length, u, u_ref, object, base, contact, tip" in str(err.value)
    with pytest.raises(ValueError, match="unknown column name 'angle/index_j1'; valid prefixes: q, qd, q_ref"):
        Trajectory([0.0, 1.0], {"angle/index_j1": [0.0, 1.0]})
    with pytest.raises(ValueError, match="unknown field 'w' of group 'tip'"):
        Trajectory([0.0, 1.0], {"tip/index/w": [0.0, 1.0]})
    with pytest.raises(ValueError, match="unknown column name 'q/'"):
        Trajectory([0.0, 1.0], {"q/": [0.0, 1.0]})
    with pytest.raises(ValueError, match="'time' is the time axis"):
        Trajectory([0.0, 1.0], {"time": [0.0, 1.0]})


def test_nan_in_q_is_refused_but_allowed_in_contact_points():
    with pytest.raises(ValueError, match=r"q/index_j1\[1\]: value nan is not finite"):
        build_trajectory([0.0, 1.0, 2.0], {"q": {"index_j1": [0.0, np.nan, 1.0]}})
    with pytest.raises(ValueError, match="contact/index_l2/force"):
        build_trajectory([0.0, 1.0], {"contact": {"index_l2": {"force": [np.nan, 1.0]}}})
    with pytest.raises(ValueError, match="finite or NaN"):
        build_trajectory([0.0, 1.0], {"contact": {"l": {"force": [0, 1], "x": [np.inf, 0], "y": [0, 0], "z": [0, 0]}}})
    ok = build_trajectory([0.0, 1.0], {"contact": {"l": {"force": [0, 1], "x": [np.nan, 0], "y": [np.nan, 0], "z": [np.nan, 0]}}})
    assert math.isnan(ok.columns["contact/l/x"][0])


def test_all_problems_are_reported_together():
    with pytest.raises(TrajectoryError) as err:
        Trajectory([0.0, 1.0, 1.0], {"q/a": [1.0, np.nan, 2.0], "q/b": [1.0, 2.0], "bad": [1.0, 2.0, 3.0]})
    cols = [p.column for p in err.value.problems]
    assert cols == ["time", "q/a", "q/b", "bad"]


def test_quaternions_and_positions_come_in_complete_sets():
    z = [0.0, 0.0]
    with pytest.raises(ValueError, match="object/cube/qw"):
        build_trajectory([0.0, 1.0], {"object": {"cube": {"x": z, "y": z, "z": z, "qx": z, "qy": z, "qz": [1.0, 1.0]}}})
    with pytest.raises(ValueError, match="norm 2.0"):
        build_trajectory([0.0, 1.0], {"object": {"cube": {"x": z, "y": z, "z": z, "qx": z, "qy": z, "qz": z, "qw": [1.0, 2.0]}}})
    with pytest.raises(ValueError, match="lacks tip/index/z"):
        build_trajectory([0.0, 1.0], {"tip": {"index": {"x": z, "y": z}}})
    with pytest.raises(ValueError, match="without its force column"):
        build_trajectory([0.0, 1.0], {"contact": {"l": {"x": z, "y": z, "z": z}}})


def test_meta_must_be_strings():
    with pytest.raises(ValueError, match=r"meta\['seed'\] must be a str, got int"):
        Trajectory([0.0], {"q/a": [0.0]}, {"seed": 7})


# --------------------------------------------------------------- interpolation


def test_at_against_hand_computed_interpolation():
    tr = build_trajectory([0.0, 0.5, 1.5], {"q": {"a": [0.0, 1.0, -1.0], "b": [2.0, 4.0, 4.0]}})
    # Between samples: a + (t - t0)/(t1 - t0) * (b - a).
    assert tr.at(0.25) == {"q/a": 0.5, "q/b": 3.0}
    assert tr.at(1.0) == {"q/a": 0.0, "q/b": 4.0}
    assert tr.at(0.875) == {"q/a": 1.0 + 0.375 * (-2.0), "q/b": 4.0}  # = 0.25
    assert tr.at(0.875)["q/a"] == 0.25
    # At samples: the sample itself; outside: clamped to the ends.
    assert tr.at(0.5) == {"q/a": 1.0, "q/b": 4.0}
    assert tr.at(-3.0) == {"q/a": 0.0, "q/b": 2.0}
    assert tr.at(10.0) == {"q/a": -1.0, "q/b": 4.0}
    with pytest.raises(ValueError):
        tr.at(float("nan"))


def test_sample_against_hand_computed_interpolation():
    tr = build_trajectory([0.0, 0.5, 1.5], {"q": {"a": [0.0, 1.0, -1.0]}, "u": {"close": [0.0, 0.002, 0.004]}}, {"k": "v"})
    s = tr.sample([-1.0, 0.1, 0.5, 1.0, 1.2, 2.0])
    np.testing.assert_array_equal(s.time, [-1.0, 0.1, 0.5, 1.0, 1.2, 2.0])
    np.testing.assert_allclose(s.columns["q/a"], [0.0, 0.2, 1.0, 0.0, -0.4, -1.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(s.columns["u/close"], [0.0, 0.0004, 0.002, 0.003, 0.0034, 0.004], rtol=0, atol=1e-18)
    assert dict(s.meta) == {"k": "v"}
    # Resampling at the own sample times gives the trajectory back exactly.
    assert tr.sample(tr.time) == tr
    with pytest.raises(ValueError, match="strictly increasing"):
        tr.sample([0.0, 0.0])


def test_interpolation_of_quaternions_and_contact_points():
    tr = build_trajectory(
        [0.0, 1.0, 2.0],
        {
            "object": {"cube": {"x": [0, 1, 2], "y": [0, 0, 0], "z": [0, 0, 0],
                                "qx": [0, 0, 0], "qy": [0, 0, 0], "qz": [0, 1, -1], "qw": [1, 0, 0]}},
            "contact": {"l": {"force": [0, 2, 4], "x": [np.nan, 1, 3], "y": [np.nan, 1, 3], "z": [np.nan, 1, 3]}},
        },
    )
    v = tr.at(0.5)
    assert v["object/cube/x"] == 0.5
    # Halfway between identity and 180 deg about z: 90 deg about z, unit norm.
    assert v["object/cube/qz"] == pytest.approx(math.sqrt(0.5), abs=1e-15)
    assert v["object/cube/qw"] == pytest.approx(math.sqrt(0.5), abs=1e-15)
    # (0,0,1,0) and (0,0,-1,0) are the same rotation: no detour through a zero quaternion.
    v = tr.at(1.5)
    assert (v["object/cube/qz"], v["object/cube/qw"]) == (1.0, 0.0)
    # Identity to -(90 deg about z): the shorter arc's midpoint is +45 deg about z.
    c, s_ = math.cos(math.pi / 4), math.sin(math.pi / 4)
    turn = build_trajectory([0.0, 1.0], {"object": {"o": {"x": [0, 0], "y": [0, 0], "z": [0, 0],
                                                          "qx": [0, 0], "qy": [0, 0], "qz": [0, -s_], "qw": [1, -c]}}})
    v = turn.at(0.5)
    assert v["object/o/qz"] == pytest.approx(math.sin(math.pi / 8), abs=1e-15)
    assert v["object/o/qw"] == pytest.approx(math.cos(math.pi / 8), abs=1e-15)
    assert turn.at(1.0)["object/o/qw"] == -c  # the stored sample, sign included
    assert math.isnan(tr.at(0.5)["contact/l/x"])  # next to a no-contact sample
    # A sample's own values, even when its neighbour is NaN (contact starts at the last sample).
    late = build_trajectory([0.0, 1.0], {"contact": {"l": {"force": [0, 1], "x": [np.nan, 3], "y": [np.nan, 4], "z": [np.nan, 5]}}})
    assert late.at(1.0)["contact/l/x"] == 3.0
    assert late.sample([0.0, 0.5, 1.0]).columns["contact/l/z"][2] == 5.0
    assert tr.at(1.5)["contact/l/x"] == 2.0
    assert tr.at(1.0)["contact/l/x"] == 1.0
    assert tr.at(1.5)["contact/l/force"] == 3.0


# ------------------------------------------------------------------ Parquet


def test_parquet_round_trip_is_exact(traj, tmp_path):
    path = tmp_path / "run" / "traj.parquet"
    write_parquet(traj, path)
    back = read_parquet(path)
    assert_same(traj, back)
    assert np.isnan(back.columns["contact/index_l2/x"]).any()  # the NaNs survived as NaN
    assert back.meta["note"] == 'Müller, commas, "quotes"\nnew line'


def test_parquet_is_readable_by_pyarrow_directly(traj, tmp_path):
    path = tmp_path / "traj.parquet"
    write_parquet(traj, path)
    table = pq.read_table(path)
    assert table.column_names == ["time", *traj.columns]
    assert table.schema.field("q/index_j1").type == pa.float64()
    np.testing.assert_array_equal(table.column("q/index_j1").to_numpy(), 0.3 * np.sin(2 * traj.time))
    np.testing.assert_array_equal(table.column("time").to_numpy(), np.linspace(0.0, 0.98, 50))
    meta = {k.decode(): v.decode() for k, v in table.schema.metadata.items()}
    assert meta["hand"] == "human_hand"
    assert meta["seed"] == "7"
    assert json.loads(meta["units"]) == {"q": "rad", "tension": "N"}
    assert meta["handpipe.trajectory"] == "1"
    assert pq.ParquetFile(path).metadata.num_rows == 50


def test_parquet_bytes_are_identical_across_processes(traj, tmp_path):
    script = MAKE_SOURCE + textwrap.dedent(
        """
        import sys
        from pathlib import Path
        from handpipe.trajectory import write_parquet
        write_parquet(make(), Path(sys.argv[1]))
        """
    )
    outs = []
    for i, seed in enumerate(("0", "12345")):
        out = tmp_path / f"p{i}.parquet"
        env = {**os.environ, "PYTHONHASHSEED": seed}
        subprocess.run([sys.executable, "-c", script, str(out)], check=True, cwd=ROOT, env=env, timeout=120)
        outs.append(out.read_bytes())
    here = tmp_path / "here.parquet"
    write_parquet(traj, here)
    assert outs[0] == outs[1]
    assert outs[0] == here.read_bytes()
    # The only version stamp in the file: the writer library (pyarrow's parquet-cpp) and its version.
    assert pq.ParquetFile(here).metadata.created_by.startswith("parquet-cpp-arrow version ")


def test_other_parquet_files_are_accepted(tmp_path):
    """A file written by another tool: int time, float32 column, a null contact point, no handpipe key."""
    table = pa.table(
        {
            "time": pa.array([0, 1, 2], type=pa.int64()),
            "q/a": pa.array([0.5, 1.5, 2.5], type=pa.float32()),
            "contact/l/force": [0.0, 1.0, 0.0],
            "contact/l/x": [None, 0.1, None],
            "contact/l/y": [None, 0.2, None],
            "contact/l/z": [None, 0.3, None],
        },
        metadata={"hand": "gripper"},
    )
    pq.write_table(table, tmp_path / "x.parquet")
    tr = read_parquet(tmp_path / "x.parquet")
    np.testing.assert_array_equal(tr.time, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(tr.columns["q/a"], [0.5, 1.5, 2.5])
    assert math.isnan(tr.columns["contact/l/x"][0]) and tr.columns["contact/l/x"][1] == 0.1
    assert dict(tr.meta) == {"hand": "gripper"}


def test_corrupt_parquet_names_the_file(traj, tmp_path):
    garbage = tmp_path / "garbage.parquet"
    garbage.write_bytes(b"PAR1 this is not parquet at all" * 4)
    with pytest.raises(ConfigError, match=r"garbage\.parquet: .*not a readable Parquet file"):
        read_parquet(garbage)

    good = tmp_path / "good.parquet"
    write_parquet(traj, good)
    data = good.read_bytes()
    truncated = tmp_path / "truncated.parquet"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigError, match=r"truncated\.parquet: .*not a readable Parquet file"):
        read_parquet(truncated)

    # A flipped byte in the data pages: caught by the page checksums / zstd frame checks.
    chunk = pq.ParquetFile(good).metadata.row_group(0).column(1)  # q/index_j1
    flipped = bytearray(data)
    flipped[chunk.data_page_offset + chunk.total_compressed_size - 1] ^= 0xFF  # last byte of its compressed page
    bad = tmp_path / "flipped.parquet"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(ConfigError, match=r"flipped\.parquet: <document>: not a readable Parquet file \(OSError: could not verify page integrity"):
        read_parquet(bad)

    with pytest.raises(ConfigError, match=r"missing\.parquet: .*no such trajectory file"):
        read_parquet(tmp_path / "missing.parquet")


def test_parquet_without_time_or_with_bad_data_names_the_file(tmp_path):
    pq.write_table(pa.table({"q/a": [0.0, 1.0]}), tmp_path / "notime.parquet")
    with pytest.raises(ConfigError, match=r"notime\.parquet: <document>: has no 'time' column; columns: q/a"):
        read_parquet(tmp_path / "notime.parquet")
    pq.write_table(pa.table({"time": [0.0, 1.0], "q/a": ["x", "y"]}), tmp_path / "text.parquet")
    with pytest.raises(ConfigError, match=r"text\.parquet: q/a: has type string"):
        read_parquet(tmp_path / "text.parquet")
    pq.write_table(pa.table({"time": [0.0, 1.0], "q/a": [0.0, float("nan")]}), tmp_path / "nan.parquet")
    with pytest.raises(ConfigError, match=r"nan\.parquet: q/a: row 1: value nan is not finite"):
        read_parquet(tmp_path / "nan.parquet")
    pq.write_table(pa.table({"time": [0.0, 1.0], "joint/a": [0.0, 1.0]}), tmp_path / "prefix.parquet")
    with pytest.raises(ConfigError, match=r"prefix\.parquet: joint/a: unknown column name"):
        read_parquet(tmp_path / "prefix.parquet")


def test_failed_parquet_write_leaves_nothing(traj, tmp_path, monkeypatch):
    target = tmp_path / "out" / "traj.parquet"
    real = pq.write_table

    def half_then_fail(table, where, **kw):
        real(table.slice(0, 10), where, **kw)  # some bytes reach the sink, then the writer dies
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(pq, "write_table", half_then_fail)
    with pytest.raises(OSError, match="simulated"):
        write_parquet(traj, target)
    assert not target.exists()
    assert not target.parent.exists() or list(target.parent.iterdir()) == []


def test_failed_overwrite_keeps_the_old_file_and_no_temp(traj, tmp_path, monkeypatch):
    target = tmp_path / "traj.parquet"
    write_parquet(traj, target)
    before = target.read_bytes()

    def fail_replace(src, dst):
        raise OSError("rename failed (simulated)")

    monkeypatch.setattr(os, "replace", fail_replace)
    with pytest.raises(OSError, match="simulated"):
        write_parquet(traj.sample(traj.time[:5]), target)
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.parquet"]


# ---------------------------------------------------------------------- CSV


def test_csv_round_trip_is_exact(traj, tmp_path):
    path = tmp_path / "traj.csv"
    write_csv(traj, path)
    back = read_csv(path)
    assert_same(traj, back)


def test_csv_is_readable_by_other_tools(traj, tmp_path):
    path = tmp_path / "traj.csv"
    write_csv(traj, path)
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("# handpipe trajectory v1, meta: ")
    assert json.loads(lines[0].split("meta: ", 1)[1]) == dict(traj.meta)

    with path.open(newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
    assert rows[0] == ["time", *traj.columns]
    assert len(rows) == 51
    col = rows[0].index("tension/index_fdp")
    assert [float(r[col]) for r in rows[1:]] == list(5.0 + traj.time)

    table = pacsv.read_csv(path, read_options=pacsv.ReadOptions(skip_rows=1))
    assert table.column_names == ["time", *traj.columns]
    np.testing.assert_array_equal(table.column("q/index_j1").to_numpy(), traj.columns["q/index_j1"])
    np.testing.assert_array_equal(table.column("time").to_numpy(), traj.time)


def test_hand_written_csv_is_accepted(tmp_path):
    path = tmp_path / "drive.csv"
    path.write_text("time,u_ref/close,contact/l/force,contact/l/x,contact/l/y,contact/l/z\n"
                    "0,0,0,,,\n0.5,0.001,1,0.1,0.2,0.3\n\n1,2e-3,0,,,\n", encoding="utf-8")
    tr = read_csv(path)
    np.testing.assert_array_equal(tr.time, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(tr.columns["u_ref/close"], [0.0, 0.001, 0.002])
    assert math.isnan(tr.columns["contact/l/x"][0])
    assert dict(tr.meta) == {}


def test_csv_errors_name_file_and_line(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("# handpipe trajectory v1, meta: {}\ntime,q/a\n0,0\n0.5,abc\n1,1_0\n", encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        read_csv(path)
    msgs = [str(i) for i in err.value.issues]
    assert msgs == [
        f"{path}:4: q/a: column 'q/a': 'abc' is not a number",
        f"{path}:5: q/a: column 'q/a': '1_0' is not a number",
    ]

    path.write_text("time,q/a\n0,0\n1,1\n1,2\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.csv:4: time: time must be strictly increasing"):
        read_csv(path)

    path.write_text("time,q/a\n0,0\n1,nan\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.csv:3: q/a: value nan is not finite"):
        read_csv(path)

    path.write_text("time,q/a\n0,0\n1\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.csv:3: <document>: row has 1 cells, the header has 2"):
        read_csv(path)

    path.write_text("t,q/a\n0,0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.csv:1: <document>: header has no 'time' column"):
        read_csv(path)

    path.write_text("time,joint/a\n0,0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.csv:1: joint/a: unknown column name 'joint/a'; valid prefixes"):
        read_csv(path)

    path.write_text("# handpipe trajectory v1, meta: {not json\ntime,q/a\n0,0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.csv:1: <document>: meta is not valid JSON"):
        read_csv(path)

    with pytest.raises(ConfigError, match=r"nope\.csv: <document>: no such trajectory file"):
        read_csv(tmp_path / "nope.csv")


def test_failed_csv_write_leaves_nothing(traj, tmp_path, monkeypatch):
    target = tmp_path / "traj.csv"

    def fail_fsync(fd):
        raise OSError("fsync failed (simulated)")

    monkeypatch.setattr(os, "fsync", fail_fsync)
    with pytest.raises(OSError, match="simulated"):
        write_csv(traj, target)
    assert list(tmp_path.iterdir()) == []
