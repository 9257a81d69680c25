"""Pole-pair steps of the encoder after a read stall: checked against the flight parabola.

The AS5311 gives the position inside one 2 mm pole pair; the reader counts
the wraps, and after a read stall it chooses the count from the motion
before the stall (legdrop_daq.encoder.as5311.Unwrapper). When that choice is
in doubt (a stall long enough for a touch-down to have come during it) the
read after the stall is flagged (the LIN bit) and left out of the analysis,
but the reads after it carry whatever count was chosen: a wrong one puts
every later position a whole number of pole pairs off.

Here each flagged read in the flight before a contact is checked: in flight
the hip follows a parabola of known curvature (gravity), so a least-squares
fit of that parabola with a step at the flagged read shows the step. A step
within 0.25 mm of a whole number of pole pairs (not zero) is taken out of
the positions after it; a step that is not (a stall that did not slip
shows none) means the count was right. A flagged read that the flight
cannot check (inside the contact, or too near the touch-down) is said in
the drop's warnings: its positions may be a pole pair off.

Plain numpy, no ROS.
"""

from __future__ import annotations

import numpy as np

from legdrop_daq.encoder.as5311 import POLE_PAIR_M

#: A step this close to a whole number of pole pairs is one (m).
STEP_TOLERANCE_M = 0.25e-3
#: Flight this long on either side of a flagged read is needed to check it (s).
MIN_FLIGHT_S = 2e-3
#: The flight used on either side of a flagged read, at most (s).
MAX_FLIGHT_S = 20e-3
#: The fit's RMS above which the samples are no free flight (m): the sample
#: stamps are read times, and the chip holds each sample up to one internal
#: period (96 us, 0.2 mm at 2 m/s).
MAX_FLIGHT_RMS_M = 0.15e-3


def repair_pole_steps(
    t: np.ndarray,
    y: np.ndarray,
    doubts: np.ndarray,
    flight_end: float,
    *,
    gravity_mps2: float = 9.81,
) -> tuple[np.ndarray, list[str]]:
    """Positions ``y`` (m, up positive) at times ``t`` (s) with the whole
    pole-pair steps at ``doubts`` (the time of the first sample after each
    flagged read) taken out, and one warning per flagged read that is repaired or cannot be
    checked. ``flight_end``: the hip is in free flight before this time.
    """
    y = np.array(y, dtype=np.float64)
    notes: list[str] = []
    for at in np.sort(np.asarray(doubts, dtype=np.float64)):
        if not t[0] <= at <= t[-1]:
            continue
        step = _flight_step(t, y, at, flight_end, gravity_mps2)
        if step is None:
            notes.append(
                f"the encoder lost track in a read stall at t = {at:.4f} s, where the flight"
                " cannot check it: the positions after it may be a pole pair (2 mm) off"
            )
            continue
        pairs = round(step / POLE_PAIR_M)
        if pairs and abs(step - pairs * POLE_PAIR_M) <= STEP_TOLERANCE_M:
            y[t >= at] -= pairs * POLE_PAIR_M
            notes.append(
                f"a pole-pair step of {pairs * POLE_PAIR_M * 1e3:+.0f} mm after a read stall at"
                f" t = {at:.4f} s, repaired against the flight parabola"
            )
        elif abs(step) > STEP_TOLERANCE_M:
            notes.append(
                f"a step of {step * 1e3:+.2f} mm after a read stall at t = {at:.4f} s that is"
                " no whole number of pole pairs: the positions after it are not repaired"
            )
    return y, notes


def _flight_step(
    t: np.ndarray, y: np.ndarray, at: float, flight_end: float, g: float
) -> float | None:
    """The step at ``at`` of a free-flight parabola fitted to the samples
    around it; None when there is too little flight on either side or the
    samples do not follow a free flight."""
    if at >= flight_end:
        return None
    lo = max(at - MAX_FLIGHT_S, t[0])
    hi = min(at + MAX_FLIGHT_S, flight_end)
    use = (t >= lo) & (t < hi)
    before, after = use & (t < at), use & (t >= at)
    span = lambda mask: np.ptp(t[mask]) if mask.sum() > 1 else 0.0  # noqa: E731
    if span(before) < MIN_FLIGHT_S or span(after) < MIN_FLIGHT_S:
        return None
    tau = t[use] - at
    # y + g tau^2 / 2 = y0 + v0 tau + step [tau >= 0]
    design = np.column_stack((np.ones_like(tau), tau, (tau >= 0).astype(np.float64)))
    target = y[use] + 0.5 * g * tau * tau
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    rms = float(np.sqrt(np.mean((target - design @ coef) ** 2)))
    if rms > MAX_FLIGHT_RMS_M:
        return None
    return float(coef[2])
