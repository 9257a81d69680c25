"""A work loop's two energies, re-evaluated cheaply with its ends and stamps moved.

The uncertainty (:mod:`legdrop_analysis.uncertainty`) takes the energies'
changes with touch-down, lift-off, the force stamps and the encoder's clock
in closed form (:mod:`legdrop_analysis.loop_sensitivity`); where that cannot
tell (a force stamp on an encoder stamp) it moves them by a few microseconds
and differences the energies. :class:`LoopEnergies` gives the two energies
:func:`~legdrop_analysis.work_loop.compute_work_loop` gives (the loading
work and the integral to the loop's end) by the same arithmetic on the same
numbers, so the same bits, without the figures and arrays a loop carries,
and reuses the filtered samples while the same samples stay inside the
contact (a shift of microseconds rarely moves one across an end).

Plain numpy, no ROS.
"""

from __future__ import annotations

import numpy as np

from legdrop_analysis.filters import moving_average
from legdrop_analysis.touch_down import extrapolate_start
from legdrop_analysis.work_loop import (
    WorkLoopError,
    compute_work_loop,
    end_knots,
    merged_knots,
)


def _increasing(t: np.ndarray) -> bool:
    return len(t) < 2 or bool(np.all(t[1:] > t[:-1]))


class LoopEnergies:
    """(E_loading, end integral) of one contact's loop for moved ends and stamps.

    Built with the contact's samples and the loop's fixed settings; called
    with the stamps (``te``, ``tf``: the contact's own or moved copies that
    keep their order), touch-down (``t_td``, ``y_td``) and ``t_end``. Returns
    NaNs where compute_work_loop raises :class:`WorkLoopError`. Stamps that
    do not increase are handed to compute_work_loop itself.
    """

    def __init__(
        self,
        ye: np.ndarray,
        ff: np.ndarray,
        *,
        te: np.ndarray,
        tf: np.ndarray,
        lifted_off: bool,
        encoder_span: int,
        force_span: int,
        force_touch_down: float | None,
        n_extrapolate: int = 3,
    ) -> None:
        self.ye = np.asarray(ye, dtype=np.float64)
        self.ff = np.asarray(ff, dtype=np.float64)
        self.lifted_off = lifted_off
        self.encoder_span = encoder_span
        self.force_span = force_span
        self.force_touch_down = force_touch_down
        self.n_extrapolate = n_extrapolate
        self._te, self._tf = te, tf
        self._ordered = _increasing(np.asarray(te)) and _increasing(np.asarray(tf))
        self._ye_filtered: dict[tuple[int, int], np.ndarray] = {}
        self._ff_filtered: dict[tuple[int, int], np.ndarray] = {}

    def __call__(
        self, te: np.ndarray, tf: np.ndarray, t_td: float, y_td: float, t_end: float
    ) -> np.ndarray:
        try:
            if not self._ordered:
                return self._full(te, tf, t_td, y_td, t_end)
            return self._energies(te, tf, t_td, y_td, t_end)
        except WorkLoopError:
            return np.full(2, np.nan)

    def _full(
        self, te: np.ndarray, tf: np.ndarray, t_td: float, y_td: float, t_end: float
    ) -> np.ndarray:
        lp = compute_work_loop(
            te, self.ye, tf, self.ff, t_touch_down=t_td, y_touch_down=y_td, t_end=t_end,
            lifted_off=self.lifted_off, encoder_span=self.encoder_span,
            force_span=self.force_span, n_extrapolate=self.n_extrapolate,
            force_touch_down=self.force_touch_down,
        )  # fmt: skip
        end = lp.e_effective_j if lp.e_effective_j is not None else lp.e_loading_j
        return np.array([lp.e_loading_j, end])

    def _energies(
        self, te_all: np.ndarray, tf_all: np.ndarray, t_td: float, y_td: float, t_end: float
    ) -> np.ndarray:
        """compute_work_loop's steps, in its order (see there), on sorted stamps."""
        if not t_end > t_td:
            raise WorkLoopError(f"contact ends ({t_end}) before it starts ({t_td})")
        # the samples strictly inside (t_td, t_end), as compute_work_loop takes them
        e0 = int(te_all.searchsorted(t_td, side="right"))
        e1 = int(te_all.searchsorted(t_end, side="left"))
        f0 = int(tf_all.searchsorted(t_td, side="right"))
        f1 = int(tf_all.searchsorted(t_end, side="left"))
        te, tf = te_all[e0:e1], tf_all[f0:f1]
        if len(te) < 2:
            raise WorkLoopError(f"only {len(te)} position sample(s) inside the contact")
        if len(tf) < 1:
            raise WorkLoopError("no force sample inside the contact")
        ys = self._ye_filtered.get((e0, e1))
        if ys is None:
            ys = self._ye_filtered[(e0, e1)] = moving_average(self.ye[e0:e1], self.encoder_span)
        fs = self._ff_filtered.get((f0, f1))
        if fs is None:
            fs = self._ff_filtered[(f0, f1)] = moving_average(self.ff[f0:f1], self.force_span)
        ce = y_td - ys
        if self.force_touch_down is None:
            f_td = extrapolate_start(tf, fs, t_td, self.n_extrapolate)
        else:
            f_td = float(self.force_touch_down)
        ct, cv, ft, fv = end_knots(
            te, ce, tf, fs, t_touch_down=t_td, f_td=f_td, t_end=t_end, lifted_off=self.lifted_off
        )
        # (the contact's own stamps were checked; moved ones are checked there)
        same = te_all is self._te and tf_all is self._tf
        _, c, f = merged_knots(ct, cv, ft, fv, increasing=same)
        # integrate_f_dc's cumulative sum, read at mid-stance and at the end
        work = np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(c))
        k_ms = int(np.argmax(c))
        loading = float(work[k_ms - 1]) if k_ms > 0 else 0.0
        end = float(work[-1]) if self.lifted_off else loading
        return np.array([loading, end])
