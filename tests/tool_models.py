"""How PlotJuggler and Foxglove turn our messages into series and panels.

Written from reading their sources, not from ours, so the tests check what
a user of those tools sees:

- PlotJuggler 3.9+ (PlotJuggler/PlotJuggler, plotjuggler_plugins/ParserROS/
  ros_parser.cpp): a DiagnosticArray gives ``<topic>/header/stamp/sec``,
  ``.../nanosec`` and ``.../frame_id``; per status ``<topic>/<hardware_id>/
  <name>/level`` and ``.../message`` (``<topic>/<name>/...`` when
  hardware_id is empty), and per key/value ``.../<key>``: a number series
  when the whole value converts with ``QString::toDouble`` (C locale,
  surrounding blanks ignored, "nan" and "inf" accepted), else a text
  series. A JointState gives ``<topic>/<joint>/position``, ``velocity``
  and ``effort``. Samples are placed at the header stamp (its "use the
  embedded timestamp" setting) when that is > 0.
- Foxglove (studio-base panels/diagnostics/util.ts): a status is identified
  by ``|<hardware_id without a leading slash>|<name>|``, shown as
  ``"<hardware_id>: <name>"`` (just the name when it starts with the
  hardware_id) with its level and message in the summary panel, and its
  key/value pairs as text in the detail panel; the latest message per
  identity is shown.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

_QT_DOUBLE = re.compile(r"\s*[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|inf|nan)\s*")


def qt_to_double(text: str) -> float | None:
    """``QString::toDouble(&ok)``: the number, or None when ok would be false."""
    if not _QT_DOUBLE.fullmatch(text):
        return None
    return float(text)


@dataclass
class PlotJugglerData:
    """Series as PlotJuggler holds them: name -> [(t, value)]."""

    numbers: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    texts: dict[str, list[tuple[float, str]]] = field(default_factory=dict)

    def number(self, name: str, t: float, value: float) -> None:
        self.numbers.setdefault(name, []).append((t, value))

    def text(self, name: str, t: float, value: str) -> None:
        self.texts.setdefault(name, []).append((t, value))


def _stamp(header: Any, receive_t: float) -> float:
    t = header.stamp.sec + header.stamp.nanosec * 1e-9
    return t if t > 0 else receive_t


def plotjuggler_diagnostics(
    data: PlotJugglerData, topic: str, msg: Any, receive_t: float = 0.0
) -> None:
    """Add one DiagnosticArray (any deserialised form) to ``data``."""
    t = _stamp(msg.header, receive_t)
    data.number(f"{topic}/header/stamp/sec", t, float(msg.header.stamp.sec))
    data.number(f"{topic}/header/stamp/nanosec", t, float(msg.header.stamp.nanosec))
    data.text(f"{topic}/header/frame_id", t, msg.header.frame_id)
    for status in msg.status:
        prefix = f"{topic}/{status.hardware_id}/{status.name}" if status.hardware_id else (
            f"{topic}/{status.name}"
        )  # fmt: skip
        level = status.level
        data.number(f"{prefix}/level", t, float(level[0] if isinstance(level, bytes) else level))
        data.text(f"{prefix}/message", t, status.message)
        for kv in status.values:
            value = qt_to_double(kv.value)
            if value is None:
                data.text(f"{prefix}/{kv.key}", t, kv.value)
            else:
                data.number(f"{prefix}/{kv.key}", t, value)


def plotjuggler_joint_state(
    data: PlotJugglerData, topic: str, msg: Any, receive_t: float = 0.0
) -> None:
    """Add one JointState to ``data``."""
    t = _stamp(msg.header, receive_t)
    for field_name in ("position", "velocity", "effort"):
        values = list(getattr(msg, field_name))
        for name, value in zip(msg.name, values, strict=False):
            data.number(f"{topic}/{name}/{field_name}", t, float(value))


def plotjuggler_generic(
    data: PlotJugglerData, topic: str, msg: Any, receive_t: float = 0.0
) -> None:
    """Add a message of a type without a parser of its own (e.g. WrenchStamped):
    every numeric field is a series ``<topic>/<field>/<subfield>...``, strings
    are text series; stamped at its header when it has one."""
    header = getattr(msg, "header", None)
    t = _stamp(header, receive_t) if header is not None else receive_t

    def walk(prefix: str, value: Any) -> None:
        if hasattr(value, "get_fields_and_field_types"):
            for name in value.get_fields_and_field_types():
                walk(f"{prefix}/{name}", getattr(value, name))
        elif isinstance(value, str):
            data.text(prefix, t, value)
        elif isinstance(value, (int, float)):
            data.number(prefix, t, float(value))

    walk(topic, msg)


@dataclass(frozen=True)
class FoxgloveDiagnostic:
    id: str
    display_name: str
    level: int
    message: str
    values: dict[str, str]


def foxglove_diagnostics(msg: Any) -> list[FoxgloveDiagnostic]:
    """The diagnostics one DiagnosticArray shows in Foxglove's panels."""
    out = []
    for status in msg.status:
        hardware_id = status.hardware_id
        trimmed = hardware_id[1:] if hardware_id.startswith("/") else hardware_id
        if status.name.startswith(hardware_id):
            display = status.name
        else:
            display = f"{hardware_id}: {status.name}" if status.name else hardware_id
        level = status.level
        out.append(
            FoxgloveDiagnostic(
                id=f"|{trimmed}|{status.name}|",
                display_name=display,
                level=level[0] if isinstance(level, bytes) else int(level),
                message=status.message,
                values={kv.key: kv.value for kv in status.values},
            )
        )
    return out
