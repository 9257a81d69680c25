#!/usr/bin/env python3
"""The force frame parser on a long damaged stream: intact frames lost, damaged ones delivered.

    .venv/bin/python bench/force_parser_damage.py [--frames 196000] [--damaged 0.02]
                                                  [--max-flips 8] [--seed 1]

A stream of sample frames at 1 kHz with a status frame a second (the
firmware's), damaged in a fraction of its frames the ways a USB serial link
does: 1 to ``--max-flips`` bits flipped (four or more in one frame can pass
CRC-8, 1 in 256), 1 to 3 bytes lost, a frame cut short, 1 to 3 bytes
inserted, garbage after a frame (plain, with a stray sync word, or a
well-formed frame of another stream). It is fed to FrameParser in chunks of
1 to 64 bytes. The oracle is the stream: a frame is intact when its own 12
bytes are there in a row where it was put. Printed: intact frames, those not
delivered (and how many of them are the two patterns that are byte for byte
a damaged stream, see tests/test_force_parser_fuzz.py), delivered frames
that are not intact (damage CRC-8 missed), per kind of damage.
"""

from __future__ import annotations

import argparse
import os
import time
from collections import Counter

import numpy as np

from legdrop_daq.force.calibration import ADC_MAX_COUNT
from legdrop_daq.force.protocol import (
    FRAME_SIZE,
    SYNC,
    TYPE_SAMPLE,
    TYPE_STATUS,
    Frame,
    FrameParser,
    crc8,
    encode_frame,
)

KINDS = ("flip", "drop", "cut", "insert", "garbage", "sync", "foreign")


def build(rng: np.random.Generator, n: int, damaged: float, max_flips: int):
    frames, kinds = [], []
    seq0, t0 = 65_000, 2**32 - 3_000_000  # both wrap early on
    for k in range(n):
        t = (t0 + 1000 * k) % 2**32
        frames.append(Frame(TYPE_SAMPLE, (seq0 + k) % 65536, t, int(rng.integers(0, 1024))))
        if k % 1000 == 999:
            frames.append(Frame(TYPE_STATUS, (seq0 + k) % 65536, (t + 400) % 2**32, 0))
    out = bytearray()
    starts = []
    for i, frame in enumerate(frames):
        raw = bytearray(encode_frame(*frame))
        kind = "none"
        if 2 <= i < len(frames) - 3 and rng.random() < damaged:
            kind = str(rng.choice(KINDS))
        after = b""
        if kind == "flip":
            for b in rng.choice(FRAME_SIZE * 8, int(rng.integers(1, max_flips + 1)), replace=False):
                raw[b // 8] ^= 1 << (b % 8)
        elif kind == "drop":
            for j in sorted(rng.choice(FRAME_SIZE, int(rng.integers(1, 4)), replace=False))[::-1]:
                del raw[j]
        elif kind == "cut":
            raw = raw[: int(rng.integers(1, FRAME_SIZE))]
        elif kind == "insert":
            j = int(rng.integers(1, FRAME_SIZE))
            raw[j:j] = rng.integers(0, 256, int(rng.integers(1, 4))).astype(np.uint8).tobytes()
        elif kind in ("garbage", "sync", "foreign"):
            junk = bytearray(rng.integers(0, 256, int(rng.integers(0, 40))).astype(np.uint8))
            j = int(rng.integers(0, len(junk) + 1))
            if kind == "sync":
                junk[j:j] = SYNC
            elif kind == "foreign":
                other = (int(rng.integers(0, 65536)), int(rng.integers(0, 2**32)), 5)
                junk[j:j] = encode_frame(TYPE_SAMPLE, *other)
            after = bytes(junk)
        starts.append(len(out))
        kinds.append(kind)
        out += raw + after
    return frames, kinds, bytes(out), starts


def intact(frames, data, starts):
    found = []
    bounds = [*starts, len(data), len(data)]
    for i, frame in enumerate(frames):
        at = data.find(encode_frame(*frame), bounds[i], bounds[i + 2] + FRAME_SIZE)
        if at >= 0 and (not found or at > found[-1][2]):
            found.append((i, frame, at))
    return found


def ambiguous(data, frame, at, offsets):
    end = at + FRAME_SIZE
    if end - 1 in offsets:
        return True
    if end + 2 > len(data) or data[end : end + 2] == SYNC:
        return False
    q = data.find(SYNC, end + 1, end + 34)
    if q < 0:
        return False
    for j in (9, 10):
        other = data[at + 2 : at + j] + data[q - (FRAME_SIZE - j) : q]
        limit = ADC_MAX_COUNT if frame.frame_type == TYPE_SAMPLE else 0xFFFF
        if other != data[at + 2 : end] and crc8(other) == 0 and other[7] | other[8] << 8 <= limit:
            return True
    return False


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=196_000, help="sample frames")
    parser.add_argument("--damaged", type=float, default=0.02, help="fraction of frames damaged")
    parser.add_argument("--max-flips", type=int, default=8, help="most bits flipped in a frame")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    frames, kinds, data, starts = build(rng, args.frames, args.damaged, args.max_flips)
    found = intact(frames, data, starts)
    offsets = {at for _, _, at in found}
    start = time.perf_counter()
    fp = FrameParser()
    got = []
    pos = 0
    while pos < len(data):
        size = int(rng.integers(1, 65))
        got += fp.feed(data[pos : pos + size])
        pos += size
    got += fp.flush()
    elapsed = time.perf_counter() - start
    delivered = set(got)
    intact_set = {f for _, f, _ in found}
    lost = [(i, f, at) for i, f, at in found if f not in delivered]
    lost_ambiguous = [x for x in lost if ambiguous(data, x[1], x[2], offsets)]
    wrong = [f for f in got if f not in intact_set]
    damaged = Counter(k for k in kinds if k != "none")
    print(
        f"{len(frames)} frames ({sum(k != 'none' for k in kinds)} damaged:"
        f" {', '.join(f'{k} {n}' for k, n in sorted(damaged.items()))}), {len(data)} bytes,"
        f" parsed in {elapsed:.1f} s; load average {os.getloadavg()[0]:.1f}"
    )
    print(
        f"intact {len(found)}: delivered {len(found) - len(lost)}, not delivered {len(lost)}"
        f" (of them {len(lost_ambiguous)} in the two patterns a parser cannot tell from damage)"
    )
    by_kind = Counter(kinds[i - 1] if i else "none" for i, _, _ in lost)
    if lost:
        print("  not delivered, by the damage of the frame before:", dict(by_kind))
    print(f"delivered but not intact (damage CRC-8 did not see): {len(wrong)}")
    print(
        f"status frames: {sum(f.frame_type == TYPE_STATUS for f in intact_set)} intact,"
        f" {sum(f.frame_type == TYPE_STATUS for _, f, _ in lost)} not delivered"
    )


if __name__ == "__main__":
    main()
