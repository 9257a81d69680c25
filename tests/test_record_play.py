"""Bags without the ROS 2 command line: the bag writer, legdrop-record, legdrop-play."""

from __future__ import annotations

import itertools
import json
import re
import signal
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, String

from legdrop_daq.bags import BagError, BagWriter, typestore
from legdrop_daq.contract import (
    BATCH_QOS,
    CONDITION_QOS,
    CONDITION_TOPIC,
    ENCODER,
    FORCE,
    Condition,
    rclpy_qos,
)
from legdrop_sim.pattern import encoder_pattern, force_pattern

CONDITION = Condition(setup="diaphragm", drop="free", height_m=0.14, mass_kg=0.408)


def synthetic_bag(path, storage="mcap", seconds=1.0, t0=1_000.0):
    """A bag with a condition and `seconds` of both batch streams, 10 ms batches."""
    ts = typestore()
    string_type = ts.types["std_msgs/msg/String"]
    tables = {ENCODER.name: [], FORCE.name: []}
    with BagWriter(path, storage) as bag:
        bag.write(CONDITION_TOPIC, int(t0 * 1e9), string_type(data=CONDITION.to_json()))
        for k in range(round(seconds / 0.01)):
            for stream, n, pattern in ((ENCODER, 80, encoder_pattern), (FORCE, 10, force_pattern)):
                index = np.arange(k * n, (k + 1) * n)
                values, flags = pattern(index, stream.rate_hz)
                table = np.column_stack([index, t0 + index / stream.rate_hz, values, flags])
                tables[stream.name].append(table)
                stamp_ns = int((t0 + (k + 1) * 0.01) * 1e9)
                bag.write(stream.topic, stamp_ns, stream.to_rosbags(table, ts))
    return {name: np.concatenate(t) for name, t in tables.items()}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_writer_stores_contract_types_qos_and_values(tmp_path, storage):
    sent = synthetic_bag(tmp_path / "bag", storage)
    with AnyReader([tmp_path / "bag"]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {
            "legdrop/condition": "std_msgs/msg/String",
            "legdrop/encoder/samples": "std_msgs/msg/Float64MultiArray",
            "legdrop/force/samples": "std_msgs/msg/Float64MultiArray",
        }
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        assert qos["legdrop/condition"].durability == QosDurability.TRANSIENT_LOCAL
        assert qos["legdrop/encoder/samples"].reliability == QosReliability.RELIABLE
        assert qos["legdrop/encoder/samples"].depth == BATCH_QOS.depth
        got = {ENCODER.name: [], FORCE.name: []}
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == CONDITION_TOPIC:
                assert msg.data == CONDITION.to_json()
            else:
                stream = ENCODER if connection.topic == ENCODER.topic else FORCE
                got[stream.name].append(stream.from_msg(msg))
    for name, table in sent.items():
        assert np.array_equal(np.concatenate(got[name]), table)


def test_mcap_bag_opens_in_an_independent_reader_with_the_right_values(tmp_path):
    sent = synthetic_bag(tmp_path / "bag", "mcap")
    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    received = []
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages():
            if channel.topic == ENCODER.topic:
                assert schema.name == "std_msgs/msg/Float64MultiArray"
                assert [d.label for d in msg.layout.dim] == ["sample", ENCODER.label]
                received.append(np.asarray(msg.data).reshape(-1, 4))
    assert np.array_equal(np.concatenate(received), sent[ENCODER.name])


def test_bag_writer_refuses_an_existing_folder_and_unknown_storage(tmp_path):
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path, "mcap")
    with pytest.raises(BagError, match="unknown storage 'hdf5'"):
        BagWriter(tmp_path / "new", "hdf5")


def read_bag(path):
    with AnyReader([path]) as reader:
        out = {}
        for connection, stamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append((stamp, bytes(raw)))
    return out


def test_record_keeps_every_sample_and_the_condition(launch, tmp_path):
    out = tmp_path / "recorded"
    recorder = launch("legdrop-record", str(out), "--storage", "sqlite3")
    launch("condition_node", "--ros-args", "-p", "setup:=spring_only")
    time.sleep(1.0)  # both subscriptions matched before the pattern starts
    pattern = launch(
        "pattern_node", "--ros-args", "-p", "duration_s:=2.0", "-p", "wait_for_subscribers:=1"
    )
    assert pattern.wait(timeout=60) == 0, pattern.output()
    assert recorder.stop() == 0, recorder.output()
    output = recorder.output()
    line = re.search(r"/legdrop/encoder/samples: (\d+) received, (\d+) in the bag, (\d+) samples",
                     output)  # fmt: skip
    assert line, output
    assert line.group(1) == line.group(2)
    assert line.group(3) == "16000"

    topics = read_bag(out)
    encoder = np.concatenate(
        [ENCODER.from_msg(deserialize_message(raw, Float64MultiArray))
         for _, raw in topics["/legdrop/encoder/samples"]]
    )  # fmt: skip
    assert np.array_equal(encoder[:, 0], np.arange(16000))
    values, _ = encoder_pattern(np.arange(16000), 8000.0)
    assert np.array_equal(encoder[:, 2], values)
    force = np.concatenate(
        [FORCE.from_msg(deserialize_message(raw, Float64MultiArray))
         for _, raw in topics["/legdrop/force/samples"]]
    )  # fmt: skip
    assert len(force) == 2000
    condition = deserialize_message(topics["/legdrop/condition"][0][1], String)
    assert json.loads(condition.data)["setup"] == "spring_only"


def test_record_closes_the_bag_cleanly_on_sigterm(launch, tmp_path):
    out = tmp_path / "bag"
    recorder = launch("legdrop-record", str(out))
    condition = launch("condition_node", "--ros-args", "-p", "setup:=diaphragm")
    # (SIGTERM once both run: on a loaded machine starting takes seconds)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and not (
        "recording" in recorder.output() and "condition:" in condition.output()
    ):
        time.sleep(0.1)
    time.sleep(2.0)
    recorder.process.send_signal(signal.SIGTERM)
    recorder.wait(timeout=30)
    assert "legdrop/condition: 1 received, 1 in the bag" in recorder.output()
    assert "/legdrop/condition" in read_bag(out)


def test_record_refuses_an_existing_folder_in_one_line(launch, tmp_path):
    recorder = launch("legdrop-record", str(tmp_path))
    assert recorder.wait(timeout=30) == 2
    assert "exists already" in recorder.output()
    assert "Traceback" not in recorder.output()


def test_play_publishes_every_message_at_the_recorded_pace(make_node, spin, launch, tmp_path):
    sent = synthetic_bag(tmp_path / "bag", seconds=2.0)
    listener = make_node("legdrop_play_listener")
    arrivals = {ENCODER.name: [], FORCE.name: []}
    tables = {ENCODER.name: [], FORCE.name: []}
    conditions, clocks = [], []
    for stream in (ENCODER, FORCE):
        listener.create_subscription(
            Float64MultiArray, stream.topic,
            lambda m, s=stream: (tables[s.name].append(s.from_msg(m)),
                                 arrivals[s.name].append(time.monotonic())),
            rclpy_qos(BATCH_QOS),
        )  # fmt: skip
    listener.create_subscription(
        String, CONDITION_TOPIC, lambda m: conditions.append(m.data), rclpy_qos(CONDITION_QOS)
    )
    listener.create_subscription(
        Clock, "/clock", lambda m: clocks.append(m.clock.sec + m.clock.nanosec * 1e-9), 10
    )
    player = launch(
        "legdrop-play", str(tmp_path / "bag"), "--rate", "2", "--clock",
        "--wait-for-subscribers", "1", "--delay", "0.5",
    )  # fmt: skip
    assert spin([listener], lambda: len(tables[FORCE.name]) == 200, 60.0), player.output()
    assert player.wait(timeout=30) == 0, player.output()

    for name, table in sent.items():
        assert np.array_equal(np.concatenate(tables[name]), table)
    assert conditions == [CONDITION.to_json()]
    # 2 s of bag at rate 2: the 200 force batches span about 1 s of wall time
    span = arrivals[FORCE.name][-1] - arrivals[FORCE.name][0]
    assert 0.8 < span < 1.4
    # /clock carries the bag's time, which moves forward
    assert clocks and clocks[0] >= 999.9 and clocks[-1] <= 1002.1
    assert all(b >= a for a, b in itertools.pairwise(clocks))


@pytest.mark.parametrize(
    ("make_path", "reason"),
    [(lambda p: p / "missing", "does not exist"), (lambda p: p, "not a readable rosbag2 bag")],
)
def test_play_refuses_what_is_not_a_bag_in_one_line(launch, tmp_path, make_path, reason):
    player = launch("legdrop-play", str(make_path(tmp_path)))
    assert player.wait(timeout=30) == 2
    assert reason in player.output()
    assert "Traceback" not in player.output()
