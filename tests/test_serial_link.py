"""The force bridge's serial reader (legdrop_daq.force.serial_link) when the
device goes: what it read before the port failed is handed on, then the loss
is said. The port is a stand-in at the very edge (what pyserial's Serial
gives the reader: read, in_waiting), failing as a vanished USB device does
(EIO), at each point of a wake."""

from __future__ import annotations

import errno
import threading

import pytest

from legdrop_daq.force.serial_link import LinkState, SerialLink


class VanishingPort:
    """Gives ``first`` on the first read, ``rest`` as waiting bytes; fails
    with EIO at the ``fail_at``-th look at in_waiting, or at a read once
    everything was read."""

    def __init__(self, first: bytes, rest: bytes, fail_at: int) -> None:
        self._first, self._rest, self._fail_at = first, rest, fail_at
        self._looks = 0

    def reset_input_buffer(self) -> None:
        pass

    def read(self, size: int = 1) -> bytes:
        if self._first:
            out, self._first = self._first, b""
            return out
        if not self._rest:
            raise OSError(errno.EIO, "Input/output error")
        out, self._rest = self._rest[:size], self._rest[size:]
        return out

    @property
    def in_waiting(self) -> int:
        self._looks += 1
        if self._looks >= self._fail_at:
            raise OSError(errno.EIO, "Input/output error")
        return len(self._rest)

    def close(self) -> None:
        pass


@pytest.mark.parametrize(("fail_at", "expected"), [(1, b"A"), (2, b"ABCD"), (3, b"ABCD")])
def test_bytes_read_before_the_device_went_are_handed_on_before_the_loss(fail_at, expected):
    got: list[bytes] = []
    lost = threading.Event()

    def on_state(state: LinkState, message: str) -> None:
        if state is LinkState.LOST:
            lost.set()

    link = SerialLink(
        lambda: VanishingPort(b"A", b"BCD", fail_at),
        on_data=lambda chunks: got.extend(data for data, _ in chunks),
        on_state=on_state, retry_period_s=10.0,
    )  # fmt: skip
    link.start()
    try:
        assert lost.wait(5.0)
    finally:
        link.stop()
    assert b"".join(got) == expected
    assert link.bytes_read == len(expected)
