"""Isolated damper drops: force against piston speed (DESIGN.md 2).

The damper alone is dropped onto the plate. Its piston speed is the rate of
compression (the encoder follows the damper body), the force is the plate's.
The damping rate is the least-squares slope of force against speed on the
settling slope after the peak force: from the peak until the force has
fallen to ``end_fraction`` of the peak (or the speed to zero), with an
intercept (a Coulomb part) fitted alongside. The dissipated energy is the
work loop's area (or its loading work when the damper does not lift off).

Plain numpy, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from legdrop_analysis.work_loop import WorkLoop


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
    speed_mps: np.ndarray  # the settling slope used for the fit
    force_n: np.ndarray


def piston_speed(loop: WorkLoop) -> np.ndarray:
    """d compression / dt on the loop's time base (central differences)."""
    return np.gradient(loop.compression_m, loop.t)


def fit_damper(loop: WorkLoop, end_fraction: float = 0.1, min_samples: int = 5) -> DamperFit:
    speed = piston_speed(loop)
    f = loop.force_n
    k_peak = int(np.argmax(f))
    peak = float(f[k_peak])
    after = np.arange(k_peak, len(f))
    stop = np.flatnonzero((f[after] < end_fraction * peak) | (speed[after] <= 0.0))
    end = int(after[stop[0]]) if len(stop) else len(f)
    v, ff = speed[k_peak:end], f[k_peak:end]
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
    return DamperFit(
        rate_nspm=float(rate),
        offset_n=float(offset),
        r_squared=r2,
        n_samples=len(v),
        time_to_peak_s=float(loop.t[k_peak] - loop.t_touch_down),
        peak_force_n=peak,
        e_dissipated_j=float(energy),
        speed_mps=v,
        force_n=ff,
    )
