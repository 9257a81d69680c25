"""Work-loop energies of one contact (DESIGN.md 2).

Sign conventions (docs/analysis.md, "The figures of a contact"):

- compression c(t) = y_TD - y(t): hip height at touch-down minus hip height,
  positive when the leg is shorter than at touch-down;
- E_effective = integral of F dc from touch-down to lift-off, the area the
  loop encloses; positive when the leg lost energy (loading positive);
- E_loading = integral of F dc from touch-down to mid-stance (> 0);
- E_return = -(integral of F dc from mid-stance to lift-off), the energy the
  spring gave back, reported as a positive number, so that
  E_effective = E_loading - E_return.

Time base: the filtered position and the filtered force are each a
piecewise-linear function of their own stamps. The loop is evaluated on the
union of the encoder stamps, the force stamps inside the contact and the
exact end points t_TD and t_LO: c is interpolated at the force stamps and F
at the encoder stamps. The integral is then the exact integral of F dc of the
two piecewise-linear signals (trapezoids between merged knots).

End points: c(t_TD) = 0 by definition, and the force at t_TD is its right
limit, extrapolated back from the first contact samples (a damper's step is
not averaged with the zero before it). At lift-off the force is zero and c
is extrapolated from the last contact position samples (less than one
encoder period away).

Each side of touch-down and lift-off is filtered on its own
(:func:`legdrop_analysis.filters.moving_average`): only samples inside the
contact enter the contact's filter.

Plain numpy, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from legdrop_analysis.filters import moving_average
from legdrop_analysis.touch_down import extrapolate_start

G = 9.81


class WorkLoopError(ValueError):
    """A contact that does not hold enough samples for a work loop."""


@dataclass
class WorkLoop:
    """One contact's work loop and its figures.

    Arrays on the merged time base: ``t`` (stamps), ``compression_m``,
    ``force_n``. ``lifted_off`` False means the loop ends at ``t[-1]``
    without lift-off (then e_effective_j and e_return_j are None).
    ``raw_t_position``, ``raw_compression_m`` and ``raw_t_force``,
    ``raw_force_n``: the good samples inside the contact before any filter,
    each at its own time (the damper fit takes speeds from them).
    """

    t: np.ndarray
    compression_m: np.ndarray
    force_n: np.ndarray
    t_touch_down: float
    t_mid_stance: float
    t_end: float
    lifted_off: bool
    e_loading_j: float
    e_effective_j: float | None
    e_return_j: float | None
    max_compression_m: float
    compression_end_m: float
    peak_force_n: float
    t_peak_force: float
    impulse_n_s: float
    force_touch_down_n: float
    raw_t_position: np.ndarray | None = None
    raw_compression_m: np.ndarray | None = None
    raw_t_force: np.ndarray | None = None
    raw_force_n: np.ndarray | None = None

    def table(self) -> np.ndarray:
        """The M x 2 table of legdrop/work_loop: compression_m, force_n."""
        return np.column_stack((self.compression_m, self.force_n))


def integrate_f_dc(compression: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Cumulative integral of F dc with trapezoids (first value 0)."""
    c = np.asarray(compression, dtype=np.float64)
    f = np.asarray(force, dtype=np.float64)
    out = np.zeros(len(c))
    if len(c) > 1:
        out[1:] = np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(c))
    return out


def loop_area(compression: np.ndarray, force: np.ndarray) -> float:
    """Integral of F dc along the given path (trapezoids)."""
    c = np.asarray(compression, dtype=np.float64)
    f = np.asarray(force, dtype=np.float64)
    if len(c) < 2:
        return 0.0
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(c)))


def merged_knots(
    ct: np.ndarray, cv: np.ndarray, ft: np.ndarray, fv: np.ndarray, *, increasing: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both piecewise-linear signals on the union of their knots: (t, c, f)
    as ``t = np.union1d(ct, ft)``, ``np.interp(t, ct, cv)``, ``np.interp(t,
    ft, fv)`` give them, to the bit. ``ct`` and ``ft`` increase and share
    their first and last knot (touch-down and the end); each signal is read
    off its own knots and interpolated only at the other's (np.interp
    returns a knot's value exactly there). ``increasing``: the caller knows
    that each strictly increases (else it is checked)."""
    te, tf = ct[1:-1], ft[1:-1]
    pos = te.searchsorted(tf)
    if not (increasing or (np.all(ct[1:] > ct[:-1]) and np.all(ft[1:] > ft[:-1]))) or (
        len(te) and len(tf) and (te[np.minimum(pos, len(te) - 1)] == tf).any()
    ):
        t = np.union1d(ct, ft)  # a force stamp on an encoder stamp, or repeated stamps
        return t, np.interp(t, ct, cv), np.interp(t, ft, fv)
    n = len(te) + len(tf) + 2
    # where each signal's inner knots go: after the other's before them
    at_f = pos + np.arange(1, len(tf) + 1)
    at_e = tf.searchsorted(te) + np.arange(1, len(te) + 1)
    c = np.empty(n)
    f = np.empty(n)
    c[0], c[-1], f[0], f[-1] = cv[0], cv[-1], fv[0], fv[-1]
    c[at_e], c[at_f] = cv[1:-1], np.interp(tf, ct, cv)
    f[at_e], f[at_f] = np.interp(te, ft, fv), fv[1:-1]
    t = np.empty(n)
    t[0], t[-1] = ct[0], ct[-1]
    t[at_e], t[at_f] = te, tf
    return t, c, f


def end_knots(
    te: np.ndarray, ce: np.ndarray, tf: np.ndarray, fs: np.ndarray, *,
    t_touch_down: float, f_td: float, t_end: float, lifted_off: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Each signal's knots with the contact's end points (times and values of
    the compression, then of the force): compression 0 and the force's right
    limit ``f_td`` at touch-down; at ``t_end`` the compression on the line
    through its last two samples and the force 0 after a lift-off, else on
    the line through its last two."""
    slope_end = (ce[-1] - ce[-2]) / (te[-1] - te[-2])
    c_end = float(ce[-1] + slope_end * (t_end - te[-1]))
    if lifted_off:
        f_end = 0.0
    else:
        f_end = (
            float(fs[-1])
            if len(fs) == 1
            else float(fs[-1] + (fs[-1] - fs[-2]) / (tf[-1] - tf[-2]) * (t_end - tf[-1]))
        )
    ct = np.concatenate(([t_touch_down], te, [t_end]))
    cv = np.concatenate(([0.0], ce, [c_end]))
    ft = np.concatenate(([t_touch_down], tf, [t_end]))
    fv = np.concatenate(([f_td], fs, [f_end]))
    return ct, cv, ft, fv


def compute_work_loop(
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
) -> WorkLoop:
    """The work loop of a contact from touch-down to ``t_end``.

    ``t_enc, y_enc`` and ``t_force, f_force``: raw good samples (any window
    that covers the contact; samples outside (t_TD, t_end) are ignored).
    ``t_end`` is the lift-off time when ``lifted_off``, else the end of the
    part of the contact to analyse (no lift-off). ``force_touch_down``: the
    force's right limit at touch-down when it is known (0 for a force that
    rises from zero there); by default it is extrapolated back from the
    first ``n_extrapolate`` contact samples (a damper's step).

    Past 80 lines because its steps (one time base, each side of touch-down and lift-off
    filtered on its own, the integral) share their arrays."""
    t_enc = np.asarray(t_enc, dtype=np.float64)
    y_enc = np.asarray(y_enc, dtype=np.float64)
    t_force = np.asarray(t_force, dtype=np.float64)
    f_force = np.asarray(f_force, dtype=np.float64)
    if not t_end > t_touch_down:
        raise WorkLoopError(f"contact ends ({t_end}) before it starts ({t_touch_down})")
    inside_e = (t_enc > t_touch_down) & (t_enc < t_end)
    inside_f = (t_force > t_touch_down) & (t_force < t_end)
    te, ye = t_enc[inside_e], y_enc[inside_e]
    tf, ff = t_force[inside_f], f_force[inside_f]
    if len(te) < 2:
        raise WorkLoopError(f"only {len(te)} position sample(s) inside the contact")
    if len(tf) < 1:
        raise WorkLoopError("no force sample inside the contact")

    ce = y_touch_down - moving_average(ye, encoder_span)
    fs = moving_average(ff, force_span)
    if force_touch_down is None:
        f_td = extrapolate_start(tf, fs, t_touch_down, n_extrapolate)
    else:
        f_td = float(force_touch_down)
    ct, cv, ft, fv = end_knots(
        te, ce, tf, fs, t_touch_down=t_touch_down, f_td=f_td, t_end=t_end, lifted_off=lifted_off
    )
    c_end = float(cv[-1])
    # Merged time base (stamps of both streams are distinct in practice;
    # an exact coincidence is one knot).
    t, c, f = merged_knots(ct, cv, ft, fv)

    work = integrate_f_dc(c, f)
    k_ms = int(np.argmax(c))
    e_loading = float(work[k_ms])
    t_ms = float(t[k_ms])
    max_c = float(c[k_ms])
    # (the knots are 125 us apart at most: the sample maximum is within
    # 0.1 um of the true one at the bench's accelerations)
    if lifted_off:
        e_eff: float | None = float(work[-1])
        e_ret: float | None = float(e_loading - work[-1])
    else:
        e_eff = e_ret = None
    k_pk = int(np.argmax(f))
    impulse = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))
    return WorkLoop(
        t=t,
        compression_m=c,
        force_n=f,
        t_touch_down=float(t_touch_down),
        t_mid_stance=t_ms,
        t_end=float(t_end),
        lifted_off=lifted_off,
        e_loading_j=e_loading,
        e_effective_j=e_eff,
        e_return_j=e_ret,
        max_compression_m=max_c,
        compression_end_m=c_end,
        peak_force_n=float(f[k_pk]),
        t_peak_force=float(t[k_pk]),
        impulse_n_s=impulse,
        force_touch_down_n=f_td,
        raw_t_position=te,
        raw_compression_m=y_touch_down - ye,
        raw_t_force=tf,
        raw_force_n=ff,
    )
