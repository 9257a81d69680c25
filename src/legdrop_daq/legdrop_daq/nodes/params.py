"""Declaring node parameters the way a bench user types them.

``ros2 run ... -p duration_s:=10`` passes an integer, and a parameter
declared with a float default then refuses it with a type error. The
helpers here declare numeric parameters with dynamic typing, accept an
integer where a float is meant, and turn anything else into a ValueError
that names the parameter (which the node's main prints as one line).
"""

from __future__ import annotations

import math
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor

from legdrop_daq.nodes.priority import NICE_MAX, NICE_MIN, set_process_nice


def declare_float(
    node: Any,
    name: str,
    default: float,
    description: str = "",
    *,
    minimum: float | None = None,
    positive: bool = False,
) -> float:
    """Declare a float parameter (integers accepted) and return its value."""
    value = node.declare_parameter(
        name, float(default), ParameterDescriptor(description=description, dynamic_typing=True)
    ).value
    return check_float(name, value, minimum=minimum, positive=positive)


def check_float(
    name: str, value: Any, *, minimum: float | None = None, positive: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"parameter {name} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"parameter {name} must be finite, got {value!r}")
    if positive and number <= 0.0:
        raise ValueError(f"parameter {name} must be > 0, got {value!r}")
    if minimum is not None and number < minimum:
        raise ValueError(f"parameter {name} must be >= {minimum:g}, got {value!r}")
    return number


def declare_int(
    node: Any,
    name: str,
    default: int,
    description: str = "",
    *,
    minimum: int | None = None,
    maximum: int | None = None,
) -> int:
    """Declare an integer parameter and return its value."""
    value = node.declare_parameter(
        name, int(default), ParameterDescriptor(description=description)
    ).value
    if minimum is not None and value < minimum:
        raise ValueError(f"parameter {name} must be >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"parameter {name} must be <= {maximum}, got {value!r}")
    return int(value)


def declare_nice(node: Any) -> int:
    """Declare parameter ``nice`` and give the node's process that niceness
    (every thread; see :mod:`legdrop_daq.nodes.priority`). 0 leaves it as
    started. Warns once when a negative value is not permitted."""
    nice = declare_int(
        node, "nice", 0,
        "niceness of the node's process (all its threads), -20..19; below 0 gives it a"
        " larger share of a busy machine and needs permission; 0 = as started",
        minimum=NICE_MIN, maximum=NICE_MAX,
    )  # fmt: skip
    if nice:
        warning = set_process_nice(nice)
        if warning:
            node.get_logger().warning(warning)
    return nice
