"""Offline analysis of bags: the same :class:`DropAnalyser` the node runs.

Each bag is read in log-time order and every message is fed to the analyser
of its namespace exactly as the node receives it (decoded and checked by the
contract; :mod:`legdrop_analysis.batch_feed`). Problems do not stop the
analysis: a missing or unreadable bag, a bag without legdrop topics, a topic
of the wrong type, malformed batches, a truncated bag are each reported as
one line in ``Report.errors``, and what could be analysed is still in
``Report.drops``.

Plain Python, no ROS runtime (rosbags reads the bags).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from legdrop_analysis.bag_input import BagError, BagReader
from legdrop_analysis.bag_salvage import SalvageReader
from legdrop_analysis.batch_feed import BenchFeed
from legdrop_analysis.damper import DamperFit, DamperFitError, fit_damper
from legdrop_analysis.segmentation import AnalysisSettings, DropResult
from legdrop_analysis.stream_health import StreamHealth
from legdrop_daq.contract import ENCODER, FORCE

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


def _analyze_one(
    path: Path,
    settings: AnalysisSettings,
    dampers: set[str],
    progress: ProgressCallback | None,
    report: Report,
) -> None:
    """One bag through the analyser: opening it (salvaging a damaged one), the batches
    in stamp order with progress, and one error line for every way the bag can end.
    Past 80 lines because those endings are handled in one place."""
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
        benches: dict[str, BenchFeed] = {}
        for ns in contents.namespaces:
            roles = {t.role for t in contents.topics if t.namespace == ns}
            for role, stream in (("encoder", ENCODER), ("force", FORCE)):
                if role not in roles and roles & {"encoder", "force"}:
                    report.errors.append(
                        f"{name}: {ns or '/'} has no {stream.topic}: its drops cannot be analysed"
                    )
            benches[ns] = BenchFeed(settings, reader.deserialize)
        span_ns = max(contents.end_ns - contents.start_ns, 1)
        namespaces = sorted(benches)
        topics = contents.topics
        roles = np.array([("encoder", "force", "condition").index(t.role) for t in topics])
        bench_of = np.array([namespaces.index(t.namespace) for t in topics])
        count = 0
        try:
            for run in reader.runs(topics):
                of_bench = bench_of[run.topic]
                for k, ns in enumerate(namespaces):
                    pick = np.flatnonzero(of_bench == k) if len(namespaces) > 1 else None
                    if pick is None:
                        pick = np.arange(len(run))
                    for result in benches[ns].add_run(run, pick, roles):
                        report.drops.append(_drop(name, ns, result, dampers))
                count += len(run)
                if progress is not None and len(run):
                    stamp_ns = int(run.log_ns[-1])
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
