"""Force against position: the lag between the two streams' stamps, from the data.

The encoder and the force channel stamp their samples on different clocks,
and whatever the force path adds (USB serial, the bridge's clock mapping, an
anti-alias filter) stays in the force stamps: each force sample is stamped
``lag`` after the moment it describes, which bends the work loop. Both
sensors see one motion: with the hip a point mass m on a (nearly) massless
leg, the force in contact is F(t) = m (y''(t) + g).

:func:`estimate_force_lag` fits that relation over one contact: the
acceleration from a local quadratic of the positions (biweight over
+-``half_width_s``, centred so it does not shift in time), the force
smoothed with the same kernel, then a least-squares search over the lag
with mass and offset free; touch-down, lift-off, force steps and outliers
are left out, and the standard error comes from the fit's covariance
widened by the residuals' correlation. A contact that cannot tell its lag
(slow, short, weak, not following the model) is refused with the reason.
:mod:`legdrop_analysis.lag_pool` pools the contacts' fits into one lag.

A function of the samples given, never of batch boundaries, so the live
node and the offline command get the same lag. Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legdrop_analysis.local_fit import (
    Acceleration,
    AlignmentError,
    acceleration_grid,
    hidden_steps,
    local_acceleration,
    smoothing_matrix,
)
from legdrop_analysis.order_stats import median

__all__ = [
    "ALIGNMENT_MODES",
    "AlignmentError",
    "LagFit",
    "LagFitSettings",
    "estimate_force_lag",
    "local_acceleration",
]

G = 9.81

#: What the lag alignment can do (AnalysisSettings.force_alignment).
#: ("none", not "off": a ROS parameter or YAML file reads off as false.)
ALIGNMENT_MODES = ("fit", "fixed", "none")


@dataclass(frozen=True)
class LagFitSettings:
    """How the lag of a contact is fitted (see the module doc; times in
    seconds, forces in newtons). The defaults were chosen on simulated and
    closed-form drops (docs/analysis-accuracy.md)."""

    max_lag_s: float = 0.005  # the search range, +-
    grid_s: float = 100e-6  # coarse grid (rounded to whole position periods)
    half_width_s: float = 4e-3  # of the smoothing (acceleration and force)
    degree: int = 2  # of the local polynomial
    skip_s: float = 1e-3  # after touch-down, beyond the smoothing's half width
    ring_s: float = 0.025  # a foot's ringing is looked for this long
    outlier_sigmas: float = 5.0
    step_sigmas: float = 8.0
    #: a step found in the raw residual (:func:`local_fit.hidden_steps`)
    hidden_step_sigmas: float = 5.0
    noise_floor_n: float = 0.02  # robust spreads are taken as at least this
    min_force_fraction: float = 0.1  # of the peak force
    min_samples: int = 20
    #: A larger standard error refuses the fit: a tenth of the force's 1 ms
    #: sample interval. The first fit accepted is applied alone, and within
    #: this the loop changes with the lag about linearly, so the lag's
    #: uncertainty carries into the energies as stated; beyond, a force
    #: sample next to touch-down crosses it (on a 35 N viscous step under
    #: 0.3 N of noise, fits 150 to 320 us off moved the loop by 40 to 52 mJ,
    #: where its slope in the lag gave 14 to 28). Below, the pool's
    #: inverse-variance weights give a weak fit the little it knows (a
    #: fit's error carries the force's own noise through the fit).
    max_std_s: float = 100e-6
    mass_tolerance: float = 0.25  # relative, fitted mass against the condition's
    max_rms_fraction: float = 0.1  # residual RMS against the force's spread
    fit_mass: bool = True
    max_fit_s: float = 0.2  # of a contact, from its first sample
    #: Gaps in the positions up to this long (late, lost or flagged reads)
    #: are bridged by the cubic interpolation; a longer one leaves out the
    #: accelerations whose window reaches over it.
    max_gap_s: float = 3e-3
    match_force: bool = True

    def __post_init__(self) -> None:
        positive = ("max_lag_s", "grid_s", "half_width_s", "ring_s", "outlier_sigmas",
                    "step_sigmas", "hidden_step_sigmas", "noise_floor_n", "max_std_s",
                    "mass_tolerance", "max_rms_fraction", "max_fit_s", "max_gap_s")  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
                and value > 0
            ):
                raise AlignmentError(f"{name} must be > 0, got {value!r}")
        if not (math.isfinite(self.skip_s) and self.skip_s >= 0):
            raise AlignmentError(f"skip_s must be >= 0, got {self.skip_s!r}")
        if not 0 <= self.min_force_fraction < 1:
            raise AlignmentError(
                f"min_force_fraction must be in [0, 1), got {self.min_force_fraction!r}"
            )
        if self.degree not in (2, 3, 4, 5):
            raise AlignmentError(f"degree must be 2 to 5, got {self.degree!r}")
        if isinstance(self.min_samples, bool) or not (
            isinstance(self.min_samples, int) and self.min_samples >= 8
        ):
            raise AlignmentError(
                f"min_samples must be a whole number >= 8, got {self.min_samples!r}"
            )
        if self.grid_s >= self.max_lag_s:
            raise AlignmentError("grid_s must be smaller than max_lag_s")


@dataclass(frozen=True)
class LagFit:
    """The lag of one contact's force stamps against its position stamps.

    - lag_s: force stamp minus the time of the motion the sample describes
      (> 0: the force is stamped late); NaN when nothing could be fitted;
    - std_s: its standard error; NaN when not determined;
    - mass_kg: the fitted mass (the nominal one when the mass is fixed);
    - offset_n: the fitted force offset (m g, plus a foot's weight and a
      zero error);
    - rms_n: RMS of the residual force; n_samples: force samples fitted;
      left_out: samples left out as outliers or a foot's ringing;
    - ok: the fit is determined well enough to use; reason: why not.
    """

    lag_s: float
    std_s: float
    mass_kg: float
    offset_n: float
    rms_n: float
    n_samples: int
    ok: bool
    reason: str = ""
    left_out: int = 0


def _refused(reason: str, n: int = 0, **known: float) -> LagFit:
    values = {"lag_s": math.nan, "std_s": math.nan, "mass_kg": math.nan,
              "offset_n": math.nan, "rms_n": math.nan, **known}  # fmt: skip
    return LagFit(n_samples=n, ok=False, reason=reason, **values)


def _fit_at(
    a: np.ndarray, f: np.ndarray, mass_kg: float, fit_mass: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares of f against mass * a + offset for each row of ``a``
    (G, n); returns (rss, mass, offset) per row."""
    if fit_mass:
        am = a.mean(axis=1)
        df = f - f.mean()
        da = a - am[:, None]
        saa = np.einsum("gn,gn->g", da, da)
        saf = da @ df
        with np.errstate(all="ignore"):
            mass = saf / saa
            rss = float(df @ df) - mass * saf
        offset = f.mean() - mass * am
    else:
        mass = np.full(a.shape[0], float(mass_kg))
        offset = (f[None, :] - mass_kg * a).mean(axis=1)
        r = f[None, :] - mass_kg * a - offset[:, None]
        rss = np.einsum("gn,gn->g", r, r)
    rss = np.where(np.isfinite(rss), rss, np.inf)
    return rss, mass, offset


@dataclass(frozen=True)
class _Search:
    lag: float
    mass: float
    offset: float
    rss: float
    edge: bool


def _search(
    tf: np.ndarray,
    ff: np.ndarray,
    acc: Acceleration,
    *,
    mass_kg: float,
    s: LagFitSettings,
    around: float | None = None,
) -> _Search | None:
    """The lag of least residual: a grid of about ``grid_s`` steps over
    +-max_lag_s (given ``around``, the five steps around it), a grid 10
    times finer around its best point, a parabola through the best three."""

    def rss_of(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = acc.at(tf[None, :] - grid[:, None])
        return _fit_at(a, ff, mass_kg, s.fit_mass)

    # The coarse grid in whole steps of the acceleration's grid (indexing,
    # no search), about grid_s apart: over +-max_lag_s, or given ``around``
    # the five steps around it (and all of it if the best is at their edge).
    q = max(1, round(s.grid_s / acc.dt))
    step = q * acc.dt
    n_grid = math.ceil(s.max_lag_s / step)
    steps = np.arange(-n_grid, n_grid + 1)
    if around is not None:
        steps = steps[np.abs(steps - round(around / step)) <= 2]
    lags = steps * step
    rss, _, _ = _fit_at(acc.at_steps(tf, steps * q), ff, mass_kg, s.fit_mass)
    k = int(np.argmin(rss))
    if not np.isfinite(rss[k]):
        return None
    if k == 0 or k == len(lags) - 1:
        if around is not None:
            return _search(tf, ff, acc, mass_kg=mass_kg, s=s)
        return _Search(float(lags[k]), math.nan, math.nan, float(rss[k]), True)
    start = float(lags[k])
    fine_step = step / 10
    fine = start + np.arange(-10, 11) * fine_step
    rss_f, _, _ = rss_of(fine)
    j = int(np.argmin(rss_f))
    if not np.isfinite(rss_f[j]):
        return None
    lag = float(fine[j])
    if 0 < j < len(fine) - 1:
        r0, r1, r2 = rss_f[j - 1], rss_f[j], rss_f[j + 1]
        curvature = r0 - 2.0 * r1 + r2
        if curvature > 0:
            lag += 0.5 * (r0 - r2) / curvature * fine_step
    rss_b, mass_b, offset_b = rss_of(np.array([lag]))
    return _Search(lag, float(mass_b[0]), float(offset_b[0]), float(rss_b[0]), False)


def _outliers(r: np.ndarray, t: np.ndarray, t_first: float, s: LagFitSettings) -> np.ndarray:
    """Samples the model does not describe: residuals beyond ``outlier_sigmas``
    robust standard deviations (from the median absolute deviation, at least
    ``noise_floor_n``), and a ringing foot at the start of the contact: the
    samples before the first run of five good ones, when that run starts
    within ``ring_s`` of the first contact sample."""
    centred = r - median(r)
    scale = 1.4826 * median(np.abs(centred))
    bad = np.abs(centred) > s.outlier_sigmas * max(scale, s.noise_floor_n)
    if bad[0]:
        good = (~bad).astype(np.int64)
        runs = np.convolve(good, np.ones(_GOOD_RUN, dtype=np.int64), mode="valid")
        settled = np.flatnonzero(runs == _GOOD_RUN)
        if len(settled) and t[settled[0]] <= t_first + s.ring_s:
            bad[: settled[0]] = True
    return bad


def _force_steps(t: np.ndarray, f: np.ndarray, sigmas: float, noise_floor: float) -> np.ndarray:
    """Times of steps in a sampled force (a damper's cable going slack at
    mid-stance, friction reversing, a knee that sticks): where the third
    difference stands out of its robust spread (at least that of white
    noise of ``noise_floor``, sqrt(20) times it) by ``sigmas``. A step
    between two samples gives third differences of about -2 and +1 times
    the step, a smooth force (and its noise) far less; between 1 kHz
    samples a step cannot be smoothed like the position's acceleration is,
    so its neighbourhood is left out of the fit."""
    if len(f) < 8:
        return np.empty(0)
    d3 = np.diff(f, 3)
    scale = 1.4826 * median(np.abs(d3 - median(d3)))
    big = np.flatnonzero(np.abs(d3) > sigmas * max(scale, math.sqrt(20.0) * noise_floor))
    # d3[i] spans samples i .. i+3: the step lies between i+1 and i+2
    return 0.5 * (t[big + 1] + t[big + 2])


#: good samples in a row that end a foot's ringing (see _outliers)
_GOOD_RUN = 5


def estimate_force_lag(
    t_enc: np.ndarray,
    y_enc: np.ndarray,
    t_force: np.ndarray,
    f_force: np.ndarray,
    *,
    t_first: float,
    t_last: float,
    mass_kg: float,
    settings: LagFitSettings | None = None,
) -> LagFit:
    """The lag of the force stamps against the position stamps over one contact.

    ``t_enc, y_enc``: good position samples at the times they were sampled
    (covering the contact and ``max_lag_s + half_width_s`` more on each
    side); ``t_force, f_force``: good force samples; ``t_first`` and
    ``t_last``: the first and last force sample of the contact (force
    stamps); ``mass_kg``: the nominal mass (fixed, or the check of the
    fitted one). See the module doc.
    """
    s = settings or LagFitSettings()
    try:
        return _estimate(
            np.asarray(t_enc, dtype=np.float64),
            np.asarray(y_enc, dtype=np.float64),
            np.asarray(t_force, dtype=np.float64),
            np.asarray(f_force, dtype=np.float64),
            t_first=t_first,
            t_last=t_last,
            mass_kg=mass_kg,
            s=s,
        )
    except _Refused as refusal:
        return _refused(refusal.reason, refusal.n, **refusal.known)


def _estimate(
    te: np.ndarray,
    ye: np.ndarray,
    tf: np.ndarray,
    ff: np.ndarray,
    *,
    t_first: float,
    t_last: float,
    mass_kg: float,
    s: LagFitSettings,
) -> LagFit:
    """:func:`estimate_force_lag`'s work; a refusal is raised as _Refused.

    Fitted once, then again without the neighbourhood of the force steps
    the first fit's raw residual shows (:func:`hidden_steps`), until no
    new one is found."""
    inside = (tf >= t_first) & (tf <= t_last)
    if not inside.any():
        raise _Refused("no force sample in the contact")
    t_end = min(t_last - s.half_width_s - 1e-3, t_first + s.max_fit_s)
    reach = s.max_lag_s + 1.5 * s.half_width_s + 1e-3
    near = (te >= t_first - reach) & (te <= t_end + reach)
    acc = acceleration_grid(te[near], ye[near], s.half_width_s, s.degree, s.max_gap_s)
    if acc is None:
        raise _Refused("too few position samples in the contact")
    steps = list(_force_steps(tf[inside], ff[inside], s.step_sigmas, s.noise_floor_n))
    noise = force_noise(ff[inside])
    for _ in range(3):
        fitted = _fit_selected(
            tf, ff, acc, inside, steps=steps, t_first=t_first, t_end=t_end, mass_kg=mass_kg, s=s
        )
        best = fitted.best
        if best.edge:
            break
        ti = tf[inside]
        ri = ff[inside] - best.mass * acc.at(ti - best.lag) - best.offset
        known = np.isfinite(ri)
        found = hidden_steps(
            ti[known], ri[known], max(noise, s.noise_floor_n),
            half_width_s=s.half_width_s, degree=s.degree, sigmas=s.hidden_step_sigmas,
        )  # fmt: skip
        # (touch-down and lift-off leave the same pattern: their
        # neighbourhoods are left out already)
        new = [
            t
            for t in found
            if t_first + s.half_width_s < t < t_last - s.half_width_s
            and all(abs(t - t0) > s.half_width_s for t0 in steps)
        ]
        if not new:
            break
        steps += new
    tfit, ffit, weights, left_out = fitted.t, fitted.f, fitted.weights, fitted.left_out
    n = len(tfit)
    if best.edge:
        raise _Refused(
            f"the best lag lies on the edge of the search range (+-{s.max_lag_s * 1e3:g} ms)",
            n,
            lag_s=best.lag,
        )
    lag, mass, offset = best.lag, best.mass, best.offset
    a_at = acc.at(tfit - lag)
    r = ffit - mass * a_at - offset
    rms = math.sqrt(float(r @ r) / n)
    # Standard error from the Jacobian in (lag, offset[, mass]).
    slope = (acc.at(tfit - lag + 0.5 * acc.dt) - acc.at(tfit - lag - 0.5 * acc.dt)) / acc.dt
    cols = [-mass * slope, np.ones(n)] + ([a_at] if s.fit_mass else [])
    jac = np.column_stack(cols)
    std = max(_lag_std(jac, r), _lag_std_from_noise(jac, weights, noise))
    fit = {"lag_s": lag, "std_s": std, "mass_kg": mass, "offset_n": offset, "rms_n": rms}
    _judge(fit, n, mass_kg, float(np.std(ffit)), s)
    return LagFit(n_samples=n, ok=True, left_out=left_out, **fit)


@dataclass(frozen=True)
class _Fitted:
    best: _Search
    t: np.ndarray
    f: np.ndarray
    weights: np.ndarray
    left_out: int


def _fit_selected(
    tf: np.ndarray,
    ff: np.ndarray,
    acc: Acceleration,
    inside: np.ndarray,
    *,
    steps: list[float],
    t_first: float,
    t_end: float,
    mass_kg: float,
    s: LagFitSettings,
) -> _Fitted:
    """The search over the contact's force samples past touch-down, strong
    enough, away from the ``steps`` (and with outliers left out in turn)."""
    peak = float(ff[inside].max())
    sel = (
        inside
        & (tf >= t_first + s.half_width_s + s.skip_s)
        & (tf <= t_end)
        & (ff >= s.min_force_fraction * peak)
    )
    for t_step in steps:
        sel &= np.abs(tf - t_step) > s.half_width_s + 1e-3
    rows = np.flatnonzero(sel)
    # The fitted forces are weights @ ff: smoothed like the acceleration, or
    # the samples themselves.
    if s.match_force and len(rows):
        weights = smoothing_matrix(tf, rows, s.half_width_s, s.degree)
    else:
        weights = np.eye(len(tf))[rows]
    tfit, ffit = tf[sel], weights @ ff
    # Only force samples whose acceleration is known at every lag searched
    # (a gap in the position leaves out the force samples that would need it).
    covered = acc.known(tfit - s.max_lag_s, tfit + s.max_lag_s)
    tfit, ffit, weights = tfit[covered], ffit[covered], weights[covered]
    left_out = 0
    best: _Search | None = None
    for _ in range(4):
        if len(tfit) < s.min_samples:
            raise _Refused(
                f"too few force samples to fit ({len(tfit)}, need {s.min_samples})", len(tfit)
            )
        around = None if best is None else best.lag
        best = _search(tfit, ffit, acc, mass_kg=mass_kg, s=s, around=around)
        if best is None:
            raise _Refused("the force could not be fitted", len(tfit))
        if best.edge:
            break
        r = ffit - best.mass * acc.at(tfit - best.lag) - best.offset
        bad = _outliers(r, tfit, t_first, s)
        if not bad.any():
            break
        left_out += int(bad.sum())
        tfit, ffit, weights = tfit[~bad], ffit[~bad], weights[~bad]
    assert best is not None
    return _Fitted(best, tfit, ffit, weights, left_out)


def _judge(fit: dict[str, float], n: int, mass_kg: float, spread: float, s: LagFitSettings) -> None:
    """Refuse (raise _Refused) a fit that is not determined well enough."""
    std, mass, rms = fit["std_s"], fit["mass_kg"], fit["rms_n"]
    if not (math.isfinite(std) and std <= s.max_std_s):
        raise _Refused(
            f"lag poorly determined (standard error {std * 1e6:.0f} us, limit"
            f" {s.max_std_s * 1e6:.0f} us)",
            n,
            **fit,
        )
    if abs(mass - mass_kg) > s.mass_tolerance * mass_kg:
        raise _Refused(
            f"the force does not follow m (y'' + g): fitted mass {mass:.3f} kg against"
            f" {mass_kg:.3f} kg",
            n,
            **fit,
        )
    if rms > s.max_rms_fraction * spread:
        raise _Refused(
            f"the force does not follow m (y'' + g): residual {rms:.2f} N RMS against"
            f" {spread:.2f} N of force variation",
            n,
            **fit,
        )


class _Refused(Exception):  # noqa: N818 - an outcome, not an error
    def __init__(self, reason: str, n: int = 0, **known: float) -> None:
        super().__init__(reason)
        self.reason, self.n, self.known = reason, n, known


def force_noise(f: np.ndarray) -> float:
    """The white noise (N RMS) of force samples ``f`` taken at a steady
    rate, from the robust spread of their third differences (sqrt(20)
    times the noise; a smooth force at 1 kHz adds far less, a step is an
    outlier the median ignores)."""
    if len(f) < 8:
        return math.nan
    d3 = np.diff(np.asarray(f, dtype=np.float64), 3)
    return 1.4826 * median(np.abs(d3 - median(d3))) / math.sqrt(20.0)


def _lag_std_from_noise(jac: np.ndarray, weights: np.ndarray, noise: float) -> float:
    """Standard error of the first parameter of the fit from the force's
    white noise ``noise`` alone, carried through the fit exactly: the fitted
    forces are ``weights @ f``, so their noise has the covariance
    noise^2 W W^T, and the parameters' the sandwich A (noise^2 W W^T) A^T
    with A = (J^T J)^-1 J^T. Unlike the residuals' spread (a few dozen
    smoothed, strongly correlated samples: its estimate scatters by tens of
    percent from contact to contact), this does not depend on how the noise
    happened to fall; the residuals still count what the model misses."""
    if not math.isfinite(noise):
        return 0.0
    try:
        a = np.linalg.solve(jac.T @ jac, jac.T)[0]
    except np.linalg.LinAlgError:
        return math.inf
    return noise * float(np.linalg.norm(a @ weights))


def _lag_std(jac: np.ndarray, r: np.ndarray) -> float:
    """Standard error of the first parameter of a least-squares fit with
    Jacobian ``jac`` (n x p) and residuals ``r``: the covariance
    sigma^2 (J^T J)^-1, widened by the residuals' correlation (neighbouring
    force samples share position samples and, smoothed alike, force
    samples; what the model misses is smooth): the variance times
    1 + 2 sum of the residuals' autocorrelation at lags 1, 2, ..., summed
    while it stays positive. tests/test_alignment.py holds the error of
    the lag within four of these standard errors (plus 5 us) on analytic
    drops; on the simulator's drops with a foot the model's bias can
    exceed that (the hydraulic setups, docs/analysis-accuracy.md)."""
    n, p = jac.shape
    if n <= p:
        return math.inf
    try:
        var = float(r @ r) / (n - p) * float(np.linalg.inv(jac.T @ jac)[0, 0])
    except np.linalg.LinAlgError:
        return math.inf
    rr = r - r.mean()
    denom = float(rr @ rr)
    inflation = 1.0
    if denom > 0:
        for lag in range(1, n // 2):
            rho = float(rr[:-lag] @ rr[lag:]) / denom
            if rho <= 0:
                break
            inflation += 2.0 * rho
    return math.sqrt(var * inflation) if var >= 0 else math.inf
