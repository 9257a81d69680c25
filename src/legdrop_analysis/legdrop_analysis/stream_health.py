"""Health of a batch stream as it arrives: counts, gaps, duplicates, flags, rate.

Plain numpy, no ROS: the stream monitor node feeds it decoded batch tables
(see :mod:`legdrop_daq.contract`), tests feed it arrays.

Index bookkeeping assumes what one reliable DDS publisher gives: batches in
order. An index that is not one more than the previous one is reported:

- a forward jump of k + 1 is a gap of k missing samples;
- an index equal to the previous one is a duplicate;
- an index below the previous one is out of order (it is counted, and the
  bookkeeping continues from the highest index seen, so a late sample is not
  also counted as a new gap).

The rate is measured from the stamps, never from arrival times:
(last index - first index) / (last stamp - first stamp).

:meth:`StreamHealth.update` also says which samples of the batch are new
(above every index seen before): the stream assembly of the analysis
(:mod:`legdrop_analysis.stream_assembly`) keeps exactly those, so the monitor
and the analysis count the same gaps, duplicates and late samples. Each gap is
logged with the stamps on both sides (``gap_log``, the latest
``GAP_LOG_LENGTH``), so that the analysis can attach it to the drop it falls
in.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from legdrop_daq.contract import FLAGS, INDEX, STAMP, BatchStream

#: How many gaps ``StreamHealth.gap_log`` remembers.
GAP_LOG_LENGTH = 10000


@dataclass(frozen=True)
class Gap:
    """Samples lost between two received ones: ``missing`` samples between
    the stamps ``stamp_before`` and ``stamp_after``."""

    stamp_before: float
    stamp_after: float
    missing: int


@dataclass
class StreamHealth:
    stream: BatchStream
    batches: int = 0
    samples: int = 0
    gaps: int = 0
    missing: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    stamps_not_increasing: int = 0
    flagged: int = 0
    flag_counts: dict[str, int] = field(default_factory=dict)
    rejected_batches: int = 0
    last_error: str = ""
    first_index: int | None = None
    last_index: int | None = None
    first_stamp: float | None = None
    last_stamp: float | None = None
    max_stamp_step_s: float = 0.0
    gap_log: deque[Gap] = field(default_factory=lambda: deque(maxlen=GAP_LOG_LENGTH))
    #: the last batch was the usual one: the next indices one by one, stamps
    #: rising from the newest before, no sample flagged
    last_in_order: bool = False

    def update(self, table: np.ndarray) -> np.ndarray:
        """Account for one decoded batch (an N x 4 contract table).

        Returns a boolean mask of the samples that are new: index above every
        index seen before (in earlier batches and earlier rows). Duplicates
        and out-of-order samples are False.
        """
        self.batches += 1
        self.last_in_order = False
        n = len(table)
        if n == 0:
            return np.zeros(0, dtype=bool)
        self.samples += n
        self.last_in_order = self._update_in_order(table)
        if self.last_in_order:
            return np.ones(n, dtype=bool)
        index = table[:, INDEX].astype(np.int64)
        stamps = table[:, STAMP]
        flags = table[:, FLAGS].astype(np.int64)

        if self.last_index is None:
            self.first_index = int(index[0])
            self.first_stamp = float(stamps[0])
            previous = np.concatenate(([index[0] - 1], index[:-1]))
            prev_stamps = stamps[:-1]
            next_stamps = stamps[1:]
        else:
            previous = np.concatenate(([self.last_index], index[:-1]))
            prev_stamps = np.concatenate(([self.last_stamp], stamps[:-1]))
            next_stamps = stamps
        # Bookkeeping continues from the highest index seen so far.
        previous = np.maximum.accumulate(previous)
        step = index - previous
        gap_rows = np.flatnonzero(step > 1)
        jumps = step[gap_rows]
        self.gaps += len(jumps)
        if len(gap_rows):
            first = stamps[0] if self.last_stamp is None else self.last_stamp
            before = np.concatenate(([first], stamps[:-1]))
            for row in gap_rows:
                self.gap_log.append(Gap(float(before[row]), float(stamps[row]), int(step[row] - 1)))
        self.missing += int((jumps - 1).sum())
        self.duplicates += int((step == 0).sum())
        self.out_of_order += int((step < 0).sum())

        stamp_steps = next_stamps - prev_stamps
        self.stamps_not_increasing += int((stamp_steps <= 0).sum())
        if len(stamp_steps):
            self.max_stamp_step_s = max(self.max_stamp_step_s, float(stamp_steps.max()))

        newest = int(index.max())
        if self.last_index is None or newest >= self.last_index:
            self.last_index = newest
            self.last_stamp = float(stamps[int(np.argmax(index))])

        bad = flags != 0
        self.flagged += int(bad.sum())
        if bad.any():
            for flag in self.stream.flag_type:
                count = int(((flags & int(flag)) != 0).sum())
                if count:
                    self.flag_counts[flag.name] = self.flag_counts.get(flag.name, 0) + count
        return step > 0

    def _update_in_order(self, table: np.ndarray) -> bool:
        """The usual batch in a few whole-array passes: the next indices one by
        one, stamps rising, no sample flagged. False (nothing counted) for
        any other batch, which the row-by-row bookkeeping then takes."""
        last_index, last_stamp = self.last_index, self.last_stamp
        if last_index is None or last_stamp is None:
            return False
        index, stamps = table[:, INDEX], table[:, STAMP]
        n = len(index)
        first_step = float(stamps[0]) - last_stamp
        if (
            index[0] != last_index + 1
            or index[-1] != last_index + n
            # first and last fit: each step 1 exactly when none is below 1
            or (n > 1 and (index[1:] - index[:-1]).min() < 1.0)
            or table[:, FLAGS].any()
            or not first_step > 0
        ):
            return False
        largest = first_step
        if n > 1:
            steps = stamps[1:] - stamps[:-1]
            if not steps.min() > 0:
                return False
            largest = max(largest, float(steps.max()))
        self.max_stamp_step_s = max(self.max_stamp_step_s, largest)
        self.last_index = last_index + n
        self.last_stamp = float(stamps[-1])
        return True

    def reject(self, error: Exception | str) -> None:
        """Account for a batch that could not be decoded."""
        self.rejected_batches += 1
        self.last_error = str(error)

    @property
    def rate_hz(self) -> float | None:
        """Sample rate from the stamps, None until two distinct stamps arrived."""
        if self.first_stamp is None or self.last_stamp is None or self.first_index is None:
            return None
        span = self.last_stamp - self.first_stamp
        if span <= 0 or self.last_index == self.first_index:
            return None
        return (self.last_index - self.first_index) / span

    @property
    def intact(self) -> bool:
        """True when samples arrived and none was lost, repeated, reordered or rejected."""
        return (
            self.samples > 0
            and self.gaps == 0
            and self.duplicates == 0
            and self.out_of_order == 0
            and self.stamps_not_increasing == 0
            and self.rejected_batches == 0
        )

    def summary(self) -> dict[str, Any]:
        """The figures as a flat dict (for diagnostics, JSON and the console)."""
        rate = self.rate_hz
        return {
            "stream": self.stream.name,
            "topic": self.stream.topic,
            "batches": self.batches,
            "samples": self.samples,
            "first_index": self.first_index,
            "last_index": self.last_index,
            "rate_from_stamps_hz": rate,
            "gaps": self.gaps,
            "missing_samples": self.missing,
            "duplicates": self.duplicates,
            "out_of_order": self.out_of_order,
            "stamps_not_increasing": self.stamps_not_increasing,
            "max_stamp_step_s": self.max_stamp_step_s,
            "flagged": self.flagged,
            "flag_counts": dict(self.flag_counts),
            "rejected_batches": self.rejected_batches,
            "last_error": self.last_error,
            "intact": self.intact,
        }

    def line(self) -> str:
        """One console line of the figures."""
        rate = self.rate_hz
        rate_text = f"{rate:9.2f} Hz" if rate is not None else "      - Hz"
        text = (
            f"{self.stream.name:<8} {self.samples:>8d} samples {rate_text} from stamps,"
            f" gaps {self.gaps} ({self.missing} missing), duplicates {self.duplicates},"
            f" out of order {self.out_of_order}, flagged {self.flagged}"
        )
        if self.rejected_batches:
            text += f", REJECTED {self.rejected_batches} batch(es): {self.last_error}"
        return text
