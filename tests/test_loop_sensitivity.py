"""The work loop's derivatives with respect to its times, against differences of the loop.

legdrop_analysis.loop_sensitivity gives in closed form how the two energies
move with touch-down, the end, the force stamps and the encoder stamps;
here they are checked against central differences of compute_work_loop
itself, on stamps near zero (where float stamps resolve a step of 10 ns,
so that the differences are exact to many digits) and on steps that move
no sample across an end.
"""

from __future__ import annotations

import numpy as np
import pytest
from analytic_drops import contact_arrays

from legdrop_analysis.loop_sensitivity import LoopSensitivity
from legdrop_analysis.work_loop import compute_work_loop

H = 1e-8  # s (or a stretch of 1e-8)


@pytest.mark.parametrize(("lifted", "f_td"), [(True, None), (True, 0.0), (False, None)])
def test_time_derivatives_are_the_loops_own(lifted, f_td):
    te, ye, tf, ff = contact_arrays(3)
    t_td, y_td, v_td, t_end, t_ref = 2e-5, 0.3, -1.5, 0.0701, 0.004
    spans = {"encoder_span": 9, "force_span": 3}

    def energies(te_m, tf_m, t_td_m, y_td_m, t_end_m):
        lp = compute_work_loop(
            te_m, ye, tf_m, ff, t_touch_down=t_td_m, y_touch_down=y_td_m, t_end=t_end_m,
            lifted_off=lifted, force_touch_down=f_td, **spans,
        )  # fmt: skip
        end = lp.e_effective_j if lifted else lp.e_loading_j
        return np.array([lp.e_loading_j, end])

    closed = LoopSensitivity(
        te, ye, tf, ff, t_td=t_td, y_td=y_td, t_end=t_end, lifted_off=lifted,
        force_touch_down=f_td, **spans,
    )  # fmt: skip
    assert closed.ok
    # each motion: (the arguments moved by h, the closed form's motion)
    motions = {
        "end": (lambda h: (te, tf, t_td, y_td, t_end + h), {"end": 1.0}),
        "touch-down along the flight": (
            lambda h: (te, tf, t_td + h, y_td + v_td * h, t_end),
            {"touch_down": 1.0, "y_touch_down": v_td},
        ),
        "force stamps and the end": (
            lambda h: (te, tf - h, t_td, y_td, t_end - h),
            {"force": -1.0, "end": -1.0},
        ),
        "encoder stamps and touch-down": (
            lambda h: (te + h, tf, t_td + h, y_td, t_end),
            {"encoder": 1.0, "touch_down": 1.0},
        ),
        "encoder clock stretched": (
            lambda h: (te + (te - t_ref) * h, tf, t_td, y_td, t_end),
            {"encoder": closed.te - t_ref},
        ),
    }
    for name, (moved, motion) in motions.items():
        central = (energies(*moved(H)) - energies(*moved(-H))) / (2 * H)
        got = closed.derivative(**motion)
        assert got == pytest.approx(central, rel=1e-5, abs=1e-6), name


def test_knots_that_coincide_are_left_to_the_differences():
    """A force stamp on an encoder stamp: the closed form says it cannot tell."""
    te, ye, tf, ff = contact_arrays(3)
    tf = tf.copy()
    tf[20] = te[np.searchsorted(te, tf[20])]
    closed = LoopSensitivity(
        te, ye, tf, ff, t_td=2e-5, y_td=0.3, t_end=0.0701, lifted_off=True,
        encoder_span=9, force_span=3, force_touch_down=None,
    )  # fmt: skip
    assert not closed.ok
