"""The encoder's clock inside a contact, from the flights on both sides of it.

The clock the tracker gives a contact (:mod:`legdrop_analysis.clock_tracker`)
comes from the flights before it; a clock whose rate drifts slips within
the contact by half its drift times the contact's duration squared, and
nothing inside a contact shows the clock (the hip's motion is not smooth
enough there). After lift-off the leg flies again, and the analysis waits
for a look-ahead past the release anyway (live and offline alike): that
flight's reads are read for the clock's phase at the rate the clock before
predicts there (:func:`~legdrop_analysis.encoder_clock.measure_clock` with
a prior). The whole number of internal periods between the sample before
touch-down and the one after lift-off is the prediction's, rounded, when
the prediction is sure to well within half a period; the rate is then
taken to change linearly across the contact (a constant drift: an
oscillator's temperature moves slowly against a contact's tenth of a
second) so that both samples lie on the lattice. The time of every
position in the contact is so pinned at both ends.

When the flight after cannot be read (a slow lift by hand, a rest), the
clock before is used as it is and its source says so; when the count is
not sure, or the flight after disagrees with the prediction (the clock
moved more than the tracker allows), the contact is told why (a warning:
the drop is WARN). Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from legdrop_analysis.clock_tracker import (
    CONNECT_SIGMAS,
    ClockEstimate,
    cycles,
    sample_time,
)
from legdrop_analysis.encoder_clock import NOT_READ, ClockSettings, SegmentClock, measure_clock

#: the flight after starts this long after the release (the foot leaving
#: the plate: the force there is under half the contact threshold)
AFTER_SETTLE_S = 0.002
#: the shortest stretch of that flight read (at flight speed about 60 reads)
AFTER_MIN_SPAN_S = 0.006
#: the end of a clock's source when the clock moved within the contact
#: more than it allows (or its count across the contact is not sure)
MOVED = "across the contact not resolved"
#: the float resolution of stamps near 2e9 s, allowed as slack on the count
STAMP_SLACK_S = 0.5e-6


def across_contact(
    before: ClockEstimate, t: np.ndarray, y: np.ndarray, settings: ClockSettings
) -> ClockEstimate:
    """The clock for a contact: ``before`` (the tracker's) pinned to the
    flight after lift-off, whose good reads are ``t`` (stamps) and ``y``
    (heights); see the module doc. Only a measured clock is bridged."""
    if not before.hold or not math.isfinite(before.phase_s):
        return before
    after = _read_after(before, t, y, settings)
    if after.reason == NOT_READ:
        return _moved(
            before,
            "the clock before touch-down does not read the flight after lift-off: the"
            " encoder clock moved within the contact",
        )
    if after.hold is not True:
        why = after.reason or "it shows no sample-and-hold"
        return replace(before, source=f"{before.source}, flight after not read ({why})")
    theta_b, rate_b, drift_b = before.phase_s, before.rate_hz, before.drift_hz_per_s
    span = after.phase_s - theta_b
    predicted = float(cycles(after.phase_s, theta_b, rate_b, drift_b))
    count = round(predicted)
    # What the prediction is sure of (periods): how far the clock may have
    # moved (its rate's uncertainty, the drift's, the random walk the tracker
    # allows) and the two phases.
    moved2 = (
        (before.rate_std_hz * span) ** 2 + (0.5 * before.drift_std_hz_per_s * span**2) ** 2
        + before.rate_walk_hz2_per_s * span**3 / 3.0
    )  # fmt: skip
    phases2 = (rate_b * before.phase_std_s) ** 2 + (rate_b * after.phase_std_s) ** 2
    sigma = math.sqrt(moved2 + phases2)
    slip_us = (predicted - count) / rate_b * 1e6
    if CONNECT_SIGMAS * sigma >= 0.5:
        return _moved(
            before,
            f"the encoder clock's samples cannot be counted across the contact (known to"
            f" {sigma / rate_b * 1e6:.0f} us)",
        )
    if abs(predicted - count) > CONNECT_SIGMAS * sigma + STAMP_SLACK_S * rate_b:
        return _moved(
            before,
            f"the flight after lift-off puts the encoder clock {slip_us:+.1f} us from the"
            f" clock before touch-down (it allows {CONNECT_SIGMAS * sigma / rate_b * 1e6:.1f}"
            " us): the clock moved within the contact",
        )
    # The flight after's phase corrects the prediction as far as the clock
    # may have moved against how well the two phases are read (a steady
    # clock tracked over many flights is not pulled by one short flight),
    # the correction taken as a constant drift; the flight after is then
    # read again at the rate that gives there, and the correction made
    # anew from the prediction (the gain is not applied on itself).
    gain = moved2 / (moved2 + phases2) if moved2 > 0 else 0.0
    drift = drift_b
    for step in range(3):
        predicted = float(cycles(after.phase_s, theta_b, rate_b, drift_b))
        drift = drift_b + 2.0 * gain * (round(predicted) - predicted) / (span * span)
        if step == 2:
            break
        again = _read_after(replace(before, drift_hz_per_s=drift), t, y, settings)
        if again.hold is not True:
            break
        after = again
        span = after.phase_s - theta_b
    # What is left of the prediction's uncertainty at the flight after
    # (periods; the smaller of the two, combined), pinned at touch-down to
    # the clock before; a rate off by its uncertainty bends the lattice
    # inside by at most a quarter of it times the span.
    left = math.sqrt(moved2 * phases2 / (moved2 + phases2)) if moved2 > 0 else 0.0
    phase_std = math.hypot(
        max(before.phase_std_s, left / rate_b),
        0.25 * gain * before.rate_std_hz * span / rate_b,
    )
    drift_std = 2.0 * left / span**2 if moved2 > 0 else before.drift_std_hz_per_s
    return replace(
        before, phase_std_s=phase_std, drift_hz_per_s=drift, drift_std_hz_per_s=drift_std,
        source=f"{before.source}, across the contact", warning=_unslipped(before.warning),
    )  # fmt: skip


def _moved(before: ClockEstimate, what: str) -> ClockEstimate:
    """``before`` kept for the contact, its source and warning saying that the
    clock could not be followed across it (``what``: why)."""
    return replace(
        before, source=f"{before.source}, {MOVED}",
        warning=_join(before.warning, f"{what}; its positions timed by the clock before it"),
    )  # fmt: skip


def _read_after(
    clock: ClockEstimate, t: np.ndarray, y: np.ndarray, settings: ClockSettings
) -> SegmentClock:
    """The flight after read for the phase at the rate ``clock`` predicts there."""
    t = np.asarray(t, dtype=np.float64)
    if len(t) < 16:
        return measure_clock(t, y, settings=settings)  # (says why it cannot tell)
    theta, rate, drift = clock.phase_s, clock.rate_hz, clock.drift_hz_per_s
    middle = 0.5 * (float(t[0]) + float(t[-1]))
    k = round(float(cycles(middle, theta, rate, drift)))
    phase = float(sample_time(k, theta, rate, drift))
    rate_there = rate + drift * (phase - theta)
    s = replace(
        settings, min_span_s=min(settings.min_span_s, AFTER_MIN_SPAN_S),
        max_span_s=max(settings.max_span_s, float(t[-1] - t[0])),
    )  # fmt: skip
    return measure_clock(t, y, rate_hz=rate_there, prior=(phase, rate_there), settings=s)


def _join(first: str | None, second: str) -> str:
    return second if not first else f"{first}; {second}"


def _unslipped(warning: str | None) -> str | None:
    """``warning`` without the tracker's slip within a contact (now pinned)."""
    if warning is None or "slip" not in warning:
        return warning
    kept = [w for w in warning.split("; ") if "slip" not in w]
    return "; ".join(kept) or None
