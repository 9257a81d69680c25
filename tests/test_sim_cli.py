"""legdrop-sim: the command line, and the bags it writes (read back with rosbags and rclpy)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message

from legdrop_daq.contract import (
    BATCH_QOS,
    CONDITION_TOPIC,
    ENCODER,
    ENCODER_JOINT_STATE_TOPIC,
    FORCE,
)
from legdrop_sim.bag import TRUTH_KEY
from legdrop_sim.campaign import campaign_frames, simulate_campaign
from legdrop_sim.drop import Damper, simulate_drop
from legdrop_sim.messages import MSGTYPES, rclpy_condition, rclpy_messages

CLI = Path(sys.executable).parent / "legdrop-sim"


def get_message(msgtype: str):
    """The rclpy class of a "pkg/msg/Name" type."""
    import importlib

    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def run(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(CLI), *args],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=timeout,
        check=False,
    )


def test_drop_json_has_the_issue_keys_and_the_models_figures():
    out = run("drop", "--height", "0.14", "--viscous", "100", "--json")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    keys = ["e_total_j", "e_dissipated_j", "e_damper_j", "lifted_off", "t_touch_down_s",
            "t_mid_stance_s", "t_lift_off_s", "max_compression_m", "peak_force_n"]  # fmt: skip
    assert set(keys) <= set(got)
    expected = simulate_drop(0.14, Damper(viscous_nspm=100.0)).to_dict()
    for key in keys:
        assert got[key] == expected[key], key


def test_drop_prints_a_readable_summary():
    out = run("drop", "--height", "0.14", "--coulomb", "400")
    assert out.returncode == 0, out.stderr
    assert "E_D (balance)" in out.stdout
    assert "no (the leg comes to rest)" in out.stdout


def test_calibrate_json():
    out = run("calibrate", "--target-j", "0.2", "--damper", "viscous", "--json")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["unit"] == "Ns/m"
    assert got["e_dissipated_j"] == pytest.approx(0.2, abs=1e-9)
    again = simulate_drop(0.14, Damper(viscous_nspm=got["coefficient"]))
    assert again.e_dissipated_j == pytest.approx(0.2, abs=1e-9)
    out = run("calibrate", "--target-j", "0.1", "--damper", "coulomb", "--height", "0.1", "--json")
    assert json.loads(out.stdout)["unit"] == "N"


def test_table_json_rows():
    out = run("table", "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)["rows"]
    assert len(rows) == 10
    keys = {"set", "damper", "coefficient", "unit", "e_d0_j", "e_step_up_j", "e_step_down_j",
            "ratio_step_up", "ratio_step_down"}  # fmt: skip
    assert all(keys <= set(r) for r in rows)
    text = run("table").stdout
    assert "dE_D/dE_T up" in text and "coulomb" in text


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["drop", "--height", "-0.1"], "--height: -0.1 is not >= 0"),
        (["drop", "--height", "0.1", "--viscous", "-3"], "--viscous: -3 is not >= 0"),
        (["drop"], "--height"),
        (["drop", "--height", "tall"], "'tall' is not a number"),
        (["calibrate", "--target-j", "0.7", "--damper", "viscous"], "no damper dissipates"),
        (["calibrate", "--target-j", "0", "--damper", "coulomb"], "--target-j: 0 is not > 0"),
        (["calibrate", "--target-j", "0.1", "--damper", "none"], "invalid choice"),
        (["calibrate", "--target-j", "0.1"], "--damper"),
        (["bag", "/tmp/x", "--setup", "nope", "--mode", "free", "--trials", "1"], "unknown setup"),
        (["bag", "/tmp/x", "--setup", "diaphragm", "--mode", "free", "--trials", "0"], "trials"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_arguments_exit_non_zero_with_one_line(args, says):
    out = run(*args)
    assert out.returncode != 0
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert says in lines[0]
    assert "Traceback" not in out.stderr


def read_bag(path: Path):
    import yaml
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        connections = {c.topic: c for c in reader.connections}
        messages = [(c.topic, t, raw) for c, t, raw in reader.messages()]
    metadata = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return metadata, connections, messages


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_deserialises_with_rclpy_to_what_the_node_publishes(storage, tmp_path):
    out_dir = tmp_path / "bag"
    truth = tmp_path / "truth.json"
    start = "1800000000.25"
    out = run(
        "bag", str(out_dir), "--setup", "hydraulic_1210M", "--mode", "free", "--trials", "1",
        "--storage", storage, "--seed", "4", "--start", start, "--truth", str(truth),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    metadata, connections, messages = read_bag(out_dir)
    assert metadata["storage_identifier"] == storage

    # the same campaign, published by the node's own message builders
    campaign = simulate_campaign("hydraulic_1210M", "free", 1, 0.14, seed=4)
    expected = [(CONDITION_TOPIC, rclpy_condition(campaign.condition.to_json()))]
    for frame in campaign_frames(campaign, t0=float(start)):
        expected.extend(rclpy_messages(frame, "hydraulic_1210M"))
    got = [
        (topic.lstrip("/"), deserialize_message(raw, get_message(MSGTYPES[topic.lstrip("/")])))
        for topic, _, raw in messages
        if topic != "/diagnostics"
    ] + [
        ("/diagnostics", deserialize_message(raw, get_message(MSGTYPES["/diagnostics"])))
        for topic, _, raw in messages
        if topic == "/diagnostics"
    ]
    want = [m for m in expected if m[0] != "/diagnostics"] + [
        m for m in expected if m[0] == "/diagnostics"
    ]
    assert len(got) == len(want)
    for (topic_got, msg_got), (topic_want, msg_want) in zip(got, want, strict=True):
        assert topic_got == topic_want
        assert msg_got == msg_want, topic_got

    # the batches decode through the contract to the campaign's tables
    encoder = np.concatenate([
        ENCODER.from_msg(m) for t, m in got if t == ENCODER.topic
    ])  # fmt: skip
    np.testing.assert_array_equal(encoder, campaign.encoder_table(float(start)))
    force = np.concatenate([FORCE.from_msg(m) for t, m in got if t == FORCE.topic])
    np.testing.assert_array_equal(force, campaign.force_table(float(start)))

    # offered QoS of the contract: the condition transient local, batches keep last
    condition_qos = connections["/" + CONDITION_TOPIC].ext.offered_qos_profiles[0]
    assert condition_qos.durability.name == "TRANSIENT_LOCAL"
    batch_qos = connections["/" + ENCODER.topic].ext.offered_qos_profiles[0]
    assert (batch_qos.reliability.name, batch_qos.depth) == ("RELIABLE", BATCH_QOS.depth)
    assert "/" + ENCODER_JOINT_STATE_TOPIC in connections

    # log times are the publication times; the truth travels with the bag
    stamps = [t for _, t, _ in messages]
    assert stamps == sorted(stamps)
    assert stamps[0] == round(float(start) * 1e9)
    drops = json.loads(metadata["custom_data"][TRUTH_KEY])
    assert drops == [d.to_dict() for d in campaign.drops]
    assert json.loads(truth.read_text()) == drops


def test_bag_refuses_an_existing_folder(tmp_path):
    out = run("bag", str(tmp_path), "--setup", "spring_only", "--mode", "slow", "--trials", "1")
    assert out.returncode == 1
    assert "exists already" in out.stderr and "Traceback" not in out.stderr
