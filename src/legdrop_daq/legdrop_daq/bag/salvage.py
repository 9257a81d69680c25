"""Reading what a bag that was never closed, or was damaged, still holds.

A recorder that dies (killed, the power lost on the bench Pi) leaves an mcap
file without its summary and footer, or a sqlite3 database with no metadata
row, and a bag folder without metadata.yaml; rosbags then refuses to open
it. What was written before is still there:

- mcap: the file is a sequence of records (opcode u8, length u64, body);
  channels and schemas are defined before the messages that use them, and
  messages sit in chunks (uncompressed, lz4 or zstd). :class:`SalvagedBag`
  walks the records from the start and stops at the first one that is cut
  or unreadable (an uncompressed chunk is read up to its cut);
- sqlite3: the messages table is read with Python's sqlite3 module, which
  reads a database whose last pages are missing as far as it can.

legdrop-record writes the file at least every 0.25 s (a whole chunk, a
commit), so such a bag ends at most that long before the recorder stopped.
:meth:`SalvagedBag.report` says what the bag holds and what is missing, in
one line; legdrop-play and legdrop-analyze print it.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_FOOTER = 0x03, 0x04, 0x05, 0x06, 0x02
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")


class SalvageError(Exception):
    """Nothing could be read from the bag (the message says why)."""


@dataclass
class SalvagedConnection:
    """A topic of a salvaged bag (the fields of a rosbags connection that the tools use)."""

    id: int
    topic: str
    msgtype: str
    msgcount: int = 0


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise ValueError("a string runs past its record")
    return bytes(buf[pos : pos + n]).decode("utf-8"), pos + n


def bag_files(path: Path, suffix: str) -> list[Path]:
    """The storage files of a bag folder (or the file itself)."""
    if path.is_file():
        return [path] if path.suffix == suffix else []
    return sorted(path.glob(f"*{suffix}"))


class SalvagedBag:
    """A bag read record by record, as far as it goes (see the module doc).

    ``connections``, ``start_time``, ``end_time`` (ns) and
    ``messages(connections=...)`` as rosbags' readers have them; ``damage``
    says where reading stopped (None: the files end cleanly), ``closed``
    whether the bag was closed by its writer (metadata.yaml and, for mcap,
    the footer).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise SalvageError(f"{self.path}: no such file or directory")
        self._mcap = bag_files(self.path, ".mcap")
        self._db3 = bag_files(self.path, ".db3")
        if not self._mcap and not self._db3:
            raise SalvageError(f"{self.path}: no .mcap or .db3 file to read")
        self.damage: str | None = None
        self.footer = False
        self._channels: dict[tuple[int, int], SalvagedConnection] = {}
        self.start_time = self.end_time = 0
        count = 0
        for conn, stamp, _ in self._walk():
            conn.msgcount += 1
            if not count:
                self.start_time = self.end_time = stamp
            self.start_time = min(self.start_time, stamp)
            self.end_time = max(self.end_time, stamp)
            count += 1
        self.message_count = count
        self.connections = list(self._channels.values())

    @property
    def closed(self) -> bool:
        folder = self.path if self.path.is_dir() else self.path.parent
        metadata = (folder / "metadata.yaml").is_file()
        return metadata and (self.footer or not self._mcap) and self.damage is None

    def __enter__(self) -> SalvagedBag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        pass

    def messages(
        self, connections: Iterable[SalvagedConnection] | None = None
    ) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        """(connection, log time ns, raw CDR bytes) in file order."""
        wanted = None if connections is None else {id(c) for c in connections}
        for conn, stamp, raw in self._walk():
            if wanted is None or id(conn) in wanted:
                yield conn, stamp, raw

    def report(self) -> str:
        """One line: what the bag holds and what is missing from it."""
        span = (self.end_time - self.start_time) * 1e-9 if self.message_count else 0.0
        holds = f"{self.message_count} messages over {span:.1f} s"
        if self.closed:
            return f"{self.path}: {holds}"
        why = self.damage or "its writer did not close it (killed, or the power went)"
        return (
            f"{self.path}: not closed: {why}; read as far as it goes: {holds}; what its"
            " recorder received after its last write to the file is not in it"
            " (legdrop-record writes at least every 0.25 s)"
        )

    # -- mcap -----------------------------------------------------------------

    def _records(self, data: memoryview) -> Iterator[tuple[int, memoryview, bool]]:
        """(opcode, body, whole) of each record; a cut last record comes with
        whole = False (an uncompressed chunk can still be read up to the cut)."""
        if bytes(data[:8]) != MAGIC:
            raise ValueError("not an mcap file")
        pos = 8
        while pos < len(data):
            if pos + 9 > len(data):
                if bytes(data[pos:]) != MAGIC[: len(data) - pos]:
                    self.damage = "the file ends inside a record header"
                return
            op = data[pos]
            (length,) = _U64.unpack_from(data, pos + 1)
            body_at = pos + 9
            if body_at + length > len(data):
                self.damage = "the file ends inside a record (the last chunk is cut)"
                yield op, data[body_at:], False
                return
            yield op, data[body_at : body_at + length], True
            pos = body_at + length

    def _chunk_records(
        self, body: memoryview, whole: bool
    ) -> Iterator[tuple[int, memoryview, bool]]:
        try:
            pos = 8 + 8  # start and end times
            (size,) = _U64.unpack_from(body, pos)
            pos += 8 + 4  # uncompressed size, crc
            compression, pos = _string(body, pos)
            (n,) = _U64.unpack_from(body, pos)
            pos += 8
        except (struct.error, ValueError):
            if whole:
                raise ValueError("a chunk's header runs past its record") from None
            return  # cut inside the chunk's header: nothing of it to read
        records = body[pos : pos + n]
        if compression:
            if not whole:
                return  # a cut compressed chunk cannot be read
            from rosbags.rosbag2.storage_mcap import DECOMPRESSORS

            if compression not in DECOMPRESSORS:
                raise ValueError(f"unknown chunk compression {compression!r}")
            records = memoryview(DECOMPRESSORS[compression](bytes(records), size))
        inner = 0
        while inner + 9 <= len(records):
            op = records[inner]
            (length,) = _U64.unpack_from(records, inner + 1)
            start = inner + 9
            if start + length > len(records):
                if whole:
                    raise ValueError("a chunk record runs past its chunk")
                return  # the cut
            yield op, records[start : start + length], True
            inner = start + length

    def _walk_mcap(self, index: int, path: Path) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        data = memoryview(path.read_bytes())
        schemas: dict[int, str] = {}
        try:
            stack = [self._records(data)]
        except ValueError as exc:
            self.damage = f"{path.name}: {exc}"
            return
        while stack:
            try:
                op, body, whole = next(stack[-1])
            except StopIteration:
                stack.pop()
                continue
            except ValueError as exc:
                self.damage = f"{path.name}: {exc}"
                return
            try:
                if op == _OP_CHUNK:
                    stack.append(self._chunk_records(body, whole))
                elif not whole:
                    return
                elif op == _OP_FOOTER:
                    self.footer = True
                elif op == _OP_SCHEMA:
                    (sid,) = _U16.unpack_from(body, 0)
                    name, _ = _string(body, 2)
                    schemas[sid] = name
                elif op == _OP_CHANNEL:
                    (cid, sid) = struct.unpack_from("<HH", body, 0)
                    topic, _ = _string(body, 4)
                    key = (index, cid)
                    if key not in self._channels:
                        self._channels[key] = SalvagedConnection(
                            len(self._channels) + 1, topic, schemas.get(sid, "")
                        )
                elif op == _OP_MESSAGE:
                    cid, _, log_time, _ = _MSG_HEAD.unpack_from(body, 0)
                    conn = self._channels.get((index, cid))
                    if conn is not None:
                        yield conn, log_time, bytes(body[_MSG_HEAD.size :])
            except (ValueError, struct.error) as exc:
                self.damage = f"{path.name}: a damaged record ({exc})"
                return

    # -- sqlite3 --------------------------------------------------------------

    def _walk_db3(self, index: int, path: Path) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        # Read-only; a journal left by a killed writer holds only the
        # uncommitted transaction, which immutable=1 reads past.
        try:
            db = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
        except sqlite3.Error as exc:
            self.damage = f"{path.name}: cannot be opened ({exc})"
            return
        try:
            for tid, name, msgtype in db.execute("SELECT id, name, type FROM topics"):
                key = (index, tid)
                if key not in self._channels:
                    self._channels[key] = SalvagedConnection(len(self._channels) + 1, name, msgtype)
            rows = db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id")
            for tid, stamp, raw in rows:
                conn = self._channels.get((index, tid))
                if conn is not None:
                    yield conn, int(stamp), bytes(raw)
        except sqlite3.DatabaseError as exc:
            self.damage = f"{path.name}: the database is damaged ({exc})"
        finally:
            db.close()

    def _walk(self) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        self.damage = None
        for i, path in enumerate(self._mcap):
            yield from self._walk_mcap(i, path)
        for i, path in enumerate(self._db3):
            yield from self._walk_db3(len(self._mcap) + i, path)
