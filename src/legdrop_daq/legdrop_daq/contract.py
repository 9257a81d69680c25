"""The topic contract of DESIGN.md section 4, in one place.

Every part of legdrop that publishes or reads a legdrop topic imports its
names, QoS, batch layout, flag bits and condition format from here: the
acquisition nodes (legdrop_daq), the simulator (legdrop_sim) and the analysis
(legdrop_analysis), live over DDS and offline over rosbag2 files.

This module does not import rclpy or rosbags at import time, so the numerical
cores and their tests use it without a ROS runtime. The few functions that
build ROS objects import what they need when they are called.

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
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "BATCH_PERIOD_S",
    "BATCH_QOS",
    "CONDITION_QOS",
    "CONDITION_TOPIC",
    "DASHBOARD_QOS",
    "DIAGNOSTICS_QOS",
    "DIAGNOSTICS_TOPIC",
    "DROP_MODES",
    "DROP_TOPIC",
    "ENCODER",
    "ENCODER_JOINT_STATE_TOPIC",
    "ENCODER_SAMPLES_TOPIC",
    "FLAGS",
    "FORCE",
    "FORCE_SAMPLES_TOPIC",
    "FORCE_WRENCH_TOPIC",
    "INDEX",
    "RESULT_QOS",
    "SAMPLE_LABEL",
    "SLIDER_JOINT",
    "STAMP",
    "TOPICS",
    "VALUE",
    "WORK_LOOP",
    "WORK_LOOP_TOPIC",
    "BatchError",
    "BatchStream",
    "Condition",
    "ConditionError",
    "ContractError",
    "EncoderFlag",
    "ForceFlag",
    "QosSpec",
    "TableLayout",
    "TopicSpec",
    "parse_condition",
    "rclpy_qos",
    "rosbags_qos",
    "topic_spec",
]

# --------------------------------------------------------------------------
# Topic names. All relative, so that one namespace per bench works
# (``--ros-args -r __ns:=/bench2``); only /diagnostics is global by ROS
# convention.

ENCODER_SAMPLES_TOPIC = "legdrop/encoder/samples"
FORCE_SAMPLES_TOPIC = "legdrop/force/samples"
ENCODER_JOINT_STATE_TOPIC = "legdrop/encoder/joint_state"
FORCE_WRENCH_TOPIC = "legdrop/force/wrench"
CONDITION_TOPIC = "legdrop/condition"
DROP_TOPIC = "legdrop/drop"
WORK_LOOP_TOPIC = "legdrop/work_loop"
DIAGNOSTICS_TOPIC = "/diagnostics"

#: Name of the slider joint in legdrop/encoder/joint_state.
SLIDER_JOINT = "slider"

#: Time span of one published batch of a full-rate stream.
BATCH_PERIOD_S = 0.01


class ContractError(ValueError):
    """A message or a value does not follow the legdrop topic contract."""


class BatchError(ContractError):
    """A batch (or work-loop table) is malformed; the message says how."""


class ConditionError(ContractError):
    """A condition string is not a valid legdrop condition."""


# --------------------------------------------------------------------------
# Quality of service


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data, so that it can be written into a bag's
    metadata as well as turned into an rclpy profile (:func:`rclpy_qos`)."""

    reliability: str  # "reliable" or "best_effort"
    durability: str  # "volatile" or "transient_local"
    depth: int
    history: str = "keep_last"

    def __post_init__(self) -> None:
        if self.reliability not in ("reliable", "best_effort"):
            raise ValueError(f"unknown reliability {self.reliability!r}")
        if self.durability not in ("volatile", "transient_local"):
            raise ValueError(f"unknown durability {self.durability!r}")
        if self.history != "keep_last":
            raise ValueError(f"unsupported history {self.history!r}")
        if self.depth < 1:
            raise ValueError(f"depth must be at least 1, got {self.depth}")


#: Full-rate batch topics: nothing may be lost. Reliable keep-last drops the
#: oldest batch a subscriber has not yet acknowledged once ``depth`` newer
#: ones are queued, so the depth is how long a subscriber may stall (a
#: recorder flushing to disk, a busy workstation) before it loses data: ten
#: seconds of 10 ms batches. (With 100, one second, the emulated bench's
#: listener lost 1.6 s of force batches while the machine was overloaded.)
BATCH_QOS = QosSpec("reliable", "volatile", 1000)
#: legdrop/condition: the last condition reaches nodes that start later
#: (a recorder, an analysis node started mid-session).
CONDITION_QOS = QosSpec("reliable", "transient_local", 1)
#: legdrop/drop and legdrop/work_loop: one message per drop, none lost.
RESULT_QOS = QosSpec("reliable", "volatile", 100)
#: Decimated dashboard topics (joint_state, wrench). Reliable publishers
#: serve best-effort subscribers (plotting tools) as well as reliable ones.
DASHBOARD_QOS = QosSpec("reliable", "volatile", 10)
#: /diagnostics, as the ROS diagnostics tools expect it.
DIAGNOSTICS_QOS = QosSpec("reliable", "volatile", 10)


def rclpy_qos(spec: QosSpec) -> Any:
    """The rclpy ``QoSProfile`` for ``spec`` (imports rclpy on first use)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=(
            ReliabilityPolicy.RELIABLE
            if spec.reliability == "reliable"
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL
            if spec.durability == "transient_local"
            else DurabilityPolicy.VOLATILE
        ),
    )


def rosbags_qos(spec: QosSpec) -> Any:
    """The rosbags ``Qos`` for ``spec``: what a bag records as the offered QoS."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    # RMW_DURATION_INFINITE (2**63 - 1 ns), as Jazzy's rosbag2 records it
    infinite = QosTime(sec=9223372036, nsec=854775807)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=spec.depth,
        reliability=(
            QosReliability.RELIABLE
            if spec.reliability == "reliable"
            else QosReliability.BEST_EFFORT
        ),
        durability=(
            QosDurability.TRANSIENT_LOCAL
            if spec.durability == "transient_local"
            else QosDurability.VOLATILE
        ),
        deadline=infinite,
        lifespan=infinite,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=infinite,
        avoid_ros_namespace_conventions=False,
    )


# --------------------------------------------------------------------------
# Flag bits (0 = good sample)


class EncoderFlag(enum.IntFlag):
    """Flag bits of legdrop/encoder/samples."""

    PARITY_ERROR = 1
    CORDIC_OVERFLOW = 2  # COF = 1
    LINEARITY_ALARM = 4  # LIN = 1
    FIELD_TOO_STRONG = 8  # MagINC
    FIELD_TOO_WEAK = 16  # MagDEC
    OFFSET_NOT_READY = 32  # OCF = 0: offset compensation not finished
    LATE = 64  # sample taken after its deadline


class ForceFlag(enum.IntFlag):
    """Flag bits of legdrop/force/samples."""

    SAMPLES_LOST = 1  # samples were lost before this one
    SATURATED = 2  # ADC at a rail


# --------------------------------------------------------------------------
# Tables in Float64MultiArray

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

    def from_msg(self, msg: Any) -> np.ndarray:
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
        if not np.isfinite(arr.sum(axis=0)).all():  # a NaN or inf anywhere
            return False
        whole = arr[:, ::3]  # index and flags columns
        ints = whole.astype(np.int64)
        if not (ints == whole).all() or ints.min() < 0 or ints.max() >= _INDEX_LIMIT:
            return False
        return not (ints[:, 1] & ~self.known_flags).any()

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


# --------------------------------------------------------------------------
# Every legdrop topic with its message type and QoS (recorder, player, bags)


@dataclass(frozen=True)
class TopicSpec:
    name: str  # relative, as in the contract
    msgtype: str  # ROS 2 type name, e.g. "std_msgs/msg/Float64MultiArray"
    qos: QosSpec


TOPICS = (
    TopicSpec(ENCODER_SAMPLES_TOPIC, "std_msgs/msg/Float64MultiArray", BATCH_QOS),
    TopicSpec(FORCE_SAMPLES_TOPIC, "std_msgs/msg/Float64MultiArray", BATCH_QOS),
    TopicSpec(ENCODER_JOINT_STATE_TOPIC, "sensor_msgs/msg/JointState", DASHBOARD_QOS),
    TopicSpec(FORCE_WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped", DASHBOARD_QOS),
    TopicSpec(CONDITION_TOPIC, "std_msgs/msg/String", CONDITION_QOS),
    TopicSpec(DROP_TOPIC, "diagnostic_msgs/msg/DiagnosticStatus", RESULT_QOS),
    TopicSpec(WORK_LOOP_TOPIC, "std_msgs/msg/Float64MultiArray", RESULT_QOS),
    TopicSpec(DIAGNOSTICS_TOPIC, "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS),
)


def topic_spec(name: str) -> TopicSpec:
    """The spec of a legdrop topic, by its contract name or any name ending in it
    (a namespaced name such as ``/bench2/legdrop/drop``)."""
    bare = name.lstrip("/")
    for spec in TOPICS:
        contract_name = spec.name.lstrip("/")
        if bare == contract_name or bare.endswith("/" + contract_name):
            return spec
    raise ContractError(f"{name!r} is not a legdrop topic")


# --------------------------------------------------------------------------
# Condition (legdrop/condition, std_msgs/String holding a JSON object)

DROP_MODES = ("free", "slow")
_CONDITION_KEYS = ("setup", "orifice", "drop", "height_m", "mass_kg")


@dataclass(frozen=True)
class Condition:
    """The experimental condition of the drops that follow.

    - setup: label of the leg set-up (e.g. "spring_only", "hydraulic_1214H");
    - orifice: damper orifice setting, or None for no damper / not applicable;
    - drop: "free" (released from a height) or "slow" (lowered by hand);
    - height_m: foot clearance at release in metres (required for free drops,
      may be None for slow drops);
    - mass_kg: drop mass in kilograms.
    """

    setup: str
    drop: str
    mass_kg: float
    height_m: float | None = None
    orifice: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.setup, str) or not self.setup.strip():
            raise ConditionError(f"condition: setup must be a non-empty string, got {self.setup!r}")
        if self.setup != self.setup.strip():
            raise ConditionError(
                f"condition: setup {self.setup!r} has leading or trailing white space"
            )
        if self.drop not in DROP_MODES:
            raise ConditionError(
                f"condition: drop must be one of {', '.join(map(repr, DROP_MODES))},"
                f" got {self.drop!r}"
            )
        mass = _number("mass_kg", self.mass_kg)
        if mass <= 0.0:
            raise ConditionError(f"condition: mass_kg must be > 0, got {self.mass_kg!r}")
        object.__setattr__(self, "mass_kg", mass)
        if self.height_m is None:
            if self.drop == "free":
                raise ConditionError("condition: a free drop needs height_m (the release height)")
        else:
            height = _number("height_m", self.height_m)
            if height < 0.0:
                raise ConditionError(f"condition: height_m must be >= 0, got {self.height_m!r}")
            object.__setattr__(self, "height_m", height)
        orifice = self.orifice
        scalar = orifice is None or isinstance(orifice, (str, int, float))
        if isinstance(orifice, bool) or not scalar:
            raise ConditionError(
                f"condition: orifice must be a string, a number or null, got {orifice!r}"
            )
        if isinstance(orifice, (int, float)):
            orifice = json.dumps(orifice)
        if isinstance(orifice, str):
            orifice = orifice.strip() or None
        object.__setattr__(self, "orifice", orifice)

    def to_dict(self) -> dict[str, Any]:
        return {key: getattr(self, key) for key in _CONDITION_KEYS}

    def to_json(self) -> str:
        """The canonical JSON text (sorted keys) published on legdrop/condition."""
        return json.dumps(self.to_dict(), sort_keys=True)


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConditionError(f"condition: {key} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ConditionError(f"condition: {key} must be finite, got {value!r}")
    return number


def parse_condition(text: str | bytes) -> Condition:
    """The :class:`Condition` of a legdrop/condition JSON text.

    Raises :class:`ConditionError` with a one-line reason when the text is
    not JSON, not an object, misses a required key, has an unknown key (a
    typo such as "height" must not pass silently) or a value out of range.
    """
    try:
        obj = json.loads(text)
    except (ValueError, TypeError) as exc:
        raise ConditionError(f"condition is not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise ConditionError(f"condition must be a JSON object, got {type(obj).__name__}")
    unknown = sorted(set(obj) - set(_CONDITION_KEYS))
    if unknown:
        raise ConditionError(
            f"condition has unknown key(s) {', '.join(map(repr, unknown))};"
            f" known keys are {', '.join(_CONDITION_KEYS)}"
        )
    missing = [key for key in ("setup", "drop", "mass_kg") if key not in obj]
    if missing:
        raise ConditionError(f"condition misses key(s) {', '.join(map(repr, missing))}")
    return Condition(
        setup=obj["setup"],
        drop=obj["drop"],
        mass_kg=obj["mass_kg"],
        height_m=obj.get("height_m"),
        orifice=obj.get("orifice"),
    )
