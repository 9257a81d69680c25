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

from legdrop_analysis.bag_input import BagError, BagReader, BagTopic
from legdrop_analysis.damper import DamperFit, DamperFitError, fit_damper
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser, DropResult
from legdrop_analysis.stream_health import StreamHealth
from legdrop_daq.contract import ENCODER, FORCE, BatchError, ConditionError, parse_condition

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
    """One namespace of one bag: its analyser and its error counts."""

    def __init__(self, settings: AnalysisSettings) -> None:
        self.analyser = DropAnalyser(settings)
        self.bad: dict[str, list] = {}  # topic -> [count, first reason]

    def bad_message(self, topic: str, reason: str) -> None:
        entry = self.bad.setdefault(topic, [0, reason])
        entry[0] += 1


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
            for result in bench.analyser.finish():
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
    analyser = bench.analyser
    if topic.role == "condition":
        try:
            analyser.set_condition(parse_condition(msg.data))
        except (ConditionError, BatchError) as exc:
            bench.bad_message(topic.topic, str(exc))
        return
    stream = ENCODER if topic.role == "encoder" else FORCE
    try:
        table = stream.from_msg(msg)
    except BatchError as exc:
        (analyser.encoder if stream is ENCODER else analyser.force).health.reject(exc)
        bench.bad_message(topic.topic, str(exc))
        return
    results = analyser.add_encoder(table) if stream is ENCODER else analyser.add_force(table)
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
