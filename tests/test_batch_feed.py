"""A bag fed a chunk at a time gives what it gives fed a message at a time.

The message-at-a-time path (:meth:`BenchFeed.add_batch`, ``add_condition``)
is the offline analysis as the node receives batches; :meth:`BenchFeed.add_run`
joins the known batches of a chunk with whole-array operations. The bag
here has what could make them differ: a condition that changes between
drops, the recording looped (stamps and indices jump back), batches of
other lengths, batches with a bad layout or a bad value, and several
chunks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, batches, drop_sequence, sample
from bag_tools import typestore

from legdrop_analysis.bag_input import BagReader
from legdrop_analysis.batch_feed import BenchFeed
from legdrop_analysis.segmentation import AnalysisSettings
from legdrop_daq.contract import CONDITION_TOPIC, ENCODER, FORCE, Condition

HYDRAULIC = Condition(setup="hydraulic", drop="free", mass_kg=0.408, height_m=0.14)
SPRING = Condition(setup="spring_only", drop="free", mass_kg=0.408, height_m=0.14)


def write_awkward_bag(path, serialiser: str = "rosbags"):
    """The awkward bag; its batches serialised by rosbags or by rclpy (as
    legdrop-record stores what arrives: rclpy leaves its padding bytes as it
    finds them)."""
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=4, bounces=1)
    encoder, force = sample(seq, Sensors(), np.random.default_rng(7))
    half = seq.truths[2].t_td - 0.3 + Sensors().stamp0  # between the second and third drop
    messages = []
    for stream, table, rate in ((ENCODER, encoder, 8000.0), (FORCE, force, 1000.0)):
        for k, batch in enumerate(batches(table, rate)):
            if k % 37 == 5:  # two shorter batches instead of one: other byte lengths
                cut = len(batch) // 3
                parts = [batch[:cut], batch[cut:]]
            else:
                parts = [batch]
            for part in parts:
                messages.append((round(part[-1, 1] * 1e9), stream.name, stream, part, None))
    messages.sort(key=lambda m: (m[0], m[1]))
    first, last = messages[0][0], messages[-1][0]
    span = last - first + 10**9
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {
            s.name: writer.add_connection(
                s.topic, "std_msgs/msg/Float64MultiArray", typestore=store
            )
            for s in (ENCODER, FORCE)
        }
        conns["condition"] = writer.add_connection(
            CONDITION_TOPIC, "std_msgs/msg/String", typestore=store
        )

        def condition(t, cond):
            msg = store.types["std_msgs/msg/String"](data=cond.to_json())
            writer.write(conns["condition"], t, store.serialize_cdr(msg, "std_msgs/msg/String"))

        # the recording twice: the second time logged later, its stamps those of the first
        for loop in range(2):
            shift = loop * span
            condition(first - 1 + shift, HYDRAULIC)
            switched = False
            for i, (t, name, stream, part, _) in enumerate(messages):
                if not switched and part[-1, 1] > half:
                    condition(t - 1 + shift, SPRING)
                    switched = True
                ros = serialiser == "rclpy"
                msg = stream.to_rclpy(part) if ros else stream.to_rosbags(part, store)
                if i % 211 == 17:  # a layout the contract refuses
                    msg.layout.dim[1].label = "a,b,c,d"
                elif i % 307 == 29:  # a value the contract refuses, in a good layout
                    msg.data = msg.data if ros else msg.data.copy()
                    msg.data[3] = 0.5  # flags must be whole
                if ros:
                    raw = serialize_message(msg)
                else:
                    raw = store.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray")
                writer.write(conns[name], t + shift, raw)
    return path


def by_message(reader, topics):
    feed = BenchFeed(AnalysisSettings(), reader.deserialize)
    results = []
    for topic, _, raw in reader.messages(topics):
        if topic.role == "condition":
            results += feed.add_condition(topic.topic, topic.connection.msgtype, raw)
        else:
            results += feed.add_batch(topic.role, topic.topic, topic.connection.msgtype, raw)
    return feed, results + feed.flush() + feed.analyser.finish()


def by_run(reader, topics):
    feed = BenchFeed(AnalysisSettings(), reader.deserialize)
    roles = np.array([("encoder", "force", "condition").index(t.role) for t in topics])
    results = []
    runs = 0
    for run in reader.runs(topics):
        results += feed.add_run(run, np.arange(len(run)), roles)
        runs += 1
    assert runs > 2
    return feed, results + feed.flush() + feed.analyser.finish()


def same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


@pytest.mark.parametrize("serialiser", ["rosbags", "rclpy"])
def test_a_bag_fed_by_chunks_gives_what_it_gives_fed_by_messages(tmp_path, serialiser):
    path = write_awkward_bag(tmp_path / "awkward", serialiser)
    with BagReader(path) as reader:
        topics = reader.contents().topics
        assert reader._mcap_chunks(topics) is not None
        one, expected = by_message(reader, topics)
        slow = []
        add_batch = BenchFeed.add_batch

        def counted(self, *args):
            slow.append(args[0])
            return add_batch(self, *args)

        BenchFeed.add_batch = counted
        try:
            other, got = by_run(reader, topics)
        finally:
            BenchFeed.add_batch = add_batch
        batches = sum(t.count for t in topics if t.role != "condition")
    assert len(expected) >= 16  # 4 drops with a bounce each, twice
    assert {r.figures["setup"] for r in expected} == {"hydraulic", "spring_only"}
    assert len(got) == len(expected)
    for x, y in zip(got, expected, strict=True):
        dx, dy = x.as_dict(), y.as_dict()
        assert dx.keys() == dy.keys()
        assert all(same(dx[k], dy[k]) for k in dx), [k for k in dx if not same(dx[k], dy[k])]
    assert other.bad == one.bad and one.bad  # the same bad batches, with the same reasons
    # all but the first of each layout and the refused layouts came through in whole arrays
    assert len(slow) < 0.05 * batches
    for series in ("encoder", "force"):
        h1 = getattr(one.analyser, series).health
        h2 = getattr(other.analyser, series).health
        assert (h2.batches, h2.samples) == (h1.batches, h1.samples)
