"""Isolated damper drops: force against piston speed (DESIGN.md 2).

The damper alone is dropped onto the plate. Its piston speed is the rate of
compression (the encoder follows the damper body), the force is the plate's.
The damping rate is the least-squares slope of force against speed on the
settling slope after the peak force: the force samples from the peak until
the force has fallen to ``end_fraction`` of the peak (or the speed to zero),
each against the piston speed at its own time from a local fit of the raw
positions (:func:`speed_at`), with an intercept (a Coulomb part) fitted
alongside. The dissipated energy is the
work loop's area (or its loading work when the damper does not lift off),
and, for a damper that comes to rest, the same from the body's energy
balance (:func:`fit_damper`).

Plain numpy, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from legdrop_analysis.work_loop import G, WorkLoop


class DamperFitError(ValueError):
    """Too few samples on the settling slope for a fit."""


@dataclass(frozen=True)
class DamperFit:
    rate_nspm: float  # damping rate, N s / m
    offset_n: float  # force at zero speed of the fitted line
    r_squared: float
    n_samples: int
    time_to_peak_s: float
    peak_force_n: float
    e_dissipated_j: float
    e_balance_j: float | None  # m v_TD^2 / 2 + m g c_MS, the body's books (no lift-off)
    speed_mps: np.ndarray  # the settling slope used for the fit
    force_n: np.ndarray


#: Half width of the local fit that gives the piston speed at a force sample (s).
SPEED_HALF_WIDTH_S = 0.5e-3
#: ... and the fewest position samples it takes (a cubic has four parameters).
SPEED_MIN_SAMPLES = 6


def piston_speed(loop: WorkLoop) -> np.ndarray:
    """d compression / dt on the loop's merged time base (central differences
    of the filtered compression; for plots, not for the fit)."""
    return np.gradient(loop.compression_m, loop.t)


def speed_at(t_position: np.ndarray, compression: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Compression speed at the times ``at`` from the raw position samples:
    the slope at each time of the least-squares cubic through the samples
    within +- SPEED_HALF_WIDTH_S of it (wider where the samples are sparse,
    so that it holds SPEED_MIN_SAMPLES); NaN where the window is not wholly
    inside the samples.

    Why not differences of the filtered compression: the AS5311 reads put
    positions at irregular internal-sample times, and a moving average placed
    at its centre sample's time is then off by tens of microseconds, which
    central differences turn into speed errors of tens of per cent; a fit of
    force against such a speed is biased low (the error is in the regressor).
    A symmetric cubic has no error from the curvature of an exponential
    settling up to the fourth power of (window / time constant)."""
    t = np.asarray(t_position, dtype=np.float64)
    c = np.asarray(compression, dtype=np.float64)
    at = np.asarray(at, dtype=np.float64)
    out = np.full(len(at), np.nan)
    if len(t) < SPEED_MIN_SAMPLES:
        return out
    half = max(SPEED_HALF_WIDTH_S, 0.5 * SPEED_MIN_SAMPLES * float(np.median(np.diff(t))))
    for i, ti in enumerate(at):
        if ti - half < t[0] or ti + half > t[-1]:
            continue
        lo, hi = np.searchsorted(t, [ti - half, ti + half], side="left")
        hi = max(hi, lo + SPEED_MIN_SAMPLES)
        if hi > len(t):
            continue
        tau = (t[lo:hi] - ti) / half
        coef = np.polynomial.polynomial.polyfit(tau, c[lo:hi], 3)
        out[i] = coef[1] / half
    return out


def fit_damper(
    loop: WorkLoop,
    end_fraction: float = 0.1,
    min_samples: int = 5,
    *,
    mass_kg: float | None = None,
    touch_down_speed_mps: float | None = None,
) -> DamperFit:
    """The damping rate on the settling slope of ``loop`` (see the module doc).

    The fit takes the force samples as measured (no filter, no
    interpolation) from the largest one until the force falls below
    ``end_fraction`` of it or the speed to zero, and the piston speed at
    each from the raw positions (:func:`speed_at`). The speed is the
    body's: a compliance k in series with the damper (rod, plate) adds F'/k
    to it, which makes the rate read high by about c^2 / (m k)
    (docs/analysis.md, "Isolated damper drops").

    ``e_balance_j`` (given the mass and the touch-down speed, and when the
    damper came to rest without lift-off): the same loading work from the
    body's energy balance, m v_TD^2 / 2 + m g c_MS (the body stands at
    mid-stance), from the 8 kHz position alone. The loop's area integrates
    the 1 kHz force linearly between samples, which on a settling a few
    milliseconds long reads high by about (1 ms)^2 / (12 tau^2) of it, and
    its first interval holds a step extrapolated back to touch-down.
    """
    if loop.raw_t_force is None or loop.raw_t_position is None:
        raise DamperFitError("the work loop carries no raw samples to fit")
    tf = np.asarray(loop.raw_t_force, dtype=np.float64)
    f = np.asarray(loop.raw_force_n, dtype=np.float64)
    if not len(f):
        raise DamperFitError("no force sample inside the contact")
    k_peak = int(np.argmax(f))
    peak = float(f[k_peak])
    speed = speed_at(loop.raw_t_position, loop.raw_compression_m, tf[k_peak:])
    ff = f[k_peak:]
    stop = np.flatnonzero((ff < end_fraction * peak) | (speed <= 0.0))
    end = int(stop[0]) if len(stop) else len(ff)
    v, ff = speed[:end], ff[:end]
    ok = np.isfinite(v)  # (a sample too close to touch-down for a whole window)
    v, ff = v[ok], ff[ok]
    if len(v) < min_samples:
        raise DamperFitError(
            f"only {len(v)} samples on the settling slope after the peak force (need {min_samples})"
        )
    a = np.column_stack((v, np.ones_like(v)))
    (rate, offset), *_ = np.linalg.lstsq(a, ff, rcond=None)
    resid = ff - a @ np.array([rate, offset])
    total = float(np.sum((ff - ff.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / total if total > 0 else 1.0
    energy = loop.e_effective_j if loop.e_effective_j is not None else loop.e_loading_j
    balance = None
    if mass_kg is not None and touch_down_speed_mps is not None and not loop.lifted_off:
        balance = mass_kg * (0.5 * touch_down_speed_mps**2 + G * loop.max_compression_m)
    return DamperFit(
        rate_nspm=float(rate),
        offset_n=float(offset),
        r_squared=r2,
        n_samples=len(v),
        time_to_peak_s=float(tf[k_peak] - loop.t_touch_down),
        peak_force_n=peak,
        e_dissipated_j=float(energy),
        e_balance_j=None if balance is None else float(balance),
        speed_mps=v,
        force_n=ff,
    )
