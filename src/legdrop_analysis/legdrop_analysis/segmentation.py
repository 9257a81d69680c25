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

from legdrop_analysis.clock_tracker import ClockEstimate
from legdrop_analysis.contact_analysis import (
    ContactSamples,
    bounce_number,
    contact_figures,
    drop_mode,
    incompleteness,
    lift_off_from_position,
    lift_off_std,
    locate_lift_off,
    locate_touch_down,
)
from legdrop_analysis.contact_scan import Contact, ContactScanner
from legdrop_analysis.drop_result import (
    FIGURE_KEYS,
    OK,
    WARN,
    DropResult,
    UncertaintyInputs,
    plain_value,
)
from legdrop_analysis.pole_slip import repair_pole_steps
from legdrop_analysis.sensor_timing import ForceLag, SensorTiming
from legdrop_analysis.settings import AnalysisSettings, SettingsError
from legdrop_analysis.stream_assembly import SampleSeries
from legdrop_analysis.uncertainty import (
    ClockReference,
    contact_uncertainty,
    measure_force_zero,
    sensor_noise,
)
from legdrop_analysis.work_loop import G, WorkLoop, WorkLoopError, compute_work_loop
from legdrop_daq.contract import ENCODER, FORCE, INDEX, STAMP, Condition
from legdrop_daq.encoder.as5311 import JUMP_FLAG

#: The hip is taken to fly freely until this long before the force says contact
#: (the force stamps' lag, and the foot's first touch, are shorter).
_BEFORE_CONTACT_S = 0.002
#: A read whose internal sample changes with the clock moved by this many
#: standard uncertainties of its phase either way (the coverage factor of
#: the drops' expanded uncertainty) is put where its neighbours say.
LAG_SURE_SIGMAS = 2.0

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
        self.encoder = SampleSeries(ENCODER, doubt_flags=int(JUMP_FLAG))
        self.force = SampleSeries(FORCE)
        self.noise_rms_n: float | None = None
        self._noise_until: float | None = None
        self.scanner = ContactScanner(self.settings)
        self._previous: DropResult | None = None
        self._drop_index = 0
        self.timing = SensorTiming(self.settings)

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
        """New settings apply to the contacts analysed from now on (a new
        encoder_internal_rate_hz starts the sensors' timing afresh: the
        clock, and the lag fits made on positions timed by the old one)."""
        if settings.encoder_internal_rate_hz != self.settings.encoder_internal_rate_hz:
            self.timing = SensorTiming(settings)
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
        # A contact needs the flight before it (the encoder clock's evidence).
        margin = s.td_search_s + s.td_flight_s + 0.05
        before = margin + s.clock_flight_s
        keep = scan.scan_t - max(before, s.rest_s + 0.05)
        if scan.pending:
            keep = min(keep, scan.pending[0].t_start - before)
        if scan.state != "flight":
            keep = min(keep, scan.start_t - before)
            keep = max(keep, scan.scan_t - s.max_contact_s - before)
        if math.isfinite(keep):
            self.encoder.trim(keep)
            self.force.trim(keep)

    def _samples(
        self, contact: Contact, mass: float, warnings: list[str]
    ) -> tuple[ContactSamples, ClockEstimate, ForceLag]:
        """The contact's samples on the position's time base: the positions
        at their sample times (the encoder's clock), the force stamps moved
        back by the force lag; the clock and the lag used."""
        s = self.settings
        lo_edge = max(contact.t_start - s.td_search_s, contact.t_floor)
        t0 = max(lo_edge - s.td_flight_s, contact.t_floor)
        t1 = contact.t_release + s.lookahead_s
        te, ye = self.encoder.window(t0, t1)
        tf, ff = self.force.window(t0, t1)
        # A read stall where the wrap count was in doubt: checked against the
        # flight (before the sample times are fitted to it), from the first
        # sample stamped after the flagged read.
        doubts = self.encoder.doubts(t0, t1)
        if len(doubts) and len(te):
            ye, notes = repair_pole_steps(
                te, ye, doubts + 1e-9, contact.t_start - _BEFORE_CONTACT_S, gravity_mps2=G
            )
            warnings.extend(notes)
        clock = self.timing.encoder_clock(self.encoder, contact, s)
        if clock.warning:
            warnings.append(clock.warning)
        # A read whose internal sample the clock is not sure of is put at the
        # candidate its neighbours agree with (one a period off kinks the
        # curve the lag's acceleration is read from and bends the touch-down
        # fit; a clock known to 3 us puts 1 read in 8 in doubt). One without
        # such neighbours keeps the clock's sample time and stays out of the
        # lag's fit only: a clock sure of nothing (a leg at rest, no motion to
        # read it from) must not take the contact's positions away.
        te, known = clock.resolved_times(te, ye, LAG_SURE_SIGMAS)
        # Reads that came late, one after the other, can return one internal
        # sample twice: it is one position, at one time (and a read put a
        # sample back must not come before one kept).
        once = np.concatenate(([True], te[1:] > np.maximum.accumulate(te)[:-1]))
        if not once.all():
            te, ye, known = te[once], ye[once], known[once]
        lag = self.timing.force_lag(te[known], ye[known], tf, ff, contact=contact, mass=mass, s=s)
        if lag.warning:
            warnings.append(lag.warning)
        if lag.lag_s:
            tf = tf - lag.lag_s
            contact = replace(
                contact,
                t_start=contact.t_start - lag.lag_s,
                t_before=contact.t_before - lag.lag_s,
                t_release=contact.t_release - lag.lag_s,
                t_last=contact.t_last - lag.lag_s,
            )
        lag_std = lag.std_s if math.isfinite(lag.std_s) else 0.0
        return ContactSamples(te, ye, tf, ff, contact, t0, lo_edge, lag_std), clock, lag

    def _analyse(self, contact: Contact) -> DropResult:
        """One contact from its samples to its DropResult: touch-down, lift-off, the
        work loop, the figures, the uncertainty and the completeness, in that order,
        on the contact's windows. Past 80 lines because it is that recipe read top to
        bottom."""
        s = self.settings
        self.contacts += 1
        warnings: list[str] = []
        condition = contact.condition
        mass = condition.mass_kg if condition is not None else s.mass_kg
        setup = s.setup or (condition.setup if condition is not None else "")
        w, clock, lag = self._samples(contact, mass, warnings)
        flight = self.timing.flight_window(contact, s)
        zero = measure_force_zero(self.force.window(*flight)[1], w.ff[(w.tf >= w.contact.t_start)])
        # The force's zero as the flight before the contact read it (an
        # unloaded plate): a load cell's offset and the ADC's truncation
        # would otherwise go into the loading and return work.
        w = replace(w, ff=w.ff - zero.zero_n)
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
        completeness = self._completeness(w.t0, contact.t_release + s.lookahead_s, warnings)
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
        noise = self.timing.flight_noise(
            self.encoder, self.force, *self.timing.flight_window(contact, s)
        )
        figures.update(_timing_figures(clock, lag))
        figures.update(completeness)
        figures["force_noise_n"] = plain_value(noise.force_n)
        figures["encoder_noise_rest_m"] = plain_value(noise.encoder_rest_m)
        segment = self.timing.clock.last
        inputs = UncertaintyInputs(
            encoder_time_std_s=clock.time_std_s,
            encoder_rate_std_hz=clock.rate_std_hz if clock.hold else 0.0,
            force_lag_std_s=lag.std_s,
            touch_down_std_s=td.t_std_s,
            lift_off_std_s=lift_off_std(w, t_end, noise.force_n) if lifted else math.nan,
            force_noise_n=noise.force_n,
            encoder_noise_rest_m=noise.encoder_rest_m,
            encoder_noise_motion_m=segment.noise_m if segment is not None else math.nan,
        )
        figures["force_zero_n"] = plain_value(zero.zero_n)
        if loop is not None:
            u = contact_uncertainty(
                w, td, t_end, lifted, loop, s=s, mass=mass, setup=setup,
                noise=sensor_noise(zero, inputs, w.ye), inputs=inputs,
                clock=ClockReference(clock.phase_s, clock.rate_hz) if clock.hold else None,
            )  # fmt: skip
            figures.update(u.figures())
        result = DropResult(figures=figures, loop=loop, warnings=warnings, inputs=inputs)
        if loop is not None:
            self._previous = result
        if bounce == 0:
            self.drops += 1
        return result

    def _completeness(self, t0: float, t1: float, warnings: list[str]) -> dict[str, object]:
        """Whether both streams are whole from ``t0`` (the flight before
        touch-down) to ``t1`` (lift-off and the look-ahead); the figures
        that say so, and a warning when they are not."""
        s = self.settings
        lost_e, lost_f = self.encoder.losses(t0, t1), self.force.losses(t0, t1)
        incomplete = incompleteness(lost_e, lost_f, (ENCODER.rate_hz, FORCE.rate_hz))
        if incomplete:
            warnings.append(
                f"samples lost or unusable from the flight before touch-down to lift-off:"
                f" {incomplete};"
                + (" kept in" if s.include_flagged else " left out of")
                + " the composition and plots"
                + ("" if s.include_flagged else " (include_flagged takes it in)")
            )
        return {
            "samples_complete": not incomplete,
            "samples_incomplete_why": incomplete or None,
            "encoder_lost_ms": (lost_e.missing + lost_e.flagged) / ENCODER.rate_hz * 1e3,
            "force_lost_ms": (lost_f.missing + lost_f.flagged) / FORCE.rate_hz * 1e3,
        }


def _timing_figures(clock: ClockEstimate, lag: ForceLag) -> dict[str, object]:
    """The figures that say which sensor timing a contact was analysed with."""
    fit = lag.fit
    figures: dict[str, object] = {
        "encoder_internal_rate_hz": plain_value(clock.rate_hz) if clock.hold else None,
        "encoder_internal_rate_std_hz": plain_value(clock.rate_std_hz) if clock.hold else None,
        "encoder_clock_from": clock.source,
        "encoder_clock_phase_s": plain_value(clock.phase_s) if clock.hold else None,
        "encoder_clock_phase_std_s": plain_value(clock.time_std_s),
        "force_lag_s": float(lag.lag_s),
        "force_lag_std_s": plain_value(lag.std_s),
        "force_lag_standard_error_s": (
            plain_value(lag.pooled.standard_error_s) if lag.pooled else None
        ),
        "force_lag_from": lag.source,
    }
    # (a contact the lag was not fitted on has all four None)
    figures["force_lag_fit_s"] = plain_value(fit.lag_s) if fit else None
    figures["force_lag_fit_std_s"] = plain_value(fit.std_s) if fit else None
    figures["force_lag_fit_mass_kg"] = plain_value(fit.mass_kg) if fit else None
    figures["force_lag_fit_refused"] = None if fit is None or fit.ok else fit.reason
    return figures
