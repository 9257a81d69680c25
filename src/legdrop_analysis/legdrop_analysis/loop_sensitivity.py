"""A work loop's two energies' derivatives with respect to its times, in closed form.

The uncertainty (:mod:`legdrop_analysis.uncertainty`) needs how the loading
work and the loop's integral move when touch-down, the loop's end, the
force stamps or the encoder's stamps move (the force lag, the encoder
clock's phase and rate). The loop is the trapezoid sum of F dc over the
knots of both signals (:func:`~legdrop_analysis.work_loop.merged_knots`):
no time enters it but through the values each signal takes at the other's
knots, by linear interpolation, and through the compression's and the
force's end points (compression 0 at touch-down, the lines through the last
two samples at the end, the force's line through its first samples when it
is extrapolated to touch-down). So moving the knots in time moves each
interpolated value by its segment's slope times the knot's motion against
the segment's ends, and the energies by their linear weights on the merged
knots' values (the same sums the finite differences take, without a
re-evaluation per step). A move so small that no sample enters or leaves
the contact is taken: the derivative of the loop the contact has.

Plain numpy, no ROS.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from legdrop_analysis.filters import moving_average
from legdrop_analysis.loop_weights import prefix_weights
from legdrop_analysis.touch_down import extrapolate_start, line_fit
from legdrop_analysis.work_loop import end_knots


def _segments(knots: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points ``at`` inside increasing ``knots``: the segment's first
    knot, the fraction along it and its span."""
    a = np.minimum(np.maximum(knots.searchsorted(at, side="right") - 1, 0), len(knots) - 2)
    span = knots[a + 1] - knots[a]
    return a, (at - knots[a]) / span, span


class LoopSensitivity:
    """d (E_loading, end integral) for moved times of one contact's loop.

    Built with the arguments of :func:`~legdrop_analysis.work_loop.compute_work_loop`
    (stamps increasing); :meth:`derivative` takes the motion of each time
    per unit of the parameter moved. ``ok`` is False when the loop's knots
    are not distinct (a force stamp on an encoder stamp): the caller then
    differences the energies instead.
    """

    def __init__(
        self, te: np.ndarray, ye: np.ndarray, tf: np.ndarray, ff: np.ndarray, *,
        t_td: float, y_td: float, t_end: float, lifted_off: bool, encoder_span: int,
        force_span: int, force_touch_down: float | None, n_extrapolate: int = 3,
    ) -> None:  # fmt: skip
        e0, e1 = int(te.searchsorted(t_td, side="right")), int(te.searchsorted(t_end, "left"))
        f0, f1 = int(tf.searchsorted(t_td, side="right")), int(tf.searchsorted(t_end, "left"))
        self.te, self.tf = te[e0:e1], tf[f0:f1]
        self.t_td, self.lifted_off = t_td, lifted_off
        te, tf = self.te, self.tf
        self.ok = len(te) >= 2 and len(tf) >= 1 and bool(np.all(np.diff(te) > 0))
        self.ok = self.ok and bool(np.all(np.diff(tf) > 0))
        if not self.ok:
            return
        ce = y_td - moving_average(ye[e0:e1], encoder_span)
        fs = moving_average(ff[f0:f1], force_span)
        # the force's line to touch-down: its slope moves its value there
        self.f_td_slope = 0.0
        if force_touch_down is None:
            f_td = extrapolate_start(tf, fs, t_td, n_extrapolate)
            if min(len(tf), n_extrapolate) > 1:
                self.f_td_slope = line_fit(tf[:n_extrapolate] - t_td, fs[:n_extrapolate])[0]
        else:
            f_td = float(force_touch_down)
        ct, cv, ft, fv = end_knots(
            te, ce, tf, fs, t_touch_down=t_td, f_td=f_td, t_end=t_end, lifted_off=lifted_off
        )
        pos = te.searchsorted(tf)
        if (te[np.minimum(pos, len(te) - 1)] == tf).any():
            self.ok = False
            return
        self.at_f = pos + np.arange(1, len(tf) + 1)
        self.at_e = tf.searchsorted(te) + np.arange(1, len(te) + 1)
        n = len(te) + len(tf) + 2
        c, f = np.empty(n), np.empty(n)
        c[0], c[-1], f[0], f[-1] = cv[0], cv[-1], fv[0], fv[-1]
        # each signal's values at the other's knots, and where they come from
        self.seg_f = _segments(ft, te)  # the force at the encoder's knots
        self.seg_c = _segments(ct, tf)  # the compression at the force's knots
        a, lam, _ = self.seg_f
        c[self.at_e], f[self.at_e] = cv[1:-1], fv[a] + (fv[a + 1] - fv[a]) * lam
        a, lam, _ = self.seg_c
        c[self.at_f], f[self.at_f] = cv[a] + (cv[a + 1] - cv[a]) * lam, fv[1:-1]
        self.slope_f = np.diff(fv)[self.seg_f[0]] / self.seg_f[2]
        self.slope_c = np.diff(cv)[self.seg_c[0]] / self.seg_c[2]
        # the ends' lines (compression always, force without a lift-off)
        self.end_c = ((ce[-1] - ce[-2]) / (te[-1] - te[-2]), (t_end - te[-1]) / (te[-1] - te[-2]))
        self.end_f = 0.0
        if not lifted_off and len(fs) > 1:
            self.end_f = float((fs[-1] - fs[-2]) / (tf[-1] - tf[-2]))
        k_ms = int(np.argmax(c))
        w = [prefix_weights(c, f, k_ms), prefix_weights(c, f, n - 1 if lifted_off else k_ms)]
        self.w_f = np.stack([wf for wf, _ in w], axis=1)  # (knots, the two energies)
        self.w_c = np.stack([wc for _, wc in w], axis=1)
        # the knots whose value is read off a segment that ends at touch-down or
        # at the end (whose motion differs): the rest move with the stamps alone
        a_f, a_c = self.seg_f[0], self.seg_c[0]
        self.edge_e = np.flatnonzero((a_f == 0) | (a_f == len(ft) - 2))
        self.edge_f = np.flatnonzero((a_c == 0) | (a_c == len(ct) - 2))
        inner_e, inner_f = np.ones(len(te), bool), np.ones(len(tf), bool)
        inner_e[self.edge_e], inner_f[self.edge_f] = False, False
        self.force_at_e = self.w_f[self.at_e] * (self.slope_f * inner_e)[:, None]
        self.comp_at_f = self.w_c[self.at_f] * (self.slope_c * inner_f)[:, None]
        self.inner_c = np.minimum(np.maximum(a_c, 1), len(te) - 1)  # (a stamp for every knot)
        self.y_weight = self.w_c[1:].sum(axis=0)  # (every compression but touch-down's 0)

    def derivative(
        self, *, encoder: float | np.ndarray = 0.0, force: float = 0.0, touch_down: float = 0.0,
        y_touch_down: float = 0.0, end: float = 0.0,
    ) -> np.ndarray:  # fmt: skip
        """d (E_loading, end integral) / dp when the encoder stamps move by
        ``encoder`` (a number, or one per stamp of :attr:`te`), the force
        stamps by ``force``, touch-down by ``touch_down`` (its height by
        ``y_touch_down``) and the end by ``end``, each per unit of p."""
        motion = {
            "encoder": encoder, "force": force, "touch_down": touch_down,
            "y_touch_down": y_touch_down, "end": end,
        }  # fmt: skip
        return self.derivatives({"p": motion})["p"]

    def derivatives(self, motions: dict[str, dict[str, Any]]) -> dict[str, np.ndarray]:
        """:meth:`derivative` of each named motion (its keyword arguments), all
        in one pass (a column each)."""
        names = list(motions)
        m, n_e, n_f = len(names), len(self.te), len(self.tf)

        def column(key: str) -> np.ndarray:
            return np.array([float(motions[k].get(key, 0.0)) for k in names])

        force, td, y, end = (
            column("force"),
            column("touch_down"),
            column("y_touch_down"),
            column("end"),
        )
        de = np.empty((n_e, m))
        for i, k in enumerate(names):
            de[:, i] = motions[k].get("encoder", 0.0)
        c_slope, alpha = self.end_c
        dc_end = y + c_slope * ((end - de[-1]) - alpha * (de[-1] - de[-2]))
        df_end = self.end_f * (end - force)  # (the force stamps move alike)
        df_td = self.f_td_slope * (td - force)
        # inside: the force at an encoder knot moves by its slope times the knot's
        # motion against the force stamps', the compression at a force knot by its
        # slope times the force stamp's motion against the two encoder knots'
        a, lam = self.inner_c, self.seg_c[1][:, None]
        at_f = force - (1 - lam) * de[a - 1] - lam * de[a]
        out = self.force_at_e.T @ (de - force) + self.comp_at_f.T @ at_f
        out += np.outer(self.y_weight, y)
        # the knots next to touch-down and the end, as their interpolation reads them
        d_ct = np.vstack((td, de, end))
        d_cv = np.vstack((np.zeros(m), np.broadcast_to(y, (n_e, m)), dc_end))
        d_ft = np.vstack((td, np.broadcast_to(force, (n_f, m)), end))
        d_fv = np.zeros((n_f + 2, m))
        d_fv[0], d_fv[-1] = df_td, df_end
        i = self.edge_e
        a, lam = self.seg_f[0][i], self.seg_f[1][i][:, None]
        df = (
            d_fv[a] * (1 - lam) + d_fv[a + 1] * lam
            + self.slope_f[i][:, None] * ((de[i] - d_ft[a]) - lam * (d_ft[a + 1] - d_ft[a]))
        )  # fmt: skip
        out += self.w_f[self.at_e[i]].T @ df
        i = self.edge_f
        a, lam = self.seg_c[0][i], self.seg_c[1][i][:, None]
        dc = (
            d_cv[a] * (1 - lam) + d_cv[a + 1] * lam
            + self.slope_c[i][:, None] * ((force - d_ct[a]) - lam * (d_ct[a + 1] - d_ct[a]))
        )  # fmt: skip
        out += self.w_c[self.at_f[i]].T @ (dc - y)  # (y counted with every knot's)
        out += np.outer(self.w_f[0], df_td) + np.outer(self.w_f[-1], df_end)
        out += np.outer(self.w_c[-1], dc_end - y)
        out = out.T
        return {k: out[i] for i, k in enumerate(names)}
