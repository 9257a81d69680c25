"""legdrop-analyze on bags written with rosbags: figures, outputs, bad input."""

from __future__ import annotations

import csv
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, drop_sequence, sample, slow_press_sequence
from bag_tools import write_bag

from legdrop_analysis.analyze import run
from legdrop_daq.contract import Condition

BIN = Path(sys.executable).parent
HYDRAULIC = Condition(setup="hydraulic", drop="free", mass_kg=0.408, height_m=0.14)
SPRING = Condition(setup="spring_only", drop="free", mass_kg=0.408, height_m=0.14)


@pytest.fixture(scope="module")
def drops_bag(tmp_path_factory):
    """Two free drops of a damped leg (each with one bounce), as mcap."""
    seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=2, bounces=1)
    encoder, force = sample(seq, Sensors(), np.random.default_rng(4))
    path = tmp_path_factory.mktemp("bags") / "drops"
    return write_bag(path, encoder, force, condition=HYDRAULIC), seq


def analyze(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(BIN / "legdrop-analyze"), *args],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=120,
        check=False,
    )


def test_json_has_one_entry_per_contact_with_the_figures_of_the_issue(drops_bag):
    path, seq = drops_bag
    done = analyze(str(path), "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert set(out) == {"drops", "composition", "errors"}
    drops = out["drops"]
    assert [(d["index"], d["bounce"]) for d in drops] == [(1, 0), (1, 1), (2, 0), (2, 1)]
    keys = {
        "index",
        "setup",
        "mode",
        "lifted_off",
        "e_effective_j",
        "e_loading_j",
        "e_return_j",
        "max_compression_m",
        "peak_force_n",
        "peak_force_bw",
        "contact_time_s",
        "touch_down_speed_mps",
        "t_touch_down_s",
        "bounce",
        "impulse_n_s",
        "peak_force_time_s",
        "work_loop_points",
        "level",
        "message",
        "summary",
    }
    for d, truth in zip(drops, seq.truths, strict=True):
        assert keys <= set(d)
        assert d["setup"] == "hydraulic" and d["mode"] == "free"
        assert d["e_effective_j"] == pytest.approx(truth.energy, rel=0.01)
        assert d["impulse_ns"] == d["impulse_n_s"]  # the old name, kept for now
        assert d["lifted_off"] is True
        assert d["t_touch_down_s"] - Sensors().stamp0 == pytest.approx(truth.t_td, abs=1e-4)
    (row,) = out["composition"]
    assert row["setup"] == "hydraulic" and row["e_effective_n"] == 2
    assert row["e_effective_j"] == pytest.approx(seq.truths[0].energy, rel=0.01)
    assert out["errors"] == []


def test_tables_csv_and_plots(drops_bag, tmp_path):
    path, _ = drops_bag
    done = analyze(str(path), "--csv", str(tmp_path / "csv"), "--plots", str(tmp_path / "png"))
    assert done.returncode == 0, done.stderr
    assert "4 contact(s) in 1 bag(s)" in done.stdout
    assert "E_eff mJ" in done.stdout and "composition per setup" in done.stdout
    with open(tmp_path / "csv" / "drops.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 and "e_effective_j" in rows[0]
    # booleans 1/0, a figure a drop does not have an empty cell
    assert {r["lifted_off"] for r in rows} == {"1"}
    assert all(r["height_m"] == "0.14" and r["samples_incomplete_why"] == "" for r in rows)
    assert "e_viscous_j" in (tmp_path / "csv" / "composition.csv").read_text()
    figures = sorted(p.name for p in (tmp_path / "png").iterdir())
    assert figures == [
        "composition.pdf", "composition.png", "hydraulic_grf.pdf", "hydraulic_grf.png",
        "hydraulic_work_loops.pdf", "hydraulic_work_loops.png",
    ]  # fmt: skip
    for name in figures:
        data = (tmp_path / "png" / name).read_bytes()
        if name.endswith(".pdf"):
            assert data[:5] == b"%PDF-"
        else:
            assert data[:4] == b"\x89PNG"
            assert png_dpi(data) >= 200


def png_dpi(data: bytes) -> float:
    """The resolution a PNG says it has (its pHYs chunk), in dots per inch."""
    at = data.index(b"pHYs")
    x_per_m, _, unit = struct.unpack(">IIB", data[at + 4 : at + 13])
    assert unit == 1  # metres
    return x_per_m * 0.0254


def test_sqlite3_bag_gives_the_same_figures_as_mcap(drops_bag, tmp_path):
    path, seq = drops_bag
    encoder, force = sample(seq, Sensors(), np.random.default_rng(4))
    other = write_bag(tmp_path / "db3", encoder, force, condition=HYDRAULIC, storage="sqlite3")
    a = json.loads(analyze(str(path), "--json").stdout)["drops"]
    b = json.loads(analyze(str(other), "--json").stdout)["drops"]
    for x, y in zip(a, b, strict=True):
        x.pop("bag"), y.pop("bag")
        assert x == y


def test_namespaced_topics_are_analysed_per_bench(tmp_path):
    seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=1, bounces=0)
    encoder, force = sample(seq, Sensors())
    path = write_bag(tmp_path / "ns", encoder, force, condition=HYDRAULIC, namespace="/bench2")
    out = json.loads(analyze(str(path), "--json").stdout)
    (drop,) = out["drops"]
    assert drop["namespace"] == "/bench2" and drop["setup"] == "hydraulic"


def test_composition_over_several_bags(tmp_path):
    bags = []
    for name, leg, cond in (
        ("so", Leg(k=2000.0, f0=1.5), SPRING),
        ("hy", Leg(k=2000.0, d=10.0, f0=1.5), HYDRAULIC),
    ):
        enc, frc = sample(drop_sequence(leg, drops=2, bounces=0), Sensors())
        bags.append(write_bag(tmp_path / f"{name}_free", enc, frc, condition=cond))
        slow = Condition(setup=cond.setup, drop="slow", mass_kg=0.408)
        enc, frc = sample(slow_press_sequence(leg, presses=2, depth=0.03, speed=0.02), Sensors())
        bags.append(write_bag(tmp_path / f"{name}_slow", enc, frc, condition=slow))
    out = json.loads(analyze(*map(str, bags), "--json").stdout)
    rows = {r["setup"]: r for r in out["composition"]}
    assert rows["spring_only"]["e_viscous_j"] == 0.0
    assert rows["hydraulic"]["e_cfriction_n"] == 2
    assert rows["hydraulic"]["e_impact_j"] == rows["spring_only"]["e_impact_j"]
    total = sum(rows["hydraulic"][k] for k in ("e_cfriction_j", "e_impact_j", "e_viscous_j"))
    assert total == pytest.approx(rows["hydraulic"]["e_effective_j"], abs=1e-12)


def test_progress_bar_goes_to_stderr(drops_bag):
    path, _ = drops_bag
    done = analyze(str(path), "--progress")
    assert "100.0 %" in done.stderr and "[" in done.stderr
    assert "100.0 %" not in done.stdout


def _bad(args, capsys):
    status = run(args)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_missing_path_and_not_a_bag_exit_non_zero_with_one_line(tmp_path, drops_bag, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not a bag")
    path, _ = drops_bag
    status, out, err = _bad([str(tmp_path / "nothing"), str(junk), str(path), "--json"], capsys)
    assert status == 1
    lines = err.strip().splitlines()
    assert len(lines) == 2
    assert "nothing: no such file or directory" in lines[0]
    assert "junk.mcap: not a readable rosbag2 bag" in lines[1]
    assert "Traceback" not in err
    assert len(json.loads(out)["drops"]) == 4  # the good bag is still analysed


def test_bag_without_legdrop_topics_or_with_wrong_types(tmp_path, capsys):
    from bag_tools import typestore
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    path = tmp_path / "other"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(
            "/legdrop/encoder/samples", "std_msgs/msg/String", typestore=store
        )
        msg = store.types["std_msgs/msg/String"](data="x")
        writer.write(conn, 1, store.serialize_cdr(msg, "std_msgs/msg/String"))
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        writer.write(conn, 2, store.serialize_cdr(msg, "std_msgs/msg/String"))
    status, out, err = _bad([str(path)], capsys)
    assert status == 1
    assert "topic /legdrop/encoder/samples has type std_msgs/msg/String" in err
    assert "no legdrop batch topics" in err
    assert "0 contact(s)" in out


def test_malformed_batches_are_left_out_and_reported(tmp_path, capsys):
    from bag_tools import typestore
    from rosbags.rosbag2 import StoragePlugin, Writer

    seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=1, bounces=0)
    encoder, force = sample(seq, Sensors())
    path = write_bag(tmp_path / "good", encoder, force, condition=HYDRAULIC)
    # the same data plus two malformed batches on the force topic
    store = typestore()
    bad_path = tmp_path / "bad"
    from rosbags.highlevel import AnyReader

    writer_bag = Writer(bad_path, version=9, storage_plugin=StoragePlugin.MCAP)
    with AnyReader([path]) as reader, writer_bag as writer:
        conns = {
            c.topic: writer.add_connection(c.topic, c.msgtype, typestore=store)
            for c in reader.connections
        }
        for i, (c, t, raw) in enumerate(reader.messages()):
            writer.write(conns[c.topic], t, raw)
            if c.topic.endswith("force/samples") and i in (50, 51):
                msg = reader.deserialize(raw, c.msgtype)
                msg.layout.dim[1].label = "index,stamp_s,position_m,flags"
                writer.write(conns[c.topic], t, store.serialize_cdr(msg, c.msgtype))
            if c.topic.endswith("encoder/samples") and i == 60:
                # a layout that passes, a value that does not: gathered with
                # good batches, the contract still finds it
                msg = reader.deserialize(raw, c.msgtype)
                msg.data = msg.data.copy()
                msg.data[2] = float("nan")
                writer.write(conns[c.topic], t, store.serialize_cdr(msg, c.msgtype))
    status, out, err = _bad([str(bad_path), "--json"], capsys)
    assert status == 1
    assert "malformed message(s) on /legdrop/force/samples" in err
    assert "columns are labelled" in err
    assert "1 malformed message(s) on /legdrop/encoder/samples" in err
    assert "position_m is nan in a sample flagged good" in err
    assert len(json.loads(out)["drops"]) == 1


@pytest.mark.parametrize("metadata", [True, False], ids=["with metadata", "recorder died"])
def test_truncated_mcap_is_one_line_and_its_drops_before_the_cut_are_reported(
    tmp_path, drops_bag, capsys, metadata
):
    seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=3, bounces=0)
    encoder, force = sample(seq, Sensors())
    path = write_bag(tmp_path / "cut", encoder, force, condition=HYDRAULIC)
    (mcap,) = path.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * 0.7)])
    if not metadata:
        (path / "metadata.yaml").unlink()
    good, _ = drops_bag
    status, out, err = _bad([str(path), str(good), "--json"], capsys)
    assert status == 1
    (line,) = err.strip().splitlines()
    assert str(path) in line and "read as a damaged bag: the file ends inside a record" in line
    assert "Traceback" not in err
    drops = json.loads(out)["drops"]
    cut = [d for d in drops if d["bag"] == str(path)]
    assert len(drops) - len(cut) == 4  # the good bag
    assert len(cut) == 2  # the cut falls in the third drop
    for d, truth in zip(cut, seq.truths, strict=False):
        assert d["e_effective_j"] == pytest.approx(truth.energy, rel=0.01)


def test_truncated_sqlite3_bag_is_one_line(tmp_path, capsys):
    seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=2, bounces=0)
    encoder, force = sample(seq, Sensors())
    path = write_bag(tmp_path / "cut", encoder, force, storage="sqlite3")
    (db3,) = path.glob("*.db3")
    data = db3.read_bytes()
    db3.write_bytes(data[: int(len(data) * 0.7)])
    status, _, err = _bad([str(path)], capsys)
    assert status == 1
    (line,) = err.strip().splitlines()
    assert str(path) in line and "Traceback" not in err


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["x", "--preset", "matlab"], "--preset: invalid choice: 'matlab'"),
        (["x", "--encoder-span", "0"], "--encoder-span: 0 is not >= 1"),
        (["x", "--force-alignment", "off"], "--force-alignment: invalid choice: 'off'"),
        (["x", "--mode", ""], "--mode: invalid choice: ''"),
        (["x", "--mass-kg", "nan"], "--mass-kg: 'nan' is not a finite number"),
        ([], "the following arguments are required: BAG"),
    ],
)
def test_bad_options_exit_2_in_one_line(capsys, args, says):
    with pytest.raises(SystemExit) as exc:
        run(args)
    assert exc.value.code == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert says in line


def test_damper_setups_get_a_damper_fit_and_a_force_speed_plot(tmp_path):
    # (the fit itself is checked against a known rate in test_analysis_core)
    seq = drop_sequence(Leg(k=4000.0, d=60.0, m=0.3), drops=2, bounces=0, height=0.05)
    encoder, force = sample(seq, Sensors())
    cond = Condition(setup="damper_only", drop="free", mass_kg=0.3, height_m=0.05)
    path = write_bag(tmp_path / "damper", encoder, force, condition=cond)
    args = ["--json", "--damper-setup", "damper_only", "--plots", str(tmp_path / "png")]
    done = analyze(str(path), *args)
    assert done.returncode == 0, done.stderr
    first = [d for d in json.loads(done.stdout)["drops"] if d["bounce"] == 0]
    assert len(first) == 2
    for d in first:
        assert d["damper_rate_nspm"] > 0 and 0 <= d["damper_time_to_peak_s"] < 0.05
        assert d["damper_e_dissipated_j"] == d["e_effective_j"]
    assert (tmp_path / "png" / "damper_only_damper.png").read_bytes()[:4] == b"\x89PNG"


def test_csv_of_a_spring_bag_and_a_damper_bag_has_every_column(drops_bag, tmp_path):
    # the damper drops' rows have columns the spring drops' rows lack
    seq = drop_sequence(Leg(k=4000.0, d=60.0, m=0.3), drops=1, bounces=0, height=0.05)
    encoder, force = sample(seq, Sensors())
    cond = Condition(setup="damper_only", drop="free", mass_kg=0.3, height_m=0.05)
    damper = write_bag(tmp_path / "damper", encoder, force, condition=cond)
    spring, _ = drops_bag
    out = tmp_path / "csv"
    done = analyze(str(spring), str(damper), "--damper-setup", "damper_only", "--csv", str(out))
    assert done.returncode == 0, done.stderr
    with open(out / "drops.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["bag"] for r in rows} == {str(spring), str(damper)}
    damper_rows = [r for r in rows if r["bag"] == str(damper) and r["bounce"] == "0"]
    assert float(damper_rows[0]["damper_rate_nspm"]) > 0
    assert all(r["damper_rate_nspm"] == "" for r in rows if r["bag"] == str(spring))
    assert not list(out.glob(".*.tmp"))
