"""A fast reader of the messages of an indexed MCAP file, chunk by chunk.

rosbags reads a message in about 8 us of Python (a BytesIO, a record
object and a heap merge per message); the offline analysis reads a
hundred thousand batches per bag. This reader takes the file's summary
(channels and chunk index, MCAP specification v0), decompresses each chunk
(none, lz4, zstd: what rosbag2 and rosbags write; the compressed ones with
rosbags' decompressors) with its CRC checked, and
walks its message records with one ``struct`` call each, in the order
rosbags gives: chunks by time, the messages of a chunk sorted by log time
(stable).

It reads only what it is sure of: a file without a summary, without chunk
indexes, with chunks that overlap in time (messages of several chunks
interleaved), with records outside chunks, or with an unknown compression
is refused with :class:`McapLayoutError` before a message is read, and the
caller reads it with rosbags instead. Damage found while reading (a CRC
mismatch, a cut record) raises :class:`McapDamageError` after the messages
before it.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from zlib import crc32

import numpy as np

__all__ = ["McapChannel", "McapChunks", "McapDamageError", "McapLayoutError"]

MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_DATA_END = 0x06, 0x07, 0x08, 0x0F
_RECORD = struct.Struct("<BQ")  # opcode, content length
_MESSAGE = struct.Struct("<BQHIQ")  # opcode, length, channel id, sequence, log time
_MESSAGE_HEAD = 1 + 8 + 2 + 4 + 8 + 8  # ... and publish time, then the data
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4


class McapLayoutError(Exception):
    """The file is not laid out as this reader needs (read it with rosbags)."""


class McapDamageError(Exception):
    """The file is damaged where this reader got to; one line."""


@dataclass(frozen=True)
class McapChannel:
    id: int
    topic: str
    msgtype: str  # the schema's name, e.g. std_msgs/msg/Float64MultiArray
    encoding: str  # e.g. cdr


@dataclass(frozen=True)
class _Chunk:
    start_ns: int
    end_ns: int
    offset: int
    length: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    index_offsets: tuple[int, ...]  # file offsets of its message index records
    index_length: int


def _decompressor(name: str) -> Callable[[bytes, int], bytes] | None:
    """(data, uncompressed size) -> records, for a chunk compression; None if unknown."""
    if name == "":
        return lambda data, size: data
    try:  # rosbags' own, for the compressions it reads (lz4, zstd)
        from rosbags.rosbag2.storage_mcap import DECOMPRESSORS
    except ImportError:  # another rosbags: those files are read by rosbags itself
        return None
    return DECOMPRESSORS.get(name)


class _Cursor:
    """Reads the fields of one record's content."""

    def __init__(self, data: bytes, pos: int = 0) -> None:
        self.data = data
        self.pos = pos

    def u16(self) -> int:
        (value,) = _U16.unpack_from(self.data, self.pos)
        self.pos += 2
        return value

    def u32(self) -> int:
        (value,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return value

    def u64(self) -> int:
        (value,) = _U64.unpack_from(self.data, self.pos)
        self.pos += 8
        return value

    def string(self) -> str:
        n = self.u32()
        text = bytes(self.data[self.pos : self.pos + n]).decode()
        self.pos += n
        return text

    def skip_block(self) -> None:
        self.pos += 4 + self.u32()  # a map or a byte array with a u32 length


class McapChunks:
    """An MCAP file's channels and chunks (a context manager).

    Raises :class:`McapLayoutError` when the file is not one this reader
    takes, OSError when it cannot be opened.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = open(self.path, "rb")  # noqa: SIM115 - closed by close()
        try:
            self.channels, self._chunks = self._summary()
        except BaseException:
            self._file.close()
            raise

    def __enter__(self) -> McapChunks:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    @property
    def start_ns(self) -> int:
        return self._chunks[0].start_ns if self._chunks else 0

    @property
    def end_ns(self) -> int:
        return self._chunks[-1].end_ns if self._chunks else 0

    def _summary(self) -> tuple[dict[int, McapChannel], list[_Chunk]]:
        f = self._file
        size = f.seek(0, 2)
        if size < 2 * len(MAGIC) + _FOOTER_SIZE:
            raise McapLayoutError("too short for an MCAP file")
        f.seek(0)
        if f.read(len(MAGIC)) != MAGIC:
            raise McapLayoutError("no MCAP magic at the start")
        f.seek(size - len(MAGIC) - _FOOTER_SIZE)
        tail = f.read()
        if tail[-len(MAGIC) :] != MAGIC or tail[0] != _OP_FOOTER:
            raise McapLayoutError("no footer (a file not closed?)")
        summary_start, offsets_start = struct.unpack_from("<QQ", tail, 9)
        if summary_start == 0:
            raise McapLayoutError("no summary section")
        end = offsets_start or size - len(MAGIC) - _FOOTER_SIZE
        f.seek(summary_start)
        summary = f.read(end - summary_start)
        schemas: dict[int, str] = {}
        raw_channels: list[tuple[int, int, str, str]] = []
        chunks: list[_Chunk] = []
        pos = 0
        while pos + 9 <= len(summary):
            op, length = _RECORD.unpack_from(summary, pos)
            c = _Cursor(summary, pos + 9)
            if op == _OP_SCHEMA:
                schema_id = c.u16()
                schemas[schema_id] = c.string()
            elif op == _OP_CHANNEL:
                channel_id, schema_id = c.u16(), c.u16()
                topic, encoding = c.string(), c.string()
                raw_channels.append((channel_id, schema_id, topic, encoding))
            elif op == _OP_CHUNK_INDEX:
                start_ns, end_ns, offset, chunk_length = c.u64(), c.u64(), c.u64(), c.u64()
                map_end = c.u32() + c.pos
                index_offsets = []
                while c.pos < map_end:
                    c.u16()  # the channel
                    index_offsets.append(c.u64())
                index_length = c.u64()
                compression = c.string()
                compressed, uncompressed = c.u64(), c.u64()
                chunks.append(_Chunk(start_ns, end_ns, offset, chunk_length, compression,
                                     compressed, uncompressed, tuple(index_offsets),
                                     index_length))  # fmt: skip
            pos += 9 + length
        channels = {
            cid: McapChannel(cid, topic, schemas.get(sid, ""), encoding)
            for cid, sid, topic, encoding in raw_channels
        }
        if not chunks:
            raise McapLayoutError("no chunk index")
        chunks.sort(key=lambda ch: (ch.start_ns, ch.offset))
        for before, after in itertools.pairwise(chunks):
            if after.start_ns < before.end_ns or after.offset < before.offset:
                raise McapLayoutError("chunks overlap in time")
        for ch in chunks:
            if _decompressor(ch.compression) is None:
                raise McapLayoutError(f"chunk compression {ch.compression!r}")
        self._check_no_loose_messages(chunks, summary_start)
        return channels, chunks

    def _check_no_loose_messages(self, chunks: list[_Chunk], data_end: int) -> None:
        """Refuse a file with records between the chunks that hold messages."""
        f = self._file
        pos = len(MAGIC)
        f.seek(pos)
        head = f.read(9)
        _, length = _RECORD.unpack_from(head, 0)
        pos += 9 + length  # the header record
        for ch in chunks:
            pos = self._skip_to(pos, ch.offset, data_end)
            pos = ch.offset + ch.length
        self._skip_to(pos, data_end, data_end)

    def _skip_to(self, pos: int, target: int, data_end: int) -> int:
        f = self._file
        while pos < target:
            f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                raise McapLayoutError("cut record in the data section")
            op, length = _RECORD.unpack_from(head, 0)
            if op in (_OP_MESSAGE, _OP_CHUNK):
                raise McapLayoutError("messages outside the chunk index")
            if op == _OP_DATA_END:
                return target
            pos += 9 + length
        return pos

    def chunk_bytes(self, chunk: _Chunk) -> bytes | memoryview:
        """The records of one chunk, decompressed and CRC-checked."""
        f = self._file
        f.seek(chunk.offset)
        record = memoryview(f.read(chunk.length))
        if len(record) != chunk.length:
            raise McapDamageError(f"chunk at byte {chunk.offset} cut short")
        c = _Cursor(record, 9 + 8 + 8 + 8)  # opcode, length, start, end, size
        crc = c.u32()
        compression = c.string()
        n = c.u64()
        data = record[c.pos : c.pos + n]
        decompress = _decompressor(compression)
        if decompress is None or len(data) != n:
            raise McapDamageError(f"chunk at byte {chunk.offset} is damaged")
        try:
            records = decompress(data, chunk.uncompressed_size)
        except Exception as exc:
            raise McapDamageError(f"chunk at byte {chunk.offset}: {exc}") from None
        if len(records) != chunk.uncompressed_size or (crc and crc32(records) != crc):
            raise McapDamageError(f"chunk at byte {chunk.offset}: checksum mismatch")
        return records

    def chunks(self, channel_ids: set[int]) -> Iterator[tuple[bytes | memoryview, np.ndarray]]:
        """Per chunk: its records and its messages on ``channel_ids`` in log-time order.

        The messages are a structured array (channel, log_ns, start, stop):
        the data of message i is ``records[start:stop]``.
        """
        for chunk in self._chunks:
            records = self.chunk_bytes(chunk)
            messages = self._indexed(chunk, records)
            if messages is None:
                messages = self._walk(chunk, records)
            messages = messages[np.isin(messages["channel"], list(channel_ids))]
            if len(messages) > 1 and np.any(np.diff(messages["log_ns"].astype(np.int64)) < 0):
                messages = messages[np.argsort(messages["log_ns"], kind="stable")]
            yield records, messages

    def _walk(self, chunk: _Chunk, records: bytes | memoryview) -> np.ndarray:
        """The chunk's message records, in record order, one record at a time."""
        unpack = _MESSAGE.unpack_from
        record = _RECORD.unpack_from
        found: list[tuple[int, int, int, int]] = []
        pos, end = 0, len(records)
        while pos < end:
            if end - pos < 9:
                raise McapDamageError(f"chunk at byte {chunk.offset}: cut record")
            if records[pos] == _OP_MESSAGE:
                _, length, cid, _, t = unpack(records, pos)
                nxt = pos + 9 + length
                if length < 22 or nxt > end:
                    raise McapDamageError(f"chunk at byte {chunk.offset}: bad message record")
                found.append((cid, t, pos + _MESSAGE_HEAD, nxt))
            else:
                _, length = record(records, pos)
                nxt = pos + 9 + length
            pos = nxt
        return np.array(found, dtype=_MESSAGES)

    def _indexed(self, chunk: _Chunk, records: bytes | memoryview) -> np.ndarray | None:
        """The chunk's message records, in record order, from its message index.

        Every entry is checked against the record it points to (opcode,
        channel, log time, length) and the records must tile the chunk with
        nothing but records that are not messages between them, so that no
        message can be missing. None when there is no index or it does not
        hold (then the chunk is walked).
        """
        if not chunk.index_offsets:
            return None
        f = self._file
        first = min(chunk.index_offsets)
        f.seek(first)
        block = f.read(chunk.index_length)
        entries = []
        try:
            for offset in chunk.index_offsets:
                pos = offset - first
                op, _ = _RECORD.unpack_from(block, pos)
                c = _Cursor(block, pos + 9)
                cid = c.u16()
                n = c.u32()
                if op != _OP_MESSAGE_INDEX or n % 16 or c.pos + n > len(block):
                    return None
                pairs = np.frombuffer(block, dtype="<u8", count=n // 8, offset=c.pos)
                entry = np.empty(n // 16, dtype=_MESSAGES)
                entry["channel"] = cid
                entry["log_ns"] = pairs[0::2]
                entry["start"] = pairs[1::2].astype(np.int64)  # the record's offset, for now
                entries.append(entry)
        except (struct.error, ValueError):
            return None
        found = np.concatenate(entries) if entries else np.empty(0, dtype=_MESSAGES)
        found = found[np.argsort(found["start"], kind="stable")]
        at = found["start"]
        if not self._index_holds(records, found):
            return None
        found["stop"] = (
            at + 9 + _field(np.frombuffer(records, np.uint8), at, 1, "<u8").astype(np.int64)
        )
        found["start"] = at + _MESSAGE_HEAD
        return found

    def _index_holds(self, records: bytes | memoryview, found: np.ndarray) -> bool:
        """Each entry points at its message record, and nothing else is a message."""
        at = found["start"]
        size = len(records)
        if len(at) and (at[0] < 0 or at[-1] + _MESSAGE_HEAD > size):
            return False
        buffer = np.frombuffer(records, dtype=np.uint8)
        length = _field(buffer, at, 1, "<u8").astype(np.int64)
        ends = at + 9 + length
        if not (
            (buffer[at] == _OP_MESSAGE).all()
            and (_field(buffer, at, 9, "<u2") == found["channel"]).all()
            and (_field(buffer, at, 15, "<u8") == found["log_ns"]).all()
            and (length >= 22).all()
            and (ends <= size).all()
        ):
            return False
        # between the messages (and before the first, after the last): no message
        starts = np.concatenate([at, [size]])
        previous_end = np.concatenate([[0], ends])
        return all(
            self._no_message_between(records, int(previous_end[gap]), int(starts[gap]))
            for gap in np.flatnonzero(starts != previous_end).tolist()
        )

    @staticmethod
    def _no_message_between(records: bytes | memoryview, pos: int, end: int) -> bool:
        while pos < end:
            if end - pos < 9 or records[pos] == _OP_MESSAGE:
                return False
            _, length = _RECORD.unpack_from(records, pos)
            pos += 9 + length
        return pos == end

    def messages(self, channel_ids: set[int]) -> Iterator[tuple[int, int, bytes]]:
        """(channel id, log time ns, data) of each message on ``channel_ids``, in order."""
        for records, messages in self.chunks(channel_ids):
            for cid, t, a, b in messages.tolist():
                yield cid, t, bytes(records[a:b])


def _field(buffer: np.ndarray, at: np.ndarray, offset: int, dtype: str) -> np.ndarray:
    """The little-endian ``dtype`` values at byte ``at + offset`` of ``buffer``."""
    width = np.dtype(dtype).itemsize
    raw = buffer[(at + offset)[:, None] + np.arange(width)]
    return np.ascontiguousarray(raw).view(dtype)[:, 0]


_MESSAGES = np.dtype([("channel", "<u2"), ("log_ns", "<u8"), ("start", "<i8"), ("stop", "<i8")])
