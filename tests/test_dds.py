"""Contract messages over DDS: between nodes, and between node processes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Float64MultiArray, String

from legdrop_daq.contract import (
    BATCH_QOS,
    CONDITION_QOS,
    CONDITION_TOPIC,
    ENCODER,
    FORCE,
    EncoderFlag,
    ForceFlag,
    parse_condition,
    rclpy_qos,
)
from legdrop_sim.pattern import encoder_pattern, force_pattern


class Collector:
    """Subscribes to the batch topics and keeps every decoded table."""

    def __init__(self, node) -> None:
        self.tables = {ENCODER.name: [], FORCE.name: []}
        self.subscriptions = [
            node.create_subscription(
                Float64MultiArray,
                stream.topic,
                lambda msg, s=stream: self.tables[s.name].append(s.from_msg(msg)),
                rclpy_qos(BATCH_QOS),
            )
            for stream in (ENCODER, FORCE)
        ]

    def count(self, name: str) -> int:
        return sum(len(t) for t in self.tables[name])

    def table(self, name: str) -> np.ndarray:
        return np.concatenate(self.tables[name]) if self.tables[name] else np.empty((0, 4))


def random_batch(stream, start: int, n: int, rng: np.random.Generator) -> np.ndarray:
    table = np.empty((n, 4))
    table[:, 0] = np.arange(start, start + n)
    table[:, 1] = 1.7e9 + table[:, 0] / stream.rate_hz
    table[:, 2] = rng.normal(0.0, 100.0, n)
    bits = [int(f) for f in stream.flag_type]
    table[:, 3] = np.where(rng.random(n) < 0.1, rng.choice(bits, n), 0)
    flagged = np.flatnonzero(table[:, 3])
    if len(flagged):
        table[flagged[0], 2] = math.nan  # a flagged sample may carry no value
    return table


def test_batches_cross_dds_between_two_nodes_with_every_value_intact(make_node, spin):
    sender, receiver = make_node("legdrop_sender"), make_node("legdrop_receiver")
    publishers = {
        s.name: sender.create_publisher(Float64MultiArray, s.topic, rclpy_qos(BATCH_QOS))
        for s in (ENCODER, FORCE)
    }
    collector = Collector(receiver)
    assert spin(
        [sender, receiver],
        lambda: all(p.get_subscription_count() for p in publishers.values()),
        10.0,
    )

    rng = np.random.default_rng(7)
    sent = {ENCODER.name: [], FORCE.name: []}
    for k in range(100):
        for stream, n in ((ENCODER, 80), (FORCE, 10)):
            table = random_batch(stream, k * n, n, rng)
            sent[stream.name].append(table)
            publishers[stream.name].publish(stream.to_rclpy(table))
        assert spin(
            [sender, receiver],
            lambda k=k: all(len(t) == k + 1 for t in collector.tables.values()),
            5.0,
        )

    for stream in (ENCODER, FORCE):
        got, want = collector.table(stream.name), np.concatenate(sent[stream.name])
        assert got.shape == want.shape
        # every value, NaN where NaN was sent
        assert np.array_equal(got, want, equal_nan=True)
        assert np.isnan(got[:, 2]).sum() >= 1


def test_condition_reaches_a_node_that_subscribes_later(make_node, spin):
    sender = make_node("legdrop_condition_sender")
    publisher = sender.create_publisher(String, CONDITION_TOPIC, rclpy_qos(CONDITION_QOS))
    text = '{"drop": "slow", "mass_kg": 0.5, "setup": "diaphragm"}'
    publisher.publish(String(data=text))

    late = make_node("legdrop_late_subscriber")
    received = []
    late.create_subscription(
        String, CONDITION_TOPIC, lambda m: received.append(m.data), rclpy_qos(CONDITION_QOS)
    )
    assert spin([sender, late], lambda: received, 10.0)
    assert parse_condition(received[0]).setup == "diaphragm"


def test_pattern_node_process_delivers_every_sample_of_the_pattern(make_node, spin, launch):
    receiver = make_node("legdrop_pattern_receiver")
    collector = Collector(receiver)
    pattern = launch(
        "pattern_node", "--ros-args", "-p", "duration_s:=2.0", "-p", "wait_for_subscribers:=1"
    )
    assert spin(
        [receiver],
        lambda: collector.count("encoder") >= 16000 and collector.count("force") >= 2000,
        30.0,
    ), pattern.output()
    assert pattern.wait(timeout=15) == 0, pattern.output()

    for stream, pattern_of, n in ((ENCODER, encoder_pattern, 16000), (FORCE, force_pattern, 2000)):
        table = collector.table(stream.name)
        index = np.arange(n)
        assert np.array_equal(table[:, 0], index), f"{stream.name}: samples lost or repeated"
        t0 = table[0, 1]
        assert np.array_equal(table[:, 1], t0 + index / stream.rate_hz)
        values, flags = pattern_of(index, stream.rate_hz)
        assert np.array_equal(table[:, 2], values)
        assert np.array_equal(table[:, 3], flags)
    # both streams start on the same clock reading
    assert collector.table("encoder")[0, 1] == collector.table("force")[0, 1]


def test_condition_node_publishes_its_parameters_and_changes_at_run_time(make_node, spin, launch):
    listener = make_node("legdrop_condition_listener")
    received = []
    listener.create_subscription(
        String, CONDITION_TOPIC, lambda m: received.append(m.data), rclpy_qos(CONDITION_QOS)
    )
    node = launch(
        "condition_node",
        "--ros-args",
        "-p",
        "setup:=hydraulic_1214H",
        "-p",
        "orifice:=2",
        "-p",
        "height_m:=0.165",
        "-p",
        "mass_kg:=0.5",
    )
    assert spin([listener], lambda: received, 30.0), node.output()
    assert json.loads(received[0]) == {
        "setup": "hydraulic_1214H",
        "orifice": "2",
        "drop": "free",
        "height_m": 0.165,
        "mass_kg": 0.5,
    }

    client = AsyncParameterClient(listener, "condition_node")
    assert client.wait_for_services(timeout_sec=10.0)

    def set_parameter(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        assert spin([listener], future.done, 10.0)
        return future.result().results[0]

    result = set_parameter("drop", "slow")
    assert result.successful
    assert spin([listener], lambda: len(received) >= 2, 10.0)
    assert parse_condition(received[1]).drop == "slow"

    result = set_parameter("mass_kg", -1.0)
    assert not result.successful
    assert "mass_kg must be > 0" in result.reason
    assert not spin([listener], lambda: len(received) > 2, 1.0)  # nothing new published


def test_condition_node_without_setup_exits_with_one_line_reason(launch):
    node = launch("condition_node")
    assert node.wait(timeout=30) == 2
    output = node.output()
    assert "condition_node: condition: setup must be a non-empty string" in output
    assert "--params-file" in output
    assert "Traceback" not in output


def test_stream_monitor_passes_whole_streams(launch, tmp_path):
    summary_path = tmp_path / "summary.json"
    monitor = launch(
        "stream_monitor_node",
        "--ros-args",
        "-p",
        "idle_exit_s:=1.0",
        "-p",
        "duration_s:=60.0",
        "-p",
        f"summary_path:={summary_path}",
    )
    launch("pattern_node", "--ros-args", "-p", "duration_s:=1.0", "-p", "wait_for_subscribers:=1")
    assert monitor.wait(timeout=60) == 0, monitor.output()
    summary = json.loads(summary_path.read_text())
    assert summary["streams"]["encoder"]["samples"] == 8000
    assert summary["streams"]["force"]["samples"] == 1000
    assert summary["streams"]["encoder"]["rate_from_stamps_hz"] == pytest.approx(8000.0, rel=1e-6)
    assert "first encoder samples" in monitor.output()


def test_stream_monitor_fails_on_lost_samples_and_malformed_batches(
    make_node, spin, launch, tmp_path
):
    summary_path = tmp_path / "summary.json"
    monitor = launch(
        "stream_monitor_node",
        "--ros-args",
        "-p",
        "idle_exit_s:=1.0",
        "-p",
        "duration_s:=60.0",
        "-p",
        f"summary_path:={summary_path}",
        "-p",
        "expect_streams:=[encoder]",
    )
    sender = make_node("legdrop_bad_sender")
    publisher = sender.create_publisher(Float64MultiArray, ENCODER.topic, rclpy_qos(BATCH_QOS))
    assert spin([sender], lambda: publisher.get_subscription_count() > 0, 30.0), monitor.output()

    rng = np.random.default_rng(1)
    publisher.publish(ENCODER.to_rclpy(random_batch(ENCODER, 0, 80, rng)))
    publisher.publish(ENCODER.to_rclpy(random_batch(ENCODER, 100, 80, rng)))  # 20 lost
    malformed = ENCODER.to_rclpy(random_batch(ENCODER, 180, 80, rng))
    malformed.layout.dim[1].label = "index,stamp_s,force_n,flags"
    publisher.publish(malformed)
    publisher.wait_for_all_acked()
    assert monitor.wait(timeout=60) == 1, monitor.output()

    encoder = json.loads(summary_path.read_text())["streams"]["encoder"]
    assert encoder["samples"] == 160
    assert encoder["missing_samples"] == 20
    assert encoder["rejected_batches"] == 1
    assert "columns are labelled 'index,stamp_s,force_n,flags'" in encoder["last_error"]
    assert "rejected a batch" in monitor.output()


def test_flag_fields_survive_dds_as_their_enum_values(make_node, spin):
    # The flags column carries IntFlag values that a receiver can decode.
    sender, receiver = make_node("legdrop_flag_sender"), make_node("legdrop_flag_receiver")
    publisher = sender.create_publisher(Float64MultiArray, FORCE.topic, rclpy_qos(BATCH_QOS))
    collector = Collector(receiver)
    assert spin([sender, receiver], lambda: publisher.get_subscription_count() > 0, 10.0)
    table = np.array(
        [
            [0, 1.0, 2.0, 0],
            [1, 1.001, 3.0, int(ForceFlag.SAMPLES_LOST)],
            [2, 1.002, 1023.0, int(ForceFlag.SATURATED | ForceFlag.SAMPLES_LOST)],
        ]
    )
    publisher.publish(FORCE.to_rclpy(table))
    assert spin([sender, receiver], lambda: collector.count("force") == 3, 10.0)
    flags = [ForceFlag(int(f)) for f in collector.table("force")[:, 3]]
    assert flags == [
        ForceFlag(0),
        ForceFlag.SAMPLES_LOST,
        ForceFlag.SATURATED | ForceFlag.SAMPLES_LOST,
    ]
    assert EncoderFlag.LATE not in ForceFlag.__members__.values()
