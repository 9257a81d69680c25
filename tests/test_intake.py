"""Subscriptions taken in bulk (legdrop_daq.nodes.intake), over DDS between real nodes."""

from __future__ import annotations

import time

import pytest
from std_msgs.msg import String

from legdrop_daq.contract import QosSpec, rclpy_qos
from legdrop_daq.nodes.intake import Intake, in_arrival_order

QOS = rclpy_qos(QosSpec("reliable", "volatile", 1000))


def _wait_for_match(spin, nodes, publisher, timeout_s: float = 10.0) -> None:
    assert spin(nodes, lambda: publisher.get_subscription_count() > 0, timeout_s)


def test_every_message_arrives_once_in_order_taken_in_bulk_by_the_nodes_timer(make_node, spin):
    sender = make_node("intake_sender")
    node = make_node("intake_listener")
    intake = Intake(node, 0.2)
    got: list[tuple[str, int]] = []
    topic = intake.subscribe(
        String, "intake_test/text", lambda m, info: got.append((m.data, info)), QOS, with_info=True
    )
    assert topic == "/intake_test/text"
    pub = sender.create_publisher(String, "intake_test/text", QOS)
    _wait_for_match(spin, [sender, node], pub)
    before_ns = time.time_ns()
    for i in range(300):
        pub.publish(String(data=f"m{i}"))
        if i % 50 == 49:
            time.sleep(0.05)
    assert spin([sender, node], lambda: len(got) >= 300, 20.0)
    after_ns = time.time_ns()
    assert [text for text, _ in got] == [f"m{i}" for i in range(300)]
    assert intake.taken == {"/intake_test/text": 300}
    # in bulk: six bursts of 50, taken in a few rounds, not 300
    assert 1 <= intake.rounds <= 30
    # stamped when DDS received each message, not when it was taken: the
    # bursts 50 ms apart stay apart in the stamps, taken in one round or not
    received = [info["received_timestamp"] for _, info in got]
    assert before_ns <= received[0] <= received[-1] <= after_ns
    between_bursts = [received[k + 1] - received[k] for k in range(49, 299, 50)]
    assert min(between_bursts) > 20e6, between_bursts


def test_the_executor_never_runs_the_intakes_subscriptions(make_node, spin):
    sender = make_node("intake_sender2")
    node = make_node("intake_listener2")
    intake = Intake(node, 3600.0)  # its timer never fires during the test
    got: list[str] = []
    intake.subscribe(String, "intake_test/held", lambda m: got.append(m.data), QOS)
    pub = sender.create_publisher(String, "intake_test/held", QOS)
    _wait_for_match(spin, [sender, node], pub)
    for i in range(20):
        pub.publish(String(data=str(i)))
    spin([sender, node], lambda: False, 1.0)  # spun a second: nothing taken
    assert got == []
    # held by DDS in the subscription's queue until taken
    assert intake.take_all() == 20
    assert got == [str(i) for i in range(20)]
    assert intake.take_all() == 0


def test_topics_resolve_in_the_nodes_namespace(make_node):
    node = make_node("intake_ns", namespace="/bench2")
    intake = Intake(node, 1.0)
    assert intake.subscribe(String, "legdrop/drop", lambda m: None, QOS) == "/bench2/legdrop/drop"
    assert intake.subscribe(String, "/absolute", lambda m: None, QOS) == "/absolute"
    assert "intake_ns_intake" in node.get_node_names()


def test_a_period_must_be_positive(make_node):
    with pytest.raises(ValueError, match="period_s"):
        Intake(make_node("intake_bad"), 0.0)


def test_messages_of_several_topics_reach_their_callbacks_in_the_order_they_arrived(
    make_node, spin
):
    sender = make_node("intake_sender3")
    node = make_node("intake_listener3")
    intake = Intake(node, 3600.0)
    got: list[str] = []
    for name in ("a", "b"):
        intake.subscribe(
            String, f"intake_test/{name}", lambda m, n=name: got.append(n + m.data), QOS
        )
    pubs = {n: sender.create_publisher(String, f"intake_test/{n}", QOS) for n in ("a", "b")}
    for pub in pubs.values():
        _wait_for_match(spin, [sender, node], pub)
    sent = []
    for i in range(30):
        name = "ab"[(i * 7) % 3 % 2]
        pubs[name].publish(String(data=str(i)))
        sent.append(name + str(i))
        time.sleep(0.002)
    spin([sender, node], lambda: False, 0.5)
    assert intake.take_all() == 30
    assert got == sent


def test_merged_in_stamp_order_without_reordering_a_topic():
    # topic b's third message was received before its second (a retransmission,
    # a clock stepped back): b's own order stands
    a = [(10, "a0"), (40, "a1")]
    b = [(20, "b0"), (35, "b1"), (30, "b2"), (50, "b3")]
    merged = [name for _, name in in_arrival_order([a, b])]
    assert merged == ["a0", "b0", "b1", "b2", "a1", "b3"]
    assert [n for n in merged if n[0] == "b"] == ["b0", "b1", "b2", "b3"]
    assert in_arrival_order([b]) == b
    assert in_arrival_order([]) == []
