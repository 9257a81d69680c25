"""Drop segmentation: an incremental analyser for live streams and recordings.

:class:`DropAnalyser` is fed decoded batches of both streams (in any
interleaving) and conditions, and returns a :class:`DropResult` for each
contact once it is closed. The live node and the offline command feed the
same object, so they give the same figures:

- contacts are found by a sequential scan of the force samples in index
  order (:mod:`legdrop_analysis.contact_scan`);
- a contact is analysed only when *both* streams hold good samples up to
  its release plus a look-ahead (a watermark on stamps), from the samples of
  windows defined by stamps (:mod:`legdrop_analysis.contact_analysis`).

The settings live in :mod:`legdrop_analysis.settings`, the results in
:mod:`legdrop_analysis.drop_result`; this module re-exports both.

Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from legdrop_analysis.alignment import AlignmentError, LagFit, LagTracker, estimate_force_lag
from legdrop_analysis.contact_analysis import (
    ContactSamples,
    bounce_number,
    contact_figures,
    drop_mode,
    lift_off_from_position,
    locate_lift_off,
    locate_touch_down,
    loss_warnings,
)
from legdrop_analysis.contact_scan import Contact, ContactScanner
from legdrop_analysis.drop_result import FIGURE_KEYS, OK, WARN, DropResult, plain_value
from legdrop_analysis.settings import AnalysisSettings, SettingsError
from legdrop_analysis.stream_assembly import SampleSeries
from legdrop_analysis.touch_down import (
    OnsetError,
    estimate_internal_phase,
    internal_sample_times,
)
from legdrop_analysis.work_loop import G, WorkLoop, WorkLoopError, compute_work_loop
from legdrop_daq.contract import ENCODER, FORCE, INDEX, STAMP, Condition

__all__ = [
    "FIGURE_KEYS",
    "OK",
    "WARN",
    "AnalysisSettings",
    "DropAnalyser",
    "DropResult",
    "SettingsError",
]


class DropAnalyser:
    """The incremental analyser (see the module doc)."""

    def __init__(self, settings: AnalysisSettings | None = None) -> None:
        self.settings = settings or AnalysisSettings()
        self.condition: Condition | None = None
        self.notes: list[str] = []
        self.resets = 0
        self.drops = 0
        self.contacts = 0
        self._chatter_before = 0  # chatter counted before the last reset
        self._reset_state()

    # ----------------------------------------------------------------- state

    def _reset_state(self) -> None:
        self.encoder = SampleSeries(ENCODER)
        self.force = SampleSeries(FORCE)
        self.noise_rms_n: float | None = None
        self._noise_until: float | None = None
        self.scanner = ContactScanner(self.settings)
        self._previous: DropResult | None = None
        self._drop_index = 0
        self.lags = LagTracker(self.settings.force_lag_history)

    @property
    def chatter(self) -> int:
        """Contacts shorter than min_contact_s, dropped as chatter."""
        return self._chatter_before + self.scanner.chatter

    def reset(self, reason: str) -> None:
        """Forget every sample and contact (a jump back in time, a restart)."""
        self.resets += 1
        self.notes.append(f"analysis reset: {reason}")
        index = self._drop_index
        self._chatter_before += self.scanner.chatter
        self._reset_state()
        self._drop_index = index  # drop numbers go on counting

    def update_settings(self, settings: AnalysisSettings) -> None:
        """New settings apply to the contacts analysed from now on."""
        self.settings = settings
        self.scanner.settings = settings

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
        if self.noise_rms_n is not None:
            t_last = self.force.last_good_stamp or self.scanner.start_t
            self.scanner.close(t_last, self.condition)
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
        threshold = self.contact_threshold_n
        assert threshold is not None
        self.scanner.scan(self.force, self.encoder, threshold, self.body_weight_n, self.condition)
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

    # --------------------------------------------------------------- analyse

    def _process_pending(self, final: bool = False) -> list[DropResult]:
        results: list[DropResult] = []
        s = self.settings
        pending = self.scanner.pending
        while pending:
            contact = pending[0]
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
            pending.pop(0)
            results.append(self._analyse(contact))
        self._trim()
        return results

    def _trim(self) -> None:
        s = self.settings
        scan = self.scanner
        margin = s.td_search_s + s.td_flight_s + 0.05
        keep = scan.scan_t - max(margin, s.rest_s + 0.05)
        if scan.pending:
            keep = min(keep, scan.pending[0].t_start - margin)
        if scan.state != "flight":
            keep = min(keep, scan.start_t - margin)
            keep = max(keep, scan.scan_t - s.max_contact_s - margin)
        if math.isfinite(keep):
            self.encoder.trim(keep)
            self.force.trim(keep)

    def _samples(
        self, contact: Contact, mass: float, warnings: list[str]
    ) -> tuple[ContactSamples, float, str, LagFit | None]:
        """The contact's samples on the position's time base, and the force
        lag applied to them (value, where it came from, this contact's fit)."""
        s = self.settings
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
        return ContactSamples(te, ye, tf, ff, contact, t0, lo_edge), lag, lag_from, lag_fit

    def _analyse(self, contact: Contact) -> DropResult:
        s = self.settings
        self.contacts += 1
        warnings: list[str] = []
        condition = contact.condition
        mass = condition.mass_kg if condition is not None else s.mass_kg
        setup = s.setup or (condition.setup if condition is not None else "")
        w, lag, lag_from, lag_fit = self._samples(contact, mass, warnings)
        td = locate_touch_down(w, mass=mass, setup=setup, s=s, warnings=warnings)
        t_end = locate_lift_off(w, s, warnings)
        lifted = contact.kind == "lift_off"
        loop: WorkLoop | None = None
        try:
            loop = compute_work_loop(
                w.te,
                w.ye,
                w.tf,
                w.ff,
                t_touch_down=td.t,
                y_touch_down=td.y,
                t_end=t_end,
                lifted_off=lifted,
                encoder_span=s.encoder_span,
                force_span=s.force_span,
                force_touch_down=td.force_start,
            )
        except WorkLoopError as exc:
            warnings.append(f"no work loop: {exc}")
        lo_offset = v_lo = math.nan
        if lifted and loop is not None:
            threshold = self.contact_threshold_n or 0.0
            lo_offset, v_lo = lift_off_from_position(w, t_end, threshold, s, warnings)
        bounce = bounce_number(self._previous, td, s) if loop is not None else 0
        if bounce == 0:
            self._drop_index += 1
        mode = drop_mode(td, condition, bounce, s, warnings)
        losses_e = self.encoder.losses(td.t, t_end)
        losses_f = self.force.losses(td.t, t_end)
        loss_warnings(losses_e, losses_f, warnings)
        figures = contact_figures(
            index=self._drop_index,
            s=s,
            condition=condition,
            mass=mass,
            loop=loop,
            td=td,
            v_lo=v_lo,
            lo_offset=lo_offset,
            bounce=bounce,
            mode=mode,
            losses_e=losses_e,
            losses_f=losses_f,
            lifted=lifted,
        )
        figures["force_lag_s"] = float(lag)
        figures["force_lag_from"] = lag_from
        if lag_fit is not None:
            figures["force_lag_fit_s"] = plain_value(lag_fit.lag_s)
            figures["force_lag_fit_std_s"] = plain_value(lag_fit.std_s)
            figures["force_lag_fit_mass_kg"] = plain_value(lag_fit.mass_kg)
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
        contact: Contact,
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
