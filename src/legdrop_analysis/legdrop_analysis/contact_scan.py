"""The streaming contact scanner: flight, contact and rest from the force.

Contacts are found by a sequential scan of the force samples in stamp
order; every decision depends only on sample values and stamps, never on
where a batch begins or when it arrived, so a live stream and a recording
give the same contacts.

Flight / contact (threshold with hysteresis): a contact starts at the first
sample above the contact threshold and is released at the first sample
below the release threshold that starts a run of at least ``min_flight_s``
below it; shorter dips are chatter inside the contact. A contact shorter
than ``min_contact_s`` is chatter and is dropped (counted). The contact
threshold is ``contact_threshold_n`` or, when that is 0, the larger of
``threshold_bw`` body weights and ``threshold_noise`` times the force noise
RMS measured at the start of the stream (DropAnalyser); the release
threshold is ``release_fraction`` of it.

No lift-off: a contact in which, for ``rest_s``, the force stays within
``rest_force_fraction`` of the body weight and the hip moves less than
``rest_speed_mps * rest_s`` is closed as a "rest"; the scanner then waits
for the leg to leave the plate without reporting that as a contact. A
contact longer than ``max_contact_s`` is closed as "too_long".

Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legdrop_analysis.settings import AnalysisSettings
from legdrop_analysis.stream_assembly import SampleSeries
from legdrop_daq.contract import Condition

#: How a contact ended.
CONTACT_KINDS = ("lift_off", "rest", "too_long", "cut")


@dataclass(frozen=True)
class Contact:
    """A contact found by the scan, waiting for the data to analyse it
    (force stamps, seconds)."""

    t_start: float  # first force sample above the contact threshold
    t_before: float  # the force sample before it (-inf if none)
    t_release: float  # first sample of the release run (or the rest point)
    t_last: float  # last force sample of the contact
    kind: str  # one of CONTACT_KINDS ("cut": the recording ended)
    condition: Condition | None
    t_floor: float  # nothing of an earlier contact lies after this


class ContactScanner:
    """The flight / contact / rest state machine (see the module doc).

    :meth:`scan` advances over the force samples not yet scanned and
    appends each closed contact to :attr:`pending`, which the caller
    empties as it analyses them.
    """

    def __init__(self, settings: AnalysisSettings) -> None:
        self.settings = settings
        self.pending: list[Contact] = []
        self.chatter = 0
        self.scan_t = -math.inf  # stamp of the last force sample scanned
        self.state = "flight"  # "flight", "contact" or "rest"
        self.start_t = 0.0  # first sample of the open contact
        self._before_t = -math.inf
        self._checkpoint = 0.0
        self._dip_t: float | None = None
        self._previous_release = -math.inf

    def scan(
        self,
        force: SampleSeries,
        encoder: SampleSeries,
        threshold: float,
        weight_n: float,
        condition: Condition | None,
    ) -> None:
        """Advance over the new force samples (``threshold`` in newtons)."""
        release = self.settings.release_fraction * threshold
        t_all, f_all = force.t, force.v
        while True:
            i = int(np.searchsorted(t_all, self.scan_t, side="right"))
            if i >= len(t_all):
                return
            if self.state == "flight":
                above = np.flatnonzero(f_all[i:] > threshold)
                if not len(above):
                    self.scan_t = float(t_all[-1])
                    return
                k = i + int(above[0])
                self.state = "contact"
                self.start_t = float(t_all[k])
                self._before_t = float(t_all[k - 1]) if k > 0 else -math.inf
                self._checkpoint = self.start_t + self.settings.rest_s
                self._dip_t = None
                self.scan_t = self.start_t
                continue
            args = (force, encoder, i, threshold, release, weight_n, condition)
            if not self._scan_contact(*args):
                return

    def close(self, t_last: float, condition: Condition | None) -> None:
        """The data ended: close an open contact as "cut"."""
        if self.state == "contact":
            self.pending.append(self._make_contact(t_last, t_last, "cut", condition))
            self.state = "flight"

    def _scan_contact(  # noqa: PLR0917 - the scan's state, passed on
        self,
        force: SampleSeries,
        encoder: SampleSeries,
        i: int,
        threshold: float,
        release: float,
        weight_n: float,
        condition: Condition | None,
    ) -> bool:
        """Advance inside a contact (or a rest); False when more data is needed."""
        s = self.settings
        t_all, f_all = force.t, force.v
        t_good = float(t_all[-1])
        if self._dip_t is None:
            below = np.flatnonzero(f_all[i:] < release)
            j = i + int(below[0]) if len(below) else None
        else:
            j = int(np.searchsorted(t_all, self._dip_t, side="left"))
        t_dip = float(t_all[j]) if j is not None else math.inf
        if self.state == "contact":
            # A rest (or over-long contact) decided before the dip wins.
            while self._checkpoint < t_dip and self._checkpoint <= t_good:
                if encoder.last_good_stamp is None or encoder.last_good_stamp < self._checkpoint:
                    self.scan_t = float(t_all[max(i - 1, 0)])
                    return False
                kind = self._rest_kind(force, encoder, self._checkpoint, weight_n)
                if kind:
                    k = int(np.searchsorted(t_all, self._checkpoint, side="right")) - 1
                    self.pending.append(
                        self._make_contact(self._checkpoint, float(t_all[k]), kind, condition)
                    )
                    self.state = "rest"
                    self.scan_t = float(t_all[k])
                    return True
                self._checkpoint += 0.05
        if j is None:
            self.scan_t = t_good
            return False
        # A run below the release threshold starts at j: long enough?
        rise = np.flatnonzero(f_all[j:] >= release)
        if len(rise):
            k = j + int(rise[0])
            if t_all[k] - t_all[j] < s.min_flight_s:
                self._dip_t = None
                self.scan_t = float(t_all[k])
                return True  # chatter inside the contact
        elif t_good - t_all[j] < s.min_flight_s:
            self._dip_t = t_dip
            self.scan_t = float(t_all[j - 1]) if j > 0 else -math.inf
            return False  # wait for more samples
        # Released at j.
        self._dip_t = None
        t_last = float(t_all[j - 1]) if j > 0 else t_dip
        if self.state == "contact":
            if t_last - self.start_t < s.min_contact_s:
                self.chatter += 1
            else:
                self.pending.append(self._make_contact(t_dip, t_last, "lift_off", condition))
        self._previous_release = t_dip
        self.state = "flight"
        self.scan_t = t_last
        return True

    def _make_contact(
        self, t_release: float, t_last: float, kind: str, condition: Condition | None
    ) -> Contact:
        floor = self.pending[-1].t_release if self.pending else self._previous_release
        return Contact(
            t_start=self.start_t,
            t_before=self._before_t,
            t_release=t_release,
            t_last=t_last,
            kind=kind,
            condition=condition,
            t_floor=floor,
        )

    def _rest_kind(
        self, force: SampleSeries, encoder: SampleSeries, tc: float, weight_n: float
    ) -> str:
        s = self.settings
        if tc - self.start_t >= s.max_contact_s:
            return "too_long"
        _, f = force.window(tc - s.rest_s, tc)
        _, y = encoder.window(tc - s.rest_s, tc)
        if len(f) < 2 or len(y) < 2:
            return ""
        still = float(y.max() - y.min()) < s.rest_speed_mps * s.rest_s
        loaded = bool(np.all(np.abs(f - weight_n) <= s.rest_force_fraction * weight_n))
        return "rest" if still and loaded else ""
