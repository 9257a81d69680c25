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

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from legdrop_analysis.bag_input import BagError, BagReader, BagTopic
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
    """

    GATHER = 100

    def __init__(self, settings: AnalysisSettings) -> None:
        self.analyser = DropAnalyser(settings)
        self.bad: dict[str, list] = {}  # topic -> [count, first reason]
        self.gathered: dict[str, list[Any]] = {"encoder": [], "force": []}
        self.last: dict[str, tuple[float, float]] = {}  # stream -> (last index, last stamp)
        self.topics: dict[str, str] = {}

    def bad_message(self, topic: str, reason: str) -> None:
        entry = self.bad.setdefault(topic, [0, reason])
        entry[0] += 1

    def add_batch(self, role: str, topic: str, msg: Any) -> list[DropResult]:
        self.topics[role] = topic
        results: list[DropResult] = []
        data = getattr(msg, "data", None)
        if isinstance(data, np.ndarray) and data.ndim == 1 and data.size >= _WIDTH:
            previous = self.last.get(role)
            if previous is not None:
                jump_s = self.analyser.settings.jump_back_s
                rate = ENCODER.rate_hz if role == "encoder" else FORCE.rate_hz
                if previous[1] - data[1] > jump_s or previous[0] - data[0] > rate * jump_s:
                    results += self.flush()
            self.last[role] = (data[-_WIDTH], data[1 - _WIDTH])
        self.gathered[role].append(msg)
        if len(self.gathered[role]) >= self.GATHER:
            results += self.flush()
        return results

    def flush(self) -> list[DropResult]:
        results: list[DropResult] = []
        for role in ("encoder", "force"):
            msgs = self.gathered[role]
            if not msgs:
                continue
            self.gathered[role] = []
            stream = ENCODER if role == "encoder" else FORCE
            series = self.analyser.encoder if stream is ENCODER else self.analyser.force
            tables, accepted = _decode_all(stream, msgs, self.topics[role], self)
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


def _decode_all(
    stream: BatchStream, msgs: list[Any], topic: str, bench: _Bench
) -> tuple[list[np.ndarray], int]:
    """The checked tables of gathered messages, in order, and how many
    messages they hold; bad ones left out and counted (the contract's reason)."""
    if all(_layout_ok(stream, m) for m in msgs):
        flat = np.concatenate([m.data for m in msgs])
        try:
            stream.check(flat.reshape(-1, stream.width))
        except BatchError:
            pass  # one of them is bad: let the contract say which, below
        else:
            return [flat.reshape(-1, stream.width)], len(msgs)
    tables = []
    series = bench.analyser.encoder if stream is ENCODER else bench.analyser.force
    for m in msgs:
        try:
            tables.append(stream.from_msg(m))
        except BatchError as exc:
            series.health.reject(exc)
            bench.bad_message(topic, str(exc))
    return tables, len(tables)


def _analyze_one(
    path: Path,
    settings: AnalysisSettings,
    dampers: set[str],
    progress: ProgressCallback | None,
    report: Report,
) -> None:
    name = str(path)
    try:
        reader = BagReader(path)
    except BagError as exc:
        report.errors.append(str(exc))
        return
    with reader:
        contents = reader.contents()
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
            benches[ns] = _Bench(settings)
        span_ns = max(contents.end_ns - contents.start_ns, 1)
        count = 0
        try:
            for topic, stamp_ns, raw in reader.messages(contents.topics):
                count += 1
                bench = benches[topic.namespace]
                try:
                    msg = reader.deserialize(raw, topic.connection.msgtype)
                except Exception as exc:
                    bench.bad_message(topic.topic, f"cannot deserialise: {_one_line(exc)}")
                    continue
                _feed(bench, topic, msg, report, name=name, dampers=dampers)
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


def _feed(
    bench: _Bench, topic: BagTopic, msg: Any, report: Report, *, name: str, dampers: set[str]
) -> None:
    if topic.role == "condition":
        results = bench.flush()
        try:
            bench.analyser.set_condition(parse_condition(msg.data))
        except (ConditionError, BatchError, AttributeError) as exc:
            bench.bad_message(topic.topic, str(exc))
    else:
        results = bench.add_batch(topic.role, topic.topic, msg)
    for result in results:
        report.drops.append(_drop(name, topic.namespace, result, dampers))


def _drop(bag: str, ns: str, result: DropResult, dampers: set[str]) -> AnalysedDrop:
    fit = None
    if result.loop is not None and result.figures.get("setup") in dampers:
        try:
            fit = fit_damper(result.loop)
        except DamperFitError as exc:
            result.warnings.append(f"no damper fit: {exc}")
    return AnalysedDrop(bag, ns, result, fit)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
