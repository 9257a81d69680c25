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
    node: Any, name: str, default: int, description: str = "", *, minimum: int | None = None
) -> int:
    """Declare an integer parameter and return its value."""
    value = node.declare_parameter(
        name, int(default), ParameterDescriptor(description=description)
    ).value
    if minimum is not None and value < minimum:
        raise ValueError(f"parameter {name} must be >= {minimum}, got {value!r}")
    return int(value)
