"""Batches decoded from their CDR bytes are what the contract decodes from the message.

The bytes come from two serialisers we did not write (rclpy's, as a live
``raw=True`` subscription receives them, and rosbags', as a bag holds them);
each table must equal :meth:`BatchStream.from_msg` of the deserialised
message, and every batch the contract refuses must be refused with its
reason, also when its bytes look like a known layout's.
"""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray

from legdrop_daq.contract import ENCODER, FORCE, BatchError, CdrBatches


def batch(n: int, first: int = 0, stream=ENCODER) -> np.ndarray:
    index = np.arange(first, first + n, dtype=float)
    table = np.column_stack((index, 1.7e9 + index / stream.rate_hz, np.sin(index), np.zeros(n)))
    table[::7, 3] = int(next(iter(stream.flag_type)))  # a flag the contract knows
    return table


def rclpy_bytes(stream, table) -> bytes:
    return serialize_message(stream.to_rclpy(table))


def rclpy_decoder(stream) -> CdrBatches:
    return CdrBatches(stream, lambda raw: deserialize_message(raw, Float64MultiArray))


@pytest.mark.parametrize("stream", [ENCODER, FORCE])
def test_tables_from_bytes_are_the_contracts_tables_of_the_messages(stream):
    decoder = rclpy_decoder(stream)
    for k, n in enumerate([80, 80, 79, 81, 80, 1, 0, 80, 160, 80]):
        table = batch(n, first=100 * k, stream=stream)
        raw = rclpy_bytes(stream, table)
        expected = stream.from_msg(deserialize_message(raw, Float64MultiArray))
        got = decoder.decode(raw)
        assert got.shape == expected.shape and np.array_equal(got, expected)
        assert np.array_equal(got, table)
    # one layout learned per byte length, and the later batches read from their bytes
    assert set(decoder.headers) == {
        len(rclpy_bytes(stream, batch(n))) for n in (80, 79, 81, 1, 0, 160)
    }
    assert all(decoder.headers.values())


def test_rosbags_bytes_decode_the_same_and_differ_from_rclpys_only_in_the_padding():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    msgtype = "std_msgs/msg/Float64MultiArray"
    decoder = CdrBatches(ENCODER, lambda raw: store.deserialize_cdr(bytes(raw), msgtype))
    for k in range(5):
        table = batch(80, first=80 * k)
        raw = bytes(store.serialize_cdr(ENCODER.to_rosbags(table, store), msgtype))
        assert np.array_equal(decoder.decode(raw), table)
        ours = rclpy_bytes(ENCODER, table)  # a recorder stores these
        mask = decoder.masks[len(raw)]
        assert len(ours) == len(raw) and mask.count(0) > 0
        assert all((a == b) or not m for a, b, m in zip(raw, ours, mask, strict=False))
        assert np.array_equal(decoder.decode(ours), table) and decoder.header(ours)


def test_a_bad_value_in_a_known_layout_is_refused_with_the_contracts_reason():
    decoder = rclpy_decoder(ENCODER)
    decoder.decode(rclpy_bytes(ENCODER, batch(80)))
    msg = ENCODER.to_rclpy(batch(80, first=80))
    msg.data[4 * 5 + 2] = float("nan")  # NaN in a sample flagged good
    raw = serialize_message(msg)
    assert decoder.header(raw)  # the layout is the known one
    with pytest.raises(BatchError) as from_bytes:
        decoder.decode(raw)
    with pytest.raises(BatchError) as from_message:
        ENCODER.from_msg(deserialize_message(raw, Float64MultiArray))
    assert str(from_bytes.value) == str(from_message.value)
    assert "flagged good" in str(from_bytes.value)


def test_another_layout_of_the_same_length_is_decided_by_the_contract():
    decoder = rclpy_decoder(ENCODER)
    decoder.decode(rclpy_bytes(ENCODER, batch(80)))
    msg = ENCODER.to_rclpy(batch(80, first=80))
    label = msg.layout.dim[1].label
    msg.layout.dim[1].label = label.replace("position_m", "position_x")  # same length
    raw = serialize_message(msg)
    assert len(raw) in decoder.headers and not decoder.header(raw)
    with pytest.raises(BatchError, match="columns are labelled"):
        decoder.decode(raw)


@pytest.mark.parametrize("stream", [ENCODER, FORCE])
def test_encoded_batches_are_messages_rclpy_reads_back_as_the_table(stream):
    encoder = CdrBatches(
        stream,
        lambda raw: deserialize_message(raw, Float64MultiArray),
        lambda table: serialize_message(stream.to_rclpy(table)),
    )
    for k, n in enumerate([80, 80, 3, 80, 0, 10]):
        table = batch(n, first=100 * k, stream=stream)
        raw = encoder.encode(table)
        back = deserialize_message(raw, Float64MultiArray)  # rclpy's own reading
        assert np.array_equal(stream.from_msg(back), table)
        assert len(raw) == len(rclpy_bytes(stream, table))
    bad = batch(5, stream=stream)
    bad[2, 0] = 2.5  # not a whole index
    with pytest.raises(BatchError, match="whole-number"):
        encoder.encode(bad)
