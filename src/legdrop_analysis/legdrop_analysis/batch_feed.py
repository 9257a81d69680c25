"""Feeding one bench's recorded batches to its :class:`DropAnalyser`, as the node receives them.

Consecutive batches of a stream are gathered and fed to the analyser as one
table: the analyser's results do not depend on batch boundaries or on how
the two streams interleave, and one big table costs the same bookkeeping as
one small one. Everything gathered is fed before a condition is applied and
before a batch whose stamps or indices jump back (a looped recording), so
that conditions and resets fall exactly where they fall live.

Decoding: the first batch of each byte length is deserialised by rosbags
and its layout checked; if the contract accepts that layout, its CDR bytes
before the data are remembered (:class:`legdrop_daq.contract.CdrBatches`),
and a later batch of the same length whose bytes before the data are
identical has the same layout, so its data is read straight from its bytes.
Anything else is deserialised by rosbags and decided by the contract's
:meth:`BatchStream.from_msg`. Every gathered table then goes through the
contract's value checks
(:meth:`BatchStream.check`); if it fails, each of its batches is decided by
``from_msg`` on its own, so the contract names the bad one.

:meth:`BenchFeed.add_run` takes a run of messages (a chunk of the bag) at
once: the batches of known layout are found, cut at the jumps back and
joined with whole-array operations, and only a condition or a batch of
another layout goes through :meth:`BenchFeed.add_batch` one by one; the
order of what the analyser sees is the same.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Callable
from typing import Any

import numpy as np

from legdrop_analysis.bag_input import MessageRun
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser, DropResult
from legdrop_daq.contract import (
    ENCODER,
    FORCE,
    SAMPLE_LABEL,
    BatchError,
    BatchStream,
    CdrBatches,
    ConditionError,
    parse_condition,
)

__all__ = ["BenchFeed"]

#: Columns of both batch streams (index, stamp, value, flags).
_WIDTH = ENCODER.width
assert FORCE.width == _WIDTH
_ROW_BYTES = 8 * _WIDTH
_STREAMS = {"encoder": ENCODER, "force": FORCE}
_TWO_DOUBLES = struct.Struct("<dd")


class BenchFeed:
    """One namespace of one bag: its analyser, its pending batches, its error counts."""

    GATHER = 100

    def __init__(self, settings: AnalysisSettings, deserialize: Callable[[Any, str], Any]) -> None:
        self.analyser = DropAnalyser(settings)
        self.deserialize = deserialize
        self.bad: dict[str, list] = {}  # topic -> [count, first reason]
        # per stream: items in order, each a _Known (the data of a batch whose
        # layout is known good), a _Joined (many of them) or a deserialised message
        self.gathered: dict[str, list[Any]] = {"encoder": [], "force": []}
        self.last: dict[str, tuple[float, float]] = {}  # stream -> (last index, last stamp)
        self.topics: dict[str, tuple[str, str]] = {}  # stream -> (topic, msgtype)
        # per stream: the leading bytes of each byte length's known-good layout
        self.cdr = {role: CdrBatches(stream, bytes) for role, stream in _STREAMS.items()}

    def bad_message(self, topic: str, reason: str) -> None:
        entry = self.bad.setdefault(topic, [0, reason])
        entry[0] += 1

    # -- one message at a time

    def add_condition(self, topic: str, msgtype: str, raw: bytes) -> list[DropResult]:
        try:
            msg = self.deserialize(raw, msgtype)
        except Exception as exc:
            self.bad_message(topic, f"cannot deserialise: {_one_line(exc)}")
            return []
        results = self.flush()
        try:
            self.analyser.set_condition(parse_condition(msg.data))
        except (ConditionError, AttributeError, TypeError) as exc:
            self.bad_message(topic, str(exc))
        return results

    def _item(self, role: str, raw: bytes, msgtype: str) -> Any:
        """The data bytes of a batch of known-good layout, else the message."""
        cdr = self.cdr[role]
        head = cdr.header(raw)
        if not head:
            msg = self.deserialize(raw, msgtype)
            if not _layout_ok(_STREAMS[role], msg):
                return msg
            head = cdr.learn(raw, msg.data)
            if not head:
                return msg
        return _Known(cdr.headers[len(raw)], raw[head:])

    def add_batch(self, role: str, topic: str, msgtype: str, raw: bytes) -> list[DropResult]:
        self.topics[role] = (topic, msgtype)
        results: list[DropResult] = []
        item = self._item(role, raw, msgtype)
        rows = _first_and_last(item)
        if rows is not None:
            if self._jumps_back(role, rows[0], rows[1]):
                results += self.flush()
            self.last[role] = (rows[2], rows[3])
        gathered = self.gathered[role]
        gathered.append(item)
        if len(gathered) >= self.GATHER:
            results += self.flush()
        return results

    def _jumps_back(self, role: str, index: float, stamp: float) -> bool:
        previous = self.last.get(role)
        if previous is None:
            return False
        jump_s = self.analyser.settings.jump_back_s
        return previous[1] - stamp > jump_s or previous[0] - index > _STREAMS[role].rate_hz * jump_s

    # -- a run of messages at once

    def add_run(self, run: MessageRun, pick: np.ndarray, roles: np.ndarray) -> list[DropResult]:
        """The messages ``pick`` (indices into ``run``, in order) of this bench.

        ``roles[t]`` is the role of ``run.topics[t]``: 0 encoder, 1 force,
        2 condition. Returns the results, in order, as message by message.
        """
        results: list[DropResult] = []
        role_of = roles[run.topic[pick]]
        fast, learned = self._known(run, pick, role_of), self._learned()
        pos, n = 0, len(pick)
        while pos < n:
            slow = np.flatnonzero(~fast[pos:])
            stop = pos + int(slow[0]) if len(slow) else n
            if stop > pos:
                results += self._add_known(run, pick[pos:stop], role_of[pos:stop])
            if stop < n:
                i = int(pick[stop])
                topic = run.topics[int(run.topic[i])]
                msgtype = topic.connection.msgtype
                if role_of[stop] == 2:
                    results += self.add_condition(topic.topic, msgtype, run.raw(i))
                else:
                    try:
                        results += self.add_batch(topic.role, topic.topic, msgtype, run.raw(i))
                    except Exception as exc:
                        self.bad_message(topic.topic, f"cannot deserialise: {_one_line(exc)}")
                if self._learned() != learned:  # a new layout: the rest may be known now
                    fast[stop + 1 :] = self._known(run, pick[stop + 1 :], role_of[stop + 1 :])
                    learned = self._learned()
            pos = stop + 1
        return results

    def _learned(self) -> int:
        return sum(len(c.headers) for c in self.cdr.values())

    def _known(self, run: MessageRun, pick: np.ndarray, role_of: np.ndarray) -> np.ndarray:
        """Which of the messages are batches whose bytes before the data are a known layout's."""
        known = np.zeros(len(pick), dtype=bool)
        if not len(pick):
            return known
        lengths = run.stop[pick] - run.start[pick]
        buffer = np.frombuffer(run.records, dtype=np.uint8)
        for role_code, role in enumerate(("encoder", "force")):
            of_role = role_of == role_code
            for length in np.unique(lengths[of_role]).tolist():
                cdr = self.cdr[role]
                header = cdr.headers.get(length)
                if not header:
                    continue
                sel = np.flatnonzero(of_role & (lengths == length))
                starts = run.start[pick[sel]]
                heads = buffer[starts[:, None] + np.arange(len(header))]
                mask = np.frombuffer(cdr.masks[length], dtype=np.uint8)
                expected = np.frombuffer(header, dtype=np.uint8) & mask
                known[sel] = ((heads & mask) == expected).all(axis=1)  # padding may differ
        return known

    def _add_known(
        self, run: MessageRun, pick: np.ndarray, role_of: np.ndarray
    ) -> list[DropResult]:
        """Batches of known layout, in order: joined per stream, flushed at each jump back."""
        view = memoryview(run.records)
        cuts: set[int] = set()  # positions in pick before which everything is flushed
        parts: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        for role_code, role in enumerate(("encoder", "force")):
            sel = np.flatnonzero(role_of == role_code)
            if not len(sel):
                continue
            topic = run.topics[int(run.topic[pick[sel[0]]])]
            self.topics[role] = (topic.topic, topic.connection.msgtype)
            start, stop = run.start[pick[sel]], run.stop[pick[sel]]
            headers = self.cdr[role].headers
            data_start = start + np.array(
                [len(headers[n] or b"") for n in (stop - start).tolist()], dtype=np.int64
            )
            joined = b"".join(
                [view[a:b] for a, b in zip(data_start.tolist(), stop.tolist(), strict=True)]
            )
            table = np.frombuffer(joined, dtype="<f8").reshape(-1, _WIDTH)
            rows = (stop - data_start) // _ROW_BYTES
            ends = np.cumsum(rows)
            full = rows > 0
            if full.any():
                first, last = table[(ends - rows)[full]], table[ends[full] - 1]
                prev = np.empty((int(full.sum()), 2))
                prev[1:] = last[:-1, :2]
                previous = self.last.get(role)
                prev[0] = previous if previous is not None else (-np.inf, -np.inf)
                jump_s = self.analyser.settings.jump_back_s
                jumps = (prev[:, 1] - first[:, 1] > jump_s) | (
                    prev[:, 0] - first[:, 0] > _STREAMS[role].rate_hz * jump_s
                )
                cuts.update(sel[full][jumps].tolist())
                self.last[role] = (float(last[-1, 0]), float(last[-1, 1]))
            parts[role_code] = (
                sel,
                table,
                ends - rows,
                rows,
                np.stack([start, data_start, stop], 1),
            )
        results: list[DropResult] = []
        edges = sorted({0, *cuts, len(pick)})
        for a, b in itertools.pairwise(edges):
            if a in cuts:
                results += self.flush()
            for role_code, (sel, table, first_row, rows, spans) in parts.items():
                lo, hi = np.searchsorted(sel, [a, b]).tolist()
                if lo == hi:
                    continue
                r0 = int(first_row[lo])
                r1 = int(first_row[hi - 1] + rows[hi - 1])
                role = ("encoder", "force")[role_code]
                self.gathered[role].append(_Joined(table[r0:r1], run.records, spans[lo:hi]))
        if any(sum(_batches(i) for i in items) >= self.GATHER for items in self.gathered.values()):
            results += self.flush()
        return results

    # -- into the analyser

    def flush(self) -> list[DropResult]:
        results: list[DropResult] = []
        for role in ("encoder", "force"):
            items = self.gathered[role]
            if not items:
                continue
            self.gathered[role] = []
            stream = _STREAMS[role]
            series = self.analyser.encoder if stream is ENCODER else self.analyser.force
            tables, accepted = self._decode(stream, role, items)
            if not tables:
                continue
            table = np.concatenate(tables) if len(tables) > 1 else tables[0]
            batches_before = series.health.batches
            if stream is ENCODER:
                results += self.analyser.add_encoder(table)
            else:
                results += self.analyser.add_force(table)
            # count the batches, not the gathered tables
            series.health.batches = batches_before + accepted
        return results

    def _decode(
        self, stream: BatchStream, role: str, items: list[Any]
    ) -> tuple[list[np.ndarray], int]:
        """Checked tables of gathered items, in order, and how many batches
        they hold; bad ones left out and counted with the contract's reason."""
        if all(isinstance(i, (_Known, _Joined)) or _layout_ok(stream, i) for i in items):
            parts = [
                np.frombuffer(i.data, "<f8")
                if isinstance(i, _Known)
                else i.table.ravel()
                if isinstance(i, _Joined)
                else i.data
                for i in items
            ]
            flat = (np.concatenate(parts) if len(parts) > 1 else parts[0]).reshape(-1, _WIDTH)
            try:
                table = stream.check(flat)
            except BatchError:
                pass  # one of them is bad: let the contract say which, below
            else:
                return [table], sum(_batches(i) for i in items)
        topic, msgtype = self.topics[role]
        tables = []
        series = self.analyser.encoder if stream is ENCODER else self.analyser.force
        for item in [k for i in items for k in (i.known() if isinstance(i, _Joined) else [i])]:
            if isinstance(item, _Known):
                msg = self.deserialize(item.header + item.data, msgtype)
            else:
                msg = item
            try:
                tables.append(stream.from_msg(msg))
            except BatchError as exc:
                series.health.reject(exc)
                self.bad_message(topic, str(exc))
        return tables, len(tables)


def _first_and_last(item: Any) -> tuple[float, float, float, float] | None:
    """(index, stamp) of the first and of the last row of a batch, if it has rows."""
    if isinstance(item, _Known):
        data = item.data
        if len(data) < _ROW_BYTES:
            return None
        return (*_TWO_DOUBLES.unpack_from(data, 0),
                *_TWO_DOUBLES.unpack_from(data, len(data) - _ROW_BYTES))  # fmt: skip
    values = getattr(item, "data", None)
    if isinstance(values, np.ndarray) and values.ndim == 1 and values.size >= _WIDTH:
        return (float(values[0]), float(values[1]), float(values[-4]), float(values[-3]))
    return None


class _Known:
    """A batch whose layout is known good: its CDR bytes before the data
    (shared by every batch of that layout) and its data bytes."""

    __slots__ = ("data", "header")

    def __init__(self, header: bytes, data: bytes) -> None:
        self.header = header
        self.data = data


class _Joined:
    """Consecutive batches of known layout, joined into one table.

    ``spans`` holds each batch's (start, data start, stop) in ``records``,
    to give them back one by one (:meth:`known`) when the contract refuses
    the table and must say which batch is bad.
    """

    __slots__ = ("records", "spans", "table")

    def __init__(self, table: np.ndarray, records: Any, spans: np.ndarray) -> None:
        self.table = table
        self.records = records
        self.spans = spans

    def known(self) -> list[_Known]:
        return [
            _Known(bytes(self.records[a:b]), bytes(self.records[b:c]))
            for a, b, c in self.spans.tolist()
        ]


def _batches(item: Any) -> int:
    return len(item.spans) if isinstance(item, _Joined) else 1


def _layout_ok(stream: BatchStream, msg: Any) -> bool:
    """A fast test that passes only batches whose layout the contract accepts
    (labels, sizes, strides, offset, length); the contract's own
    :meth:`BatchStream.from_msg` decides every batch this test does not pass."""
    try:
        dims = msg.layout.dim
        if len(dims) != 2 or msg.layout.data_offset != 0:
            return False
        rows, cols = dims
        w = _WIDTH
        n = rows.size
        data = msg.data
        return (
            rows.label == SAMPLE_LABEL
            and cols.label == stream.label
            and cols.size == w
            and cols.stride == w
            and rows.stride == w * n
            and isinstance(data, np.ndarray)
            and data.dtype == np.float64
            and data.ndim == 1
            and data.size == w * n
        )
    except (AttributeError, TypeError, ValueError):
        return False


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
