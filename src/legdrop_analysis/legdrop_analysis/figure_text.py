"""A drop's figures as text: the digits each one carries, and the one-line summary.

The legdrop/drop message carries numbers as text, so every figure is
written with the digits it can honestly claim:

- with an uncertainty (the key ``<name>_uncertainty_<unit>`` beside
  ``<name>_<unit>``, e.g. ``e_effective_uncertainty_j``): the uncertainty to
  two significant digits and the value to the same decimal place;
- without one: the figure's resolution (:data:`RESOLUTIONS`, one power of
  ten per kind of figure, at or below what the sensors resolve; the
  reasons are in docs/analysis.md, "Digits");
- figures the analysis does not round (the condition's mass and height, new
  keys): the shortest text that reads back to the same float.

Spellings (docs/analysis.md, "Drop records"): integers as integers,
booleans ``1``/``0``, a figure a contact does not have ``nan`` (numbers) or
empty (text). Plain Python, no ROS.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

#: Figures that are text, whatever they look like (an orifice "2").
TEXT_KEYS = frozenset(
    {
        "setup",
        "orifice",
        "mode",
        "condition_drop",
        "touch_down_from",
        "force_lag_from",
        "force_lag_fit_refused",
        "encoder_clock_from",
        "samples_incomplete_why",
        "level",
        "message",
        "warnings",
        "summary",
    }
)
#: Figures that are true or false.
BOOLEAN_KEYS = frozenset({"lifted_off", "samples_complete"})
#: Figures that are counts.
INTEGER_KEYS = frozenset(
    {
        "index",
        "bounce",
        "encoder_gaps",
        "encoder_missing",
        "encoder_flagged",
        "force_gaps",
        "force_missing",
        "force_flagged",
        "encoder_span",
        "force_span",
        "work_loop_points",
    }
)

# Resolutions, by kind (docs/analysis.md, "Digits", gives the reasons).
_ENERGY_J = 1e-6  # 1 uJ: below one encoder step (0.49 um) times 40 N
_LENGTH_M = 1e-7  # 0.1 um: below the AS5311's step of 2 mm / 4096
_FORCE_N = 1e-3  # 1 mN: below one 10-bit ADC step of any force sensor over 1 N
_TIME_S = 1e-6  # 1 us: the force device's clock tick
_SPEED_MPS = 1e-5
_RATIO = 1e-4

#: Resolution of each figure the analysis rounds (absolute, in its unit).
RESOLUTIONS: dict[str, float] = {
    "e_effective_j": _ENERGY_J,
    "e_loading_j": _ENERGY_J,
    "e_return_j": _ENERGY_J,
    "max_compression_m": _LENGTH_M,
    "compression_lift_off_m": _LENGTH_M,
    "touch_down_fit_rms_m": 1e-9,
    "peak_force_n": _FORCE_N,
    "force_touch_down_n": _FORCE_N,
    "peak_force_bw": _RATIO,
    "impulse_n_s": 1e-6,
    "impulse_ns": 1e-6,
    "peak_force_time_s": _TIME_S,
    "contact_time_s": _TIME_S,
    "t_touch_down_s": _TIME_S,
    "t_mid_stance_s": _TIME_S,
    "t_lift_off_s": _TIME_S,
    "lift_off_position_offset_s": _TIME_S,
    "stream_time_at_publish_s": _TIME_S,
    "force_lag_s": _TIME_S,
    "force_lag_fit_s": _TIME_S,
    "force_lag_fit_std_s": 1e-7,
    "force_lag_fit_mass_kg": 1e-5,
    "touch_down_speed_mps": _SPEED_MPS,
    "lift_off_speed_mps": _SPEED_MPS,
    "force_lag_std_s": 1e-7,
    "force_lag_standard_error_s": 1e-7,
    "encoder_internal_rate_hz": 1e-2,
    "encoder_internal_rate_std_hz": 1e-2,
    "encoder_clock_phase_s": 1e-7,
    "encoder_clock_phase_std_s": 1e-7,
    "force_noise_n": _FORCE_N,
    "force_zero_n": _FORCE_N,
    "encoder_noise_rest_m": 1e-9,
    "encoder_lost_ms": 1e-3,
    "force_lost_ms": 1e-3,
}

#: Unit suffixes, longest first (``_n_s`` before ``_s``).
_UNITS = ("_n_s", "_mps", "_bw", "_kg", "_j", "_m", "_n", "_s")


def uncertainty_key(key: str) -> str | None:
    """``e_effective_j`` -> ``e_effective_uncertainty_j`` (None without a unit)."""
    for unit in _UNITS:
        if key.endswith(unit) and len(key) > len(unit):
            return key[: -len(unit)] + "_uncertainty" + unit
    return None


def significant_step(value: float) -> float:
    """The decimal step of ``value``'s second significant digit (0.0018 -> 0.0001)."""
    return 10.0 ** (math.floor(math.log10(abs(value))) - 1)


def step_of(key: str, figures: dict[str, Any] | None = None) -> float | None:
    """The decimal step ``key`` is written to: from its uncertainty in
    ``figures`` when there is one (two significant digits of it, never finer
    than the resolution), else its resolution; None = not rounded."""
    resolution = RESOLUTIONS.get(key)
    if resolution is None and key.startswith("e_effective_u_"):
        resolution = _ENERGY_J  # a part of E_effective's uncertainty
    ukey = uncertainty_key(key)
    u = (figures or {}).get(ukey) if ukey else None
    if isinstance(u, (int, float)) and not isinstance(u, bool) and math.isfinite(u) and u > 0:
        step = significant_step(u)
        return max(step, resolution) if resolution else step
    return resolution


def fixed(value: float, step: float) -> str:
    """``value`` rounded to ``step`` (a power of ten), as decimal text."""
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    text = f"{round(value / step) * step:.{decimals}f}"
    if text.lstrip("-").strip("0.") == "":
        text = text.lstrip("-")  # no "-0.000"
    return text


def figure_text(key: str, value: Any, figures: dict[str, Any] | None = None) -> str:
    """The text of one figure in a legdrop/drop message (see the module doc)."""
    if key in TEXT_KEYS:
        return "" if value is None else str(value)
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "nan"
    if isinstance(value, bool) or key in BOOLEAN_KEYS:
        return "1" if value else "0"
    if isinstance(value, int) or key in INTEGER_KEYS or not isinstance(value, float):
        return str(int(value)) if key in INTEGER_KEYS else str(value)
    if "_uncertainty_" in key:
        step = significant_step(value) if value else None
    else:
        step = step_of(key, figures)
    return repr(value) if step is None else fixed(value, step)


def parse_figure(key: str, text: str) -> Any:
    """A figure's value from its text (the inverse of :func:`figure_text`)."""
    if key in TEXT_KEYS:
        return text if text != "" else None
    if key in BOOLEAN_KEYS:
        return text in ("1", "true", "True")
    if text == "none":
        return None  # older recordings' spelling of a missing figure
    value: Any = text  # not a number: the text itself
    with contextlib.suppress(ValueError):
        value = int(text) if key in INTEGER_KEYS or text.lstrip("+-").isdigit() else float(text)
    return None if isinstance(value, float) and math.isnan(value) else value


def _with_uncertainty(figures: dict[str, Any], key: str, scale: float, unit: str) -> str:
    value = figures.get(key)
    ukey = uncertainty_key(key)
    u = figures.get(ukey) if ukey else None
    if isinstance(u, (int, float)) and math.isfinite(u) and u > 0:
        step = significant_step(u * scale)
        return f"{fixed(value * scale, step)} +- {fixed(u * scale, step)} {unit}"
    return f"{value * scale:.2f} {unit}"


def summary(figures: dict[str, Any]) -> str:
    """The one-line summary of a drop ("E_eff 150.2 +- 1.8 mJ, c_max 57.6 mm,
    4.7 BW"): each figure with the digits its uncertainty allows, or as
    ``legdrop-analyze`` tabulates it (0.01 mJ, 0.01 mm, 0.01 BW) without one."""
    parts = []
    if figures.get("e_effective_j") is not None:
        parts.append("E_eff " + _with_uncertainty(figures, "e_effective_j", 1e3, "mJ"))
    elif figures.get("e_loading_j") is not None:
        parts.append("no lift-off, E_load " + _with_uncertainty(figures, "e_loading_j", 1e3, "mJ"))
    else:
        parts.append("no work loop")
    if figures.get("max_compression_m") is not None:
        parts.append("c_max " + _with_uncertainty(figures, "max_compression_m", 1e3, "mm"))
    if figures.get("peak_force_bw") is not None:
        parts.append(_with_uncertainty(figures, "peak_force_bw", 1.0, "BW"))
    return ", ".join(parts)
