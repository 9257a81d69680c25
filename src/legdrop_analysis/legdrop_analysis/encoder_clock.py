"""The encoder's internal clock from one stretch of smooth motion.

An AS5311 samples the strip on an on-chip oscillator (about 10.4 kHz; it
differs from chip to chip and drifts with temperature) and a read returns
its latest internal sample: the position read at stamp t was sampled at the
latest ``phase + k / rate`` not after t, up to one internal period earlier.
Other encoders have no sample-and-hold: a position is the one at its stamp.

:func:`measure_clock` tells which from reads of a smooth motion (a flight,
a hand lifting the leg), in four steps:

1. a cubic spline (knots every ``knot_s``) through the positions at their
   read stamps: a held position leaves a residual of minus the velocity
   times its age, a sawtooth far above the noise at flight speeds; dividing
   by the velocity gives each read's internal sample time, up to a constant;
2. those times lie on a lattice ``phase + k / rate``: a periodogram over the
   allowed rates (``rate_range`` around the nominal one) finds the rate, a
   least-squares fit of the times against their lattice numbers refines it;
3. the phase inside one period: each read returns the *latest* internal
   sample, so of the phases between two neighbouring read residues exactly
   one puts every position on a smooth curve (the spline refitted at the
   assigned times); the width of that interval is the phase's uncertainty;
4. the verdict: the positions at their internal sample times leave the
   noise; if that is far below the residual at the read stamps the chip
   holds, if the lattice finds nothing where a hold would show at this
   speed it does not, otherwise the stretch cannot tell.

Plain numpy and scipy, no ROS.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from legdrop_analysis.order_stats import median
from legdrop_daq.as5311 import INTERNAL_RATE_HZ

#: The residual at the read stamps over the residual at the lattice's times
#: that says "hold": a hold's sawtooth at flight speed is ten to a hundred
#: times the noise; a fourfold drop is far beyond what chance gives.
HOLD_RATIO = 4.0
#: Why a stretch read at a tracked clock (``prior``) is refused: that clock's
#: lattice does not put its positions on a smooth curve (it has moved).
NOT_READ = "the clock given does not put the positions on a smooth curve"


@dataclass(frozen=True)
class ClockSettings:
    """How a stretch is read for the clock (times in seconds)."""

    nominal_rate_hz: float = INTERNAL_RATE_HZ
    #: the rate is searched within this fraction of the nominal rate
    rate_range: float = 0.2
    #: knot spacing of the smooth curve: wide against the hold's sawtooth
    #: (whose pattern repeats within a few ms), narrow against a hand's motion
    knot_s: float = 0.01
    #: slower reads tell little: at 0.6 um noise the age of a read is then
    #: known to worse than 8 us, a twelfth of a period
    min_speed_mps: float = 0.08
    min_span_s: float = 0.02
    #: the evidence used of one stretch: its last (fastest) part, for cost
    max_span_s: float = 0.12
    #: sub-windows of the periodogram's first, incoherent pass
    window_s: float = 0.006


@dataclass(frozen=True)
class SegmentClock:
    """What one stretch says about the encoder's clock.

    - hold: True (sample-and-hold seen), False (reads are instantaneous),
      None (the stretch cannot tell: ``reason`` says why);
    - rate_hz, rate_std_hz: the internal rate and its standard uncertainty
      (NaN without a hold);
    - phase_s, phase_std_s: one internal sample time (the last one before
      ``t_end``) and its standard uncertainty;
    - t_start, t_end: the reads used; reads: how many;
    - noise_m: RMS residual of the positions at their sample times (the
      encoder's noise in motion), NaN when nothing was fitted.
    """

    hold: bool | None
    rate_hz: float
    rate_std_hz: float
    phase_s: float
    phase_std_s: float
    t_start: float
    t_end: float
    reads: int
    noise_m: float
    reason: str = ""


def _undecided(reason: str, t: np.ndarray | None = None, noise: float = math.nan) -> SegmentClock:
    t0, t1 = (float(t[0]), float(t[-1])) if t is not None and len(t) else (math.nan, math.nan)
    n = 0 if t is None else len(t)
    nan = math.nan
    return SegmentClock(None, nan, nan, nan, nan, t0, t1, n, noise, reason)


def fast_stretch(t: np.ndarray, y: np.ndarray, s: ClockSettings) -> slice | None:
    """The last run of reads moving at least ``min_speed_mps`` for at least
    ``min_span_s``, cut to its last ``max_span_s``; None when there is none."""
    n = len(t)
    if n < 16:
        return None
    step = max(1, round(0.002 / max(float(median(np.diff(t[: min(n, 200)]))), 1e-6)))
    idx = np.arange(0, n, step)
    if len(idx) < 3:
        return None
    speed = np.abs(np.gradient(y[idx], t[idx]))
    fast = speed >= s.min_speed_mps
    # runs of fast points: [start, stop) in idx
    edges = np.diff(np.concatenate(([0], fast.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    for a, b in zip(starts[::-1], stops[::-1], strict=True):
        i0, i1 = int(idx[a]), int(idx[b - 1]) + 1
        if t[i1 - 1] - t[i0] >= s.min_span_s:
            i0 = max(i0, int(np.searchsorted(t, t[i1 - 1] - s.max_span_s)))
            return slice(i0, i1)
    return None


class _Spline:
    """Least squares with a uniform cubic B-spline on [x0, x1] (knots every
    ``knot_s`` or a little less, extending past both ends)."""

    def __init__(self, x0: float, x1: float, knot_s: float) -> None:
        self.pieces = max(1, math.ceil((x1 - x0) / knot_s - 1e-9))
        self.x0, self.h = x0, (x1 - x0) / self.pieces
        self.size = self.pieces + 3
        self._last: tuple | None = None  # (y, x, fit): see fit

    def _local(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = (np.asarray(x, dtype=np.float64) - self.x0) / self.h
        j = np.minimum(np.maximum(np.floor(u), 0.0), self.pieces - 1).astype(np.intp)
        return j, u - j

    @staticmethod
    def _weights(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        u2, u3, v = u * u, u * u * u, 1 - u
        return (v * v * v / 6.0, (3 * u3 - 6 * u2 + 4) / 6.0,
                (-3 * u3 + 3 * u2 + 3 * u + 1) / 6.0, u3 / 6.0)  # fmt: skip

    def basis(self, x: np.ndarray) -> np.ndarray:
        """The design matrix (len(x) x size), filled by flat index."""
        j, u = self._local(x)
        b = np.zeros(len(u) * self.size)
        at = np.arange(0, len(u) * self.size, self.size) + j
        for i, w in enumerate(self._weights(u)):
            b[at + i] = w
        return b.reshape(len(u), self.size)

    def fit(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(coefficients, residuals, rss) of y against the spline at x (normal equations:
        a B-spline's are well conditioned when every piece holds samples); the
        last fit is kept (the phase search and the consistency check ask in turn)."""
        last = self._last
        if last is not None and last[0] is y and np.array_equal(last[1], x):
            return last[2]
        b = self.basis(x)
        try:
            coef = np.linalg.solve(b.T @ b, b.T @ y)
        except np.linalg.LinAlgError:
            coef, *_ = np.linalg.lstsq(b, y, rcond=None)
        r = y - b @ coef
        self._last = (y, x, (coef, r, float(r @ r)))
        return self._last[2]

    def value(self, coef: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The curve at x (its four coefficients per point, no design matrix)."""
        j, u = self._local(x)
        w0, w1, w2, w3 = self._weights(u)
        return w0 * coef[j] + w1 * coef[j + 1] + w2 * coef[j + 2] + w3 * coef[j + 3]

    def slope(self, coef: np.ndarray, x: np.ndarray) -> np.ndarray:
        j, u = self._local(x)
        d = np.stack((-((1 - u) ** 2), 3 * u * u - 4 * u, -3 * u * u + 2 * u + 1, u * u), axis=1)
        c = coef[j[:, None] + np.arange(4)[None, :]]
        return (d * c).sum(axis=1) / (2.0 * self.h)


def assign(x: np.ndarray, phase: float, period: float) -> np.ndarray:
    """Internal sample times of reads at ``x``: the latest ``phase + k period``
    not after each read."""
    return phase + np.floor((x - phase) / period) * period


#: the last stretch read: contact_clock reads the flight after a contact at up to three clocks
_last_read: list[tuple[np.ndarray, np.ndarray, ClockSettings, tuple]] = []


def _read_stretch(t: np.ndarray, y: np.ndarray, s: ClockSettings) -> tuple | SegmentClock:
    """Step 1's curve through the fast reads at their stamps (stamps, x, heights, spline,
    residuals, rss, slope, noise; x and heights from the first; the clocks read from
    it so far), or why the stretch cannot tell; the last stretch's is kept."""
    for t_last, y_last, s_last, read in _last_read:
        if s_last == s and np.array_equal(t_last, t) and np.array_equal(y_last, y):
            return read
    part = fast_stretch(t, y, s)
    if part is None:
        return _undecided(
            f"no {s.min_span_s * 1e3:g} ms of motion faster than {s.min_speed_mps:g} m/s", t
        )
    stamps = t[part]
    x, yy = stamps - stamps[0], y[part] - y[part][0]
    # (from a period before the first read: its sample may be that old)
    spline = _Spline(-1.5 / s.nominal_rate_hz, float(x[-1]), s.knot_s)
    n, p = len(x), spline.size
    if n < 4 * p:
        return _undecided("too few reads in the stretch", stamps)
    coef, r_read, rss_read = spline.fit(x, yy)
    v = spline.slope(coef, x)
    read = (stamps, x, yy, spline, r_read, rss_read, v, math.sqrt(rss_read / (n - p)), {})
    _last_read[:] = [(t.copy(), y.copy(), s, read)]
    return read


def measure_clock(
    t: np.ndarray,
    y: np.ndarray,
    *,
    rate_hz: float | None = None,
    prior: tuple[float, float] | None = None,
    settings: ClockSettings | None = None,
) -> SegmentClock:
    """The encoder's clock from good reads ``t`` (stamps, s, increasing) and
    ``y`` (heights, m) of one stretch of smooth motion; ``rate_hz`` forces the
    rate (None: found). ``prior``: (an internal sample time, rate) known well
    enough to count samples across the stretch (a tracked clock): steps 1
    and 2 are then skipped, and a lattice that does not drop the residual
    as a hold would (the clock has moved) is refused (``NOT_READ``). See
    the module doc."""
    s = settings or ClockSettings()
    read = _read_stretch(np.asarray(t, dtype=np.float64), np.asarray(y, dtype=np.float64), s)
    if isinstance(read, SegmentClock):
        return read
    t, x, yy, spline, r_read, rss_read, v, noise_read, done = read
    n, t_a, t_b = len(x), float(t[0]), float(t[-1])

    def no_hold(rate: float) -> SegmentClock:
        # Would a hold show at this speed? Its sawtooth against the noise.
        if _expected_coherence(noise_read, v, rate) > 0.5:
            nan = math.nan
            return SegmentClock(False, nan, nan, nan, nan, t_a, t_b, n, noise_read)
        return _undecided("the motion is too slow to tell", t, noise_read)

    if prior is not None and (rate_hz, prior) not in done:
        period = 1.0 / (float(rate_hz) if rate_hz is not None else prior[1])
        phase = prior[0] - t_a - math.floor((prior[0] - t_a) / period) * period
        done[rate_hz, prior] = _finish(
            x, yy, spline=spline, phase=phase, period=period, rss_read=rss_read,
            no_hold=no_hold, t_a=t_a, t_b=t_b, fixed=rate_hz, verify=True,
        )  # fmt: skip
    if prior is not None:
        return done[rate_hz, prior]
    # 1. each read's internal sample time, up to the curve's local shift
    tau = x + r_read / v
    if rate_hz is None:
        lo = s.nominal_rate_hz * (1 - s.rate_range)
        hi = s.nominal_rate_hz * (1 + s.rate_range)
        found = _find_rate(tau, x, lo, hi, s)
        if found is None:
            return no_hold(s.nominal_rate_hz)
        period = 1.0 / found
    else:
        period = 1.0 / float(rate_hz)
    # 2. number each read's sample; a line through the times gives the lattice
    turns = tau / period
    centre = float(np.angle(np.mean(np.exp(2j * np.pi * turns))) / (2 * np.pi))
    k = np.round(turns - centre)
    if rate_hz is None:
        period, offset = _weighted_line(k, tau, v * v)
    else:
        offset = float(median(tau - k * period))
    # 3. the phase: the candidate that puts the positions on a smooth curve,
    # then the lattices that assign every read as it does
    ages = x - (offset + k * period)
    phase = offset - 0.5 * (period - float(ages.max()) - float(ages.min()))
    return _finish(
        x, yy, spline=spline, phase=phase, period=period, rss_read=rss_read,
        no_hold=no_hold, t_a=t_a, t_b=t_b, fixed=rate_hz,
    )  # fmt: skip


def _finish(
    x: np.ndarray,
    yy: np.ndarray,
    *,
    spline: _Spline,
    phase: float,
    period: float,
    rss_read: float,
    no_hold: Callable[[float], SegmentClock],
    t_a: float,
    t_b: float,
    fixed: float | None,
    verify: bool = False,
) -> SegmentClock:
    """Steps 3 and 4 of the module doc, from a lattice near the right one;
    ``verify``: a lattice given (not searched) must pass the hold verdict."""
    s_fixed = fixed is not None
    n = len(x)
    region = None
    for _ in range(3):
        phase, _ = _best_phase(x, yy, spline, phase, period)
        keep = _consistent(x, yy, spline, phase, period)
        region = _feasible(x[keep], phase, period, fixed=s_fixed)
        if region is None:
            break
        before = assign(x, phase, period)
        phase, period = region.phase, region.period
        if np.all(np.abs(assign(x, phase, period) - before) < 0.5 * period):
            break  # the region's lattice assigns every read as the search did
    tau_fit = assign(x, phase, period)
    _, r_fit, rss = spline.fit(tau_fit, yy)
    noise = 1.4826 * float(median(np.abs(r_fit)))
    # 4. the verdict
    if not s_fixed and rss_read < HOLD_RATIO * rss:
        return no_hold(1.0 / period)
    if verify and rss_read < HOLD_RATIO * rss:
        # (the stretch is fast enough for a hold to show far above the noise:
        # fast_stretch; the lattice is wrong, not the motion slow)
        return _undecided(NOT_READ, x + t_a, noise)
    if region is None:
        return _undecided("no lattice assigns the reads consistently", x + t_a, noise)
    last = float(tau_fit[-1])
    return SegmentClock(
        hold=True,
        rate_hz=1.0 / period,
        rate_std_hz=region.period_std / period**2,
        phase_s=t_a + last,
        phase_std_s=region.phase_std,
        t_start=t_a,
        t_end=t_b,
        reads=n,
        noise_m=noise,
    )


def _expected_coherence(noise_m: float, v: np.ndarray, rate_hz: float) -> float:
    """Mean resultant length a hold at ``rate_hz`` would give the estimated
    sample times, given their scatter noise / |v| (Gaussian phase noise)."""
    sigma = noise_m / np.maximum(np.abs(v), 1e-9)
    return float(np.mean(np.exp(-0.5 * (2 * np.pi * rate_hz * sigma) ** 2)))


def _find_rate(
    tau: np.ndarray, x: np.ndarray, lo: float, hi: float, s: ClockSettings
) -> float | None:
    """The lattice rate of the estimated sample times ``tau`` in [lo, hi], or
    None when they show none: an incoherent periodogram over sub-windows,
    then a coherent one over the stretch around its peak."""
    window = np.floor(x / s.window_s).astype(np.int64)
    starts = np.flatnonzero(np.concatenate(([True], np.diff(window) > 0)))
    counts = np.diff(np.concatenate((starts, [len(x)])))
    keep = counts >= 8
    step = 0.25 / s.window_s
    freqs = np.arange(lo, hi + step, step)
    sums = np.add.reduceat(_phasors(tau, freqs), starts, axis=1)[:, keep]
    weight = counts[keep].astype(np.float64)
    power = (np.abs(sums) ** 2 / weight[None, :]).mean(axis=1)
    # under no lattice each window's |sum|^2 / count is about 1; a lattice
    # makes it the count times the coherence squared
    mean_count = float(weight.mean())
    best = int(np.argmax(power))
    coherence2 = (power[best] - 1.0) / max(mean_count - 1.0, 1.0)
    if coherence2 < 0.25 or power[best] < 10.0:
        return None
    f0 = float(freqs[best])
    span = float(x[-1] - x[0])
    fine_step = 0.25 / max(span, s.window_s)
    fine = f0 + np.arange(-2 * step, 2 * step + fine_step, fine_step)
    coherent = np.abs(_phasors(tau, fine).mean(axis=1))
    j = int(np.argmax(coherent))
    f1 = float(fine[j])
    if 0 < j < len(fine) - 1:
        c0, c1, c2 = coherent[j - 1], coherent[j], coherent[j + 1]
        curvature = c0 - 2 * c1 + c2
        if curvature < 0:
            f1 += 0.5 * (c0 - c2) / curvature * fine_step
    return f1


def _phasors(tau: np.ndarray, freqs: np.ndarray) -> np.ndarray:
    """exp(2 pi i f tau) for an evenly spaced ``freqs`` (rows) and ``tau``
    (columns), by powers of the step's phasor (two exponentials, not F x n)."""
    first = np.exp(2j * np.pi * freqs[0] * tau)
    if len(freqs) == 1:
        return first[None, :]
    step = np.exp(2j * np.pi * (freqs[1] - freqs[0]) * tau)
    out = np.empty((len(freqs), len(tau)), dtype=np.complex128)
    out[0] = first
    for j in range(1, len(freqs)):
        np.multiply(out[j - 1], step, out=out[j])
    return out


def _weighted_line(k: np.ndarray, tau: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """Slope and intercept of tau against k, weighted; samples beyond five
    robust standard deviations are left out (once more after the first fit)."""
    keep = np.ones(len(k), dtype=bool)
    slope = intercept = math.nan
    for _ in range(2):
        a = np.column_stack((k[keep], np.ones(int(keep.sum()))))
        sw = np.sqrt(w[keep])
        (slope, intercept), *_ = np.linalg.lstsq(a * sw[:, None], tau[keep] * sw, rcond=None)
        r = tau - (slope * k + intercept)
        scale = 1.4826 * float(median(np.abs(r[keep] - median(r[keep]))))
        bad = np.abs(r) > 5 * max(scale, 1e-9)
        if not (bad & keep).any():
            break
        keep &= ~bad
    return float(slope), float(intercept)


def _best_phase(
    x: np.ndarray, y: np.ndarray, spline: _Spline, start: float, period: float
) -> tuple[float, float]:
    """The phase whose assignment leaves the least residual against a smooth
    curve, searched over a whole period around ``start``: (phase, rss).

    The curve is fitted at the times ``start`` assigns. Moving the phase by
    d moves every lattice point by d (which a refitted curve takes up as a
    shift) and sends the reads whose age lies between the old and the new
    point to the neighbouring sample, one period off (which no smooth
    curve follows). So each read's residual is known for both cases, and
    the residual of every phase is a cumulative sum over the reads in the
    order of their ages; the best is refitted and searched again."""
    rss = math.inf
    for _ in range(3):
        base = assign(x, start, period)
        coef, r_here, rss = spline.fit(base, y)
        r_before = y - spline.value(coef, base - period)
        r_after = y - spline.value(coef, base + period)
        here2 = r_here * r_here
        ages = x - base  # in [0, period)
        order = np.argsort(ages)
        a = ages[order]
        # d > 0: reads younger than d go one sample back
        up = np.cumsum((r_before * r_before - here2)[order])
        # d < 0: reads older than period - |d| go one sample on
        down = np.cumsum((r_after * r_after - here2)[order][::-1])
        gaps_up = 0.5 * (a[:-1] + a[1:])  # d between the m-th and (m+1)-th youngest
        gaps_down = -(period - 0.5 * (a[::-1][:-1] + a[::-1][1:]))
        half = 0.5 * period
        cand = np.concatenate(([0.0], gaps_up, gaps_down))
        score = np.concatenate(([0.0], up[:-1], down[:-1]))
        score[np.abs(cand) > half] = np.inf
        best = int(np.argmin(score))
        if score[best] >= -1e-12 * max(rss, 1e-30):
            break
        # the middle of the new gap (a shift of the whole lattice)
        start = start + float(cand[best])
    return start, rss


def _consistent(
    x: np.ndarray, y: np.ndarray, spline: _Spline, phase: float, period: float
) -> np.ndarray:
    """The reads whose position fits the smooth curve at its assigned time
    (a read whose latch fell on the other side of an internal sample than
    its stamp says sits one period off: far beyond the noise)."""
    _, r, _rss = spline.fit(assign(x, phase, period), y)
    sigma = 1.4826 * float(median(np.abs(r)))
    return np.abs(r) <= 6.0 * max(sigma, 1e-9)


#: how far (relative) the period is searched around a lattice's, first;
#: a region reaching that far is searched ten times as far, up to the last
#: (the periods it allows are then stated whole, not clipped at the search)
RATE_SEARCH = 1e-4
RATE_SEARCH_MAX = 1e-2


@dataclass(frozen=True)
class _Region:
    """The lattices that assign a stretch's reads alike: the centre's phase
    (an internal sample time) and period, their standard uncertainties
    (of a uniform spread), the phase interval's width."""

    phase: float
    period: float
    phase_std: float
    period_std: float
    phase_width: float
    clipped: bool = False  # the periods allowed reach the search's edge


def _feasible(x: np.ndarray, phase: float, period: float, *, fixed: bool) -> _Region | None:
    """The region of :func:`_feasible_within`, searched as far as it reaches
    (a short stretch allows periods further off than ``RATE_SEARCH``; its
    rate's uncertainty would be stated too small if clipped there)."""
    search = RATE_SEARCH
    while True:
        region = _feasible_within(x, phase, period, fixed=fixed, search=search)
        if region is None or fixed or not region.clipped or search >= RATE_SEARCH_MAX:
            return region
        search = min(10 * search, RATE_SEARCH_MAX)


def _feasible_within(
    x: np.ndarray, phase: float, period: float, *, fixed: bool, search: float
) -> _Region | None:
    """The lattices ``phase' + k period'`` under which each read at ``x``
    still returns the sample ``assign`` gives it with (phase, period):
    phase' + k_i period' <= x_i < phase' + (k_i + 1) period', with k counted
    from the last read's sample. For a period p the phases allowed are an
    interval [L(p), U(p)]; its width is concave in p, so the periods allowed
    are an interval too, searched within ``search`` (relative) of
    ``period``. The stamps' float resolution is allowed as slack; None when
    no lattice fits (the assignment is inconsistent)."""
    anchor = float(assign(x[-1:], phase, period)[0])
    k = np.floor((x - anchor) / period + 1e-9)
    slack = 2.5e-7  # the resolution of a float stamp near 2e9 s
    span = search * period * float(np.abs(k).max())  # how far an age can move
    ages = x - (anchor + k * period)
    near = (ages <= ages.min() + 2 * span + 1e-6) | (ages >= ages.max() - 2 * span - 1e-6)
    x, k = x[near], k[near]  # only the youngest and oldest reads can bind

    def bounds(p: float) -> tuple[float, float]:
        return float((x - (k + 1) * p).max()) - slack, float((x - k * p).min()) + slack

    def width(p: float) -> float:
        lo, hi = bounds(p)
        return hi - lo

    if fixed:
        lo, hi = bounds(period)
        if hi < lo:
            return None
        return _Region(0.5 * (lo + hi), period, (hi - lo) / math.sqrt(12), 0.0, hi - lo)
    # the widest point, by golden-section search on the concave width
    p_min, p_max = period * (1 - search), period * (1 + search)
    a, b = p_min, p_max
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    wc, wd = width(c), width(d)
    for _ in range(32):
        if wc > wd:
            b, d, wd = d, c, wc
            c = b - g * (b - a)
            wc = width(c)
        else:
            a, c, wc = c, d, wd
            d = a + g * (b - a)
            wd = width(d)
    p_best = 0.5 * (a + b)
    if width(p_best) < 0:
        return None

    def edge(outside: float) -> float:
        inside = p_best
        for _ in range(32):
            mid = 0.5 * (inside + outside)
            if width(mid) >= 0:
                inside = mid
            else:
                outside = mid
        return inside

    p_lo, p_hi = edge(p_min), edge(p_max)
    # The region is slanted: over the periods allowed the phases allowed
    # reach from the least lower bound to the greatest upper bound (L is
    # convex in p, U concave). The lattice returned is the region's widest
    # point, which lies inside it.
    phase_lo = _golden(lambda q: bounds(q)[0], p_lo, p_hi, lowest=True)
    phase_hi = _golden(lambda q: bounds(q)[1], p_lo, p_hi, lowest=False)
    lo, hi = bounds(p_best)
    return _Region(
        phase=0.5 * (lo + hi),
        period=p_best,
        phase_std=(phase_hi - phase_lo) / math.sqrt(12),
        period_std=(p_hi - p_lo) / math.sqrt(12),
        phase_width=phase_hi - phase_lo,
        clipped=width(p_min) >= 0 or width(p_max) >= 0,
    )


def _golden(f: Callable[[float], float], a: float, b: float, *, lowest: bool) -> float:
    """The least (``lowest``) or greatest value of a convex (or concave)
    function on [a, b], by golden-section search."""
    sign = 1.0 if lowest else -1.0
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = sign * f(c), sign * f(d)
    for _ in range(24):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = sign * f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = sign * f(d)
    return sign * min(fc, fd, sign * f(a), sign * f(b))
