#!/usr/bin/env python3
"""Cost of the contract's batch conversion, against an unchecked baseline.

Every 10 ms batch (80 encoder samples, 10 force samples) is built into a
Float64MultiArray by the publisher and checked and decoded by every
subscriber. This prints, per batch, the time of

- baseline: the fastest unchecked fill (array.array from bytes) and the
  unchecked read (numpy.frombuffer + reshape),
- contract: ENCODER.to_rclpy (with its checks) and ENCODER.from_msg,

and the share of one core that the contract's work takes at the bench's
batch rate (100 encoder + 100 force batches per second, one subscriber).

Run: .venv/bin/python bench/contract_batch.py
"""

from __future__ import annotations

import array
import time

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from legdrop_daq.contract import ENCODER, FORCE


def table(n: int) -> np.ndarray:
    out = np.zeros((n, 4))
    out[:, 0] = np.arange(n)
    out[:, 1] = 1.7e9 + np.arange(n) / 8000.0
    out[:, 2] = 0.3
    return out


def per_call_us(fn, repeat: int = 20000) -> float:
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - start) / repeat)
    return best * 1e6


def main() -> None:
    for stream, n in ((ENCODER, 80), (FORCE, 10)):
        t = table(n)
        msg = stream.to_rclpy(t)

        def baseline_encode(t=t, label=stream.label, n=n):
            m = Float64MultiArray()
            m.layout.dim = [
                MultiArrayDimension(label="sample", size=n, stride=4 * n),
                MultiArrayDimension(label=label, size=4, stride=4),
            ]
            m.data = array.array("d", t.tobytes())
            return m

        def baseline_decode(msg=msg, n=n):
            return np.frombuffer(msg.data, dtype=np.float64).reshape(n, 4)

        base_enc = per_call_us(baseline_encode)
        base_dec = per_call_us(baseline_decode)
        enc = per_call_us(lambda t=t, s=stream: s.to_rclpy(t))
        dec = per_call_us(lambda msg=msg, s=stream: s.from_msg(msg))
        print(
            f"{stream.name:<8} {n:3d} samples/batch: encode {enc:6.1f} us (baseline"
            f" {base_enc:5.1f} us, x{enc / base_enc:4.1f}), decode {dec:6.1f} us (baseline"
            f" {base_dec:5.1f} us, x{dec / base_dec:4.1f})"
        )
        if stream is ENCODER:
            enc_total = enc + dec
        else:
            force_total = enc + dec
    share = 100.0 * (enc_total + force_total) * 100 / 1e6  # 100 batches/s per stream
    print(f"contract work at 100 + 100 batches/s: {share:.2f} % of one core")


if __name__ == "__main__":
    main()
