#!/usr/bin/env python3
"""Throughput of the force frame parser, against a naive byte-at-a-time parser.

Both parse the same bytes in the same run: 100 000 frames (100 s of the
Arduino's stream) fed in chunks of a USB burst's size and in large chunks,
clean and with damage (1 % of the frames with a flipped bit, 1 % followed
by 7 bytes of garbage), five runs each, alternating; each one's best run
counts. The target is 200 000 frames per second (200 times
the stream's rate) for FrameParser on the clean stream.

    .venv/bin/python bench/force_parser.py

The machine is shared: the load average is printed with the figures.
"""

from __future__ import annotations

import os
import time

import numpy as np

from legdrop_daq.force_protocol import (
    FRAME_SIZE,
    SYNC0,
    SYNC1,
    TYPE_SAMPLE,
    TYPE_STATUS,
    FrameParser,
    crc8,
    encode_frame,
)

FRAMES = 100_000
TARGET = 200_000


class NaiveParser:
    """One byte at a time: hunt the sync word, collect ten bytes, check the
    CRC. No structure checks (it passes the damaged frames CRC-8 misses)."""

    def __init__(self) -> None:
        self.state = 0
        self.body = bytearray()
        self.crc_errors = 0

    def feed(self, data: bytes) -> list[tuple[int, int, int, int]]:
        out = []
        for byte in data:
            if self.state == 0:
                self.state = 1 if byte == SYNC0 else 0
            elif self.state == 1:
                self.state = 2 if byte == SYNC1 else (1 if byte == SYNC0 else 0)
                self.body.clear()
            else:
                self.body.append(byte)
                if len(self.body) == FRAME_SIZE - 2:
                    self.state = 0
                    if crc8(self.body) != 0:
                        self.crc_errors += 1
                        continue
                    b = self.body
                    out.append(
                        (
                            b[0],
                            b[1] | b[2] << 8,
                            int.from_bytes(b[3:7], "little"),
                            b[7] | b[8] << 8,
                        )
                    )
        return out


def stream(damaged: bool) -> bytes:
    rng = np.random.default_rng(1)
    parts = []
    for k in range(FRAMES):
        frame = bytearray(encode_frame(TYPE_SAMPLE, k, 1000 * k, (k * 7) % 1024))
        if damaged and rng.random() < 0.01:
            frame[rng.integers(2, FRAME_SIZE)] ^= 0x10
        parts.append(bytes(frame))
        if k % 1000 == 999:
            parts.append(encode_frame(TYPE_STATUS, k, 1000 * k + 300, 0))
        if damaged and rng.random() < 0.01:
            parts.append(bytes(rng.integers(0, 256, 7).astype(np.uint8)))
    return b"".join(parts)


def rate(parser_type: type, data: bytes, chunk: int) -> tuple[float, int]:
    parser = parser_type()
    n = 0
    start = time.perf_counter()
    for i in range(0, len(data), chunk):
        n += len(parser.feed(data[i : i + chunk]))
    if hasattr(parser, "flush"):
        n += len(parser.flush())
    return n / (time.perf_counter() - start), n


def main() -> int:
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{'stream':8} {'chunk':>6} {'FrameParser':>14} {'naive':>14} {'ratio':>6}")
    ok = True
    for damaged in (False, True):
        data = stream(damaged)
        for chunk in (64, 4096):
            # Alternate the two, five runs each, and keep each one's best run:
            # the machine is shared, and a burst of other work hits one run.
            runs = [
                (rate(FrameParser, data, chunk), rate(NaiveParser, data, chunk)) for _ in range(5)
            ]
            fast, n_fast = max(r[0] for r in runs)
            slow, n_slow = max(r[1] for r in runs)
            name = "damaged" if damaged else "clean"
            print(
                f"{name:8} {chunk:6d} {fast:10.0f} f/s {slow:10.0f} f/s {fast / slow:5.1f}x"
                f"   ({n_fast} and {n_slow} frames)"
            )
            if not damaged:
                ok &= fast >= TARGET
    print(f"load average after:  {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"target {TARGET} frames/s on the clean stream: {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
