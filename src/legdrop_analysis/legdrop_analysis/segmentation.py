"""Drop segmentation: an incremental analyser for live streams and recordings.

:class:`DropAnalyser` is fed decoded batches of both streams (in any
interleaving) and conditions, and returns a :class:`DropResult` for each
contact once it is closed. The live node and the offline command feed the
same object, so they give the same figures:

- contacts are found by a sequential scan of the force samples in index
  order; every decision depends only on sample values and stamps, never on
  where a batch begins or when it arrived;
- a contact is analysed only when *both* streams hold good samples up to
  its release plus a look-ahead (a watermark on stamps), from the samples of
  windows defined by stamps.

Flight / contact (force, threshold with hysteresis): a contact starts at the
first sample above the contact threshold and is released at the first sample
below the release threshold that starts a run of at least ``min_flight_s``
below it; shorter dips are chatter inside the contact. A contact shorter
than ``min_contact_s`` is chatter and is dropped (counted). The contact
threshold is ``contact_threshold_n`` or, when that is 0, the larger of
``threshold_bw`` body weights and ``threshold_noise`` times the force noise
RMS measured (median absolute deviation) over the first ``noise_window_s`` of
the stream; the release threshold is ``release_fraction`` of it.

Inside a contact (:mod:`legdrop_analysis.touch_down`,
:mod:`legdrop_analysis.work_loop`): touch-down from the position's onset
fit, lift-off from the force's zero crossing (checked against the position),
mid-stance at maximum compression, the energies.

No lift-off: a contact in which, for ``rest_s``, the force stays within
``rest_force_fraction`` of the body weight and the hip moves less than
``rest_speed_mps * rest_s`` is "no lift-off": its result has the loading
work and no E_effective; the analyser then waits for the leg to leave the
plate without reporting that as a contact. A contact longer than
``max_contact_s`` is closed the same way, with a warning.

Bounces: a contact is a bounce of the previous one when the flight between
them is shorter than ``bounce_max_flight_s`` and ballistic: the touch-down
speed matches the previous lift-off speed carried through free fall
(within ``bounce_speed_tolerance``, relative, + 0.05 m/s). Otherwise it is a
new drop.

Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from legdrop_analysis.alignment import (
    ALIGNMENT_MODES,
    AlignmentError,
    LagFit,
    LagTracker,
    estimate_force_lag,
)
from legdrop_analysis.filters import DEFAULT, FilterSpans
from legdrop_analysis.stream_assembly import Losses, SampleSeries
from legdrop_analysis.touch_down import (
    OnsetError,
    estimate_internal_phase,
    extrapolate_start,
    force_rise_start,
    force_zero_crossing,
    force_zero_start,
    internal_sample_times,
    locate_onset,
)
from legdrop_analysis.work_loop import G, WorkLoop, WorkLoopError, compute_work_loop
from legdrop_daq.as5311 import INTERNAL_RATE_HZ
from legdrop_daq.contract import DROP_MODES, ENCODER, FORCE, INDEX, STAMP, Condition

OK, WARN = 0, 1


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
    contact_threshold_n: float = 0.0  # 0 = automatic (see module doc)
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
    #: weights; touch-down is then taken from the force (see _analyse).
    impact_margin_bw: float = 0.5
    #: Setups that are a damper dropped alone (legdrop-analyze --damper-setup):
    #: no unsprung foot, the whole body is the damper's, so a force above the
    #: hip's acceleration step at touch-down is the damper's own step, never a
    #: foot's impact pulse (see _analyse).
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
        out = {key: _plain(self.figures.get(key)) for key in FIGURE_KEYS}
        out["level"] = "WARN" if self.level == WARN else "OK"
        out["message"] = self.message
        return out


@dataclass
class _Contact:
    """A contact found by the scan, waiting for the data to analyse it."""

    t_start: float  # first force sample above the contact threshold
    t_before: float  # the force sample before it (-inf if none)
    t_release: float  # first sample of the release run (or the rest point)
    t_last: float  # last force sample of the contact
    kind: str  # "lift_off", "rest" or "too_long" or "cut" (recording ended)
    condition: Condition | None
    t_floor: float  # nothing of an earlier contact lies after this


class DropAnalyser:
    """The incremental analyser (see the module doc)."""

    def __init__(self, settings: AnalysisSettings | None = None) -> None:
        self.settings = settings or AnalysisSettings()
        self.condition: Condition | None = None
        self.notes: list[str] = []
        self.resets = 0
        self.chatter = 0
        self.drops = 0
        self.contacts = 0
        self._reset_state()

    # ----------------------------------------------------------------- state

    def _reset_state(self) -> None:
        self.encoder = SampleSeries(ENCODER)
        self.force = SampleSeries(FORCE)
        self.noise_rms_n: float | None = None
        self._noise_until: float | None = None
        self._scan_t = -math.inf  # stamp of the last force sample scanned
        self._state = "flight"
        self._start_t = 0.0
        self._before_t = -math.inf
        self._checkpoint = 0.0
        self._dip_t: float | None = None
        self._pending: list[_Contact] = []
        self._previous: DropResult | None = None
        self._previous_release = -math.inf
        self._drop_index = 0
        self.lags = LagTracker(self.settings.force_lag_history)

    def reset(self, reason: str) -> None:
        """Forget every sample and contact (a jump back in time, a restart)."""
        self.resets += 1
        self.notes.append(f"analysis reset: {reason}")
        index = self._drop_index
        self._reset_state()
        self._drop_index = index  # drop numbers go on counting

    def update_settings(self, settings: AnalysisSettings) -> None:
        """New settings apply to the contacts analysed from now on."""
        self.settings = settings

    def set_condition(self, condition: Condition) -> None:
        self.condition = condition

    @property
    def body_weight_n(self) -> float:
        return self.mass_kg * G

    @property
    def mass_kg(self) -> float:
        return self.condition.mass_kg if self.condition is not None else self.settings.mass_kg

    @property
    def contact_threshold_n(self) -> float | None:
        s = self.settings
        if s.contact_threshold_n > 0:
            return s.contact_threshold_n
        if self.noise_rms_n is None:
            return None
        return max(s.threshold_bw * self.body_weight_n, s.threshold_noise * self.noise_rms_n)

    # ----------------------------------------------------------------- input

    def add_encoder(self, table: np.ndarray) -> list[DropResult]:
        self._check_jump(self.encoder, table)
        self.encoder.add(table)
        return self._advance()

    def add_force(self, table: np.ndarray) -> list[DropResult]:
        self._check_jump(self.force, table)
        self.force.add(table)
        return self._advance()

    def finish(self) -> list[DropResult]:
        """The end of the data: analyse what is pending, close an open contact."""
        results = self._advance(final=True)
        if self._state == "contact" and self.noise_rms_n is not None:
            t_last = self.force.last_good_stamp or self._start_t
            self._pending.append(self._make_contact(t_last, t_last, "cut"))
            self._state = "flight"
        results += self._process_pending(final=True)
        return results

    def _check_jump(self, series: SampleSeries, table: np.ndarray) -> None:
        if not len(table) or series.health.last_index is None:
            return
        s = self.settings
        back = series.covered_until - float(table[0, STAMP])
        index_back = series.health.last_index - int(table[0, INDEX])
        if back > s.jump_back_s:
            self.reset(f"{series.stream.name} stamps jumped back {back:.3f} s (a looped replay?)")
        elif index_back > series.stream.rate_hz * s.jump_back_s:
            self.reset(
                f"{series.stream.name} sample index jumped back by {index_back}"
                " (the device restarted?)"
            )

    # ------------------------------------------------------------------ scan

    def _advance(self, final: bool = False) -> list[DropResult]:
        if self.noise_rms_n is None and not self._estimate_noise(final):
            return []
        self._scan()
        return self._process_pending()

    def _estimate_noise(self, final: bool) -> bool:
        t = self.force.t
        if not len(t):
            return False
        if self._noise_until is None:
            self._noise_until = float(t[0]) + self.settings.noise_window_s
        if t[-1] < self._noise_until and not final:
            return False
        _, f = self.force.window(-math.inf, self._noise_until)
        if len(f) < 2:
            f = self.force.v
        self.noise_rms_n = float(1.4826 * np.median(np.abs(f - np.median(f))))
        return True

    def _scan(self) -> None:
        threshold = self.contact_threshold_n
        assert threshold is not None
        release = self.settings.release_fraction * threshold
        t_all, f_all = self.force.t, self.force.v
        while True:
            i = int(np.searchsorted(t_all, self._scan_t, side="right"))
            if i >= len(t_all):
                return
            if self._state == "flight":
                above = np.flatnonzero(f_all[i:] > threshold)
                if not len(above):
                    self._scan_t = float(t_all[-1])
                    return
                k = i + int(above[0])
                self._state = "contact"
                self._start_t = float(t_all[k])
                self._before_t = float(t_all[k - 1]) if k > 0 else -math.inf
                self._checkpoint = self._start_t + self.settings.rest_s
                self._dip_t = None
                self._scan_t = self._start_t
                continue
            if not self._scan_contact(i, t_all, f_all, threshold, release):
                return

    def _scan_contact(
        self, i: int, t_all: np.ndarray, f_all: np.ndarray, threshold: float, release: float
    ) -> bool:
        """Advance inside a contact (or a rest); False when more data is needed."""
        s = self.settings
        t_good = float(t_all[-1])
        if self._dip_t is None:
            below = np.flatnonzero(f_all[i:] < release)
            j = i + int(below[0]) if len(below) else None
        else:
            j = int(np.searchsorted(t_all, self._dip_t, side="left"))
        t_dip = float(t_all[j]) if j is not None else math.inf
        if self._state == "contact":
            # A rest (or over-long contact) decided before the dip wins.
            while self._checkpoint < t_dip and self._checkpoint <= t_good:
                if self.encoder.last_good_stamp is None or (
                    self.encoder.last_good_stamp < self._checkpoint
                ):
                    self._scan_t = float(t_all[max(i - 1, 0)])
                    return False
                kind = self._rest_kind(self._checkpoint)
                if kind:
                    k = int(np.searchsorted(t_all, self._checkpoint, side="right")) - 1
                    self._pending.append(
                        self._make_contact(self._checkpoint, float(t_all[k]), kind)
                    )
                    self._state = "rest"
                    self._scan_t = float(t_all[k])
                    return True
                self._checkpoint += 0.05
        if j is None:
            self._scan_t = t_good
            return False
        # A run below the release threshold starts at j: long enough?
        rise = np.flatnonzero(f_all[j:] >= release)
        if len(rise):
            k = j + int(rise[0])
            if t_all[k] - t_all[j] < s.min_flight_s:
                self._dip_t = None
                self._scan_t = float(t_all[k])
                return True  # chatter inside the contact
        elif t_good - t_all[j] < s.min_flight_s:
            self._dip_t = t_dip
            self._scan_t = float(t_all[j - 1]) if j > 0 else -math.inf
            return False  # wait for more samples
        # Released at j.
        self._dip_t = None
        t_last = float(t_all[j - 1]) if j > 0 else t_dip
        if self._state == "contact":
            if t_last - self._start_t < s.min_contact_s:
                self.chatter += 1
            else:
                self._pending.append(self._make_contact(t_dip, t_last, "lift_off"))
        self._previous_release = t_dip
        self._state = "flight"
        self._scan_t = t_last
        return True

    def _make_contact(self, t_release: float, t_last: float, kind: str) -> _Contact:
        floor = self._pending[-1].t_release if self._pending else self._previous_release
        return _Contact(
            t_start=self._start_t,
            t_before=self._before_t,
            t_release=t_release,
            t_last=t_last,
            kind=kind,
            condition=self.condition,
            t_floor=floor,
        )

    def _rest_kind(self, tc: float) -> str:
        s = self.settings
        if tc - self._start_t >= s.max_contact_s:
            return "too_long"
        _, f = self.force.window(tc - s.rest_s, tc)
        _, y = self.encoder.window(tc - s.rest_s, tc)
        if len(f) < 2 or len(y) < 2:
            return ""
        weight = self.body_weight_n
        still = float(y.max() - y.min()) < s.rest_speed_mps * s.rest_s
        loaded = bool(np.all(np.abs(f - weight) <= s.rest_force_fraction * weight))
        return "rest" if still and loaded else ""

    # --------------------------------------------------------------- analyse

    def _process_pending(self, final: bool = False) -> list[DropResult]:
        results: list[DropResult] = []
        s = self.settings
        while self._pending:
            contact = self._pending[0]
            need = contact.t_release + s.lookahead_s
            enc_last = self.encoder.last_good_stamp
            frc_last = self.force.last_good_stamp
            ready = (
                enc_last is not None
                and frc_last is not None
                and enc_last >= need
                and frc_last >= need
            )
            if not (ready or final):
                break
            self._pending.pop(0)
            results.append(self._analyse(contact))
        self._trim()
        return results

    def _trim(self) -> None:
        s = self.settings
        margin = s.td_search_s + s.td_flight_s + 0.05
        keep = self._scan_t - max(margin, s.rest_s + 0.05)
        if self._pending:
            keep = min(keep, self._pending[0].t_start - margin)
        if self._state != "flight":
            keep = min(keep, self._start_t - margin)
            keep = max(keep, self._scan_t - s.max_contact_s - margin)
        if math.isfinite(keep):
            self.encoder.trim(keep)
            self.force.trim(keep)

    def _analyse(self, contact: _Contact) -> DropResult:
        s = self.settings
        self.contacts += 1
        warnings: list[str] = []
        condition = contact.condition
        mass = condition.mass_kg if condition is not None else s.mass_kg
        weight = mass * G
        threshold = self.contact_threshold_n or 0.0
        lo_edge = max(contact.t_start - s.td_search_s, contact.t_floor)
        t0 = max(lo_edge - s.td_flight_s, contact.t_floor)
        t1 = contact.t_release + s.lookahead_s
        te, ye = self.encoder.window(t0, t1)
        tf, ff = self.force.window(t0, t1)
        te = self._sample_times(te, ye, t0, lo_edge, warnings)
        # Reads that came late, one after the other, can return one internal
        # sample twice: it is one position, at one time.
        once = np.concatenate(([True], np.diff(te) > 0))
        if not once.all():
            te, ye = te[once], ye[once]
        lag, lag_from, lag_fit = self._force_lag(te, ye, tf, ff, contact, mass)
        if lag:
            tf = tf - lag
            contact = replace(
                contact,
                t_start=contact.t_start - lag,
                t_before=contact.t_before - lag,
                t_release=contact.t_release - lag,
                t_last=contact.t_last - lag,
            )

        # Touch-down from the position; the force brackets it.
        td_from = "position"
        rms = math.nan
        f_start: float | None = None  # the force's right limit at touch-down if known
        try:
            onset = locate_onset(
                te[te >= t0],
                ye[te >= t0],
                lo_edge,
                contact.t_start,
                flight_s=s.td_flight_s,
                contact_s=s.td_contact_s,
            )
            t_td, y_td, v_td, rms = onset.t, onset.y, onset.v, onset.rms_m
            first = tf >= contact.t_start
            t_rise = force_rise_start(tf[first], ff[first], contact.t_before)
            # A force that steps at touch-down steps the hip's acceleration by
            # F / m (a massless foot: the plate force is the leg's). Force well
            # above that when the hip left its flight is an unsprung foot's
            # impact on its pad, which the hip feels only later and gently,
            # through the knee; the pad's force rises from zero.
            f_hip = mass * max(onset.accel_step, 0.0) + s.impact_margin_bw * weight
            setup = s.setup or (condition.setup if condition is not None else "")
            if setup in s.damper_setups:
                # A damper dropped alone has no foot: its force steps at
                # touch-down, and the onset fit's acceleration step (over
                # td_contact_s, longer than the damper's settling) falls short
                # of it; taking it for an impact pulse would start the loop at
                # the last flight sample with a ramp of invented force.
                f_hip = math.inf
            if t_rise is not None and (
                float(np.interp(t_td, [t_rise, tf[first][0]], [0.0, ff[first][0]])) > f_hip
            ):
                # ... and the first samples trace its rise back: that is touch-down
                t_new, f_start = t_rise, 0.0
                td_from = "force rise"
            elif (
                first.any()
                and math.isfinite(contact.t_before)
                and extrapolate_start(tf[first], ff[first], t_td, 3) > f_hip
            ):
                # ... but the samples came after its peak: where it began between
                # the last flight sample and the first contact sample is unknown,
                # and extrapolating the falling samples back invents force. The
                # pulse is taken to rise from zero at the last flight sample (the
                # plain trapezoid over the samples; README.md, known limits).
                t_new, f_start = min(t_td, contact.t_before), 0.0
                td_from = "impact pulse"
            else:
                # The force cannot be negative in contact: touch-down is not
                # before the zero of the line through the first force samples.
                t_new = max(t_td, min(force_zero_start(tf[first], ff[first], 3), contact.t_start))
                if t_new > t_td:
                    td_from = "position, force zero"
            dt = t_new - t_td
            t_td += dt
            y_td += v_td * dt + 0.5 * onset.accel_flight * dt * dt
            v_td += onset.accel_flight * dt
        except OnsetError as exc:
            td_from = "force"
            warnings.append(f"touch-down located from the force only ({exc})")
            t_td = (
                contact.t_start
                if not math.isfinite(contact.t_before)
                else 0.5 * (contact.t_before + contact.t_start)
            )
            y_td, v_td = _interp_with_slope(te, ye, t_td)

        # Lift-off from the force.
        lifted = contact.kind == "lift_off"
        if lifted:
            inside = (tf >= contact.t_start) & (tf <= contact.t_last)
            t_end = force_zero_crossing(tf[inside], ff[inside], 3)
            t_end = min(max(t_end, contact.t_last), contact.t_release + 0.002)
        else:
            t_end = contact.t_release
            if contact.kind == "rest":
                warnings.append("no lift-off: the leg came to rest on the plate")
            elif contact.kind == "too_long":
                warnings.append(f"contact longer than max_contact_s = {s.max_contact_s:g} s")
            else:
                warnings.append("the data ended during the contact")

        loop: WorkLoop | None = None
        figures: dict[str, Any] = {}
        try:
            loop = compute_work_loop(
                te,
                ye,
                tf,
                ff,
                t_touch_down=t_td,
                y_touch_down=y_td,
                t_end=t_end,
                lifted_off=lifted,
                encoder_span=s.encoder_span,
                force_span=s.force_span,
                force_touch_down=f_start,
            )
        except WorkLoopError as exc:
            warnings.append(f"no work loop: {exc}")

        # Lift-off seen from the position, and the lift-off speed.
        lo_offset = math.nan
        v_lo = math.nan
        if lifted and loop is not None:
            flight_end = contact.t_release + s.lo_check_s
            nxt = np.flatnonzero((tf > contact.t_release) & (ff > threshold))
            if len(nxt):
                flight_end = min(flight_end, float(tf[nxt[0]]))
            try:
                sel = te <= flight_end
                lo_onset = locate_onset(
                    te[sel],
                    ye[sel],
                    t_end - 2 * s.lo_tolerance_s / 3,
                    min(t_end + 2 * s.lo_tolerance_s / 3, flight_end - 0.002),
                    flight_s=max(flight_end - t_end - 0.001, 0.002),
                    contact_s=s.td_contact_s,
                    reverse=True,
                    min_flight_samples=8,
                    coarse=True,
                )
                lo_offset = lo_onset.t - t_end
                v_lo = lo_onset.v
                if abs(lo_offset) > s.lo_tolerance_s:
                    warnings.append(
                        f"lift-off from the position is {lo_offset * 1e3:+.1f} ms from the force's"
                    )
            except OnsetError:
                try:
                    _, v_lo = _interp_with_slope(te, ye, t_end)
                except WorkLoopError:
                    v_lo = math.nan

        # Drop or bounce, free or slow.
        td_speed = -v_td
        bounce = 0
        prev = self._previous
        if prev is not None and prev.figures.get("lifted_off") and loop is not None:
            flight = t_td - prev.figures["t_lift_off_s"]
            v_up = prev.figures["lift_off_speed_mps"]
            drop_h = prev.figures["y_lift_off_m"] - y_td
            if 0 < flight <= s.bounce_max_flight_s and math.isfinite(v_up):
                # Free fall from the lift-off: the speed and the flight time it gives.
                expected = math.sqrt(max(v_up * v_up + 2 * G * drop_h, 0.0))
                t_expected = (v_up + expected) / G
                tol = s.bounce_speed_tolerance
                speed_ok = abs(td_speed - expected) <= tol * expected + 0.05
                time_ok = abs(flight - t_expected) <= tol * t_expected + 0.005
                if speed_ok and time_ok:
                    bounce = prev.bounce + 1
        if bounce == 0:
            self._drop_index += 1
        speed_mode = "free" if td_speed >= s.slow_speed_mps else "slow"
        mode = s.mode or speed_mode
        if condition is not None and bounce == 0 and condition.drop != speed_mode:
            warnings.append(
                f"touch-down speed {td_speed:.3f} m/s says {speed_mode} drop, the condition"
                f" says {condition.drop}"
            )

        losses_e = self.encoder.losses(t_td, t_end)
        losses_f = self.force.losses(t_td, t_end)
        if losses_e.gaps or losses_f.gaps:
            warnings.append(
                f"samples lost in the contact: encoder {losses_e.missing}, force {losses_f.missing}"
            )
        if losses_e.flagged or losses_f.flagged:
            warnings.append(
                f"flagged samples left out of the contact: encoder {losses_e.flagged},"
                f" force {losses_f.flagged}"
            )
        figures = self._figures(
            condition=condition,
            mass=mass,
            weight=weight,
            loop=loop,
            t_td=t_td,
            y_td=y_td,
            td_speed=td_speed,
            v_lo=v_lo,
            lo_offset=lo_offset,
            rms=rms,
            td_from=td_from,
            bounce=bounce,
            mode=mode,
            losses_e=losses_e,
            losses_f=losses_f,
            lifted=lifted,
        )
        figures["force_lag_s"] = float(lag)
        figures["force_lag_from"] = lag_from
        if lag_fit is not None:
            figures["force_lag_fit_s"] = _plain(lag_fit.lag_s)
            figures["force_lag_fit_std_s"] = _plain(lag_fit.std_s)
            figures["force_lag_fit_mass_kg"] = _plain(lag_fit.mass_kg)
            figures["force_lag_fit_refused"] = None if lag_fit.ok else lag_fit.reason
        result = DropResult(figures=figures, loop=loop, warnings=warnings)
        if loop is not None:
            self._previous = result
        if bounce == 0:
            self.drops += 1
        return result

    def _force_lag(  # noqa: PLR0917 - the contact's four sample arrays
        self,
        te: np.ndarray,
        ye: np.ndarray,
        tf: np.ndarray,
        ff: np.ndarray,
        contact: _Contact,
        mass: float,
    ) -> tuple[float, str, LagFit | None]:
        """How far to move this contact's force stamps back, where that
        came from ("none", "fixed", "median of N fit(s)"), and the contact's
        own fit (None unless force_alignment is "fit")."""
        s = self.settings
        if s.force_alignment == "none":
            return 0.0, "none", None
        if s.force_alignment == "fixed":
            return s.force_lag_s, "fixed", None
        try:
            fit = estimate_force_lag(
                te, ye, tf, ff, t_first=contact.t_start, t_last=contact.t_last, mass_kg=mass
            )
        except AlignmentError as exc:
            fit = LagFit(math.nan, math.nan, math.nan, math.nan, math.nan, 0, False, str(exc))
        if self.lags.history != s.force_lag_history:
            self.lags = self.lags.resized(s.force_lag_history)
        self.lags.add(fit)
        running = self.lags.value
        if running is None:
            return s.force_lag_s, "fixed", fit
        return running, f"median of {self.lags.count} fit(s)", fit

    def _sample_times(
        self, te: np.ndarray, ye: np.ndarray, t0: float, t_flight_end: float, warnings: list[str]
    ) -> np.ndarray:
        """The times the positions were sampled at (see encoder_internal_rate_hz)."""
        rate = self.settings.encoder_internal_rate_hz
        if not rate or not len(te):
            return te
        flight = (te >= max(t0, t_flight_end - 0.015)) & (te < t_flight_end)
        try:
            phase, _ = estimate_internal_phase(te[flight], ye[flight], rate)
        except OnsetError:
            warnings.append("encoder's internal clock not found (no flight before the contact)")
            return te - 0.5 / rate
        return internal_sample_times(te, phase, rate)

    def _figures(
        self,
        *,
        condition: Condition | None,
        mass: float,
        weight: float,
        loop: WorkLoop | None,
        t_td: float,
        y_td: float,
        td_speed: float,
        v_lo: float,
        lo_offset: float,
        rms: float,
        td_from: str,
        bounce: int,
        mode: str,
        losses_e: Losses,
        losses_f: Losses,
        lifted: bool,
    ) -> dict[str, Any]:
        s = self.settings
        setup = s.setup or (condition.setup if condition is not None else "")
        orifice = s.orifice or ((condition.orifice or "") if condition is not None else "")

        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)

        fig: dict[str, Any] = {
            "index": self._drop_index,
            "bounce": bounce,
            "setup": setup,
            "orifice": orifice,
            "mode": mode,
            "lifted_off": bool(lifted and loop is not None),
            "t_touch_down_s": float(t_td),
            "touch_down_speed_mps": num(td_speed),
            "touch_down_fit_rms_m": num(rms),
            "touch_down_from": td_from,
            "mass_kg": mass,
            "condition_drop": condition.drop if condition is not None else None,
            "height_m": condition.height_m if condition is not None else None,
            "encoder_gaps": losses_e.gaps,
            "encoder_missing": losses_e.missing,
            "encoder_flagged": losses_e.flagged,
            "force_gaps": losses_f.gaps,
            "force_missing": losses_f.missing,
            "force_flagged": losses_f.flagged,
            "encoder_span": s.encoder_span,
            "force_span": s.force_span,
        }
        if loop is None:
            return fig
        fig.update(
            {
                "e_effective_j": loop.e_effective_j,
                "e_loading_j": loop.e_loading_j,
                "e_return_j": loop.e_return_j,
                "max_compression_m": loop.max_compression_m,
                "peak_force_n": loop.peak_force_n,
                "peak_force_bw": loop.peak_force_n / weight,
                "peak_force_time_s": loop.t_peak_force - t_td,
                "impulse_ns": loop.impulse_ns,
                "contact_time_s": (loop.t_end - t_td) if lifted else None,
                "lift_off_speed_mps": num(v_lo) if lifted else None,
                "t_mid_stance_s": loop.t_mid_stance,
                "t_lift_off_s": loop.t_end if lifted else None,
                "compression_lift_off_m": loop.compression_end_m if lifted else None,
                "force_touch_down_n": loop.force_touch_down_n,
                "lift_off_position_offset_s": num(lo_offset),
                "y_lift_off_m": y_td - loop.compression_end_m,
            }
        )
        return fig


def _plain(value: Any) -> Any:
    """JSON-ready: numpy scalars as Python numbers, NaN and inf as None."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _interp_with_slope(t: np.ndarray, y: np.ndarray, at: float) -> tuple[float, float]:
    """Height and slope of the position samples at ``at`` (nearest two samples)."""
    if len(t) < 2:
        raise WorkLoopError("fewer than two position samples near the contact")
    k = int(np.clip(np.searchsorted(t, at), 1, len(t) - 1))
    slope = (y[k] - y[k - 1]) / (t[k] - t[k - 1])
    return float(y[k - 1] + slope * (at - t[k - 1])), float(slope)
