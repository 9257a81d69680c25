"""rosbag2 files of legdrop topics, written and read with rosbags.

No ROS runtime is needed: the bench Pi has ``ros2 bag``, a pip-only install
does not. Every connection carries the contract's message type and QoS
(legdrop_daq.contract.TOPICS) and the message definition, so ``ros2 bag``,
the mcap tools and rosbags all read the bags.
"""

from __future__ import annotations

import os
from functools import cache
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from legdrop_daq.contract import ContractError, rosbags_qos, topic_spec

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
#: rosbag2 metadata version written (the one Jazzy's rosbag2 writes).
BAG_VERSION = 9


class BagError(Exception):
    """A bag cannot be written or read; the message says why."""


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
    """

    def __init__(self, path: str | os.PathLike[str], storage: str = "mcap") -> None:
        if storage not in STORAGES:
            raise BagError(f"unknown storage {storage!r}; use one of {', '.join(STORAGES)}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: give a new folder for the bag")
        if not self.path.parent.is_dir():
            raise BagError(f"{self.path.parent} is not a folder")
        self.storage = storage
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=STORAGES[storage])
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._open = False

    def __enter__(self) -> BagWriter:
        try:
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"cannot create the bag {self.path}: {exc}") from None
        self._open = True
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._open:
            self._open = False
            self._writer.close()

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
            self.counts[topic] = 0
        return connection

    def write_raw(self, topic: str, stamp_ns: int, data: bytes, msgtype: str | None = None) -> None:
        """Store one serialised (CDR) message received at ``stamp_ns``."""
        self._writer.write(self._connection(topic, msgtype), int(stamp_ns), data)
        self.counts[topic] += 1

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Serialise a rosbags message and store it."""
        msgtype = msg.__msgtype__
        data = typestore().serialize_cdr(msg, msgtype)
        self.write_raw(topic, stamp_ns, bytes(data), msgtype)
