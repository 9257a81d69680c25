"""Local polynomial fits for the force lag (:mod:`legdrop_analysis.alignment`).

The hip's acceleration from the positions where they were sampled (a
weighted local quadratic on a uniform grid, :func:`local_acceleration`),
and the force smoothed with the very kernel that fit applies to the true
acceleration (:func:`smoothed_force`), so that the two smoothed signals
obey F = m (y'' + g) as the raw ones do. Plain numpy, no ROS.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


class AlignmentError(ValueError):
    """Input the lag fit cannot use (the message says what was wrong)."""


@dataclass(frozen=True)
class Acceleration:
    """An acceleration on a uniform time grid (NaN where it is not known)."""

    t0: float
    dt: float
    values: np.ndarray
    times: np.ndarray

    def at(self, t: np.ndarray) -> np.ndarray:
        """Linear interpolation at times ``t`` (NaN outside or next to a gap)."""
        return np.interp(t, self.times, self.values, left=np.nan, right=np.nan)

    def at_steps(self, t: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """``at(t - step * dt)`` for each integer step (rows) and time (columns),
        by indexing: the shifts keep each time's place between grid points."""
        x = (t - self.t0) / self.dt
        m = np.floor(x).astype(np.intp)
        frac = x - m
        idx = m[None, :] - steps[:, None]
        last = len(self.values) - 1
        inside = (idx >= 0) & (idx < last)
        idx = np.clip(idx, 0, last - 1)
        v0 = self.values[idx]
        out = v0 + frac[None, :] * (self.values[idx + 1] - v0)
        out[~inside] = np.nan
        return out

    def known(self, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
        """True where the acceleration is known over all of [t0, t1]."""
        nan = np.concatenate(([0], np.cumsum(np.isnan(self.values))))
        lo = np.floor((t0 - self.t0) / self.dt).astype(np.intp)
        hi = np.ceil((t1 - self.t0) / self.dt).astype(np.intp)
        inside = (lo >= 0) & (hi <= len(self.values) - 1)
        lo = np.clip(lo, 0, len(self.values) - 1)
        hi = np.clip(hi, 0, len(self.values) - 1)
        return inside & (nan[hi + 1] - nan[lo] == 0)


def acceleration_grid(
    t: np.ndarray, y: np.ndarray, half_width_s: float, degree: int, max_gap_s: float = 1e-3
) -> Acceleration | None:
    """See :func:`local_acceleration`; None when there are too few samples."""
    n = len(t)
    if n < degree + 3:
        return None
    spacing = float(t[-1] - t[0]) / (n - 1)
    if not spacing > 0 or np.any(np.diff(t) <= 0):
        raise AlignmentError("position stamps do not increase")
    # A grid of about the samples' mean spacing, rounded to 10 ns.
    spacing = round(spacing, 8)
    h = half_width_s
    count = math.floor((t[-1] - t[0] - 2 * h) / spacing) + 1
    if count < 2:
        return None
    centre = t[0] + h + np.arange(count) * spacing
    # The samples within +-h of each grid point (a ragged window, padded).
    lo = np.searchsorted(t, centre - h, side="right")
    hi = np.searchsorted(t, centre + h, side="left")
    width = int((hi - lo).max())
    idx = lo[:, None] + np.arange(width)[None, :]
    inside = idx < hi[:, None]
    idx = np.minimum(idx, n - 1)
    u = (t[idx] - centre[:, None]) / h
    w = np.where(inside, (1.0 - u * u) ** 2, 0.0)
    # The normal equations from the weighted moments sum w u^p (p <= 2 degree)
    # and sum w u^p dy (p <= degree): each a sum over the window, no
    # (grid, width, degree + 1) products.
    dy = y[idx] - y[lo][:, None]
    moments = np.empty((count, 2 * degree + 1))
    aty = np.empty((count, degree + 1))
    wu = w
    for p in range(2 * degree + 1):
        if p:
            wu = wu * u
        moments[:, p] = wu.sum(axis=1)
        if p <= degree:
            aty[:, p] = np.einsum("gk,gk->g", wu, dy)
    ata = moments[:, np.add.outer(np.arange(degree + 1), np.arange(degree + 1))]
    # Known where both halves of the window hold samples, the window's
    # weight is at least half that of evenly spread samples, and no gap
    # inside it is longer than max_gap_s.
    gaps = np.diff(t) > max(2.5 * spacing, max_gap_s)
    gap_count = np.concatenate(([0], np.cumsum(gaps)))
    has_gap = gap_count[np.maximum(hi - 1, lo)] - gap_count[lo] > 0
    expected = (16.0 / 15.0) * h / spacing
    left = np.where(u < 0, w, 0.0).sum(axis=1)  # (w is 0 outside the window)
    right = np.where(u > 0, w, 0.0).sum(axis=1)
    ok = (~has_gap) & (left >= 0.25 * expected) & (right >= 0.25 * expected)
    acc = np.full(count, np.nan)
    if ok.any():
        coef = np.linalg.solve(ata[ok], aty[ok][..., None])[..., 0]
        acc[ok] = 2.0 * coef[:, 2] / (h * h)
    return Acceleration(float(centre[0]), spacing, acc, centre)


def local_acceleration(
    t: np.ndarray, y: np.ndarray, half_width_s: float, degree: int = 2, max_gap_s: float = 1e-3
) -> tuple[np.ndarray, np.ndarray]:
    """Second derivative of ``y(t)`` from local polynomials.

    At every point of a uniform grid of the samples' mean spacing, a
    polynomial of ``degree`` is fitted by weighted least squares to the
    samples within +-``half_width_s`` where they are (the AS5311's internal
    samples are 96 or 192 us apart, and late reads leave holes), with the
    biweight (1 - (dt / half_width_s)^2)^2. The weights fall smoothly to 0 at
    the window's edges, so the estimate moves smoothly from one point to the
    next (a hard-edged window jumps each time a sample enters or leaves). A
    centred fit is unbiased for any motion of degree up to ``degree`` (and
    ``degree`` + 1 when even) and does not shift the signal in time. A grid
    point whose window reaches past the samples or over a gap longer than
    2.5 mean spacings and ``max_gap_s`` (lost, late or flagged reads), or
    holds less than a quarter of the weight evenly spread samples would
    give on either side, gets none. Returns (times, accelerations) of the
    grid points that got one; ``t`` must increase.
    """
    acc = acceleration_grid(
        np.asarray(t, dtype=np.float64), np.asarray(y, dtype=np.float64), half_width_s, degree,
        max_gap_s,
    )  # fmt: skip
    if acc is None:
        return np.empty(0), np.empty(0)
    good = np.isfinite(acc.values)
    return acc.times[good], acc.values[good]


@functools.lru_cache(maxsize=8)
def acceleration_kernel(degree: int, points: int = 2001) -> tuple[np.ndarray, np.ndarray]:
    """The smoothing that :func:`local_acceleration` applies to the true
    acceleration, as a function of u = dt / half_width on [-1, 1].

    The local polynomial's second derivative is a weighted sum of positions,
    y''_est(t) = integral g(u) y(t + u h) du, with g of zero mean and zero
    first moment; integrated by parts twice this is integral G(u) y''(t + u h)
    du with G the second integral of g: a smooth bump on [-1, 1] whose area
    is 1. Returns (u, G(u)) on a fine grid."""
    u = np.linspace(-1.0, 1.0, points)
    w = (1.0 - u * u) ** 2
    powers = u[:, None] ** np.arange(degree + 1)
    du = u[1] - u[0]
    moments = (powers * w[:, None]).T @ powers * du
    g = 2.0 * np.linalg.solve(moments, (powers * w[:, None]).T)[2]
    first = np.concatenate(([0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * du)))
    second = np.concatenate(([0.0], np.cumsum(0.5 * (first[1:] + first[:-1]) * du)))
    return u, second


def smoothed_force(
    tf: np.ndarray, ff: np.ndarray, centres: np.ndarray, half_width_s: float, degree: int
) -> np.ndarray:
    """The force at the samples ``centres`` (indices into tf) smoothed as the
    position's acceleration is (:func:`acceleration_kernel`): the weights of
    the neighbours within +-half_width_s, normalised to a sum of 1, so that
    the model F = m (y'' + g) holds between the two smoothed signals exactly
    as between the raw ones (a smooth bump summed at 1 ms steps integrates a
    smooth force to far below its noise)."""
    return smoothing_matrix(tf, centres, half_width_s, degree) @ ff


def smoothing_matrix(
    tf: np.ndarray, centres: np.ndarray, half_width_s: float, degree: int
) -> np.ndarray:
    """The weights of :func:`smoothed_force` as a matrix (len(centres) x
    len(tf)): the smoothed forces are ``W @ ff``, and white force noise of
    sigma leaves them the covariance sigma^2 W W^T."""
    u, kernel = acceleration_kernel(degree)
    span = (math.ceil(half_width_s / float(np.median(np.diff(tf))))) + 1
    idx = centres[:, None] + np.arange(-span, span + 1)[None, :]
    inside = (idx >= 0) & (idx < len(tf))
    idx = np.clip(idx, 0, len(tf) - 1)
    x = (tf[idx] - tf[centres][:, None]) / half_width_s
    weight = np.interp(x, u, kernel, left=0.0, right=0.0) * inside
    weight /= weight.sum(axis=1, keepdims=True)
    flat = (np.arange(len(centres))[:, None] * len(tf) + idx).ravel()
    w = np.bincount(flat, weight.ravel(), minlength=len(centres) * len(tf))
    return w.reshape(len(centres), len(tf))


def hidden_steps(
    t: np.ndarray,
    r: np.ndarray,
    noise: float,
    *,
    half_width_s: float,
    degree: int,
    sigmas: float,
    phases: int = 4,
    most: int = 8,
) -> np.ndarray:
    """Times of steps in a force (friction reversing, a cable going slack)
    found in its raw residual ``r`` at samples ``t`` against the smoothed
    acceleration: there a step of D leaves D (H(t - ts) - C(t - ts)), C the
    cumulative of :func:`acceleration_kernel`, an odd pattern over
    +-half_width_s. Matched against that pattern (made blind to a local
    offset and slope, what the smoothing leaves of a smooth force) at
    ``phases`` points between each two samples, a step stands out of white
    noise ``noise`` by about 0.5 D / noise: it is found far below what the
    force's own differences show, and its neighbourhood can be left out
    (1 kHz samples cannot place a step within their interval the way the
    positions' acceleration does, so a step left in moves the fitted lag).
    The best matches beyond ``sigmas``, at least half_width_s apart."""
    if len(t) < 8 or not (math.isfinite(noise) and noise > 0):
        return np.empty(0)
    u, kernel = acceleration_kernel(degree)
    cumulative = np.concatenate(
        ([0.0], np.cumsum(0.5 * (kernel[1:] + kernel[:-1]) * (u[1] - u[0])))
    )
    cumulative /= cumulative[-1]
    frac = (np.arange(phases) + 0.5) / phases
    ts = (t[:-1, None] + np.diff(t)[:, None] * frac[None, :]).ravel()
    # Each candidate against the samples of a band around it (half again
    # the pattern's reach: the pattern's own support is |x| < 1 below).
    lo = np.searchsorted(t, ts - 1.5 * half_width_s)
    hi = np.searchsorted(t, ts + 1.5 * half_width_s, side="right")
    idx = lo[:, None] + np.arange(int((hi - lo).max()))[None, :]
    there = idx < len(t)
    idx = np.minimum(idx, len(t) - 1)
    x = (t[idx] - ts[:, None]) / half_width_s  # (candidates, band)
    near = (np.abs(x) < 1.0) & there
    pattern = np.where(near, (x > 0) - np.interp(x, u, cumulative), 0.0)
    # blind to a + b x over the pattern's support
    n1 = near.sum(axis=1)
    sx, sxx = (x * near).sum(axis=1), (x * x * near).sum(axis=1)
    sp, spx = pattern.sum(axis=1), (pattern * x).sum(axis=1)
    det = n1 * sxx - sx * sx
    with np.errstate(all="ignore"):
        b = (n1 * spx - sx * sp) / det
        a = (sp - b * sx) / n1
    pattern = np.where(near, pattern - a[:, None] - b[:, None] * x, 0.0)
    norm = np.sqrt(np.einsum("ck,ck->c", pattern, pattern))
    with np.errstate(all="ignore"):
        z = np.abs(np.einsum("ck,ck->c", pattern, r[idx])) / (noise * norm)
    z = np.where(np.isfinite(z) & (n1 >= 6), z, 0.0)
    found: list[float] = []
    while len(found) < most:
        k = int(np.argmax(z))
        if z[k] <= sigmas:
            break
        found.append(float(ts[k]))
        z[np.abs(ts - ts[k]) < half_width_s] = 0.0
    return np.array(sorted(found))
