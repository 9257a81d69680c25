"""How much each sample weighs in a work loop's energies: the loop's linear weights.

:func:`legdrop_analysis.work_loop.compute_work_loop` is, for fixed touch-down
and lift-off, a linear function of the force samples (moving average,
extrapolation to touch-down, linear interpolation onto the merged time base,
trapezoids) and, separately, of the position samples. :func:`loop_weights`
gives those weights: the derivative of the loading work and of the whole
loop's integral with respect to every force and position sample inside the
contact, so that white noise of RMS sigma on one stream moves the energies
by sigma * sqrt(sum of squared weights) (:mod:`legdrop_analysis.uncertainty`).
Each step below mirrors one step of ``compute_work_loop``; the tests check
the weights against finite differences of that function.

Plain numpy, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from legdrop_analysis.work_loop import merged_knots


@dataclass(frozen=True)
class LoopWeights:
    """d(E_loading, end integral)/d sample, one row per sample inside the contact.

    ``force``: (n_f, 2) against the raw force samples ``t_force[force_index]``;
    ``position``: (n_e, 2) against the raw positions ``t_enc[position_index]``
    (compression counts positive: a higher position lowers the compression).
    Column 0 is the loading work (touch-down to mid-stance), column 1 the
    integral to the loop's end (E_effective when the leg lifted off).
    ``mid_stance``: index of mid-stance on the merged time base ``t``, and
    ``compression_rate``: dc/dt at the force knots (``force_knot_t``), the
    knots' values ``force_knot_n`` (touch-down, samples, end).
    """

    force: np.ndarray
    force_index: np.ndarray
    position: np.ndarray
    position_index: np.ndarray
    t: np.ndarray
    mid_stance: int
    force_knot_t: np.ndarray
    force_knot_n: np.ndarray
    compression_rate: np.ndarray


def moving_average_transpose(w: np.ndarray, span: int) -> np.ndarray:
    """The transpose of :func:`legdrop_analysis.filters.moving_average`
    applied to ``w``: the weights on the raw samples of weights on the
    smoothed ones (same edge rule: windows shrink symmetrically)."""
    w = np.asarray(w, dtype=np.float64)
    n = len(w)
    half = (int(span) - 1) // 2
    if n == 0 or half == 0:
        return w.copy()
    k = np.arange(n)
    h = np.minimum(np.minimum(k, n - 1 - k), half)
    share = w / (2 * h + 1)
    d = np.bincount(k - h, share, minlength=n + 1) - np.bincount(k + h + 1, share, minlength=n + 1)
    return np.cumsum(d)[:n]


def _interp_transpose(t: np.ndarray, knots: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Transpose of np.interp(t, knots, values): weights on the knot values."""
    j = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
    span = knots[j + 1] - knots[j]
    frac = np.where(span > 0, (t - knots[j]) / np.where(span > 0, span, 1.0), 0.0)
    n = len(knots)
    out = np.empty((n, *w.shape[1:]))
    for col in range(w.shape[1]):
        out[:, col] = np.bincount(j, w[:, col] * (1.0 - frac), minlength=n)
        out[:, col] += np.bincount(j + 1, w[:, col] * frac, minlength=n)
    return out


def _line_at(x: np.ndarray) -> np.ndarray:
    """Weights of the least-squares line's value at x = 0 on the points' values."""
    if len(x) == 1:
        return np.ones(1)
    # intercept = sum_i (Sxx - Sx x_i) y_i / (n Sxx - Sx^2)
    sx, sxx = float(x.sum()), float(x @ x)
    return (sxx - sx * x) / (len(x) * sxx - sx * sx)


def _gradient(f: np.ndarray, x: np.ndarray) -> np.ndarray:
    """np.gradient(f, x) for knots ``x`` that are not evenly spaced: second
    order inside, first order at the ends (its formula, without its
    generality; evenly spaced knots differ by rounding only)."""
    dx = np.diff(x)
    dx1, dx2 = dx[:-1], dx[1:]
    out = np.empty(len(f))
    out[1:-1] = (
        -dx2 / (dx1 * (dx1 + dx2)) * f[:-2]
        + (dx2 - dx1) / (dx1 * dx2) * f[1:-1]
        + dx1 / (dx2 * (dx1 + dx2)) * f[2:]
    )
    out[0] = (f[1] - f[0]) / dx[0]
    out[-1] = (f[-1] - f[-2]) / dx[-1]
    return out


def prefix_weights(c: np.ndarray, f: np.ndarray, stop: int) -> tuple[np.ndarray, np.ndarray]:
    """d/df and d/dc of sum_{k < stop} (f_k + f_{k+1}) / 2 * (c_{k+1} - c_k)."""
    n = len(c)
    wf, wc = np.zeros(n), np.zeros(n)
    if stop <= 0:
        return wf, wc
    dc = np.diff(c[: stop + 1])
    fm = 0.5 * (f[:stop] + f[1 : stop + 1])
    wf[:stop] += 0.5 * dc
    wf[1 : stop + 1] += 0.5 * dc
    wc[:stop] -= fm
    wc[1 : stop + 1] += fm
    return wf, wc


def loop_weights(
    t_enc: np.ndarray,
    y_enc: np.ndarray,
    t_force: np.ndarray,
    f_force: np.ndarray,
    *,
    t_touch_down: float,
    y_touch_down: float,
    t_end: float,
    lifted_off: bool,
    encoder_span: int,
    force_span: int,
    n_extrapolate: int = 3,
    force_touch_down: float | None = None,
) -> LoopWeights:
    """The weights of the loop :func:`~legdrop_analysis.work_loop.compute_work_loop`
    computes from the same arguments (see the module doc).

    Past 80 lines because it follows compute_work_loop step by step (one time base, each
    side of touch-down and lift-off), so the two read side by side."""
    from legdrop_analysis.filters import moving_average

    t_enc = np.asarray(t_enc, dtype=np.float64)
    t_force = np.asarray(t_force, dtype=np.float64)
    ie = np.flatnonzero((t_enc > t_touch_down) & (t_enc < t_end))
    jf = np.flatnonzero((t_force > t_touch_down) & (t_force < t_end))
    te, tf = t_enc[ie], t_force[jf]
    ce = y_touch_down - moving_average(np.asarray(y_enc, dtype=np.float64)[ie], encoder_span)
    fs = moving_average(np.asarray(f_force, dtype=np.float64)[jf], force_span)
    line0 = _line_at(tf[:n_extrapolate] - t_touch_down)
    f_td = (
        float(force_touch_down) if force_touch_down is not None else float(line0 @ fs[: len(line0)])
    )
    alpha = (t_end - te[-1]) / (te[-1] - te[-2])
    c_end = float(ce[-1] + alpha * (ce[-1] - ce[-2]))
    if lifted_off:
        f_end, beta = 0.0, None
    elif len(fs) == 1:
        f_end, beta = float(fs[-1]), 0.0
    else:
        beta = (t_end - tf[-1]) / (tf[-1] - tf[-2])
        f_end = float(fs[-1] + beta * (fs[-1] - fs[-2]))
    ct = np.concatenate(([t_touch_down], te, [t_end]))
    cv = np.concatenate(([0.0], ce, [c_end]))
    ft = np.concatenate(([t_touch_down], tf, [t_end]))
    fv = np.concatenate(([f_td], fs, [f_end]))
    t, c, f = merged_knots(ct, cv, ft, fv)
    k_ms = int(np.argmax(c))
    wf = np.zeros((len(t), 2))
    wc = np.zeros((len(t), 2))
    for col, stop in enumerate((k_ms, len(t) - 1)):
        wf[:, col], wc[:, col] = prefix_weights(c, f, stop)
    # onto the knots of each signal
    wfv = _interp_transpose(t, ft, wf)
    wcv = _interp_transpose(t, ct, wc)
    # force knots -> smoothed samples (touch-down's and the end's extrapolations)
    wfs = wfv[1:-1].copy()
    if force_touch_down is None:
        wfs[: len(line0)] += line0[:, None] * wfv[0][None, :]
    if beta is not None and len(fs) > 1:
        wfs[-1] += (1.0 + beta) * wfv[-1]
        wfs[-2] -= beta * wfv[-1]
    elif beta is not None:
        wfs[-1] += wfv[-1]
    # position knots -> compression samples (c at the end extrapolated)
    wce = wcv[1:-1].copy()
    wce[-1] += (1.0 + alpha) * wcv[-1]
    wce[-2] -= alpha * wcv[-1]
    force = np.column_stack([moving_average_transpose(wfs[:, k], force_span) for k in range(2)])
    position = -np.column_stack(
        [moving_average_transpose(wce[:, k], encoder_span) for k in range(2)]
    )
    rate = _gradient(cv, ct) if len(ct) > 2 else np.zeros(len(ct))
    return LoopWeights(
        force=force,
        force_index=jf,
        position=position,
        position_index=ie,
        t=t,
        mid_stance=k_ms,
        force_knot_t=ft,
        force_knot_n=fv,
        compression_rate=np.interp(ft, ct, rate),
    )
