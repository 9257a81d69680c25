"""Offline analysis of bags: the same :class:`DropAnalyser` the node runs.

Each bag is read in log-time order and every message is fed to the analyser
of its namespace exactly as the node receives it (decoded and checked by the
contract). Problems do not stop the analysis: a missing or unreadable bag, a
bag without legdrop topics, a topic of the wrong type, malformed batches, a
truncated bag are each reported as one line in ``Report.errors``, and what
could be analysed is still in ``Report.drops``.

Plain Python, no ROS runtime (rosbags reads the bags).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from legdrop_analysis.bag_input import BagError, BagReader
from legdrop_analysis.bag_salvage import SalvageReader
from legdrop_analysis.damper import DamperFit, DamperFitError, fit_damper
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser, DropResult
from legdrop_analysis.stream_health import StreamHealth
from legdrop_daq.contract import (
    ENCODER,
    FORCE,
    SAMPLE_LABEL,
    BatchError,
    BatchStream,
    ConditionError,
    parse_condition,
)

#: Columns of both batch streams (index, stamp, value, flags).
_WIDTH = ENCODER.width
assert FORCE.width == _WIDTH

ProgressCallback = Callable[[str, float, float], None]  # (bag, fraction, data seconds)


@dataclass
class AnalysedDrop:
    bag: str
    namespace: str
    result: DropResult
    damper: DamperFit | None = None

    def as_dict(self) -> dict:
        out = {"bag": self.bag, "namespace": self.namespace, **self.result.as_dict()}
        if self.damper is not None:
            out["damper_rate_nspm"] = self.damper.rate_nspm
            out["damper_offset_n"] = self.damper.offset_n
            out["damper_r_squared"] = self.damper.r_squared
            out["damper_time_to_peak_s"] = self.damper.time_to_peak_s
            out["damper_e_dissipated_j"] = self.damper.e_dissipated_j
            out["damper_e_balance_j"] = self.damper.e_balance_j
        return out


@dataclass
class Report:
    drops: list[AnalysedDrop] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    health: dict[tuple[str, str, str], StreamHealth] = field(default_factory=dict)
    samples: int = 0
    data_seconds: float = 0.0
    messages: int = 0


def analyze_bags(
    paths: Iterable[str | Path],
    settings: AnalysisSettings,
    *,
    damper_setups: Iterable[str] = (),
    progress: ProgressCallback | None = None,
) -> Report:
    report = Report()
    dampers = set(damper_setups)
    for path in paths:
        _analyze_one(Path(path), settings, dampers, progress, report)
    return report


class _Bench:
    """One namespace of one bag: its analyser, its pending batches, its error counts.

    Consecutive batches of a stream are gathered (up to ``GATHER`` of them)
    and fed to the analyser as one table: the analyser's results do not depend
    on batch boundaries or on how the two streams interleave, and one big
    table costs the same bookkeeping as one small one. Everything gathered is
    fed before a condition is applied and before a batch whose stamps or
    indices jump back (a looped recording), so that conditions and resets fall
    exactly where they fall live.

    Decoding: the first batch of each byte length is deserialised by rosbags
    and its layout checked; if the contract accepts that layout, its CDR bytes
    before the data are remembered, and a later batch of the same length whose
    bytes before the data are identical has the same layout, so its data is
    read straight from its bytes. Anything else is deserialised by rosbags and
    decided by the contract's :meth:`BatchStream.from_msg`. Every gathered
    table then goes through the contract's value checks
    (:meth:`BatchStream.check`); if it fails, each of its batches is decided
    by ``from_msg`` on its own, so the contract names the bad one.
    """

    GATHER = 100

    def __init__(self, settings: AnalysisSettings, deserialize: Callable[[Any, str], Any]) -> None:
        self.analyser = DropAnalyser(settings)
        self.deserialize = deserialize
        self.bad: dict[str, list] = {}  # topic -> [count, first reason]
        # per stream: items in order, each bytes (the data of a batch whose
        # layout is known good) or a deserialised message
        self.gathered: dict[str, list[Any]] = {"encoder": [], "force": []}
        self.last: dict[str, tuple[float, float]] = {}  # stream -> (last index, last stamp)
        self.topics: dict[str, tuple[str, str]] = {}  # stream -> (topic, msgtype)
        self._headers: dict[tuple[str, int], bytes | None] = {}

    def bad_message(self, topic: str, reason: str) -> None:
        entry = self.bad.setdefault(topic, [0, reason])
        entry[0] += 1

    def _item(self, role: str, raw: bytes, msgtype: str) -> Any:
        """The data bytes of a batch of known-good layout, else the message."""
        key = (role, len(raw))
        header = self._headers.get(key, b"")
        if header and raw[: len(header)] == header:
            return _Known(header, raw[len(header) :])
        msg = self.deserialize(raw, msgtype)
        if key not in self._headers:
            stream = ENCODER if role == "encoder" else FORCE
            self._headers[key] = None
            if _layout_ok(stream, msg):
                size = 8 * msg.data.size
                head = len(raw) - size
                payload = raw[head:]
                if head > 0 and np.array_equal(np.frombuffer(payload, "<f8"), msg.data):
                    self._headers[key] = bytes(raw[:head])
                    return _Known(self._headers[key], payload)
        return msg

    def add_batch(self, role: str, topic: str, msgtype: str, raw: bytes) -> list[DropResult]:
        self.topics[role] = (topic, msgtype)
        results: list[DropResult] = []
        item = self._item(role, raw, msgtype)
        rows = _first_and_last(item)
        if rows is not None:
            previous = self.last.get(role)
            if previous is not None:
                jump_s = self.analyser.settings.jump_back_s
                rate = ENCODER.rate_hz if role == "encoder" else FORCE.rate_hz
                if previous[1] - rows[1] > jump_s or previous[0] - rows[0] > rate * jump_s:
                    results += self.flush()
            self.last[role] = (rows[2], rows[3])
        gathered = self.gathered[role]
        gathered.append(item)
        if len(gathered) >= self.GATHER:
            results += self.flush()
        return results

    def flush(self) -> list[DropResult]:
        results: list[DropResult] = []
        for role in ("encoder", "force"):
            items = self.gathered[role]
            if not items:
                continue
            self.gathered[role] = []
            stream = ENCODER if role == "encoder" else FORCE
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
        if all(isinstance(i, _Known) or _layout_ok(stream, i) for i in items):
            parts = [
                np.frombuffer(i.data, "<f8") if isinstance(i, _Known) else i.data for i in items
            ]
            flat = np.concatenate(parts).reshape(-1, _WIDTH)
            try:
                table = stream.check(flat)
            except BatchError:
                pass  # one of them is bad: let the contract say which, below
            else:
                return [table], len(items)
        topic, msgtype = self.topics[role]
        tables = []
        series = self.analyser.encoder if stream is ENCODER else self.analyser.force
        for item in items:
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


_TWO_DOUBLES = struct.Struct("<dd")


def _first_and_last(item: Any) -> tuple[float, float, float, float] | None:
    """(index, stamp) of the first and of the last row of a batch, if it has rows."""
    if isinstance(item, _Known):
        data = item.data
        if len(data) < 32:
            return None
        return (*_TWO_DOUBLES.unpack_from(data, 0), *_TWO_DOUBLES.unpack_from(data, len(data) - 32))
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


def _analyze_one(
    path: Path,
    settings: AnalysisSettings,
    dampers: set[str],
    progress: ProgressCallback | None,
    report: Report,
) -> None:
    name = str(path)
    salvaged = None
    try:
        reader: BagReader | SalvageReader = BagReader(path)
        contents = reader.contents()
    except BagError as exc:
        # Not readable as a whole: read what a damaged file still holds.
        if not path.exists():
            report.errors.append(str(exc))
            return
        try:
            reader = SalvageReader(path)
            contents = reader.contents()
        except (BagError, OSError) as exc2:
            del exc2
            report.errors.append(str(exc))
            return
        if not contents.topics:
            report.errors.append(str(exc))
            return
        salvaged = str(exc)
    with reader:
        report.errors.extend(contents.problems)
        batch_topics = [t for t in contents.topics if t.role in ("encoder", "force")]
        if not batch_topics:
            report.errors.append(
                f"{name}: no legdrop batch topics ({ENCODER.topic}, {FORCE.topic},"
                " also under a namespace)"
            )
            return
        benches: dict[str, _Bench] = {}
        for ns in contents.namespaces:
            roles = {t.role for t in contents.topics if t.namespace == ns}
            for role, stream in (("encoder", ENCODER), ("force", FORCE)):
                if role not in roles and roles & {"encoder", "force"}:
                    report.errors.append(
                        f"{name}: {ns or '/'} has no {stream.topic}: its drops cannot be analysed"
                    )
            benches[ns] = _Bench(settings, reader.deserialize)
        span_ns = max(contents.end_ns - contents.start_ns, 1)
        count = 0
        try:
            for topic, stamp_ns, raw in reader.messages(contents.topics):
                count += 1
                bench = benches[topic.namespace]
                if topic.role == "condition":
                    try:
                        msg = reader.deserialize(raw, topic.connection.msgtype)
                    except Exception as exc:
                        bench.bad_message(topic.topic, f"cannot deserialise: {_one_line(exc)}")
                        continue
                    results = bench.flush()
                    try:
                        bench.analyser.set_condition(parse_condition(msg.data))
                    except (ConditionError, AttributeError, TypeError) as exc:
                        bench.bad_message(topic.topic, str(exc))
                else:
                    try:
                        results = bench.add_batch(
                            topic.role, topic.topic, topic.connection.msgtype, raw
                        )
                    except Exception as exc:
                        bench.bad_message(topic.topic, f"cannot deserialise: {_one_line(exc)}")
                        continue
                for result in results:
                    report.drops.append(_drop(name, topic.namespace, result, dampers))
                if progress is not None and count % 64 == 0:
                    progress(
                        name,
                        (stamp_ns - contents.start_ns) / span_ns,
                        1e-9 * (stamp_ns - contents.start_ns),
                    )
        except Exception as exc:
            report.errors.append(
                f"{name}: damaged or truncated after {count} messages ({_one_line(exc)});"
                " the drops before that are reported"
            )
        if salvaged is not None:
            damage = getattr(reader, "damage", None) or (
                "its writer did not close it (killed, or the power went)"
            )
            report.errors.append(
                f"{salvaged}; read as a damaged bag: {damage}; the {count} messages before"
                " that are analysed; what its recorder received after its last write to the"
                " file is not in it (legdrop-record writes at least every 0.25 s)"
            )
        if progress is not None:
            progress(name, 1.0, 1e-9 * span_ns)
        report.messages += count
        report.data_seconds += 1e-9 * span_ns
        for ns, bench in benches.items():
            for result in bench.flush() + bench.analyser.finish():
                report.drops.append(_drop(name, ns, result, dampers))
            for note in bench.analyser.notes:
                report.notes.append(f"{name}{' ' + ns if ns else ''}: {note}")
            for topic, (n, reason) in bench.bad.items():
                report.errors.append(
                    f"{name}: {n} malformed message(s) on {topic} left out (first: {reason})"
                )
            for series in (bench.analyser.encoder, bench.analyser.force):
                report.health[(name, ns, series.stream.name)] = series.health
                report.samples += series.health.samples


def _drop(bag: str, ns: str, result: DropResult, dampers: set[str]) -> AnalysedDrop:
    fit = None
    if result.loop is not None and result.figures.get("setup") in dampers:
        try:
            fit = fit_damper(
                result.loop,
                mass_kg=result.figures.get("mass_kg"),
                touch_down_speed_mps=result.figures.get("touch_down_speed_mps"),
            )
        except DamperFitError as exc:
            result.warnings.append(f"no damper fit: {exc}")
        flagged = result.figures.get("force_flagged") or 0
        if fit is not None and flagged:
            # a force beyond the ADC's rails is flagged and left out: the
            # fit then starts below the true peak, on slower speeds
            result.warnings.append(
                f"damper fit without {flagged} flagged force sample(s) of the contact"
                " (saturated? the rate and the peak miss them)"
            )
    return AnalysedDrop(bag, ns, result, fit)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
