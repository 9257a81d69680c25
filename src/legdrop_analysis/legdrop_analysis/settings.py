"""The analysis settings: everything the analysis can be told.

The node's parameters and the command line's options end up in one frozen
:class:`AnalysisSettings`; a value out of range raises :class:`SettingsError`
naming it. What the thresholds mean is told in
:mod:`legdrop_analysis.contact_scan` (flight, contact, rest) and
:mod:`legdrop_analysis.contact_analysis` (touch-down, lift-off, bounces).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from legdrop_analysis.alignment import ALIGNMENT_MODES
from legdrop_analysis.filters import DEFAULT, FilterSpans
from legdrop_daq.as5311 import INTERNAL_RATE_HZ
from legdrop_daq.contract import DROP_MODES


class SettingsError(ValueError):
    """An analysis setting out of range; the message names it."""


@dataclass(frozen=True)
class AnalysisSettings:
    """Everything the analysis can be told (the node's parameters, the
    command line's options). Times in seconds, forces in newtons."""

    mass_kg: float = 0.408
    encoder_span: int = DEFAULT.encoder
    force_span: int = DEFAULT.force
    setup: str = ""  # "" = from the condition
    orifice: str = ""  # "" = from the condition
    mode: str = ""  # "" = from the touch-down speed; or "free" / "slow"
    contact_threshold_n: float = 0.0  # 0 = automatic (see contact_scan)
    threshold_bw: float = 0.1
    threshold_noise: float = 6.0
    release_fraction: float = 0.5
    noise_window_s: float = 0.2
    min_contact_s: float = 0.005
    min_flight_s: float = 0.015
    slow_speed_mps: float = 0.3
    td_search_s: float = 0.003
    td_flight_s: float = 0.010
    td_contact_s: float = 0.004
    #: An unsprung foot's impact: the force at the position's touch-down
    #: exceeds the hip's acceleration step times the mass by this many body
    #: weights; touch-down is then taken from the force (see contact_analysis).
    impact_margin_bw: float = 0.5
    #: Setups that are a damper dropped alone (legdrop-analyze --damper-setup):
    #: no unsprung foot, the whole body is the damper's, so a force above the
    #: hip's acceleration step at touch-down is the damper's own step, never a
    #: foot's impact pulse (see contact_analysis).
    damper_setups: tuple[str, ...] = ()
    lo_check_s: float = 0.010
    lo_tolerance_s: float = 0.003
    rest_s: float = 0.5
    rest_speed_mps: float = 0.005
    rest_force_fraction: float = 0.25
    max_contact_s: float = 10.0
    bounce_max_flight_s: float = 1.0
    bounce_speed_tolerance: float = 0.2
    jump_back_s: float = 1.0
    #: The AS5311 samples internally at about 10.4 kHz and a read returns
    #: the latest internal sample: each position is up to one internal
    #: period older than its read's stamp. The analysis finds the phase of
    #: that clock in the flight before each contact and puts every position
    #: at the time of its internal sample. 0 = reads are instantaneous.
    encoder_internal_rate_hz: float = INTERNAL_RATE_HZ
    #: Force against position (:mod:`legdrop_analysis.alignment`): the force
    #: stamps of a contact are moved back by its lag before anything else is
    #: located or integrated. "none": the stamps as they come; "fixed": every
    #: contact by ``force_lag_s``; "fit": each contact by the lag fitted from
    #: F = m (y'' + g): by the median of the last ``force_lag_history``
    #: accepted fits, this contact's included (the lag of a serial path is
    #: steady; one contact's fit scatters by tens of microseconds); before
    #: any fit is accepted (slow drops, weak or short contacts are refused)
    #: by ``force_lag_s``.
    force_alignment: str = "none"
    force_lag_s: float = 0.0
    force_lag_history: int = 5

    def __post_init__(self) -> None:
        FilterSpans(self.encoder_span, self.force_span)  # checks the spans
        if not (isinstance(self.mass_kg, (int, float)) and self.mass_kg > 0):
            raise SettingsError(f"mass_kg must be > 0, got {self.mass_kg!r}")
        if self.mode not in ("", *DROP_MODES):
            raise SettingsError(f"mode must be '', 'free' or 'slow', got {self.mode!r}")
        positive = (
            "threshold_bw",
            "threshold_noise",
            "noise_window_s",
            "min_contact_s",
            "min_flight_s",
            "slow_speed_mps",
            "td_search_s",
            "td_flight_s",
            "td_contact_s",
            "impact_margin_bw",
            "lo_check_s",
            "lo_tolerance_s",
            "rest_s",
            "rest_speed_mps",
            "rest_force_fraction",
            "max_contact_s",
            "bounce_max_flight_s",
            "bounce_speed_tolerance",
            "jump_back_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SettingsError(f"{name} must be > 0, got {value!r}")
        if not (math.isfinite(self.contact_threshold_n) and self.contact_threshold_n >= 0):
            raise SettingsError(
                "contact_threshold_n must be >= 0 (0 = automatic),"
                f" got {self.contact_threshold_n!r}"
            )
        if self.force_alignment not in ALIGNMENT_MODES:
            raise SettingsError(
                f"force_alignment must be one of {', '.join(ALIGNMENT_MODES)},"
                f" got {self.force_alignment!r}"
            )
        lag = self.force_lag_s
        if not (
            isinstance(lag, (int, float)) and not isinstance(lag, bool) and math.isfinite(lag)
            and abs(lag) < 0.1
        ):  # fmt: skip
            raise SettingsError(f"force_lag_s must be a number of seconds under 0.1, got {lag!r}")
        history = self.force_lag_history
        if isinstance(history, bool) or not (isinstance(history, int) and history >= 1):
            raise SettingsError(f"force_lag_history must be a whole number >= 1, got {history!r}")
        rate = self.encoder_internal_rate_hz
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate >= 0):
            raise SettingsError(f"encoder_internal_rate_hz must be >= 0, got {rate!r}")
        if isinstance(self.damper_setups, str) or not all(
            isinstance(name, str) for name in self.damper_setups
        ):
            raise SettingsError(f"damper_setups must be setup names, got {self.damper_setups!r}")
        object.__setattr__(self, "damper_setups", tuple(self.damper_setups))
        if not 0 < self.release_fraction <= 1:
            raise SettingsError(
                f"release_fraction must be in (0, 1], got {self.release_fraction!r}"
            )

    @property
    def lookahead_s(self) -> float:
        """How far past a release both streams must reach before it is analysed."""
        return max(self.lo_check_s, self.min_flight_s)

    def with_spans(self, spans: FilterSpans) -> AnalysisSettings:
        return replace(self, encoder_span=spans.encoder, force_span=spans.force)
