"""The ``main()`` of every legdrop node, in one place.

Initialises rclpy, builds the node, spins it, treats Ctrl-C and an external
shutdown as a normal end, and shuts down cleanly. A node that cannot start
because of a bad parameter or missing hardware raises one of
``startup_errors`` from its constructor: that becomes one line on stderr and
exit status 2, not a traceback.

A node may have
- ``finished``: an ``rclpy.task.Future``; spinning stops when it completes;
- ``finish()``: called once after spinning (also after Ctrl-C); its return
  value is the exit status.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor


def run_node(
    make_node: Callable[[], Any],
    args: list[str] | None = None,
    *,
    prog: str,
    startup_errors: tuple[type[BaseException], ...] = (ValueError,),
) -> int:
    """Run the node that ``make_node()`` builds; the process exit status.

    A parameter of the wrong type (rclpy's ParameterException) is always a
    start-up error.
    """
    startup_errors = (*startup_errors, ParameterException)
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        try:
            node = make_node()
        except startup_errors as exc:
            print(f"{prog}: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        finished = getattr(node, "finished", None)
        try:
            if finished is None:
                executor.spin()
            else:
                executor.spin_until_future_complete(finished)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            executor.remove_node(node)
            if hasattr(node, "finish"):
                status = int(node.finish())
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status
