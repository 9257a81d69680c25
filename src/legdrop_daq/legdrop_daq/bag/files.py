"""rosbag2 files of legdrop topics, written and read with rosbags.

No ROS runtime is needed: the bench Pi has ``ros2 bag``, a pip-only install
does not. Every connection carries the contract's message type and QoS
(legdrop_daq.contract.TOPICS) and the message definition, so ``ros2 bag``,
the mcap tools and rosbags all read the bags.
"""

from __future__ import annotations

import os
import time
from functools import cache
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, WriterError
from rosbags.typesys import Stores, get_typestore

from legdrop_daq.bag.storage import DurableWriter, StorageFullError
from legdrop_daq.contract import ContractError, rosbags_qos, topic_spec

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
#: rosbag2 metadata version written (the one Jazzy's rosbag2 writes).
BAG_VERSION = 9


class BagError(Exception):
    """A bag cannot be written or read; the message says why."""


class BagFullError(BagError):
    """The bag's file cannot take more (disk full, file-size limit); the bag
    holds everything up to its last sync and can still be closed."""


@cache
def typestore() -> Any:
    """The ROS 2 Jazzy message types of rosbags."""
    return get_typestore(Stores.ROS2_JAZZY)


class BagWriter:
    """Writes legdrop messages into a new rosbag2 bag folder.

    ``write_raw(topic, stamp_ns, cdr_bytes)`` stores a serialised message as
    it came off the wire; ``write(topic, stamp_ns, msg)`` serialises a rosbags
    message first. Connections are added on first use, with the type and QoS
    of the contract (topic names may carry a namespace). Use as a context
    manager; the bag is complete once closed.

    What is written reaches the file at least every ``sync_period_s`` (an mcap
    chunk, a sqlite3 commit; :mod:`legdrop_daq.bag.storage`), and the disk
    every ``fsync_period_s``: a process killed, or a power cut, loses at most
    that much. :meth:`sync_if_due` lets a writer that is idle keep that
    promise. When the file cannot take more, :class:`BagFullError` is raised and
    the bag keeps what it had at its last sync; :meth:`close` still writes
    its summary and metadata.yaml.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        storage: str = "mcap",
        *,
        sync_period_s: float = 0.25,
        fsync_period_s: float = 0.5,
    ) -> None:
        if storage not in STORAGES:
            raise BagError(f"unknown storage {storage!r}; use one of {', '.join(STORAGES)}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: give a new folder for the bag")
        if not self.path.parent.is_dir():
            raise BagError(f"{self.path.parent} is not a folder")
        self.storage = storage
        self.sync_period_s = sync_period_s
        self.fsync_period_s = fsync_period_s
        self._writer = DurableWriter(
            self.path, version=BAG_VERSION, storage_plugin=STORAGES[storage]
        )
        self._connections: dict[str, Any] = {}
        self._open = False
        #: why the bag took no more (BagFullError's message), or None
        self.full: str | None = None
        #: True once closed with its summary (an mcap file without room for it ends at its
        #: last chunk, readable without one)
        self.summary_written = False
        self._last_sync = self._last_fsync = time.monotonic()

    def __enter__(self) -> BagWriter:
        try:
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"cannot create the bag {self.path}: {exc}") from None
        self._open = True
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic in the bag (after a BagFullError: those it holds)."""
        return {topic: self._writer.counts[c.id] for topic, c in self._connections.items()}

    def sync(self) -> None:
        """Put everything written so far into the file (BagFullError if it has no room)."""
        if not self._open or self.full is not None:
            return
        now = time.monotonic()
        fsync = now - self._last_fsync >= self.fsync_period_s
        try:
            self._writer.sync(fsync=fsync)
        except StorageFullError as exc:
            self.full = f"{self.path}: {exc.strerror}: the bag holds what came before"
            raise BagFullError(self.full) from None
        except OSError as exc:
            self._writer.discard()
            self.full = f"{self.path}: cannot write ({exc.strerror or exc})"
            raise BagFullError(self.full) from None
        self._last_sync = now
        if fsync:
            self._last_fsync = now

    def sync_if_due(self) -> None:
        if time.monotonic() - self._last_sync >= self.sync_period_s:
            self.sync()

    def close(self) -> None:
        """Sync, then write the summary and metadata.yaml (also after BagFullError).

        Raises BagError when metadata.yaml cannot be written.
        """
        if not self._open:
            return
        self._open = False
        if self.full is None:
            try:
                self._writer.sync(fsync=True)
            except OSError as exc:
                self._writer.discard()
                self.full = f"{self.path}: {exc.strerror or exc}: the bag holds what came before"
        else:
            self._writer.discard()
        try:
            self.summary_written = self._writer.close()
        except OSError as exc:
            raise BagError(f"cannot write {self.path / 'metadata.yaml'}: {exc}") from None

    def set_custom_data(self, key: str, value: str) -> None:
        """Store a key/value string in the bag's metadata (rosbag2 custom_data)."""
        self._writer.set_custom_data(key, value)

    def _connection(self, topic: str, msgtype: str | None) -> Any:
        connection = self._connections.get(topic)
        if connection is None:
            try:
                spec = topic_spec(topic)
            except ContractError:
                if msgtype is None:
                    raise BagError(f"{topic!r} is not a legdrop topic and has no type") from None
                qos = []
            else:
                if msgtype not in (None, spec.msgtype):
                    raise BagError(f"{topic}: type {msgtype}, the contract says {spec.msgtype}")
                msgtype = spec.msgtype
                qos = [rosbags_qos(spec.qos)]
            connection = self._writer.add_connection(
                topic, msgtype, typestore=typestore(), offered_qos_profiles=qos
            )
            self._connections[topic] = connection
        return connection

    def write_raw(self, topic: str, stamp_ns: int, data: bytes, msgtype: str | None = None) -> None:
        """Store one serialised (CDR) message received at ``stamp_ns``.

        Raises BagFullError once the file has no room (the message is not stored).
        """
        if self.full is not None:
            raise BagFullError(self.full)
        self._writer.write(self._connection(topic, msgtype), int(stamp_ns), data)
        self.sync_if_due()

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Serialise a rosbags message and store it."""
        msgtype = msg.__msgtype__
        data = typestore().serialize_cdr(msg, msgtype)
        self.write_raw(topic, stamp_ns, bytes(data), msgtype)
