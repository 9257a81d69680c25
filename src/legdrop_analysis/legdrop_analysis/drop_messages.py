"""The analysis node's drop messages (legdrop/drop, legdrop/work_loop): built and read here.

legdrop/drop is a diagnostic_msgs/DiagnosticArray per contact (DESIGN.md
section 4), the shape PlotJuggler and Foxglove turn into series and panels:

- header.stamp = the touch-down; one status, named :data:`DROP_NAME` for a
  first contact and :data:`BOUNCE_NAME` for a bounce (names that do not
  change from drop to drop, so every drop lands in the same series);
- hardware_id = the setup label, so each setup has its own series;
- level (the record's "level") WARN when there are warnings; message (the
  record's "message") the one-line summary, then the warnings if any;
- values = the rest of the drop's record (:meth:`DropResult.as_dict`: the
  same keys as ``legdrop-analyze --json`` and ``--csv``), each number
  written with the digits it carries (:mod:`legdrop_analysis.figure_text`),
  plus :data:`LIVE_KEYS`. Level and message are not repeated among the
  values: PlotJuggler names the status fields' series ``.../level`` and
  ``.../message`` already.

Reading back: :func:`results_from_messages` makes
:class:`~legdrop_analysis.segmentation.DropResult` objects again, so the
offline code (composition, envelopes, plots) runs on live results. It also
reads the bare DiagnosticStatus messages that older recordings hold.

Pairing: the node publishes a contact's work loop right after its drop
message, and the drop says how many points the loop has
(``work_loop_points``, 0 for none). Each topic arrives in order, so the k-th
loop belongs to the k-th drop with points > 0, whatever the order in which
the two topics interleave.

ROS message classes are imported only by :func:`to_rclpy`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from legdrop_analysis.figure_text import figure_text, parse_figure
from legdrop_analysis.segmentation import WARN, DropResult
from legdrop_daq.contract.stamps import stamp_parts

#: Status name of a first contact, and of a bounce.
DROP_NAME = "legdrop drop"
BOUNCE_NAME = "legdrop bounce"
#: Values only the live message has: the stream time (the older of the two
#: streams' newest stamps) when the node published the drop.
LIVE_KEYS = ("stream_time_at_publish_s",)
#: Record keys the status carries in its own fields.
STATUS_FIELDS = ("level", "message")
#: DiagnosticStatus levels.
OK_LEVEL, WARN_LEVEL = 0, 1


@dataclass(frozen=True)
class DropMessage:
    """The fields of one legdrop/drop message, as plain values."""

    stamp_s: float
    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]


def drop_message(result: DropResult, live: dict[str, Any] | None = None) -> DropMessage:
    """The legdrop/drop message of ``result``; ``live``: values of :data:`LIVE_KEYS`."""
    record = result.as_dict()
    figures = {**result.figures, **record}
    items = {k: v for k, v in {**record, **(live or {})}.items() if k not in STATUS_FIELDS}
    message = record["summary"]
    if record["warnings"]:
        message += "; " + record["warnings"]
    stamp = record.get("t_touch_down_s")
    if stamp is None:
        stamp = (live or {}).get("stream_time_at_publish_s") or 0.0
    return DropMessage(
        stamp_s=float(stamp),
        level=WARN_LEVEL if result.level == WARN else OK_LEVEL,
        name=BOUNCE_NAME if result.bounce else DROP_NAME,
        message=message,
        hardware_id=str(record.get("setup") or ""),
        values=tuple((key, figure_text(key, value, figures)) for key, value in items.items()),
    )


def to_rclpy(message: DropMessage) -> Any:
    """The diagnostic_msgs/DiagnosticArray of a :class:`DropMessage`."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    array = DiagnosticArray()
    sec, nanosec = stamp_parts(message.stamp_s)
    array.header.stamp = Time(sec=sec, nanosec=nanosec)
    status = DiagnosticStatus(
        level=bytes([message.level]),
        name=message.name,
        message=message.message,
        hardware_id=message.hardware_id,
    )
    status.values = [KeyValue(key=k, value=v) for k, v in message.values]
    array.status = [status]
    return array


# ------------------------------------------------------------------ reading


def drop_statuses(messages: Iterable[Any]) -> list[Any]:
    """The drop statuses of legdrop/drop messages (rclpy or rosbags), in
    order: each DiagnosticArray's statuses, or a bare DiagnosticStatus as
    older recordings hold."""
    out: list[Any] = []
    for msg in messages:
        if hasattr(msg, "status"):
            out.extend(msg.status)
        else:
            out.append(msg)
    return out


def figures_of(message: Any) -> dict[str, Any]:
    """The record of one drop (a status, or an array with one status) as
    Python values: numbers, True/False, None for a figure it does not have."""
    statuses = drop_statuses([message])
    if len(statuses) != 1:
        raise ValueError(f"a legdrop/drop message holds one status, this one {len(statuses)}")
    return {kv.key: parse_figure(kv.key, kv.value) for kv in statuses[0].values}


@dataclass(frozen=True)
class LoopTable:
    """A published work loop: what composition, envelopes and the work-loop plot
    need of a WorkLoop (it has no times: ``t`` is None)."""

    compression_m: np.ndarray
    force_n: np.ndarray
    lifted_off: bool
    t: None = None


def results_from_messages(messages: Sequence[Any], loops: Iterable[np.ndarray]) -> list[DropResult]:
    """DropResults of legdrop/drop messages and their work-loop tables (in arrival order)."""
    loops = iter(loops)
    results = []
    for status in drop_statuses(messages):
        figures = figures_of(status)
        loop = None
        points = figures.get("work_loop_points") or 0
        if points:
            table = next(loops, None)
            what = f"drop {figures.get('index')}" + (
                f" bounce {figures['bounce']}" if figures.get("bounce") else ""
            )
            if table is None:
                raise ValueError(f"{what}: its work loop has not arrived")
            if len(table) != points:
                raise ValueError(
                    f"{what}: a work loop of {len(table)} points, the drop says {points}"
                )
            loop = LoopTable(
                np.asarray(table[:, 0]), np.asarray(table[:, 1]), bool(figures["lifted_off"])
            )
        text = figures.get("warnings", status.message)
        warnings = [] if text in (None, "", "ok") else [text]
        results.append(DropResult(figures=figures, loop=loop, warnings=warnings))  # type: ignore[arg-type]
    return results
