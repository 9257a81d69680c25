"""The sensors' timing for each contact: the encoder's clock and the force lag.

:class:`SensorTiming` holds what the recording has shown so far and gives,
for each contact in turn, the encoder clock to put its positions at their
sample times (:mod:`legdrop_analysis.clock_tracker`, fed with the flight
before the contact) and the lag to move its force stamps by
(:mod:`legdrop_analysis.lag_pool`, fed with the contact's own fit), each
with its standard uncertainty and where it came from. It also measures the
noise of both sensors in that flight. Everything depends only on the
samples of the contacts seen so far, so the live node and the offline
command get the same timing. Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legdrop_analysis.alignment import AlignmentError, LagFit, estimate_force_lag
from legdrop_analysis.clock_tracker import ClockEstimate, EncoderClockTracker
from legdrop_analysis.contact_clock import AFTER_SETTLE_S, MOVED, across_contact
from legdrop_analysis.contact_scan import Contact
from legdrop_analysis.lag_pool import LagPool, PooledLag
from legdrop_analysis.order_stats import median
from legdrop_analysis.settings import AnalysisSettings
from legdrop_analysis.stream_assembly import SampleSeries

#: the flight before a contact starts this long after the previous release
#: (the leg leaving the plate, a foot's ringing)
SETTLE_S = 0.01
#: the force lag is fitted on every contact until this many fits agree to
#: within FIT_ALL_UNTIL_S (the pooled standard error), then on one in FIT_EVERY
FIT_ALL = 10
FIT_ALL_UNTIL_S = 10e-6
FIT_EVERY = 10
#: a pooled lag less sure than this is applied with a warning (0.1 ms moves
#: a spring-only loop by 14 %)
LAG_WARN_S = 50e-6


@dataclass(frozen=True)
class ForceLag:
    """The lag applied to one contact's force stamps: value (s), standard
    uncertainty (s; NaN when not assessed: "none", "fixed", nothing fitted
    yet), where it came from, the contact's own fit (None unless fitting),
    the pool it came from, and why it is weak (or None)."""

    lag_s: float
    std_s: float
    source: str
    fit: LagFit | None = None
    pooled: PooledLag | None = None
    warning: str | None = None


@dataclass(frozen=True)
class FlightNoise:
    """The sensors' noise measured in the flight before a contact: force
    (N RMS, robust) and encoder at rest (m RMS about a line, from the
    quietest stretches; NaN when the leg never held still)."""

    force_n: float
    encoder_rest_m: float


class SensorTiming:
    """The recording's sensor timing so far (see the module doc)."""

    def __init__(self, settings: AnalysisSettings) -> None:
        self.clock = EncoderClockTracker(settings.encoder_internal_rate_hz)
        self.lags = LagPool()
        self._history = settings.force_lag_history
        self._pooled: PooledLag | None = None
        self._since_fit = 0
        self._clock_moved = False  # the last contact's clock disagreed across it

    @property
    def pooled_lag_s(self) -> float | None:
        """The force lag pooled over the contacts fitted so far (None before any)."""
        return None if self._pooled is None else self._pooled.lag_s

    def _wants_fit(self) -> bool:
        """Whether this contact's lag is fitted: every contact until the
        pool holds FIT_ALL accepted fits and its standard error is under
        FIT_ALL_UNTIL_S, then one contact in FIT_EVERY (a fit costs far
        more than the rest of a contact's analysis; the ones in between
        take the pooled lag, and a lag that changes is still followed)."""
        pooled = self._pooled
        if pooled is None or pooled.fits < FIT_ALL or pooled.standard_error_s > FIT_ALL_UNTIL_S:
            return True
        return self._since_fit + 1 >= FIT_EVERY

    def flight_window(self, contact: Contact, s: AnalysisSettings) -> tuple[float, float]:
        """The stamps of the flight before ``contact`` used as evidence."""
        t0 = max(contact.t_floor + SETTLE_S, contact.t_start - s.clock_flight_s)
        return t0, contact.t_start - s.td_search_s - 0.002

    def encoder_clock(
        self, encoder: SampleSeries, contact: Contact, s: AnalysisSettings
    ) -> ClockEstimate:
        """Take in the flight before ``contact``; the clock for the contact,
        pinned to the flight after it (legdrop_analysis.contact_clock)."""
        t0, t1 = self.flight_window(contact, s)
        if t1 > t0:
            doubts = encoder.doubts(t0, t1)
            if len(doubts):
                # A read stall (its wrap count in doubt, its reads bunched at
                # its end): the flight before it is the evidence, as a step
                # of a pole pair would spoil the parabola the clock is read from.
                t1 = float(doubts.min()) - 1e-9
            self.clock.observe(*_view(encoder, t0, t1))
        clock = self.clock.estimate(contact.t_start)
        self._clock_moved = False
        if contact.kind != "lift_off" or self.clock.forced_rate is not None:
            return clock  # (a rate given is used as it is)
        # The flight after lift-off, up to the look-ahead the analysis waits
        # for (live and offline alike), pins the clock inside the contact.
        a0, a1 = contact.t_release + AFTER_SETTLE_S, contact.t_release + s.lookahead_s
        doubts = encoder.doubts(a0, a1)
        if len(doubts):
            a1 = float(doubts.min()) - 1e-9
        clock = across_contact(clock, *_view(encoder, a0, a1), self.clock.settings)
        self._clock_moved = clock.source.endswith(MOVED)
        return clock

    def force_lag(
        self,
        te: np.ndarray,
        ye: np.ndarray,
        tf: np.ndarray,
        ff: np.ndarray,
        *,
        contact: Contact,
        mass: float,
        s: AnalysisSettings,
    ) -> ForceLag:
        """The lag for ``contact`` (positions ``te`` at their sample times)."""
        if s.force_alignment == "none":
            return ForceLag(0.0, math.nan, "none")
        if s.force_alignment == "fixed":
            return ForceLag(s.force_lag_s, math.nan, "fixed")
        self._history = s.force_lag_history
        fit = None
        # (a contact whose positions' times are known to be off does not
        # fit the lag: its fit would move every later contact's)
        if self._wants_fit() and not self._clock_moved:
            try:
                fit = estimate_force_lag(
                    te, ye, tf, ff, t_first=contact.t_start, t_last=contact.t_last, mass_kg=mass
                )
            except AlignmentError as exc:
                fit = LagFit(math.nan, math.nan, math.nan, math.nan, math.nan, 0, False, str(exc))
            self.lags.add(fit)
            self._since_fit = 0
            self._pooled = self.lags.estimate(last=self._history or None)
        else:
            self._since_fit += 1
        pooled = self._pooled
        if pooled is None:
            return ForceLag(
                s.force_lag_s, math.nan, "fit: none accepted yet", fit, None,
                f"the force lag is not measured yet (no contact fitted so far): force stamps"
                f" moved by force_lag_s = {s.force_lag_s:g} s",
            )  # fmt: skip
        source = f"fit: {pooled.fits} contact(s) pooled"
        if pooled.left_out:
            source += f", {pooled.left_out} left out"
        warning = None
        if pooled.std_s > LAG_WARN_S:
            warning = (
                f"the force lag is poorly determined: {pooled.lag_s * 1e6:.0f} +-"
                f" {pooled.std_s * 1e6:.0f} us from {pooled.fits} contact(s)"
                + (
                    f" (the fits scatter {pooled.spread_s * 1e6:.0f} us beyond their errors)"
                    if pooled.spread_s > 0
                    else ""
                )
            )
        return ForceLag(pooled.lag_s, pooled.std_s, source, fit, pooled, warning)

    @staticmethod
    def flight_noise(
        encoder: SampleSeries, force: SampleSeries, t0: float, t1: float
    ) -> FlightNoise:
        """The noise of both sensors between stamps ``t0`` and ``t1`` (a flight)."""
        _, f = _view(force, t0, t1)
        force_n = 1.4826 * median(np.abs(f - median(f))) if len(f) > 8 else math.nan
        return FlightNoise(force_n, _rest_noise(*_view(encoder, t0, t1)))


def _view(series: SampleSeries, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, values) of the good samples in [t0, t1]: views, not copies."""
    t = series.t
    i0, i1 = int(np.searchsorted(t, t0)), int(np.searchsorted(t, t1, side="right"))
    return t[i0:i1], series.v[i0:i1]


def _rest_noise(t: np.ndarray, y: np.ndarray, window_s: float = 0.025) -> float:
    """RMS about a line of the positions in the stretches where the leg held
    still (moving under 1 mm/s), the median over such windows; NaN if none."""
    if len(t) < 32:
        return math.nan
    k = np.floor((t - t[0]) / window_s).astype(np.int64)
    starts = np.flatnonzero(np.concatenate(([True], np.diff(k) > 0)))
    n = np.diff(np.concatenate((starts, [len(t)]))).astype(np.float64)
    x = t - t[0] - k * window_s
    yc = y - y[starts].repeat(n.astype(np.int64))

    def total(v: np.ndarray) -> np.ndarray:
        return np.add.reduceat(v, starts)

    sx, sy, sxx, sxy, syy = total(x), total(yc), total(x * x), total(x * yc), total(yc * yc)
    with np.errstate(all="ignore"):
        vxx = sxx - sx * sx / n
        vxy = sxy - sx * sy / n
        vyy = syy - sy * sy / n
        slope = vxy / vxx
        rss = vyy - slope * vxy
    still = (n >= 16) & (np.abs(slope) < 1e-3) & np.isfinite(slope)
    if not still.any():
        return math.nan
    return median(np.sqrt(np.maximum(rss[still], 0.0) / (n[still] - 2)))
