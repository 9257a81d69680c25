"""Sample stamps (float seconds on the node clock) as a message header's
builtin_interfaces/Time: whole seconds and nanoseconds. No ROS import."""

from __future__ import annotations

import math

__all__ = ["stamp_parts"]


def stamp_parts(stamp_s: float) -> tuple[int, int]:
    """(sec, nanosec) of a builtin_interfaces/Time for ``stamp_s`` seconds
    (nanosec kept under 10^9 where the float rounds up to it)."""
    sec = math.floor(stamp_s)
    return int(sec), min(round((stamp_s - sec) * 1e9), 999_999_999)
