"""A process's scheduling priority (its niceness), for every one of its threads.

A busy host (a compile, a browser, a stress test) shares the cores fairly
among everything that runs; the acquisition nodes and the recorder then get
a small share and fall behind the devices. A negative niceness gives them a
larger share (nice -10 weighs about nine times a normal process) without
real-time scheduling's power to lock the machine. Linux keeps the niceness
per thread, so it is set on each thread the process has (DDS starts its own
threads first); threads started later inherit it from the thread that
starts them. Lowering the niceness below 0 needs permission: root, the
CAP_SYS_NICE capability or a ``nice`` limit in /etc/security/limits.d.
"""

from __future__ import annotations

import os

#: The range of niceness Linux allows.
NICE_MIN, NICE_MAX = -20, 19


def check_nice(value: int) -> int:
    """``value`` as a niceness, or ValueError."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"nice must be a whole number, got {value!r}")
    if not NICE_MIN <= value <= NICE_MAX:
        raise ValueError(f"nice must be {NICE_MIN}..{NICE_MAX}, got {value}")
    return value


def set_process_nice(nice: int) -> str | None:
    """Set the niceness of every thread of this process.

    Returns None when done, or one line saying why it was not permitted
    (the process then keeps its niceness). Raises ValueError for a value
    out of range.
    """
    check_nice(nice)
    try:
        threads = [int(tid) for tid in os.listdir("/proc/self/task")]
    except OSError:
        threads = [0]
    for tid in threads:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        except PermissionError as exc:
            return (
                f"niceness {nice} is not permitted ({exc.strerror}): running at"
                f" {os.getpriority(os.PRIO_PROCESS, 0)}; allow it with a 'nice' limit in"
                " /etc/security/limits.d (see docs/bench-and-pi.md)"
            )
    return None


def name_this_thread(name: str) -> None:
    """Give the calling thread ``name`` (its first 15 bytes) in the OS, so
    that ``top -H``, ``ps -L`` and /proc show which thread of a node costs
    what. Python 3.11 keeps thread names to itself. Nothing happens where the
    OS does not allow it."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass
