"""The live work loop for legdrop/contact: compression, its rate and force during a contact.

The analysis closes a contact only after lift-off plus a look-ahead, and
only then fits its touch-down; a live XY plot needs the samples while the
leg is on the plate. :class:`LiveContact` follows the same
:class:`~legdrop_analysis.segmentation.DropAnalyser` (its contact scan and
its sample series) and gives, at every force sample of a contact, as soon
as the filters have the samples they need:

- stamp: the force sample's stamp moved by the force lag the analysis
  applies (``force_alignment``), i.e. on the position's time base;
- compression_m: hip height at the provisional touch-down minus the
  moving-averaged hip height (the analysis's encoder span), interpolated at
  the stamp;
- rate_mps: the time derivative of that compression (positive while the
  leg compresses);
- force_n: the moving-averaged force (the analysis's force span).

What is provisional (docs/analysis.md, "The live contact stream"):

- the touch-down is the onset fit of the positions, not before the zero
  of the line through the first force samples (the analysis brackets it
  further, e.g. for a foot's impact pulse, and with the force lag fitted
  on this contact), and the compression is measured from the filtered hip
  height there;
- the filters see flight samples around touch-down (the analysis filters
  the contact alone); the force lag is the one known at the contact's start (a fit of
  this contact's own lag comes with its drop);
- the stream ends at the contact's last force sample above the release
  threshold, not at the fitted lift-off; rows come only up to the force
  sample the contact scan has decided on (it waits ``min_flight_s`` to
  tell a release from a dip).

A contact is streamed once it has lasted ``min_contact_s`` (so chatter
never is), starting from its touch-down (a first row at the fitted
touch-down: compression 0, the force extrapolated back from the first
samples, as the work loop does): the first rows come in a burst.
legdrop/work_loop and legdrop/drop, which follow after lift-off, are the
final figures. Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from legdrop_analysis.clock_tracker import ClockEstimate
from legdrop_analysis.contact_scan import ContactScanner
from legdrop_analysis.encoder_clock import measure_clock
from legdrop_analysis.filters import moving_average
from legdrop_analysis.segmentation import DropAnalyser
from legdrop_analysis.touch_down import (
    OnsetError,
    extrapolate_start,
    force_zero_start,
    locate_onset,
)
from legdrop_daq.contract import FORCE


@dataclass(frozen=True)
class ContactRows:
    """Rows of the live contact stream (see the module doc)."""

    stamp_s: np.ndarray
    compression_m: np.ndarray
    rate_mps: np.ndarray
    force_n: np.ndarray

    def __len__(self) -> int:
        return len(self.stamp_s)


@dataclass
class _Open:
    t_start: float  # first force sample above the contact threshold
    t_touch_down: float  # provisional: the position's onset fit (position time base)
    lag_s: float
    clock: ClockEstimate  # the encoder's clock the analysis would use now
    y_touch_down: float | None = None
    emitted_until: float = -math.inf  # force stamp of the last row given
    t_end: float | None = None  # last force sample of the contact, once closed
    scanned_until: float = math.inf  # while open: the scan's last decided sample


class LiveContact:
    """Follows a DropAnalyser and gives the rows of its contacts (see the module doc)."""

    def __init__(self) -> None:
        self._scanner: ContactScanner | None = None
        self._open: _Open | None = None
        self._done_start = -math.inf  # t_start of the last contact streamed

    def update(self, analyser: DropAnalyser) -> ContactRows | None:
        """Rows that became ready since the last call (None when there are none)."""
        scan = analyser.scanner
        if scan is not self._scanner:  # a reset: forget the open contact
            self._scanner, self._open = scan, None
            self._done_start = -math.inf
        self._follow(analyser, scan)
        if self._open is None:
            return None
        rows = self._rows(analyser, self._open)
        if self._open.t_end is not None and self._open.emitted_until >= self._open.t_end:
            self._done_start = self._open.t_start
            self._open = None
        return rows

    # ------------------------------------------------------------ contacts

    def _follow(self, analyser: DropAnalyser, scan: ContactScanner) -> None:
        s = analyser.settings
        last = scan.last_contact
        if self._open is None:
            if last is not None and last.t_start > self._done_start:
                self._open = self._start(analyser, last.t_start, last.t_last)  # closed already
            elif (
                scan.state == "contact"
                and scan.start_t > self._done_start
                and scan.scan_t - scan.start_t >= s.min_contact_s
            ):
                self._open = self._start(analyser, scan.start_t, None)
        elif self._open.t_end is None and last is not None:
            if last.t_start == self._open.t_start:
                self._open.t_end = last.t_last
            elif last.t_start > self._open.t_start:
                # it closed and a later one too, between two calls: stop here
                self._open.t_end = self._open.emitted_until
        if self._open is not None and self._open.t_end is None:
            # the scan has decided up to scan_t (past it may be the release)
            self._open.scanned_until = scan.scan_t

    def _start(self, analyser: DropAnalyser, t_start: float, t_end: float | None) -> _Open | None:
        """The contact from its touch-down, once the positions reach past its
        onset fit (None until then)."""
        s = analyser.settings
        lo_edge = t_start - s.td_search_s
        last = analyser.encoder.last_good_stamp
        if last is None or last < t_start + s.td_contact_s + 0.002:
            return None
        # the samples the analysis fits: td_flight_s of flight before lo_edge
        te, ye = analyser.encoder.window(lo_edge - s.td_flight_s, t_start + 0.01)
        clock = _clock(analyser, t_start, lo_edge)
        te, ye = _position_times(te, ye, clock)
        try:
            onset = locate_onset(
                te, ye, lo_edge, t_start, flight_s=s.td_flight_s, contact_s=s.td_contact_s
            )
            # a force cannot be negative: not before the zero of the line
            # through the first contact samples (the analysis's bracket)
            tf, ff = analyser.force.window(t_start, t_start + 0.01)
            t_td = max(onset.t, min(force_zero_start(tf, ff, 3), t_start))
        except OnsetError:
            # too few positions: the last force sample before the rise
            t, f = analyser.force.window(lo_edge - s.td_flight_s, t_start)
            threshold = s.release_fraction * (analyser.contact_threshold_n or 0.0)
            below = np.flatnonzero((f < threshold) & (t < t_start))
            t_td = float(t[below[-1]]) if len(below) else t_start
        return _Open(
            t_start=t_start, t_touch_down=t_td, lag_s=_lag(analyser), clock=clock, t_end=t_end
        )

    # ---------------------------------------------------------------- rows

    def _rows(self, analyser: DropAnalyser, c: _Open) -> ContactRows | None:
        s = analyser.settings
        he = (s.encoder_span - 1) // 2
        hf = (s.force_span - 1) // 2
        tf_all, ff_all = analyser.force.t, analyser.force.v
        te_all, ye_all = analyser.encoder.t, analyser.encoder.v
        if len(tf_all) <= hf + 1 or len(te_all) <= he + 2:
            return None
        # the newest force stamp whose filtered force and position are
        # complete, and that the scan has not left the contact before
        ready = min(float(tf_all[-hf - 1]), float(te_all[-he - 2]) + c.lag_s)
        ready = min(ready, c.t_end if c.t_end is not None else c.scanned_until)
        # rows from the first force sample after the touch-down
        lo = max(c.emitted_until, c.t_touch_down + c.lag_s)
        i0 = int(np.searchsorted(tf_all, lo, side="right"))
        i1 = int(np.searchsorted(tf_all, ready, side="right"))
        first = c.y_touch_down is None
        if i1 <= i0 or (first and i1 - i0 < 3 and c.t_end is None):
            return None  # (the touch-down force is extrapolated from three rows)
        a, b = max(0, i0 - hf), min(len(tf_all), i1 + hf)
        force = moving_average(ff_all[a:b], s.force_span)[i0 - a : i1 - a]
        stamps = tf_all[i0:i1] - c.lag_s
        t_from = min(stamps[0], c.t_touch_down)
        j0 = max(0, int(np.searchsorted(te_all, t_from)) - he - 2)
        j1 = min(len(te_all), int(np.searchsorted(te_all, stamps[-1])) + he + 3)
        te, ye = _position_times(te_all[j0:j1], ye_all[j0:j1], c.clock)
        ye = moving_average(ye, s.encoder_span)
        slope_all = np.gradient(ye, te) if len(te) >= 2 else np.zeros(len(te))
        if first:
            # the loop starts at touch-down: compression 0, the force
            # extrapolated back from the first samples (as the work loop's)
            c.y_touch_down = float(np.interp(c.t_touch_down, te, ye))
            f_td = max(0.0, extrapolate_start(stamps, force, c.t_touch_down, 3))
            stamps = np.concatenate(([c.t_touch_down], stamps))
            force = np.concatenate(([f_td], force))
        y = np.interp(stamps, te, ye)
        slope = np.interp(stamps, te, slope_all)
        c.emitted_until = float(tf_all[i1 - 1])
        return ContactRows(stamps.copy(), c.y_touch_down - y, -slope, force)


def _clock(analyser: DropAnalyser, t_start: float, lo_edge: float) -> ClockEstimate:
    """The encoder clock for a contact starting at ``t_start``: the one the
    analysis has tracked, or, before it has measured one (the recording's
    first contact), this flight's own, as the analysis will find it when
    the contact is over."""
    tracker = analyser.timing.clock
    clock = tracker.estimate(t_start)
    if clock.hold and not math.isfinite(clock.phase_s):
        s = analyser.settings
        t, y = analyser.encoder.window(t_start - s.clock_flight_s, lo_edge)
        if len(t) > 2:
            flight = measure_clock(t, y, rate_hz=tracker.forced_rate, settings=tracker.settings)
            if flight.hold:
                clock = replace(
                    clock, rate_hz=flight.rate_hz, phase_s=flight.phase_s,
                    phase_std_s=flight.phase_std_s,
                )  # fmt: skip
    return clock


def _position_times(
    te: np.ndarray, ye: np.ndarray, clock: ClockEstimate
) -> tuple[np.ndarray, np.ndarray]:
    """The positions at the times they were sampled, by the encoder clock the
    analysis has found so far (two reads of one internal sample are one
    position)."""
    t = clock.sample_times(te)
    once = np.concatenate(([True], np.diff(t) > 0))
    return t[once], ye[once]


class RowBudget:
    """At most ``rate_hz`` rows a second of wall time, in bursts of up to
    ``burst``: the live view never costs more than at real time. Played
    faster than real time (a bag replay, the demo), the rows are thinned
    evenly and counted in :attr:`thinned`, so the analysis keeps up."""

    def __init__(self, rate_hz: float = 1.1 * FORCE.rate_hz, burst: int = 200) -> None:
        self.rate_hz = rate_hz
        self.burst = burst
        self.thinned = 0
        self._tokens = float(burst)
        self._last: float | None = None

    def thin(self, rows: ContactRows, now_s: float) -> ContactRows:
        """``rows``, or an evenly spread part of them that fits the budget."""
        if self._last is not None:
            self._tokens = min(self.burst, self._tokens + (now_s - self._last) * self.rate_hz)
        self._last = now_s
        n = len(rows)
        if n <= self._tokens:
            self._tokens -= n
            return rows
        k = int(self._tokens)
        keep = np.unique(np.linspace(0, n - 1, k).round().astype(int)) if k > 0 else []
        self._tokens -= len(keep)
        self.thinned += n - len(keep)
        return ContactRows(
            rows.stamp_s[keep], rows.compression_m[keep], rows.rate_mps[keep], rows.force_n[keep]
        )


def _lag(analyser: DropAnalyser) -> float:
    """The force lag the analysis would apply to a contact starting now."""
    s = analyser.settings
    if s.force_alignment == "none":
        return 0.0
    if s.force_alignment == "fit":
        pooled = analyser.timing.pooled_lag_s
        return s.force_lag_s if pooled is None else pooled
    return s.force_lag_s
