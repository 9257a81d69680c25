"""The encoder's internal clock followed over a recording.

Each flight before a contact is measured (:func:`~legdrop_analysis.
encoder_clock.measure_clock`); :class:`EncoderClockTracker` joins the
measurements: whether the chip holds (the flights' verdicts), and its rate
and phase by a Kalman filter on (one internal sample time, rate) with the
rate allowed a slow random walk (``rate_walk_ppm`` per square root of a
second: an oscillator drifting with temperature). A new flight is
phase-connected when the clock predicted to it is known to within a sixth
of a period (its internal samples can then be counted across the gap);
otherwise the count is lost and the flight starts the estimate afresh. A
campaign's many flights so pin the rate far better than one flight does.

:meth:`EncoderClockTracker.estimate` gives the clock at a contact with its
standard uncertainties and where it came from (``source``); when the
evidence is missing or too weak it says so (``warning``) and the positions
are put at the mean age of a nominal AS5311's sample (half a period before
the read), the uncertainty that of a uniform age.

Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from legdrop_analysis.encoder_clock import (
    NOT_READ,
    ClockSettings,
    SegmentClock,
    assign,
    measure_clock,
)

#: encoder_internal_rate_hz: find the clock in the data
AUTO = "auto"
#: How many standard uncertainties of the predicted phase must stay within
#: half a period for a flight to be phase-connected. A flight's phase and
#: rate are bounded (the lattices that assign its reads alike: a uniform
#: spread, within sqrt(3) standard uncertainties), and so is what they
#: predict; the slow random walk of the rate adds little over seconds.
CONNECT_SIGMAS = 1.8
#: A clock whose rate moves so fast that the count of its samples is lost
#: between flights slips within a contact of SLIP_CONTACT_S; beyond
#: SLIP_WARN_S (a twentieth of a period) the drop says so.
SLIP_CONTACT_S = 0.3
SLIP_WARN_S = 5e-6


@dataclass(frozen=True)
class ClockEstimate:
    """The encoder's clock used for one contact.

    - hold: True (positions are internal samples), False (reads are
      instantaneous);
    - rate_hz, rate_std_hz: internal rate and its standard uncertainty;
    - phase_s, phase_std_s: one internal sample time near the contact and
      its standard uncertainty (NaN when the phase is not known: the
      positions are then put at the mean age);
    - source: where it came from ("auto: 12 flights", "forced", "none", ...);
    - flights: flights that gave it; warning: why it is weak, or None;
    - drift_hz_per_s, drift_std_hz_per_s: the rate's change per second
      (``rate_hz`` holds at ``phase_s``; the samples' phase is then
      quadratic in time) and its standard uncertainty;
    - rate_walk_hz2_per_s: the variance per second of the rate's random walk
      the tracker allows (what it predicts beyond the drift).
    """

    hold: bool
    rate_hz: float
    rate_std_hz: float
    phase_s: float
    phase_std_s: float
    source: str
    flights: int = 0
    warning: str | None = None
    drift_hz_per_s: float = 0.0
    drift_std_hz_per_s: float = 0.0
    rate_walk_hz2_per_s: float = 0.0

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz if self.hold and self.rate_hz > 0 else 0.0

    @property
    def time_std_s(self) -> float:
        """Standard uncertainty of a position's sample time from the clock
        alone (0 without a hold)."""
        if not self.hold:
            return 0.0
        return (
            self.phase_std_s if math.isfinite(self.phase_std_s) else self.period_s / math.sqrt(12)
        )

    def sure(self, t: np.ndarray, sigmas: float) -> np.ndarray:
        """Which reads at ``t`` return the sample ``sample_times`` gives
        them whatever the clock within ``sigmas`` of its phase's standard
        uncertainty: a read closer than that to an internal sample instant
        may return the one before or after (its time then a whole period
        off). All True without a hold or a phase."""
        t = np.asarray(t, dtype=np.float64)
        if not self.hold or not math.isfinite(self.phase_s):
            return np.ones(len(t), dtype=bool)
        m = sigmas * self.time_std_s
        at = self.sample_times(t)
        return (self.sample_times(t - m) == at) & (self.sample_times(t + m) == at)

    def resolved_times(
        self, t: np.ndarray, y: np.ndarray, sigmas: float, neighbours: int = 3
    ) -> tuple[np.ndarray, np.ndarray]:
        """(sample times, known) of reads at ``t`` returning heights ``y``.

        Each read is put at whichever of two candidate samples, the one
        ``sample_times`` gives and its neighbour across the nearer sample
        instant, the quadratic through ``neighbours`` reads on either side
        that the clock is sure of (``sure``, ``sigmas``) predicts its height
        better at: moving at 1.6 m/s the two lie 0.17 mm apart, and a clock
        off by more than it states (a drift not known yet) or a read it is
        not sure of is put right by the motion; still, either is as good.
        ``known`` is False for a read not sure of with too few sure
        neighbours."""
        t = np.asarray(t, dtype=np.float64)
        at = self.sample_times(t)
        sure = self.sure(t, sigmas)
        known = sure.copy()
        ok = np.flatnonzero(sure)
        if not self.hold or not math.isfinite(self.phase_s) or len(ok) <= 2 * neighbours:
            return at, known
        period = self.period_s
        nearer_late = (t - at) >= 0.5 * period
        other = self.sample_times(np.where(nearer_late, t + 0.5 * period, t - 0.5 * period))
        # the sure reads about each read (itself left out): ``neighbours``
        # before it, as many after
        every = np.arange(len(t))
        p = np.searchsorted(ok, every)
        q = p + sure
        inside = (p >= neighbours) & (q + neighbours <= len(ok))
        each, p, q = every[inside], p[inside], q[inside]
        span = np.arange(neighbours)[None, :]
        rows = np.concatenate((ok[p[:, None] - neighbours + span], ok[q[:, None] + span]), axis=1)
        x = (at[rows] - at[each][:, None]) / period
        u = (other[each] - at[each]) / period
        with np.errstate(all="ignore"):  # (a row that tells no quadratic: not fine)
            c0, c1, c2 = _quadratics(x, y[rows])
            here = np.abs(y[each] - c0)
            there = np.abs(y[each] - (c0 + c1 * u + c2 * u * u))
        fine = np.isfinite(here) & np.isfinite(there)
        moved = each[fine & (there < here)]
        at[moved] = other[moved]
        known[each[fine]] = True
        return at, known

    def sample_times(self, t: np.ndarray) -> np.ndarray:
        """The times the positions read at ``t`` were sampled."""
        t = np.asarray(t, dtype=np.float64)
        if not self.hold:
            return t
        if not math.isfinite(self.phase_s):
            return t - 0.5 * self.period_s
        if not self.drift_hz_per_s:
            return assign(t, self.phase_s, self.period_s)
        return drifting_samples(t, self.phase_s, self.rate_hz, self.drift_hz_per_s)


def _quadratics(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares quadratics c0 + c1 x + c2 x^2 through each row of
    points (``x``, ``y``: (U, n)), by Cramer's rule on the normal
    equations (a row whose points cannot tell a quadratic, repeated times,
    gives inf or NaN, not an error)."""
    x2 = x * x
    s0, s1, s2 = x.shape[1], x.sum(axis=1), x2.sum(axis=1)
    s3, s4 = (x2 * x).sum(axis=1), (x2 * x2).sum(axis=1)
    b0, b1, b2 = y.sum(axis=1), (x * y).sum(axis=1), (x2 * y).sum(axis=1)
    m0, m1, m2 = s2 * s4 - s3 * s3, s1 * s4 - s2 * s3, s1 * s3 - s2 * s2
    det = s0 * m0 - s1 * m1 + s2 * m2
    n1, n2 = b1 * s4 - s3 * b2, s1 * b2 - b1 * s2
    c0 = (b0 * m0 - s1 * n1 + s2 * (b1 * s3 - s2 * b2)) / det
    c1 = (s0 * n1 - b0 * m1 + s2 * n2) / det
    c2 = (s0 * (s2 * b2 - b1 * s3) - s1 * n2 + b0 * m2) / det
    return c0, c1, c2


def cycles(t: np.ndarray | float, phase: float, rate: float, drift: float) -> np.ndarray | float:
    """Internal periods from the sample at ``phase`` to ``t``, the rate
    ``rate`` at ``phase`` changing by ``drift`` (Hz) per second."""
    d = np.asarray(t, dtype=np.float64) - phase
    return d * (rate + 0.5 * drift * d)


def sample_time(k: np.ndarray | float, phase: float, rate: float, drift: float) -> np.ndarray:
    """The time of internal sample ``k`` (counted from the one at ``phase``):
    the root of ``cycles = k`` near k / rate."""
    k = np.asarray(k, dtype=np.float64)
    return phase + 2.0 * k / (rate + np.sqrt(np.maximum(rate * rate + 2.0 * drift * k, 0.0)))


def drifting_samples(t: np.ndarray, phase: float, rate: float, drift: float) -> np.ndarray:
    """The latest internal sample not after each read at ``t`` of a clock
    whose rate changes linearly (``sample_time`` of the whole cycles)."""
    return sample_time(np.floor(cycles(t, phase, rate, drift)), phase, rate, drift)


class EncoderClockTracker:
    """The clock over a recording (see the module doc).

    ``setting``: "auto", a rate in Hz (forced; the phase still from the
    data) or 0 (no sample-and-hold).
    """

    def __init__(
        self,
        setting: float | str = AUTO,
        settings: ClockSettings | None = None,
        rate_walk_ppm: float = 1.0,
        locked_span_s: float = 0.03,
        skip_below_s: float = 1e-6,
    ) -> None:
        self.setting = setting
        self.settings = settings or ClockSettings()
        self.rate_walk_ppm = rate_walk_ppm
        self.locked_span_s = locked_span_s
        self.skip_below_s = skip_below_s
        self.skipped = 0  # flights not read: the clock was known to skip_below_s
        self.holds = 0  # flights that showed a hold
        self.plain = 0  # flights that showed none
        self.undecided = 0
        self.connected = 0  # flights in the current phase-connected chain
        self.losses = 0  # times the count of internal samples was lost
        self._x: np.ndarray | None = None  # (internal sample time, rate)
        self._cov = np.zeros((2, 2))
        self._phase_floor = math.inf  # best single phase measurement of the chain
        self.last: SegmentClock | None = None
        #: the rate's change per second seen when a count was last lost
        #: (relative), and signed in Hz per second with its standard
        #: uncertainty (0, 0 until two measured flights tell)
        self.drift_per_s = 0.0
        self.drift_hz_per_s = 0.0
        self.drift_std_hz_per_s = 0.0
        self._epoch = math.nan  # where the state's rate was measured
        self._epoch_std = 0.0
        self._lost: tuple[np.ndarray, np.ndarray, float] | None = None  # the state at a loss

    @property
    def forced_rate(self) -> float | None:
        return None if self.setting == AUTO else float(self.setting)

    def observe(self, t: np.ndarray, y: np.ndarray) -> SegmentClock | None:
        """Measure one flight's reads (stamps, heights) and take it in. With
        the clock tracked well enough to count its samples into the flight,
        only the flight's last ``locked_span_s`` is
        read, for the phase alone, at the tracked rate: cheap, and the
        filter still learns the rate from the phases. A flight whose phase
        is predicted to within ``skip_below_s``, or to within what the best
        flight so far could tell (a bounce soon after a measured flight), is
        not read at all. None when nothing was read."""
        forced = self.forced_rate
        if forced == 0.0 or len(t) < 2:
            return None
        prior = None
        settings = self.settings
        if self._x is not None and self.plain == 0:
            x, cov = self._predict(float(t[-1]))
            # (nor when one flight could not tell the phase better: the reads'
            # pattern against the clock's limits every flight alike)
            if math.sqrt(max(cov[0, 0], 0.0)) < max(self.skip_below_s, self._phase_floor):
                self.skipped += 1
                return None  # known well enough: the flight adds nothing worth its cost
            # Close enough to count the samples into this flight: its phase
            # alone is read (the search spans a whole period about the
            # prediction; the result must then connect, or it is read afresh).
            if 1.5 * CONNECT_SIGMAS * math.sqrt(max(cov[0, 0], 0.0)) < 0.5 / x[1]:
                prior = (float(x[0]), float(x[1]))
                settings = replace(settings, max_span_s=self.locked_span_s)
        rate = forced if forced is not None or prior is None else prior[1]
        segment = measure_clock(t, y, rate_hz=rate, prior=prior, settings=settings)
        if prior is not None and forced is None and not self._fits(segment):
            # The tracked clock does not read this flight: measure it afresh.
            self.losses += 1
            if self._x is not None:
                self._lost = (self._x, self._cov, self._epoch)
            self._x = None
            prior = None
            segment = measure_clock(t, y, settings=self.settings)
        if prior is None and forced is None and segment.hold:
            old = self._lost if self._lost is not None else self._state()
            if old is not None:
                segment = self._end_phase(t, y, segment, old)
        self.last = segment
        if segment.hold is None:
            self.undecided += 1
        elif not segment.hold:
            self.plain += 1
        else:
            self.holds += 1
            self._update(segment, phase_only=forced is not None or prior is not None)
        return segment

    def _state(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        return None if self._x is None else (self._x, self._cov, self._epoch)

    def _end_phase(
        self, t: np.ndarray, y: np.ndarray, seg: SegmentClock, old: tuple
    ) -> SegmentClock:
        """A flight measured afresh after a loss, its phase read again on its
        last ``locked_span_s`` at the rate there: a drift (the rate the
        measurement gives is the stretch's mean, the rate at its middle)
        bends the lattice by a quarter of it times the span squared, which
        the straight lattice fitted to the whole stretch shares out between
        its ends and middle."""
        x_old, _, epoch_old = old
        middle = 0.5 * (seg.t_start + seg.t_end)
        if not middle > epoch_old:
            return seg
        drift = (seg.rate_hz - float(x_old[1])) / (middle - epoch_old)
        t_last = seg.t_end - 0.5 * self.locked_span_s
        rate = seg.rate_hz + drift * (t_last - middle)
        settings = replace(self.settings, max_span_s=self.locked_span_s)
        again = measure_clock(t, y, rate_hz=rate, prior=(seg.phase_s, rate), settings=settings)
        if again.hold is not True:
            return seg
        return replace(seg, phase_s=again.phase_s, phase_std_s=again.phase_std_s)

    def _fits(self, seg: SegmentClock) -> bool:
        """Whether a flight read at the tracked clock is one the clock
        predicts (its phase within reach of the prediction)."""
        if seg.hold is not True or self._x is None:
            return seg.hold is None and seg.reason != NOT_READ
        x, cov = self._predict(seg.phase_s)
        reach = CONNECT_SIGMAS * (math.sqrt(cov[0, 0]) + seg.phase_std_s)
        return reach < 0.5 / x[1] and abs(seg.phase_s - x[0]) <= reach + 0.5e-6

    def _update(self, seg: SegmentClock, *, phase_only: bool) -> None:
        z = np.array([seg.phase_s, seg.rate_hz])
        if self._x is not None:
            x, cov = self._predict(seg.phase_s)
            period = 1.0 / x[1]
            innovation = z[0] - x[0]
            # The phase measurements are bounded (the lattices that assign a
            # flight's reads alike: within sqrt(3) standard uncertainties);
            # the count of samples across the gap is sure when the prediction
            # and the measurement cannot reach the neighbouring count.
            reach = CONNECT_SIGMAS * (math.sqrt(cov[0, 0]) + seg.phase_std_s)
            if reach < 0.5 * period and abs(innovation) <= reach + 0.5e-6:
                self._kalman(x, cov, z, seg, phase_only)
                self.connected += 1
                self._phase_floor = min(self._phase_floor, seg.phase_std_s)
                self._epoch = seg.phase_s
                return
            self.losses += 1
            self._lost = (self._x, self._cov, self._epoch)
        rate_var = 0.0 if self.forced_rate is not None else seg.rate_std_hz**2
        # (a stretch measured whole gives its mean rate: the rate at its middle)
        epoch = seg.phase_s if phase_only else 0.5 * (seg.t_start + seg.t_end)
        # (the fit weighs the reads by their speed: where in the stretch its
        # rate holds is known to its length, a uniform spread)
        self._epoch_std = 0.0 if phase_only else (seg.t_end - seg.t_start) / math.sqrt(12)
        if self._lost is not None and self.forced_rate is None:
            # How fast the rate moved since the last clock (Hz per second): a
            # contact slips by half of it times its duration squared.
            x_old, cov_old, epoch_old = self._lost
            elapsed = epoch - epoch_old
            if elapsed > 0:
                self.drift_hz_per_s = (seg.rate_hz - float(x_old[1])) / elapsed
                self.drift_std_hz_per_s = math.sqrt(rate_var + cov_old[1, 1]) / elapsed
                self.drift_per_s = abs(self.drift_hz_per_s) / float(x_old[1])
        self._lost = None
        self._x, self._cov = z, np.diag([seg.phase_std_s**2, rate_var])
        self._epoch = epoch
        self.connected = 1
        self._phase_floor = seg.phase_std_s

    def _kalman(
        self, x: np.ndarray, cov: np.ndarray, z: np.ndarray, seg: SegmentClock, phase_only: bool
    ) -> None:
        if phase_only:  # H = [1, 0]: the rate learns through its correlation
            gain = cov[:, 0] / (cov[0, 0] + seg.phase_std_s**2)
            self._x = x + gain * (z[0] - x[0])
            self._cov = cov - np.outer(gain, cov[0, :])
            return
        meas = np.diag([seg.phase_std_s**2, seg.rate_std_hz**2])
        gain = cov @ np.linalg.inv(cov + meas)
        self._x = x + gain @ (z - x)
        self._cov = (np.eye(2) - gain) @ cov

    def _predict(self, t: float, *, drift_modelled: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance moved to the internal sample nearest ``t``; a
        drift seen (and not ``drift_modelled`` by the caller) moves the phase
        by half of it times the time squared, which the constant rate does
        not follow: that is added to the phase's variance."""
        assert self._x is not None
        theta, rate = float(self._x[0]), float(self._x[1])
        m = round((t - theta) * rate)
        dt = m / rate
        f = np.array([[1.0, -dt / rate], [0.0, 1.0]])
        cov = f @ self._cov @ f.T
        if self.forced_rate is None:
            q = (self.rate_walk_ppm * 1e-6 * rate) ** 2
            a = abs(dt)
            cov = cov + q * np.array(
                [[a**3 / (3 * rate**2), -math.copysign(a * a / (2 * rate), dt)],
                 [-math.copysign(a * a / (2 * rate), dt), a]]
            )  # fmt: skip
            if not drift_modelled and self.drift_hz_per_s:
                cov[0, 0] += (0.5 * abs(self.drift_hz_per_s) * dt * dt / rate) ** 2
        return np.array([theta + dt, rate]), cov

    def estimate(self, t: float) -> ClockEstimate:
        """The clock for a contact starting at ``t`` (see ClockEstimate)."""
        nominal = self.settings.nominal_rate_hz
        forced = self.forced_rate
        if forced == 0.0:
            return ClockEstimate(False, math.nan, math.nan, math.nan, math.nan, "none")
        if forced is None and self.plain and not self.holds:
            return ClockEstimate(
                False, math.nan, math.nan, math.nan, math.nan,
                f"auto: no sample-and-hold ({self.plain} flight(s))", self.plain,
            )  # fmt: skip
        conflict = None
        if self.holds and self.plain:
            conflict = (
                f"{self.holds} flight(s) showed the encoder's sample-and-hold, {self.plain} did not"
            )
        if self._x is None:
            rate = forced if forced is not None else nominal
            what = "forced rate" if forced is not None else f"nominal {nominal:g} Hz"
            return ClockEstimate(
                True, rate, 0.0 if forced is not None else rate * self.settings.rate_range / 2,
                math.nan, math.nan, f"assumed: {what}, phase unknown", 0,
                "the encoder's internal clock is not measured yet (no flight fast enough"
                " before this contact): positions put half a period before their reads",
            )  # fmt: skip
        drifting = self.connected == 1 and self.drift_std_hz_per_s > 0
        x, cov = self._predict(t, drift_modelled=drifting)
        period = 1.0 / x[1]
        phase_std = max(math.sqrt(max(cov[0, 0], 0.0)), self._phase_floor)
        rate_std = math.sqrt(max(cov[1, 1], 0.0))
        label = "forced" if forced is not None else "auto"
        source = f"{label}: {self.connected} flight(s)"
        if CONNECT_SIGMAS * phase_std > 0.5 * period:
            return ClockEstimate(
                True, float(x[1]), rate_std, math.nan, math.nan, source + ", phase lost",
                self.connected,
                f"the encoder clock's phase is lost since the last flight measured"
                f" ({phase_std * 1e6:.0f} us): positions put half a period before their reads",
            )  # fmt: skip
        warning = conflict
        walk = 0.0 if forced is not None else (self.rate_walk_ppm * 1e-6 * x[1]) ** 2
        clock = ClockEstimate(
            True, float(x[1]), rate_std, float(x[0]), phase_std, source, self.connected, warning,
            rate_walk_hz2_per_s=walk,
        )  # fmt: skip
        if drifting:
            clock = self._drifted(clock, t)
            slip = 0.5 * self.drift_std_hz_per_s / clock.rate_hz * SLIP_CONTACT_S**2
            if slip > SLIP_WARN_S:
                clock = replace(clock, warning=(
                    f"the encoder's clock drifts {self.drift_per_s * 1e6:.0f} ppm a second,"
                    f" known to {self.drift_std_hz_per_s / clock.rate_hz * 1e6:.0f}: within a"
                    f" contact its samples slip by up to {slip * 1e6:.0f} us"
                ))  # fmt: skip
        return clock

    def _drifted(self, clock: ClockEstimate, t: float) -> ClockEstimate:
        """``clock`` (the state moved to ``t`` at a constant rate) with the
        drift seen between the last two measured flights: the state's rate
        moved from where it was measured, the phase quadratic to ``t``."""
        assert self._x is not None
        theta, drift, drift_std = float(self._x[0]), self.drift_hz_per_s, self.drift_std_hz_per_s
        rate = float(self._x[1]) + drift * (theta - self._epoch)
        k = round(float(cycles(t, theta, rate, drift)))
        phase = float(sample_time(k, theta, rate, drift))
        # the drift's uncertainty: on the rate from its epoch, on the phase from theta
        a, b = phase - self._epoch, theta - self._epoch
        phase_std = math.hypot(clock.phase_std_s, 0.5 * drift_std * abs(a * a - b * b) / rate)
        return replace(
            clock, rate_hz=rate + drift * (phase - theta), phase_s=phase, phase_std_s=phase_std,
            rate_std_hz=math.hypot(
                clock.rate_std_hz, drift_std * abs(a), drift * self._epoch_std
            ),
            drift_hz_per_s=drift, drift_std_hz_per_s=drift_std,
        )  # fmt: skip
