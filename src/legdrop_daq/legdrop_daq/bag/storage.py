"""rosbag2 storages that keep what they were given when the recorder dies or the disk fills.

rosbags' writer keeps an mcap chunk (up to 1 MiB, seconds of the bench's
streams) in memory until it is full, and commits a sqlite3 bag only when it
is closed: a recorder killed (a power cut, SIGKILL) loses that much, and a
full disk ends it with its summary and metadata unwritten. The storages here
are rosbags' own, with the writing to the file taken in hand:

- :meth:`DurableWriter.sync` puts everything written so far into the file:
  mcap closes the open chunk and writes it (a chunk is one self-contained
  record, so the file up to there is read by any mcap reader that reads a
  file without its summary), sqlite3 commits; :class:`~legdrop_daq.bag.files.BagWriter`
  calls it at least every ``sync_period_s``. Every ``fsync_period_s`` the
  file is also forced to the disk (a power cut loses what the kernel had not
  written yet); sqlite3 does that at each commit.
- Nothing is written to the file between two syncs, so a sync that fails (no
  space left, the file-size limit) leaves the file as the last sync left it:
  the storage forgets what came since (its counts included) and raises
  :class:`StorageFullError`; :meth:`DurableWriter.close` then writes the summary
  and metadata.yaml for what is in the file.
- A sync refuses beforehand (:class:`StorageFullError`) when the file would leave
  less than the room its summary and metadata.yaml need, against both the
  free space of the disk and the process's file-size limit (RLIMIT_FSIZE),
  so that the bag can always be closed.

These subclass rosbags' storages (``rosbags.rosbag2.storage_mcap.McapWriter``
and ``storage_sqlite3.Sqlite3Writer``) through the writer's own plug-in
table; they rely on the rosbags version pinned in requirements.txt, and
tests/test_bag_durability.py checks them against it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import resource
import sqlite3
import time
from collections import defaultdict
from io import BytesIO
from pathlib import Path
from types import MappingProxyType
from typing import Any, ClassVar

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

#: errno values that mean "no room for more".
FULL_ERRNOS = frozenset((errno.ENOSPC, errno.EFBIG, errno.EDQUOT))
#: Room kept for the summary and metadata.yaml beyond their estimate.
_ROOM_MARGIN = 64 * 1024


class StorageFullError(OSError):
    """The file cannot take more (disk full or file-size limit); the message says which."""


def room_left(path: Path) -> tuple[float, str]:
    """Bytes the file at ``path`` may still grow by, and what limits it."""
    limits: list[tuple[float, str]] = []
    try:
        stat = os.statvfs(path.parent)
        limits.append((stat.f_bavail * stat.f_frsize, "no space left on the disk"))
    except OSError:
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY:
        size = path.stat().st_size if path.exists() else 0
        limits.append((soft - size, f"the file-size limit ({soft} bytes, ulimit -f)"))
    return min(limits, default=(float("inf"), ""))


def _full(exc: BaseException) -> StorageFullError:
    reason = os.strerror(exc.errno) if isinstance(exc, OSError) and exc.errno else str(exc)
    return StorageFullError(errno.ENOSPC, reason)


class _AppendFile:
    """The mcap file as McapWriter sees it (write, tell, close), holding what
    is written since the last :meth:`flush` in memory."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        self.durable = os.fstat(self.fd).st_size  # bytes in the file after the last flush
        self.pending = bytearray()

    def write(self, data: bytes | bytearray | memoryview) -> int:
        self.pending += data
        return len(data)

    def tell(self) -> int:
        return self.durable + len(self.pending)

    def flush(self) -> None:
        """Write what is pending; on failure the file is cut back to where it was."""
        done = 0
        try:
            while done < len(self.pending):
                done += os.write(self.fd, self.pending[done:] if done else self.pending)
        except OSError:
            self.rollback()
            raise
        self.durable += len(self.pending)
        self.pending.clear()

    def rollback(self) -> None:
        """Forget what is pending and cut the file back to its last flush."""
        self.pending.clear()
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, self.durable)

    def fsync(self) -> None:
        os.fsync(self.fd)

    def close(self) -> None:
        """Write what is pending and close; on failure the file ends at the last flush."""
        if self.fd < 0:
            return
        try:
            self.flush()
            os.fsync(self.fd)
        finally:
            os.close(self.fd)
            self.fd = -1


class DurableMcap(McapWriter):
    """rosbags' mcap storage writing a whole chunk at each sync (see the module doc)."""

    def __init__(self, path: Path, compression: Any) -> None:
        super().__init__(path, compression)
        self.bio.close()  # the header rosbags wrote
        self.bio = _AppendFile(self.path)  # type: ignore[assignment]
        self.summary_written = False
        self._mark()

    # McapWriter closes a chunk by itself when it passes 1 MiB: in memory here.

    def _mark(self) -> None:
        self._mark_state = (
            len(self.chunks),
            dict(self.channel_stats),
            self.message_start_time,
            self.message_end_time,
        )

    def _restore(self) -> None:
        chunks, stats, start, end = self._mark_state
        del self.chunks[chunks:]
        for cid in self.channel_stats:  # (channels added since keep a count of 0)
            self.channel_stats[cid] = stats.get(cid, 0)
        self.message_start_time, self.message_end_time = start, end
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def pending_bytes(self) -> int:
        return len(self.bio.pending) + self.chunk.bio.tell()  # type: ignore[attr-defined]

    def summary_room(self) -> int:
        """Bytes the summary and footer take at most, as the bag stands."""
        defs = sum(len(s.name) + len(s.data) + 32 for s in self.schemas)
        defs += sum(len(c.topic) + len(c.metadata) + 48 for c in self.channels)
        chunk_index = 96 + 10 * len(self.channels)
        return 2 * defs + (len(self.chunks) + 1) * chunk_index + 10 * len(self.channels) + 4096

    def sync(self, fsync: bool) -> None:
        """Write the open chunk; StorageFullError (and nothing written) when there is no room."""
        if self.chunk.msgs:
            self.close_chunk()
        bio: _AppendFile = self.bio  # type: ignore[assignment]
        if not bio.pending:
            return
        room, why = room_left(self.path)
        if len(bio.pending) + self.summary_room() + _ROOM_MARGIN > room:
            bio.rollback()
            self._restore()
            raise StorageFullError(errno.ENOSPC, why)
        try:
            bio.flush()
            if fsync:
                bio.fsync()
        except OSError as exc:
            self._restore()  # (flush cut the file back already)
            raise _full(exc) if exc.errno in FULL_ERRNOS else exc from None
        self._mark()

    def discard(self) -> None:
        """Forget everything since the last sync."""
        self.bio.rollback()  # type: ignore[attr-defined]
        self._restore()

    def close(self, version: int, metadata: str) -> None:
        """The summary and footer; a file that cannot take them is left ending
        at its last chunk (any mcap reader reads it without a summary)."""
        try:
            super().close(version, metadata)
            self.summary_written = True
        except OSError:
            self.bio.close()  # (the failed write cut the file back already)


class DurableSqlite3(Sqlite3Writer):
    """rosbags' sqlite3 storage committing at each sync (see the module doc)."""

    def __init__(self, path: Path, compression: Any) -> None:
        super().__init__(path, compression)
        self.conn.commit()  # the schema
        # The recorder writes from its writer thread (one thread at a time).
        self.conn.close()
        self.conn = sqlite3.connect(f"file:{self.path}", uri=True, check_same_thread=False)
        self.cursor = self.conn.cursor()
        self._pending = 0
        self.summary_written = False

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        super().write(connection, timestamp, data)
        self._pending += len(data) + 64

    def pending_bytes(self) -> int:
        return self._pending

    def sync(self, fsync: bool) -> None:
        """Commit (sqlite forces it to the disk at each commit: ``fsync`` is moot)."""
        del fsync
        if not self.conn.in_transaction:
            return
        room, why = room_left(self.path)
        # rows take their size and about a third more in pages, the journal a few pages
        if 1.4 * self._pending + 2 * _ROOM_MARGIN > room:
            self.discard()
            raise StorageFullError(errno.ENOSPC, why)
        try:
            self.conn.commit()
        except sqlite3.OperationalError as exc:
            self.discard()
            if "full" in str(exc) or "too large" in str(exc):
                raise StorageFullError(errno.ENOSPC, str(exc)) from None
            raise
        self._pending = 0

    def discard(self) -> None:
        with contextlib.suppress(sqlite3.Error):
            self.conn.rollback()
        self._pending = 0

    def close(self, version: int, metadata: str) -> None:
        try:
            super().close(version, metadata)
            self.summary_written = True
        except sqlite3.Error:
            self.discard()
            self.conn.close()


class DurableWriter(Writer):
    """rosbags' Writer with the storages above; :meth:`sync` puts what it was
    given into the file, :meth:`discard` forgets what came since the last sync."""

    STORAGE_PLUGINS: ClassVar = MappingProxyType(
        {StoragePlugin.SQLITE3: DurableSqlite3, StoragePlugin.MCAP: DurableMcap}
    )

    def open(self) -> None:
        super().open()
        self._mark()

    def _mark(self) -> None:
        self._mark_state = (dict(self.counts), self.min_timestamp, self.max_timestamp)

    def sync(self, fsync: bool = False) -> None:
        """Raises StorageFullError (then nothing since the last sync is in the bag)."""
        storage: DurableMcap | DurableSqlite3 = self.storage  # type: ignore[assignment]
        try:
            storage.sync(fsync)
        except OSError:
            self._restore()
            raise
        self._mark()

    def discard(self) -> None:
        self.storage.discard()  # type: ignore[union-attr]
        self._restore()

    def _restore(self) -> None:
        counts, self.min_timestamp, self.max_timestamp = self._mark_state
        for cid in self.counts:
            self.counts[cid] = counts.get(cid, 0)

    def pending_bytes(self) -> int:
        return self.storage.pending_bytes()  # type: ignore[union-attr]

    def close(self) -> bool:
        """Close the bag: True if the storage's summary went in too (an mcap
        file that had no room for it ends at its last chunk; metadata.yaml is
        written either way)."""
        storage = self.storage
        super().close()
        return bool(getattr(storage, "summary_written", False))


def sync_due(last_sync: float, period_s: float, now: float | None = None) -> bool:
    """True when ``period_s`` has passed since ``last_sync`` (time.monotonic)."""
    return (time.monotonic() if now is None else now) - last_sync >= period_s
