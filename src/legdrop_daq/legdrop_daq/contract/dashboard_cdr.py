"""The dashboard messages (JointState, WrenchStamped) as their CDR bytes.

rclpy publishes a message object by converting it field by field into its C
struct and serialising that: at the 100 to 1000 messages a second of
``legdrop/encoder/joint_state``, ``legdrop/force/wrench`` and
``legdrop/contact`` this costs a node more than the rest of its work. Their
layouts are fixed (one joint, one frame id), so every message is the same
bytes but for its stamp and values: written here once, with only those
patched in per message, and published as serialised bytes (rclpy's
``publish`` takes ``bytes``). Subscribers see the same messages.

The bytes are ROS 2's CDR: the encapsulation header 00 01 00 00 (plain CDR,
little-endian), then the fields in order, each primitive aligned to its size
from the end of that header, padding zero: as rosbags writes it (rclpy's
serialiser also pads after an empty sequence; both read either).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

__all__ = ["JointStateCdr", "WrenchStampedCdr", "stamp_parts"]

_ENCAPSULATION = b"\x00\x01\x00\x00"


def stamp_parts(stamp_s: float) -> tuple[int, int]:
    """(sec, nanosec) of a builtin_interfaces/Time for ``stamp_s`` seconds."""
    sec = math.floor(stamp_s)
    return int(sec), min(round((stamp_s - sec) * 1e9), 999_999_999)


class _Writer:
    """A CDR body under construction, remembering where values go."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION)

    def align(self, size: int) -> None:
        self.buf += bytes(-(len(self.buf) - len(_ENCAPSULATION)) % size)

    def u32(self, value: int) -> int:
        self.align(4)
        at = len(self.buf)
        self.buf += struct.pack("<I", value)
        return at

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self.u32(len(data))
        self.buf += data

    def header(self, frame_id: str) -> int:
        """std_msgs/Header: where its stamp (int32 sec, uint32 nanosec) goes."""
        at = self.u32(0)
        self.u32(0)
        self.string(frame_id)
        return at

    def doubles(self, n: int, *, sequence: bool) -> int:
        """n float64 (a sequence: its length first); where the first goes.
        An empty sequence ends at its length (nothing to align)."""
        if sequence:
            self.u32(n)
        if n:
            self.align(8)
        at = len(self.buf)
        self.buf += bytes(8 * n)
        return at


class JointStateCdr:
    """sensor_msgs/JointState with fixed joint names and frame id: ``npos``,
    ``nvel``, ``neff`` values in position, velocity and effort (each either
    one per joint or none)."""

    def __init__(
        self, names: Sequence[str], *, frame_id: str = "", position: bool = True,
        velocity: bool = True, effort: bool = True,
    ) -> None:  # fmt: skip
        n = len(names)
        w = _Writer()
        self._stamp_at = w.header(frame_id)
        w.u32(n)
        for name in names:
            w.string(name)
        self._arrays = []
        for present in (position, velocity, effort):
            count = n if present else 0
            self._arrays.append((w.doubles(count, sequence=True), count))
        self._template = bytes(w.buf)

    def encode(
        self, stamp_s: float, position: Sequence[float] = (), velocity: Sequence[float] = (),
        effort: Sequence[float] = (),
    ) -> bytes:  # fmt: skip
        """The message's bytes: each given array must have the length the
        constructor set (empty for an array it left out)."""
        buf = bytearray(self._template)
        struct.pack_into("<iI", buf, self._stamp_at, *stamp_parts(stamp_s))
        for (at, count), values in zip(self._arrays, (position, velocity, effort), strict=True):
            if len(values) != count:
                raise ValueError(f"JointState array of {len(values)} values, expected {count}")
            struct.pack_into(f"<{count}d", buf, at, *values)
        return bytes(buf)


class WrenchStampedCdr:
    """geometry_msgs/WrenchStamped with a fixed frame id."""

    def __init__(self, frame_id: str = "") -> None:
        w = _Writer()
        self._stamp_at = w.header(frame_id)
        self._wrench_at = w.doubles(6, sequence=False)  # force xyz, torque xyz
        self._template = bytes(w.buf)

    def encode(
        self, stamp_s: float, force: Sequence[float] = (0.0, 0.0, 0.0),
        torque: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> bytes:  # fmt: skip
        buf = bytearray(self._template)
        struct.pack_into("<iI", buf, self._stamp_at, *stamp_parts(stamp_s))
        struct.pack_into("<6d", buf, self._wrench_at, *force, *torque)
        return bytes(buf)
