"""Command lines of the legdrop tools: one parser habit, checked option values.

Every legdrop command builds its parser with :class:`ArgumentParser`: the
help shows each option's default, and bad input is one line on stderr and
exit status 2 (``prog: error: ...; see prog --help``), never a usage block
or a traceback. The ``type=`` helpers check range and type at the boundary,
so a command never starts with a value it cannot use (a negative duration,
a start time that overflows, a NaN).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import Any, NoReturn


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)`` for every option that has a default worth showing."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or default is None
            or default is False
            or default == argparse.SUPPRESS
        ):
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            return f"{text} (default: %(default)s)" if text else "(default: %(default)s)"
        return text


class ArgumentParser(argparse.ArgumentParser):
    """argparse with defaults in the help and one-line errors (exit status 2)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {one_line(message)}; see {self.prog} --help", file=sys.stderr)
        sys.exit(2)


def one_line(text: str) -> str:
    """``text`` with its control characters (a newline in an argument) escaped,
    so that a message about bad input stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def float_range(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
) -> Callable[[str], float]:
    """An argparse ``type`` for a finite float in [low, high] (or (low, high]
    with ``low_open``)."""

    def parse(text: str) -> float:
        value = _number(text)
        if low is not None and (value <= low if low_open else value < low):
            raise argparse.ArgumentTypeError(f"{text} is not {'>' if low_open else '>='} {low:g}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{text} is not <= {high:g}")
        return value

    parse.__name__ = "number"  # argparse names the type in its messages
    return parse


def int_range(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` for a whole number in [low, high]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if low is not None and value < low:
            raise argparse.ArgumentTypeError(f"{text} is not >= {low}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{text} is not <= {high}")
        return value

    parse.__name__ = "whole number"
    return parse


#: Durations and periods in seconds: finite and >= 0.
non_negative = float_range(0.0)
#: Rates, factors, masses: finite and > 0.
positive = float_range(0.0, low_open=True)
