"""The result of one contact: its figures, its work loop, its warnings.

:data:`FIGURE_KEYS` are the keys of every drop's figures (the columns of
``legdrop-analyze --csv``, the values of a legdrop/drop message); a figure
a contact does not have is None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from legdrop_analysis.work_loop import WorkLoop

OK, WARN = 0, 1

#: Keys of every drop's figures, in the order tables show them.
FIGURE_KEYS = (
    "index",
    "bounce",
    "setup",
    "orifice",
    "mode",
    "lifted_off",
    "e_effective_j",
    "e_loading_j",
    "e_return_j",
    "max_compression_m",
    "peak_force_n",
    "peak_force_bw",
    "peak_force_time_s",
    "impulse_ns",
    "contact_time_s",
    "touch_down_speed_mps",
    "lift_off_speed_mps",
    "t_touch_down_s",
    "t_mid_stance_s",
    "t_lift_off_s",
    "compression_lift_off_m",
    "force_touch_down_n",
    "mass_kg",
    "condition_drop",
    "height_m",
    "lift_off_position_offset_s",
    "touch_down_fit_rms_m",
    "touch_down_from",
    "encoder_gaps",
    "encoder_missing",
    "encoder_flagged",
    "force_gaps",
    "force_missing",
    "force_flagged",
    "encoder_span",
    "force_span",
    "force_lag_s",
    "force_lag_from",
    "force_lag_fit_s",
    "force_lag_fit_std_s",
    "force_lag_fit_mass_kg",
    "force_lag_fit_refused",
)


@dataclass
class DropResult:
    """One contact: its figures, its work loop, its warnings."""

    figures: dict[str, Any]
    loop: WorkLoop | None
    warnings: list[str] = field(default_factory=list)

    @property
    def level(self) -> int:
        return WARN if self.warnings else OK

    @property
    def message(self) -> str:
        return "; ".join(self.warnings) if self.warnings else "ok"

    @property
    def index(self) -> int:
        return int(self.figures["index"])

    @property
    def bounce(self) -> int:
        return int(self.figures["bounce"])

    def as_dict(self) -> dict[str, Any]:
        """The figures plus level and message, JSON-ready."""
        out = {key: plain_value(self.figures.get(key)) for key in FIGURE_KEYS}
        out["level"] = "WARN" if self.level == WARN else "OK"
        out["message"] = self.message
        return out


def plain_value(value: Any) -> Any:
    """JSON-ready: numpy scalars as Python numbers, NaN and inf as None."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value
