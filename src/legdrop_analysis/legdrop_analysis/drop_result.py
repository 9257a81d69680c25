"""The result of one contact: its figures, its work loop, its warnings.

:data:`FIGURE_KEYS` are the keys of every drop's figures; a figure a
contact does not have is None. :meth:`DropResult.as_dict` is the drop's
record: the figures, the deprecated aliases (:data:`DEPRECATED_KEYS`) and
:data:`RECORD_KEYS`. The record's keys are the columns of
``legdrop-analyze --csv``, the entries of its ``--json`` and the values of a
legdrop/drop message alike (docs/analysis.md, "Drop records").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from legdrop_analysis.figure_text import summary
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
    "impulse_n_s",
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
    "encoder_internal_rate_hz",
    "encoder_internal_rate_std_hz",
    "encoder_clock_from",
    "encoder_clock_phase_s",
    "encoder_clock_phase_std_s",
    "force_lag_s",
    "force_lag_std_s",
    "force_lag_standard_error_s",
    "force_lag_from",
    "force_lag_fit_s",
    "force_lag_fit_std_s",
    "force_lag_fit_mass_kg",
    "force_lag_fit_refused",
    "force_noise_n",
    "encoder_noise_rest_m",
    "force_zero_n",
    "e_effective_uncertainty_j",
    "e_loading_uncertainty_j",
    "e_return_uncertainty_j",
    "e_effective_u_force_noise_j",
    "e_effective_u_encoder_noise_j",
    "e_effective_u_force_zero_j",
    "e_effective_u_touch_down_j",
    "e_effective_u_lift_off_j",
    "e_effective_u_force_lag_j",
    "e_effective_u_encoder_clock_j",
    "e_effective_u_sampling_j",
    "samples_complete",
    "samples_incomplete_why",
    "encoder_lost_ms",
    "force_lost_ms",
)

#: Old key -> its new name. A record carries both for now, so that scripts
#: written against the old name keep working (docs/analysis.md, "Renamed keys").
DEPRECATED_KEYS = {"impulse_ns": "impulse_n_s"}

#: Keys of a record besides the figures: the work loop's length (0 without
#: one), the level ("OK" or "WARN"), the message (the warnings, "ok" without
#: any), the warnings ("" without any) and the one-line summary.
RECORD_KEYS = ("work_loop_points", "level", "message", "warnings", "summary")


@dataclass(frozen=True)
class UncertaintyInputs:
    """What one contact's energies are uncertain by: the standard
    uncertainties of the timing used (seconds; the encoder clock's rate in
    Hz) and the noise measured in the recording. NaN where not known.

    - encoder_time_std_s: of a position's sample time from the encoder's
      clock (its phase; half a period's uniform spread when the phase is
      unknown; 0 without a sample-and-hold);
    - encoder_rate_std_hz: of the clock's rate;
    - force_lag_std_s: of the lag the force stamps were moved by (NaN for
      "none" and "fixed": not assessed);
    - touch_down_std_s, lift_off_std_s: of the two times, from their fits;
    - force_noise_n: force noise RMS in the flight before the contact;
    - encoder_noise_rest_m: encoder noise RMS where the leg held still in
      that flight; encoder_noise_motion_m: in the motion the clock was
      measured on.
    """

    encoder_time_std_s: float = math.nan
    encoder_rate_std_hz: float = math.nan
    force_lag_std_s: float = math.nan
    touch_down_std_s: float = math.nan
    lift_off_std_s: float = math.nan
    force_noise_n: float = math.nan
    encoder_noise_rest_m: float = math.nan
    encoder_noise_motion_m: float = math.nan


@dataclass
class DropResult:
    """One contact: its figures, its work loop, its warnings, and the inputs
    of its energies' uncertainty."""

    figures: dict[str, Any]
    loop: WorkLoop | None
    warnings: list[str] = field(default_factory=list)
    inputs: UncertaintyInputs = field(default_factory=UncertaintyInputs)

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

    @property
    def complete(self) -> bool:
        """Every sample of both streams was there and usable from the flight
        before touch-down to lift-off and the look-ahead."""
        return bool(self.figures.get("samples_complete", True))

    def counted(self, include_flagged: bool = False) -> bool:
        """Whether the drop goes into means, envelopes and plots: when its
        samples are complete, or when told to take it in anyway."""
        return include_flagged or self.complete

    @property
    def summary(self) -> str:
        """One line: E_eff (or E_load), c_max, peak force in body weights."""
        return summary(self.figures)

    def as_dict(self) -> dict[str, Any]:
        """The drop's record (see the module doc), JSON-ready."""
        out = {key: plain_value(self.figures.get(key)) for key in FIGURE_KEYS}
        for old, new in DEPRECATED_KEYS.items():
            out[old] = out[new]
        out["work_loop_points"] = 0 if self.loop is None else len(self.loop.compression_m)
        out["level"] = "WARN" if self.level == WARN else "OK"
        out["message"] = self.message
        out["warnings"] = "; ".join(self.warnings)
        out["summary"] = self.summary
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
