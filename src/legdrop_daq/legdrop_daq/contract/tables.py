"""Tables in ``Float64MultiArray``: the batch streams and the work loop.

A full-rate stream is published in batches: a ``std_msgs/msg/Float64MultiArray``
holding a row-major N x 4 table::

    layout.dim[0] = {label: "sample", size: N, stride: 4*N}
    layout.dim[1] = {label: "<c0>,<c1>,<c2>,<c3>", size: 4, stride: 4}

Decoding checks the layout, the data length and the index, stamp and flag
columns, and raises :class:`BatchError` naming what is wrong. A malformed
message is never reshaped into something that looks right.
"""

from __future__ import annotations

import array
import enum
import functools
import math
import struct
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from legdrop_daq.contract.errors import BatchError
from legdrop_daq.contract.flags import EncoderFlag, ForceFlag
from legdrop_daq.contract.names import ENCODER_SAMPLES_TOPIC, FORCE_SAMPLES_TOPIC, WORK_LOOP_TOPIC

#: Time span of one published batch of a full-rate stream.
BATCH_PERIOD_S = 0.01

#: Label of the row dimension of every legdrop table.
SAMPLE_LABEL = "sample"

#: Column positions shared by both batch streams.
INDEX, STAMP, VALUE, FLAGS = 0, 1, 2, 3

_INDEX_LIMIT = 2.0**53  # float64 holds every integer below this exactly


@dataclass(frozen=True)
class TableLayout:
    """An M x C table of float64 carried in a ``Float64MultiArray``.

    ``to_rclpy`` builds an rclpy message, ``to_rosbags`` a message of a
    rosbags type store; ``from_msg`` reads either kind (or anything with the
    same fields) back into an ``(M, C)`` float64 array, after checking it.
    """

    name: str
    columns: tuple[str, ...]

    @property
    def label(self) -> str:
        """The label of the column dimension: the column names joined by commas."""
        return ",".join(self.columns)

    @property
    def width(self) -> int:
        return len(self.columns)

    @property
    def where(self) -> str:
        """How error messages name this table."""
        return self.name

    def check(self, table: Any) -> np.ndarray:
        """``table`` as a float64 ``(M, C)`` array, or :class:`BatchError`.

        The array is never reshaped: a flat array or the wrong number of
        columns is an error.
        """
        try:
            arr = np.asarray(table, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise BatchError(f"{self.where}: table is not numeric: {exc}") from None
        if arr.ndim != 2 or arr.shape[1] != self.width:
            raise BatchError(
                f"{self.where}: table has shape {arr.shape}, expected (N, {self.width})"
                f" with columns {self.label}"
            )
        self._check_values(arr)
        return arr

    def _check_values(self, arr: np.ndarray) -> None:
        bad = ~np.isfinite(arr)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise BatchError(
                f"{self.where}: row {row}: {self.columns[col]} is {arr[row, col]},"
                " expected a finite number"
            )

    def to_rclpy(self, table: Any) -> Any:
        """A ``std_msgs.msg.Float64MultiArray`` (rclpy) holding ``table``."""
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension

        arr = self.check(table)
        msg = Float64MultiArray()
        msg.layout.dim = [
            MultiArrayDimension(label=label, size=size, stride=stride)
            for label, size, stride in self._dims(len(arr))
        ]
        msg.layout.data_offset = 0
        # array.array from bytes is ~10x faster than assigning the numpy array.
        msg.data = array.array("d", np.ascontiguousarray(arr).tobytes())
        return msg

    def to_rosbags(self, table: Any, typestore: Any) -> Any:
        """A ``std_msgs/msg/Float64MultiArray`` of a rosbags ``typestore``."""
        arr = self.check(table)
        types = typestore.types
        dim_type = types["std_msgs/msg/MultiArrayDimension"]
        layout_type = types["std_msgs/msg/MultiArrayLayout"]
        msg_type = types["std_msgs/msg/Float64MultiArray"]
        dims = [
            dim_type(label=label, size=size, stride=stride)
            for label, size, stride in self._dims(len(arr))
        ]
        return msg_type(
            layout=layout_type(dim=dims, data_offset=0),
            data=np.ascontiguousarray(arr).reshape(-1).copy(),
        )

    def from_cdr(
        self, data: bytes | bytearray | memoryview, *, check_values: bool = True
    ) -> np.ndarray:
        """:meth:`from_msg` of a serialised (CDR) ``Float64MultiArray``, as it
        comes off the wire or out of a bag, without deserialising it into a
        message first. ``check_values=False`` checks the layout only (a
        recorder that only counts the index column)."""
        try:
            msg = _parse_float64_multiarray(memoryview(data).cast("B"))
        except (struct.error, ValueError, UnicodeDecodeError) as exc:
            raise BatchError(f"{self.where}: not a serialised Float64MultiArray ({exc})") from None
        return self.from_msg(msg, check_values=check_values)

    def from_msg(self, msg: Any, *, check_values: bool = True) -> np.ndarray:
        """The ``(M, C)`` table of a ``Float64MultiArray``, checked.

        Works for rclpy messages and rosbags messages alike. Raises
        :class:`BatchError` when the layout labels or sizes are not the
        contract's, the data length does not match the layout, or a value
        is not allowed (see :meth:`check`).
        """
        try:
            dims = list(msg.layout.dim)
            data_offset = int(msg.layout.data_offset)
            data = msg.data
        except AttributeError as exc:
            raise BatchError(f"{self.where}: not a Float64MultiArray ({exc})") from None
        width = self.width
        if len(dims) != 2:
            raise BatchError(
                f"{self.where}: layout has {len(dims)} dimension(s), expected 2"
                f" ({SAMPLE_LABEL!r} and {self.label!r})"
            )
        rows, cols = dims
        if rows.label != SAMPLE_LABEL:
            raise BatchError(
                f"{self.where}: dim[0] is labelled {rows.label!r}, expected {SAMPLE_LABEL!r}"
            )
        if cols.label != self.label:
            raise BatchError(
                f"{self.where}: columns are labelled {cols.label!r}, expected {self.label!r}"
            )
        if cols.size != width or cols.stride != width:
            raise BatchError(
                f"{self.where}: dim[1] has size {cols.size} and stride {cols.stride},"
                f" expected {width} and {width}"
            )
        n = int(rows.size)
        if rows.stride != width * n:
            raise BatchError(
                f"{self.where}: dim[0] has size {n} and stride {rows.stride},"
                f" expected stride {width} * {n} = {width * n}"
            )
        if data_offset != 0:
            raise BatchError(f"{self.where}: data_offset is {data_offset}, expected 0")
        try:
            values = np.array(data, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise BatchError(f"{self.where}: data is not numeric: {exc}") from None
        if values.ndim != 1:
            raise BatchError(f"{self.where}: data is not a flat sequence of numbers")
        if values.size != width * n:
            raise BatchError(
                f"{self.where}: data holds {values.size} values, but the layout says"
                f" {n} x {width} = {width * n}"
            )
        table = values.reshape(n, width)
        if check_values:
            self._check_values(table)
        return table

    def _dims(self, n: int) -> list[tuple[str, int, int]]:
        return [(SAMPLE_LABEL, n, self.width * n), (self.label, self.width, self.width)]


@dataclass(frozen=True)
class BatchStream(TableLayout):
    """A full-rate sample stream: columns index, stamp_s, <value>, flags.

    - index: consecutive sample number of the device (gaps = lost samples),
      a whole number >= 0;
    - stamp_s: sample time in seconds on the publishing node's ROS clock;
    - value: calibrated measurement; may be NaN only in a flagged sample;
    - flags: bit field of :attr:`flag_type`, 0 = good sample.

    :attr:`unusable_flags` are the bits after which the value must not be
    used (a parity error, a saturated ADC); the other bits describe a sample
    whose value and stamp are right (read late, samples lost before it, a
    field-strength warning), which a consumer counts but may use.
    """

    topic: str = ""
    unit: str = ""
    rate_hz: float = 0.0
    flag_type: type[enum.IntFlag] = enum.IntFlag
    unusable_flags: int = 0

    @property
    def value_column(self) -> str:
        return self.columns[VALUE]

    @property
    def where(self) -> str:
        return f"{self.topic} batch"

    @functools.cached_property
    def known_flags(self) -> int:
        mask = 0
        for flag in self.flag_type:
            mask |= int(flag)
        return mask

    def _check_values(self, arr: np.ndarray) -> None:
        # Every batch of a live stream passes here: a few whole-array tests
        # first; the row-by-row checks, which decide, only when one fails
        # (or when a flagged sample carries NaN, which is allowed).
        if not len(arr) or self._looks_valid(arr):
            return
        self._explain(arr)

    def _looks_valid(self, arr: np.ndarray) -> bool:
        # Contiguous whole-array passes only (a sum over all, not per column:
        # ten times faster); True only where _explain would find nothing.
        if not math.isfinite(arr.sum()):  # a NaN or inf somewhere (or a huge value)
            bad = ~np.isfinite(arr[:, VALUE])
            if not bad.any() or (arr[bad, FLAGS] == 0).any():
                return False
            if not np.isfinite(arr[:, [INDEX, STAMP, FLAGS]]).all():
                return False
        # index and flags together (columns 0 and 3: a view), as few passes as can be
        whole = arr[:, INDEX : FLAGS + 1 : FLAGS - INDEX]
        with np.errstate(invalid="ignore"):  # (out of int64's range: refused below)
            ints = whole.astype(np.int64)
        if not (ints == whole).all():
            return False
        # One pass for the ranges: an index below 0 or from 2**53 on, or a flag
        # field that is negative or has an unknown bit, sets a refused bit.
        return not (ints & self._refused_bits).any()

    @functools.cached_property
    def _refused_bits(self) -> np.ndarray:
        """Per column of (index, flags): the int64 bits a valid value never has."""
        index_bits = int(_INDEX_LIMIT) - 1  # 2**53 - 1: every index below the limit
        return np.array([~index_bits, ~self.known_flags], dtype=np.int64)

    def _explain(self, arr: np.ndarray) -> None:
        """Raise the BatchError that says which row and column is wrong, if any."""
        where = self.where
        for col in (INDEX, STAMP, FLAGS):
            bad = ~np.isfinite(arr[:, col])
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                raise BatchError(
                    f"{where}: row {row}: {self.columns[col]} is {arr[row, col]},"
                    " expected a finite number"
                )
        for col, what in ((INDEX, "sample index"), (FLAGS, "flag field")):
            values = arr[:, col]
            bad = (values != np.floor(values)) | (values < 0) | (values >= _INDEX_LIMIT)
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                raise BatchError(
                    f"{where}: row {row}: {self.columns[col]} is {float(values[row])!r},"
                    f" expected a whole-number {what} >= 0"
                )
        unknown = arr[:, FLAGS].astype(np.int64) & ~self.known_flags
        if unknown.any():
            row = int(np.flatnonzero(unknown)[0])
            raise BatchError(
                f"{where}: row {row}: flags {int(arr[row, FLAGS])} has bits"
                f" {int(unknown[row]):#x} that are not {self.flag_type.__name__} bits"
            )
        bad = ~np.isfinite(arr[:, VALUE]) & (arr[:, FLAGS] == 0)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise BatchError(
                f"{where}: row {row}: {self.value_column} is {arr[row, VALUE]} in a sample"
                " flagged good (flags 0)"
            )


ENCODER = BatchStream(
    name="encoder",
    columns=("index", "stamp_s", "position_m", "flags"),
    topic=ENCODER_SAMPLES_TOPIC,
    unit="m",
    rate_hz=8000.0,
    flag_type=EncoderFlag,
    unusable_flags=int(
        EncoderFlag.PARITY_ERROR
        | EncoderFlag.CORDIC_OVERFLOW
        | EncoderFlag.LINEARITY_ALARM
        | EncoderFlag.OFFSET_NOT_READY
    ),
)

FORCE = BatchStream(
    name="force",
    columns=("index", "stamp_s", "force_n", "flags"),
    topic=FORCE_SAMPLES_TOPIC,
    unit="N",
    rate_hz=1000.0,
    flag_type=ForceFlag,
    unusable_flags=int(ForceFlag.SATURATED),
)

#: legdrop/work_loop: M x 2, filtered compression and force from TD to LO.
WORK_LOOP = TableLayout(name=WORK_LOOP_TOPIC, columns=("compression_m", "force_n"))


def _parse_float64_multiarray(data: memoryview) -> Any:
    """The fields of a CDR-serialised std_msgs/msg/Float64MultiArray (XCDR1,
    either byte order), as an object with the message's attribute names."""
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("no CDR encapsulation header")
    order = "<" if data[1] == 1 else ">"
    u32 = struct.Struct(order + "I")
    pos = 4

    def aligned(at: int, n: int) -> int:  # CDR aligns from the end of the header
        return at + (-(at - 4)) % n

    (ndim,) = u32.unpack_from(data, pos)
    pos += 4
    if ndim > 64:
        raise ValueError(f"{ndim} layout dimensions")
    dims = []
    for _ in range(ndim):
        (n,) = u32.unpack_from(data, pos)
        pos += 4
        if n < 1 or pos + n > len(data):
            raise ValueError("a dimension label runs past the message")
        label = bytes(data[pos : pos + n - 1]).decode("utf-8")
        pos = aligned(pos + n, 4)
        size, stride = struct.unpack_from(order + "II", data, pos)
        pos += 8
        dims.append(SimpleNamespace(label=label, size=size, stride=stride))
    data_offset, count = struct.unpack_from(order + "II", data, pos)
    pos = aligned(pos + 8, 8)
    if pos + 8 * count > len(data):
        raise ValueError(f"{count} values run past the message")
    values = np.frombuffer(data, dtype=order + "f8", count=count, offset=pos)
    return SimpleNamespace(layout=SimpleNamespace(dim=dims, data_offset=data_offset), data=values)
