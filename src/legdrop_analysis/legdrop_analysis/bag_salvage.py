"""Reading what a damaged or truncated rosbag2 bag still holds, for the analysis.

The records are walked by :class:`legdrop_daq.bag.salvage.SalvagedBag` (the
player reads salvaged bags the same way); this module offers its contents
through the interface of :class:`legdrop_analysis.bag_input.BagReader`
(contents, messages, deserialize), so the offline analysis feeds what it
yields through the same path. Messages come in file order.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from legdrop_analysis.bag_input import (
    BagContents,
    BagError,
    BagTopic,
    MessageRun,
    legdrop_topics,
    message_runs,
)
from legdrop_daq.bag.salvage import SalvagedBag, SalvageError


class SalvageReader:
    """A damaged bag, read as far as it goes (see the module doc)."""

    def __init__(self, path: str | Path) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        self._store = get_typestore(Stores.ROS2_JAZZY)
        try:
            self.bag = SalvagedBag(self.path)
        except SalvageError as exc:
            raise BagError(str(exc)) from None

    @property
    def damage(self) -> str | None:
        return self.bag.damage

    def report(self) -> str:
        """One line: what the bag holds and what is missing (SalvagedBag.report)."""
        return self.bag.report()

    def __enter__(self) -> SalvageReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.bag.close()

    def contents(self) -> BagContents:
        topics, problems = legdrop_topics(self.path, self.bag.connections)
        return BagContents(self.path, topics, problems, self.bag.start_time, self.bag.end_time)

    def messages(self, topics: list[BagTopic]) -> Iterator[tuple[BagTopic, int, bytes]]:
        by_conn = {id(t.connection): t for t in topics}
        for conn, stamp, raw in self.bag.messages([t.connection for t in topics]):
            yield by_conn[id(conn)], stamp, raw

    def runs(self, topics: list[BagTopic]) -> Iterator[MessageRun]:
        """:meth:`messages` in runs, as :meth:`BagReader.runs` gives them."""
        yield from message_runs(self.messages(topics), topics)

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._store.deserialize_cdr(raw, msgtype)
