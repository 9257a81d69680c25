"""Declaring node parameters the way a bench user types them.

``ros2 run ... -p duration_s:=10`` passes an integer, and a parameter
declared with a float default then refuses it with a type error. The
helpers here declare numeric parameters with dynamic typing, accept an
integer where a float is meant, check the range, and turn anything else
into a ValueError that names the parameter (which the node's main prints as
one line). A parameter that acts only at start is declared read-only, so
that ``ros2 param set`` refuses it and says so instead of reporting a
change that does nothing; :func:`warn_unknown_parameters` names, in one
warning each, the parameters a node was given but does not have (a typo).
"""

from __future__ import annotations

import difflib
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
    maximum: float | None = None,
    positive: bool = False,
    read_only: bool = False,
) -> float:
    """Declare a float parameter (integers accepted) and return its value."""
    descriptor = ParameterDescriptor(
        description=description, dynamic_typing=True, read_only=read_only
    )
    value = node.declare_parameter(name, float(default), descriptor).value
    return check_float(name, value, minimum=minimum, maximum=maximum, positive=positive)


def check_float(
    name: str,
    value: Any,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    positive: bool = False,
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
    if maximum is not None and number > maximum:
        raise ValueError(f"parameter {name} must be <= {maximum:g}, got {value!r}")
    return number


def declare_int(
    node: Any,
    name: str,
    default: int,
    description: str = "",
    *,
    minimum: int | None = None,
    maximum: int | None = None,
    read_only: bool = False,
) -> int:
    """Declare an integer parameter and return its value."""
    value = node.declare_parameter(
        name, int(default), ParameterDescriptor(description=description, read_only=read_only)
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
        minimum=NICE_MIN, maximum=NICE_MAX, read_only=True,
    )  # fmt: skip
    if nice:
        warning = set_process_nice(nice)
        if warning:
            node.get_logger().warning(warning)
    return nice


def declare_batch_periods(node: Any, default_batch_s: float) -> tuple[float, float]:
    """A sensor node's ``batch_period_s`` (the time span of one batch) and
    ``publish_period_s`` (how often it wakes to publish the batches due: a
    wake costs more than a batch, so two at a time by default, or one when
    the batches are longer), both
    read-only; ValueError when the wakes would come more often than batches."""
    batch_period_s = declare_float(
        node, "batch_period_s", default_batch_s, "time span of one batch, up to 1 s",
        positive=True, maximum=1.0, read_only=True,
    )  # fmt: skip
    publish_period_s = declare_float(
        node, "publish_period_s", max(2 * default_batch_s, batch_period_s),
        "how often the node wakes to publish the batches due (>= batch_period_s)",
        positive=True, maximum=1.0, read_only=True,
    )  # fmt: skip
    if publish_period_s < batch_period_s:
        raise ValueError(
            f"parameter publish_period_s ({publish_period_s:g} s) must not be shorter"
            f" than batch_period_s ({batch_period_s:g} s)"
        )
    return batch_period_s, publish_period_s


def declare_string(
    node: Any,
    name: str,
    default: str,
    description: str = "",
    *,
    choices: tuple[str, ...] | None = None,
    read_only: bool = False,
) -> str:
    """Declare a string parameter and return its value (ValueError if it is
    not one of ``choices``)."""
    value = node.declare_parameter(
        name, default, ParameterDescriptor(description=description, read_only=read_only)
    ).value
    if choices is not None and value not in choices:
        raise ValueError(f"parameter {name} must be one of {', '.join(choices)}, got {value!r}")
    return str(value)


def warn_unknown_parameters(node: Any) -> list[str]:
    """Warn about each parameter the node was given (``-p``, a parameter
    file) but does not have, with the nearest name it has; returns them.

    Call it after the node has declared its parameters.
    """
    # rclpy keeps the values given at start, declared or not, in this mapping.
    given = getattr(node, "_parameter_overrides", {}) or {}
    known = sorted(node.list_parameters([], 0).names)
    unknown = sorted(name for name in given if not node.has_parameter(name))
    for name in unknown:
        near = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
        hint = f"; did you mean {near[0]}?" if near else ""
        node.get_logger().warning(
            f"parameter {name!r} is not a parameter of {node.get_name()} and is ignored{hint}"
        )
    return unknown
