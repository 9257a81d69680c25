"""Where touch-down and lift-off fall, between the samples.

Touch-down from the 8 kHz position. A damper that acts on impact puts a force
*step* on the plate at touch-down, and the step falls somewhere between two
1 kHz force samples; the energy at stake in that one interval is about
F_step * v_TD * dt (20 N * 1.66 m/s * 1 ms = 33 mJ), so the interval cannot
be guessed. The hip height is sampled eight times as often and, at
touch-down, leaves its flight parabola: its acceleration jumps by
a = F_step / m and then changes smoothly. :func:`locate_onset` fits, around
the contact the force detected,

    y(t) = p0 + p1 t + p2 t^2 + H(t - T) [ (a/2) (t - T)^2 + (j/6) (t - T)^3 ]

for a grid of candidate times T (linear least squares for p0, p1, p2, a, j
at each T, with a >= 0 for touch-down), keeps the T of least residual and
refines it (a finer grid, then a parabola through the three best points).
The bigger the step, the sharper the kink that locates it, so the method is
most precise exactly where the energy depends on it. For a spring-only leg
there is no step (a ~ 0): T is found less precisely, but the force at T is
zero and the energy error is second order.

An unsprung foot changes this: its pad's force rises from zero at
touch-down and the hip feels the foot's impact only later and gently,
through the knee, so the position's onset comes late. When the force's first
samples trace back to a start inside the last flight interval
(:func:`force_rise_start`) and stand well above what the hip's acceleration
step says (F / m for a massless foot), touch-down is that start and the
force there is zero. A foot's impact pulse shorter than a few force samples
is not resolved either way (docs/analysis-accuracy.md, "Known limits").

Lift-off from the force: with the damper slack, only the spring acts on
extension and the force returns to zero continuously; with joint friction
the foot leaves before the compression is back to zero, so lift-off cannot
be taken from the position alone. :func:`force_zero_crossing` extrapolates
the last contact samples to zero. The same onset fit, run backwards in time
from the flight after lift-off, gives the position's view of lift-off, which
the analysis reports as a check (it is less sharp: the acceleration is
continuous there).

Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Time unit of the fits (keeps the normal equations well conditioned).
_SCALE_S = 1e-3


@dataclass(frozen=True)
class Onset:
    """Where a motion leaves a free (flight) quadratic.

    - t: the onset time (s, clock of the stamps);
    - y: height of the flight quadratic at t (m);
    - v: velocity of the flight quadratic at t (m/s, d height / dt);
    - accel_flight: acceleration of the flight quadratic (m/s^2);
    - accel_step: jump of the acceleration at the onset (m/s^2, >= 0 at TD);
    - rms_m: RMS residual of the fit;
    - n_samples: samples in the fit window; n_contact: of them after the onset;
    - t_std_s: standard uncertainty of t from the fit (half the width of the
      onsets whose residual exceeds the best by at most one noise variance;
      NaN from a coarse search).
    """

    t: float
    y: float
    v: float
    accel_flight: float
    accel_step: float
    rms_m: float
    n_samples: int
    n_contact: int
    t_std_s: float = math.nan


class OnsetError(ValueError):
    """Too few samples around a contact edge to locate it."""


def _fit_grid(
    tau: np.ndarray, y: np.ndarray, grid: np.ndarray, step_positive: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares fits for each candidate onset in ``grid`` (same units as
    ``tau``); returns (rss per candidate, (a, j) per candidate (G, 2)).

    The flight quadratic is the same for every candidate: it is projected out
    once (QR), and each candidate only needs its two onset columns made
    orthogonal to it and a 2 x 2 solve.
    """
    base = np.column_stack((np.ones_like(tau), tau, tau * tau))
    q, _ = np.linalg.qr(base)
    r0 = y - q @ (q.T @ y)
    rss0 = float(r0 @ r0)
    # (the onset columns are 0 up to the earliest candidate: only the
    # samples after it enter their products)
    after = tau > grid.min() if len(grid) else np.zeros(len(tau), dtype=bool)
    u = np.maximum(tau[None, after] - grid[:, None], 0.0)  # (G, samples after)
    c2 = u * u
    c2 *= 0.5
    c3 = c2 * u
    c3 /= 3.0
    q, r0 = q[after], r0[after]
    # the products of the columns made orthogonal to the flight, without
    # making them: x' y' = x y - (q^T x) (q^T y); r0 is orthogonal already
    p2, p3 = c2 @ q, c3 @ q
    s22 = np.einsum("gn,gn->g", c2, c2) - np.einsum("gi,gi->g", p2, p2)
    s23 = np.einsum("gn,gn->g", c2, c3) - np.einsum("gi,gi->g", p2, p3)
    s33 = np.einsum("gn,gn->g", c3, c3) - np.einsum("gi,gi->g", p3, p3)
    b2 = c2 @ r0
    b3 = c3 @ r0
    with np.errstate(all="ignore"):
        det = s22 * s33 - s23 * s23
        a = (s33 * b2 - s23 * b3) / det
        j = (s22 * b3 - s23 * b2) / det
        rss = rss0 - (a * b2 + j * b3)
        if step_positive:
            # The onset must not lower the acceleration: those fit with a = 0.
            negative = ~(a >= 0.0)
            a = np.where(negative, 0.0, a)
            j = np.where(negative, b3 / s33, j)
            rss = np.where(negative, rss0 - b3 * b3 / s33, rss)
    rss[~np.isfinite(rss)] = np.inf
    return rss, np.column_stack((a, j))


def _final_fit(
    tau: np.ndarray, y: np.ndarray, onset: float, a_zero: bool
) -> tuple[np.ndarray, float]:
    """Parameters (p0, p1, p2, a, j) and RSS of the fit at one onset time."""
    u = np.clip(tau - onset, 0.0, None)
    cols = [np.ones_like(tau), tau, tau * tau, 0.5 * u * u, u * u * u / 6.0]
    if a_zero:
        cols[3] = np.zeros_like(tau)
    a = np.column_stack(cols)
    p, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ p
    return p, float(r @ r)


def _best(rss: np.ndarray) -> int:
    k = int(np.argmin(rss))
    if not np.isfinite(rss[k]):
        raise OnsetError("no onset candidate could be fitted")
    return k


def locate_onset(
    t: np.ndarray,
    y: np.ndarray,
    t_min: float,
    t_max: float,
    *,
    flight_s: float = 0.010,
    contact_s: float = 0.004,
    reverse: bool = False,
    step_positive: bool = True,
    min_contact_samples: int = 4,
    min_flight_samples: int = 8,
    coarse: bool = False,
) -> Onset:
    """The onset time T in [t_min, t_max] where ``y(t)`` leaves a flight quadratic.

    ``t``, ``y``: stamps and heights of the good encoder samples around the
    edge (at least ``flight_s`` before ``t_min`` and ``contact_s`` after
    ``t_max``). With ``reverse`` the flight is *after* the onset (lift-off):
    the fit runs on reversed time. ``coarse`` stops at the first pass (50 us
    steps: enough for a check). Raises :class:`OnsetError` when there are
    too few samples on either side.

    Past 80 lines because the two passes (coarse over the whole interval, fine around
    its best) share the windows and the fit."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t_max < t_min:
        raise OnsetError(f"empty search interval [{t_min}, {t_max}]")
    sign = -1.0 if reverse else 1.0
    # Work on the time axis where the flight comes first.
    ref = t_max
    lo_s, hi_s = sorted((sign * (t_min - ref) / _SCALE_S, sign * (t_max - ref) / _SCALE_S))
    y0 = y[0] if len(y) else 0.0
    # Only the samples a window below can take (a long contact has many more;
    # 1 us more than the windows reach, so that rounding leaves none out)
    reach = max(flight_s, contact_s) + 1e-6
    near = (t >= t_min - reach) & (t <= t_max + reach)
    t, y = t[near], y[near]
    tau_all = sign * (t - ref) / _SCALE_S

    def window(start: float, stop: float) -> tuple[np.ndarray, np.ndarray]:
        inside = (tau_all >= start) & (tau_all <= stop)
        return tau_all[inside], y[inside] - y0

    flight = flight_s / _SCALE_S
    contact = contact_s / _SCALE_S

    def search(tau: np.ndarray, yy: np.ndarray, lo: float, hi: float, step: float) -> float:
        grid = np.arange(lo, hi + 0.5 * step, step)
        rss, _ = _fit_grid(tau, yy, grid, step_positive)
        k = _best(rss)
        return float(grid[k])

    # Pass 1: one window over the whole search interval, 50 us steps.
    tau, yy = window(lo_s - flight, hi_s + contact)
    _check_counts(tau, lo_s, hi_s, min_flight_samples, min_contact_samples)
    first = search(tau, yy, lo_s, hi_s, 0.05)
    t_std = math.nan
    if coarse:
        best = first
    else:
        # Pass 2: the window the model is meant for, around the first
        # estimate, 1 us steps, then a parabola through the best three.
        tau, yy = window(first - flight, first + contact)
        _check_counts(tau, first, first, min_flight_samples, min_contact_samples)
        lo2, hi2 = max(lo_s, first - 0.05), min(hi_s, first + 0.05)
        grid = np.arange(lo2, hi2 + 0.0005, 0.001)
        rss, _ = _fit_grid(tau, yy, grid, step_positive)
        k = _best(rss)
        best = float(grid[k])
        if 0 < k < len(grid) - 1 and np.isfinite(rss[k - 1]) and np.isfinite(rss[k + 1]):
            r0, r1, r2 = rss[k - 1], rss[k], rss[k + 1]
            curvature = r0 - 2.0 * r1 + r2
            if curvature > 0:
                best += 0.5 * (r0 - r2) / curvature * (grid[1] - grid[0])
        sigma2 = rss[k] / max(len(tau) - 5, 1)
        near = grid[rss <= rss[k] + sigma2]
        t_std = max(0.5 * float(near.max() - near.min()), 0.001 / math.sqrt(12)) * _SCALE_S
    # The fit at the onset, as the grid fits it: free, then with the step held
    # at zero where the free step would lower the acceleration.
    p, rss_best = _final_fit(tau, yy, best, a_zero=False)
    if step_positive and not p[3] >= 0.0:
        p, rss_best = _final_fit(tau, yy, best, a_zero=True)
    y_at = y0 + p[0] + p[1] * best + p[2] * best * best
    slope = (p[1] + 2.0 * p[2] * best) / _SCALE_S  # d y / d tau, per second
    return Onset(
        t=ref + sign * best * _SCALE_S,
        y=float(y_at),
        v=float(sign * slope),
        accel_flight=float(2.0 * p[2] / _SCALE_S**2),
        accel_step=float(p[3] / _SCALE_S**2),
        rms_m=float(np.sqrt(rss_best / len(tau))),
        n_samples=len(tau),
        n_contact=int((tau > best).sum()),
        t_std_s=t_std,
    )


def _check_counts(tau: np.ndarray, lo: float, hi: float, min_flight: int, min_contact: int) -> None:
    before = int((tau < lo).sum())
    after = int((tau > hi).sum())
    if before < min_flight or after < min_contact:
        raise OnsetError(
            f"too few position samples around the contact edge ({before} before,"
            f" {after} after; need {min_flight} and {min_contact})"
        )


def line_fit(x: np.ndarray, f: np.ndarray) -> tuple[float, float]:
    """(slope, intercept) of the least-squares line through a few points:
    np.polyfit(x, f, 1) in closed form (the force's ends are fitted on
    three samples, many times over)."""
    xs, fs = np.asarray(x, dtype=np.float64).tolist(), np.asarray(f, dtype=np.float64).tolist()
    n = len(xs)
    xm, fm = sum(xs) / n, sum(fs) / n
    sxx = sum((a - xm) * (a - xm) for a in xs)
    if not sxx > 0:  # (repeated stamps: polyfit's least-norm answer)
        slope, intercept = np.polyfit(x, f, 1)
        return float(slope), float(intercept)
    slope = sum((a - xm) * (b - fm) for a, b in zip(xs, fs, strict=True)) / sxx
    return slope, fm - slope * xm


def force_zero_crossing(t: np.ndarray, f: np.ndarray, n_fit: int = 3) -> float:
    """Time where the straight line through the last ``n_fit`` samples of a
    falling force reaches zero (least squares).

    ``t``, ``f``: the last contact samples, in time order. If the line does
    not fall (noise at a flat end), the time of the last sample is returned.
    """
    t = np.asarray(t, dtype=np.float64)[-n_fit:]
    f = np.asarray(f, dtype=np.float64)[-n_fit:]
    if len(t) == 0:
        raise OnsetError("no contact force samples to extrapolate lift-off from")
    if len(t) == 1:
        return float(t[0])
    tm = t - t[-1]
    slope, intercept = line_fit(tm, f)
    if slope >= 0.0:
        return float(t[-1])
    return float(t[-1] - intercept / slope)


def force_zero_start(t: np.ndarray, f: np.ndarray, n_fit: int = 3) -> float:
    """Time where the straight line through the first ``n_fit`` samples of a
    rising force is zero (least squares); -inf when the line does not rise."""
    t = np.asarray(t, dtype=np.float64)[:n_fit]
    f = np.asarray(f, dtype=np.float64)[:n_fit]
    if len(t) < 2:
        return -np.inf
    slope, intercept = line_fit(t - t[0], f)
    if slope <= 0.0:
        return -np.inf
    return float(t[0] - intercept / slope)


def force_rise_start(t: np.ndarray, f: np.ndarray, t_before: float, n_fit: int = 3) -> float | None:
    """Where a force that rises from zero between two samples started, or None.

    ``t``, ``f``: the first contact samples (the first above the contact
    threshold first); ``t_before``: the last sample before them. The force's
    trend is the parabola through the first ``n_fit`` samples (a line
    through two when there are only two, or when the parabola does not
    rise to the first sample from a zero in range); its zero on the branch
    rising to the first sample is returned when it lies in [t_before, t[0]],
    i.e. the force started inside the last flight interval. A force that
    steps at touch-down (a damper on a massless foot) extrapolates to zero
    before ``t_before``: None.
    """
    t = np.asarray(t, dtype=np.float64)[:n_fit]
    f = np.asarray(f, dtype=np.float64)[:n_fit]
    if len(t) < 2 or not np.isfinite(t_before) or f[0] <= 0.0:
        return None
    x = (t - t[0]) / _SCALE_S
    lo = (t_before - t[0]) / _SCALE_S
    candidates = []
    if len(t) >= 3:
        c2, c1, c0 = np.polyfit(x, f, 2)
        if c1 > 0.0:  # rising at the first sample
            disc = c1 * c1 - 4.0 * c2 * c0
            if abs(c2) < 1e-12 * abs(c1):
                candidates.append(-c0 / c1)
            elif disc >= 0.0:
                # the root nearest the first sample on its rising side
                roots = np.sort(np.roots([c2, c1, c0]).real)
                before = roots[roots <= 0.0]
                if len(before):
                    candidates.append(float(before[-1]))
    slope = (f[1] - f[0]) / (x[1] - x[0])
    if slope > 0.0:
        candidates.append(-f[0] / slope)
    for root in candidates:
        if lo <= root <= 0.0:
            return float(t[0] + root * _SCALE_S)
    return None


def extrapolate_start(t: np.ndarray, f: np.ndarray, t0: float, n_fit: int = 3) -> float:
    """Value at ``t0`` of the straight line through the first ``n_fit``
    samples (least squares): the right limit of the force at touch-down."""
    t = np.asarray(t, dtype=np.float64)[:n_fit]
    f = np.asarray(f, dtype=np.float64)[:n_fit]
    if len(t) == 0:
        raise OnsetError("no contact force samples to extrapolate touch-down from")
    if len(t) == 1:
        return float(f[0])
    _, intercept = line_fit(t - t0, f)
    return float(intercept)


def internal_sample_times(t: np.ndarray, phase: float, rate_hz: float) -> np.ndarray:
    """Times of the chip's internal samples that reads at ``t`` returned: the
    latest internal sample time ``phase + k / rate_hz`` not after each read."""
    period = 1.0 / rate_hz
    return phase + np.floor((np.asarray(t, dtype=np.float64) - phase) / period) * period


def estimate_internal_phase(
    t: np.ndarray, y: np.ndarray, rate_hz: float, merge_s: float = 0.5e-6
) -> tuple[float, float]:
    """Phase of a sensor's internal sampling clock from reads of a smooth
    (flight) motion: the phase for which the positions, put at the times of
    the internal samples they came from, lie best on one quadratic.

    Which internal sample a read returned changes only when the phase passes
    a read time (modulo the internal period); between two such points every
    sample time moves by the same amount, which the quadratic absorbs, so
    the fit cannot tell phases inside one interval apart. The candidates are
    therefore the midpoints of those intervals (at 8 kHz against exactly
    10.4 kHz the reads repeat their pattern every 10 reads: ten intervals of
    9.6 us, so the phase is known to +-4.8 us). Returns (phase, rms residual).
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if len(t) < 8:
        raise OnsetError("too few position samples to find the encoder's internal clock")
    period = 1.0 / rate_hz
    ref = t[0]
    residues = np.sort(np.mod(t - ref, period))
    edges = residues[np.concatenate(([True], np.diff(residues) > merge_s))]
    nxt = np.concatenate((edges[1:], [edges[0] + period]))
    mids = np.mod(0.5 * (edges + nxt), period)
    phases = ref + mids
    s = phases[:, None] + np.floor((t[None, :] - phases[:, None]) / period) * period - ref
    s = s / _SCALE_S  # (G, n)
    yy = y - y.mean()
    n = s.shape[1]
    a = np.stack((np.ones_like(s), s, s * s), axis=2)  # (G, n, 3)
    ata = np.einsum("gni,gnj->gij", a, a)
    aty = np.einsum("gni,n->gi", a, yy)
    with np.errstate(all="ignore"):
        p = np.linalg.solve(ata, aty[:, :, None])[:, :, 0]
    r = yy[None, :] - np.einsum("gni,gi->gn", a, p)
    rss = np.einsum("gn,gn->g", r, r)
    rss[~np.isfinite(rss)] = np.inf
    k = int(np.argmin(rss))
    return float(phases[k]), float(np.sqrt(rss[k] / n))


def onset_time_std(
    t: np.ndarray,
    y: np.ndarray,
    t_onset: float,
    *,
    flight_s: float,
    contact_s: float,
    noise_m: float = 0.0,
    max_s: float = 0.032,
) -> float:
    """Standard uncertainty (s) of an onset time that :func:`locate_onset`
    found at ``t_onset`` (touch-down; same samples and windows) from the
    positions' noise ``noise_m`` (RMS, measured where the leg held still).

    The profile of the fit's residual over candidate onsets (the other
    parameters fitted at each), read where it exceeds its minimum by one
    noise variance. A misfit of the model (a motion the cubic onset does
    not follow, positions put at slightly wrong times) is not noise: it
    would widen the profile without making the onset that uncertain, and
    is the caller's to assess (contact_uncertainty compares fit windows).
    The candidates span +-1 ms about ``t_onset`` and wider, up to
    ``max_s``, until the profile closes on both sides (a spring-only leg's
    onset is a gentle bend, known to tenths of a millisecond; a damper's
    step to microseconds).
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    tau = (t - t_onset) / _SCALE_S
    inside = (tau >= -flight_s / _SCALE_S) & (tau <= contact_s / _SCALE_S)
    tau, yy = tau[inside], y[inside] - (y[inside][0] if inside.any() else 0.0)
    if len(tau) < 8:
        return np.nan
    half = 1.0
    while True:
        step = half / 200.0
        grid = np.arange(-half, half + 0.5 * step, step)
        rss, _ = _fit_grid(tau, yy, grid, True)
        k = int(np.argmin(np.abs(grid)))
        sigma2 = noise_m**2
        outside = np.flatnonzero(rss > rss[k] + sigma2)
        left, right = outside[outside < k], outside[outside > k]
        if (len(left) and len(right)) or 2 * half * _SCALE_S > max_s:
            lo = grid[left[-1]] + 0.5 * step if len(left) else grid[0]
            hi = grid[right[0]] - 0.5 * step if len(right) else grid[-1]
            return float(0.5 * (hi - lo) * _SCALE_S)
        half *= 2.0
