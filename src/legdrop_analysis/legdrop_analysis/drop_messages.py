"""Results back from the analysis node's messages (legdrop/drop, legdrop/work_loop).

A consumer of the live topics (a test, a dashboard, a script next to the
bench) gets each contact's figures as text key/values in a DiagnosticStatus
and its work loop as an M x 2 table on another topic. Here they become
:class:`~legdrop_analysis.segmentation.DropResult` objects again, so that
the offline code (composition, envelopes, plots) runs on live results.

Pairing: the node publishes a contact's work loop right after its drop
message, and its drop message says how many points the loop has
(``work_loop_points``, 0 for none). Each topic arrives in order, so the k-th
loop belongs to the k-th drop message with points > 0, whatever the order
in which the two topics interleave.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from legdrop_analysis.segmentation import DropResult

#: Figures that are text, whatever they look like (an orifice "2").
TEXT_KEYS = frozenset({"setup", "orifice", "mode", "condition_drop", "touch_down_from"})


def parse_value(key: str, text: str) -> Any:
    """A figure's value from its text in a DiagnosticStatus."""
    if key in TEXT_KEYS:
        return text
    if text == "none":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def figures_of(status: Any) -> dict[str, Any]:
    """The figures of one legdrop/drop DiagnosticStatus (rclpy or rosbags message)."""
    return {kv.key: parse_value(kv.key, kv.value) for kv in status.values}


@dataclass(frozen=True)
class LoopTable:
    """A published work loop: what composition, envelopes and the work-loop plot
    need of a WorkLoop (it has no times: ``t`` is None)."""

    compression_m: np.ndarray
    force_n: np.ndarray
    lifted_off: bool
    t: None = None


def results_from_messages(statuses: Sequence[Any], loops: Iterable[np.ndarray]) -> list[DropResult]:
    """DropResults of drop messages and their work-loop tables (in arrival order)."""
    loops = iter(loops)
    results = []
    for status in statuses:
        figures = figures_of(status)
        loop = None
        if figures.get("work_loop_points"):
            table = next(loops, None)
            if table is None:
                raise ValueError(f"{status.name}: its work loop has not arrived")
            if len(table) != figures["work_loop_points"]:
                raise ValueError(
                    f"{status.name}: a work loop of {len(table)} points, the drop says"
                    f" {figures['work_loop_points']}"
                )
            loop = LoopTable(
                np.asarray(table[:, 0]), np.asarray(table[:, 1]), bool(figures["lifted_off"])
            )
        warnings = [] if status.message in ("", "ok") else [status.message]
        results.append(DropResult(figures=figures, loop=loop, warnings=warnings))  # type: ignore[arg-type]
    return results
