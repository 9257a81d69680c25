"""Batches straight from their serialised (CDR) bytes, decided by the contract.

A subscriber that takes a batch as the deserialised message pays for
building it (rclpy: about 0.2 ms a batch, more than all the rest of a
consumer's work). :class:`CdrBatches` takes the raw bytes instead (an rclpy
``raw=True`` subscription, a bag's record): the first batch of each byte
length is deserialised by the caller's ``deserialize`` and decided by
:meth:`BatchStream.from_msg`; when the contract accepts it, the bytes before
its data are remembered. Those bytes hold every field before the data (the
layout's labels, sizes, strides, offset and the data's length), so a later
batch of the same length that begins with the same bytes (but for the
alignment padding, which rclpy's serialiser leaves as it finds it) has the
same, accepted layout: its data is read from its bytes and goes through the
contract's value checks (:meth:`BatchStream.check`). Anything else is
deserialised and decided by ``from_msg``, as before. The table is the same
either way.

:meth:`CdrBatches.encode` is the other way, for a publisher: the bytes of a
batch of N rows are the bytes before the data of one serialised batch of N
rows (the caller's ``serialize``, done once per N) and the table's values.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from legdrop_daq.contract.tables import BatchStream

__all__ = ["CdrBatches", "padding_mask"]


class CdrBatches:
    """Decodes one stream's batches from their CDR bytes (see the module docstring).

    ``deserialize(raw)`` returns the message of ``raw`` (rclpy's or rosbags');
    :meth:`decode` raises the contract's :class:`BatchError` for a bad batch.
    """

    def __init__(
        self,
        stream: BatchStream,
        deserialize: Callable[[bytes], Any],
        serialize: Callable[[np.ndarray], bytes] | None = None,
    ) -> None:
        self.stream = stream
        self.deserialize = deserialize
        self.serialize = serialize
        self._leads: dict[int, bytes] = {}  # rows -> the bytes before the data
        #: byte length -> the bytes before the data of an accepted batch of
        #: that length, or None when one of that length had another layout
        self.headers: dict[int, bytes | None] = {}
        #: byte length -> those bytes' mask: 0xFF, and 0 at alignment padding
        self.masks: dict[int, bytes] = {}
        self._expect: dict[int, tuple[int, int]] = {}  # length -> (mask, masked header)

    def header(self, raw: bytes | memoryview) -> int:
        """The length of ``raw``'s known-good leading bytes, 0 when not known."""
        expect = self._expect.get(len(raw))
        if expect is None:
            return 0
        mask, masked = expect
        head = len(self.masks[len(raw)])
        if int.from_bytes(raw[:head], "little") & mask == masked:
            return head
        return 0

    def learn(self, raw: bytes | memoryview, values: Any) -> int:
        """Remember ``raw``'s leading bytes, if its message's data (``values``, a
        batch the contract accepted) are its last bytes; their length, else 0."""
        if len(raw) in self.headers:
            return 0
        self.headers[len(raw)] = None
        data = np.asarray(values, dtype=np.float64).ravel()
        head = len(raw) - 8 * data.size
        if head <= 0 or not np.array_equal(np.frombuffer(raw, "<f8", offset=head), data):
            return 0
        header = bytes(raw[:head])
        mask = padding_mask(header)
        if mask is None:
            return 0
        self.headers[len(raw)] = header
        self.masks[len(raw)] = mask
        bits = int.from_bytes(mask, "little")
        self._expect[len(raw)] = (bits, int.from_bytes(header, "little") & bits)
        return head

    def decode(self, raw: bytes | memoryview) -> np.ndarray:
        """The checked ``(N, 4)`` table of one batch's CDR bytes."""
        head = self.header(raw)
        if head:
            table = np.frombuffer(raw, "<f8", offset=head).reshape(-1, self.stream.width)
            return self.stream.check(table)
        table = self.stream.from_msg(self.deserialize(bytes(raw)))
        self.learn(raw, table)
        return table

    def encode(self, table: Any) -> bytes:
        """The CDR bytes of one batch (checked by the contract; ``serialize``,
        given to the constructor, makes the leading bytes once per row count)."""
        arr = self.stream.check(table)
        lead = self._leads.get(len(arr))
        if lead is None:
            if self.serialize is None:
                raise TypeError("CdrBatches.encode needs the serialize callable")
            raw = self.serialize(arr)
            head = len(raw) - arr.size * 8
            if head <= 0 or raw[head:] != np.ascontiguousarray(arr, dtype="<f8").tobytes():
                raise ValueError("the serialised batch does not end with its data")
            lead = self._leads[len(arr)] = bytes(raw[:head])
        return lead + np.ascontiguousarray(arr, dtype="<f8").tobytes()


def padding_mask(header: bytes) -> bytes | None:
    """0xFF for each byte of a Float64MultiArray's CDR bytes before its data, 0 for
    each alignment padding byte; None when the bytes are not laid out so.

    Little- or big-endian CDR (encapsulation 0x0000 / 0x0001), alignment
    relative to the byte after the 4-byte encapsulation header.
    """
    if len(header) < 4 or header[:2] not in (b"\x00\x00", b"\x00\x01"):
        return None
    order = "little" if header[1] == 1 else "big"
    mask = bytearray(b"\xff" * len(header))
    pos = 4

    def align(width: int) -> None:
        nonlocal pos
        while (pos - 4) % width:
            if pos < len(mask):
                mask[pos] = 0
            pos += 1

    def u32() -> int:
        nonlocal pos
        align(4)
        value = int.from_bytes(header[pos : pos + 4], order)
        pos += 4
        return value

    dims = u32()
    if dims > 16:
        return None
    for _ in range(dims):
        label = u32()  # the label's length, with its NUL (read before pos moves on)
        pos += label
        u32()  # size
        u32()  # stride
    u32()  # data_offset
    u32()  # the data's length
    align(8)
    return bytes(mask) if pos == len(header) else None
