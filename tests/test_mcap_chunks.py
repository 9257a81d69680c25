"""The fast MCAP reader of the offline analysis against the mcap library and rosbags.

Files are written by the mcap library (its own writer: chunk sizes,
compressions and index kinds of our choosing) and read back by the mcap
library's reader, by rosbags and by :mod:`legdrop_analysis.mcap_chunks`; the
messages, their order and their bytes must be the same.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, drop_sequence, sample
from bag_tools import write_bag
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from legdrop_analysis.bag_input import BagReader
from legdrop_analysis.mcap_chunks import McapChunks, McapDamageError, McapLayoutError
from legdrop_daq.contract import Condition

TOPICS = ("/legdrop/encoder/samples", "/legdrop/force/samples", "/other")


def write_mcap(path: Path, messages, *, compression=CompressionType.NONE, chunk_size=4096,
               index_types=IndexType.ALL, use_summary_offsets=True):  # fmt: skip
    """messages: (topic number, log time, data); returns the channel ids by number."""
    with open(path, "wb") as f:
        writer = Writer(
            f, chunk_size=chunk_size, compression=compression, index_types=index_types,
            use_summary_offsets=use_summary_offsets,
        )  # fmt: skip
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("std_msgs/msg/Float64MultiArray", "ros2msg", b"")
        ids = [writer.register_channel(t, "cdr", schema) for t in TOPICS]
        for number, log_ns, data in messages:
            writer.add_message(ids[number], log_time=log_ns, data=data, publish_time=log_ns)
        writer.finish()
    return ids


def some_messages(n: int, seed: int = 0):
    rng = random.Random(seed)
    t = 1_700_000_000_000_000_000
    out = []
    for _ in range(n):
        t += rng.randrange(1, 2_000_000)
        out.append((rng.randrange(3), t, rng.randbytes(rng.randrange(0, 700))))
    return out


def read_fast(path: Path, channels=None):
    with McapChunks(path) as m:
        wanted = set(m.channels) if channels is None else channels
        return [(cid, t, bytes(data)) for cid, t, data in m.messages(wanted)]


def read_mcap_library(path: Path):
    with open(path, "rb") as f:
        return [
            (channel.id, message.log_time, bytes(message.data))
            for _, channel, message in make_reader(f).iter_messages(log_time_order=True)
        ]


@pytest.mark.parametrize("compression", list(CompressionType))
@pytest.mark.parametrize("index_types", [IndexType.ALL, IndexType.CHUNK])
def test_messages_are_those_the_mcap_library_reads(tmp_path, compression, index_types):
    path = tmp_path / "a.mcap"
    write_mcap(path, some_messages(3000), compression=compression, index_types=index_types)
    expected = read_mcap_library(path)
    assert len(expected) == 3000
    assert read_fast(path) == expected
    with McapChunks(path) as m:
        assert len(m._chunks) > 100  # many chunks: the boundaries are crossed


def test_only_the_channels_asked_for_are_read(tmp_path):
    path = tmp_path / "a.mcap"
    ids = write_mcap(path, some_messages(500))
    everything = read_mcap_library(path)
    assert read_fast(path, {ids[1]}) == [m for m in everything if m[0] == ids[1]]


def test_messages_of_a_chunk_come_in_log_time_order_and_ties_in_record_order(tmp_path):
    path = tmp_path / "a.mcap"
    times = [50, 10, 30, 10, 20, 30, 40]
    messages = [(i % 2, t, bytes([i])) for i, t in enumerate(times)]
    ids = write_mcap(path, messages, chunk_size=1 << 20)
    # by hand: sorted by log time; of equal times, first written first
    order = [1, 3, 4, 2, 5, 6, 0]
    assert read_fast(path) == [(ids[i % 2], times[i], bytes([i])) for i in order]


def test_chunks_that_overlap_in_time_are_left_to_rosbags(tmp_path):
    path = tmp_path / "a.mcap"
    big = bytes(5000)  # each message its own chunk
    write_mcap(path, [(0, 10, big), (0, 30, big), (1, 20, big)])
    with pytest.raises(McapLayoutError, match="overlap"):
        McapChunks(path)


def test_a_file_without_summary_or_chunk_index_is_left_to_rosbags(tmp_path):
    path = tmp_path / "a.mcap"
    write_mcap(path, some_messages(50), index_types=IndexType.NONE, use_summary_offsets=False)
    with pytest.raises(McapLayoutError):
        McapChunks(path)
    cut = tmp_path / "cut.mcap"
    write_mcap(cut, some_messages(50))
    cut.write_bytes(cut.read_bytes()[:-100])
    with pytest.raises(McapLayoutError, match="footer"):
        McapChunks(cut)


def test_a_damaged_chunk_stops_the_reading_after_the_messages_before_it(tmp_path):
    path = tmp_path / "a.mcap"
    write_mcap(path, some_messages(2000))
    expected = read_mcap_library(path)
    with open(path, "rb") as f:
        chunks = sorted(
            make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset
        )
    data = bytearray(path.read_bytes())
    data[chunks[5].chunk_start_offset + chunks[5].chunk_length - 40] ^= 0xFF
    path.write_bytes(bytes(data))
    got = []
    with McapChunks(path) as m, pytest.raises(McapDamageError, match="checksum"):
        for message in m.messages(set(m.channels)):
            got.append((message[0], message[1], bytes(message[2])))
    before = sum(1 for _ in expected if _[1] < chunks[5].message_start_time)
    assert got == expected[:before] and before > 0


def test_a_message_index_that_points_elsewhere_is_not_trusted(tmp_path):
    path = tmp_path / "a.mcap"
    write_mcap(path, some_messages(800))
    expected = read_mcap_library(path)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[3]
    data = bytearray(path.read_bytes())
    # the first entry's record offset (after opcode, length, channel, array length, log time)
    entry = min(chunk.message_index_offsets.values()) + 9 + 2 + 4 + 8
    data[entry] ^= 0x01
    path.write_bytes(bytes(data))
    assert read_fast(path) == expected


def test_bag_reader_runs_are_the_messages_rosbags_reads(tmp_path):
    leg = Leg(k=2000.0, d=10.0, f0=1.5)
    encoder, force = sample(
        drop_sequence(leg, drops=8, bounces=1), Sensors(), np.random.default_rng(3)
    )
    condition = Condition(setup="hydraulic", drop="free", mass_kg=0.408, height_m=0.14)
    path = write_bag(tmp_path / "bag", encoder, force, condition=condition)
    with BagReader(path) as reader:
        topics = reader.contents().topics
        assert reader._mcap_chunks(topics) is not None  # the fast reader takes this bag
        slow = [(t.topic, s, bytes(raw)) for t, s, raw in reader.messages(topics)]
        runs = list(reader.runs(topics))
        fast = [
            (topics[int(run.topic[i])].topic, int(run.log_ns[i]), run.raw(i))
            for run in runs
            for i in range(len(run))
        ]
    assert len(runs) > 1 and fast == slow
