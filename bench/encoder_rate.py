#!/usr/bin/env python3
"""Encoder sampling at 8 kHz: the sampler process against a naive ROS timer.

In one run, with the emulated chip (or real hardware, --backend), in a
private ROS 2 session:

1. encoder_node (sampler process + node) publishing to a subscriber in
   this process, for --duration seconds;
2. the naive way, for --naive-duration seconds: an rclpy timer of period
   1/8000 s in the executor whose callback reads the same emulated chip and
   publishes a batch every 80 reads;
3. the GPIO bit-banging backend against a line request that costs nothing
   (the emulated chip's pins): the rate this code allows, and the line
   operations per read that a real libgpiod request multiplies.

For 1 and 2 it prints the late-sample fraction (a deadline without a sample
counts as late too; late = read more than half a period after its
deadline), the jitter of the read times against the deadlines t0 + k T
(p50, p99, max) and the CPU time per sample. On a shared machine note the
load average it prints: it is not a quiet benchmark box.

Run: .venv/bin/python bench/encoder_rate.py [--duration 60] [--spin-s 50e-6]
On the Pi: add --backend spidev (and --rt-priority 80 --cpu 3 --spin-s 1 for
an isolated core; see README).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np


def load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def figures(name: str, late: int, expected: int, lateness_us: np.ndarray, cpu: dict) -> None:
    p50, p99, top = np.percentile(lateness_us, [50, 99, 100]) if len(lateness_us) else [np.nan] * 3
    print(f"{name}:")
    print(f"  samples {len(lateness_us)} of {expected} deadlines,"
          f" late {late} ({100.0 * late / max(1, expected):.3f} %)")  # fmt: skip
    print(f"  jitter (read time - deadline): p50 {p50:.1f} us, p99 {p99:.1f} us, max {top:.1f} us")
    per = ", ".join(f"{k} {v * 1e6 / max(1, len(lateness_us)):.2f} us" for k, v in cpu.items())
    print(f"  CPU per sample: {per}")


def run_sampler(args, rclpy, make_subscriber) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from legdrop_daq.contract import STAMP
    from legdrop_daq.encoder_node import EncoderNode

    overrides = {
        "backend": args.backend, "spi_mode": args.spi_mode, "bus": args.bus,
        "device": args.device, "wait_for_subscribers": 1, "spin_s": args.spin_s,
        "rt_priority": args.rt_priority, "cpu": args.cpu,
    }  # fmt: skip
    node = EncoderNode(parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    # Keep every read's lateness (CLOCK_MONOTONIC read time - deadline) as the
    # pipeline computes it; the node itself keeps only the current second's.
    lateness_ns: list[np.ndarray] = []
    add = node.pipeline.stats.add

    def keep(stamps, flags, late_ns, lost, jumps):
        lateness_ns.append(np.asarray(late_ns))
        add(stamps, flags, late_ns, lost, jumps)

    node.pipeline.stats.add = keep
    sub_node, tables = make_subscriber("bench_encoder_listener")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(sub_node)
    while not tables and node.sampler.alive():
        executor.spin_once(timeout_sec=0.1)
    cpu0, sampler0 = time.process_time(), node.sampler.cpu_seconds()
    end = time.monotonic() + args.duration
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    cpu_node = time.process_time() - cpu0
    cpu_sampler = node.sampler.cpu_seconds() - sampler0
    node.finish()
    for _ in range(20):
        executor.spin_once(timeout_sec=0.05)
    table = np.concatenate(tables)
    index = table[:, 0].astype(np.int64)
    lateness_us = np.concatenate(lateness_ns) / 1e3
    if len(lateness_us) != len(table) or not np.all(np.diff(table[:, STAMP]) > 0):
        print("  WARNING: the subscriber missed batches or the stamps do not rise")
    # skip the first second (start-up), like the figures of a running bench
    steady = index >= int(node.rate_hz)
    late = int(np.count_nonzero(table[steady, 3].astype(np.int64) & 64))
    expected = int(index[-1] - int(node.rate_hz) + 1)
    missing = expected - int(steady.sum())
    figures(
        f"sampler process ({node.device}, spin {args.spin_s * 1e6:g} us,"
        f" rt_priority {args.rt_priority}, cpu {args.cpu}), {args.duration:g} s",
        late + missing, expected, lateness_us[steady],
        {"sampler process": cpu_sampler, "node process (node + subscriber)": cpu_node},
    )  # fmt: skip
    executor.remove_node(node)
    node.destroy_node()
    sub_node.destroy_node()


def run_naive(args, rclpy, make_subscriber) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from legdrop_daq.as5311_emulator import EmulatedChip, EmulatedSpi, SineMotion
    from legdrop_daq.contract import BATCH_QOS, ENCODER, rclpy_qos
    from legdrop_daq.encoder_sampler import SLOT_DTYPE
    from legdrop_daq.encoder_stream import ClockMap, EncoderPipeline

    period_ns = 1e9 / 8000.0
    node = Node("bench_naive_timer")
    clock = ClockMap()
    clock.update(node.get_clock().now().nanoseconds, time.monotonic_ns(), time.monotonic_ns())
    spi = EmulatedSpi(EmulatedChip(SineMotion()), 2)
    publisher = node.create_publisher(Float64MultiArray, ENCODER.topic, rclpy_qos(BATCH_QOS))
    t0 = time.monotonic_ns() + 50_000_000
    pipeline = EncoderPipeline(spi.frame_format(), t0_ns=t0, period_ns=period_ns)
    reads: list[tuple[int, int]] = []
    pending: list[tuple[int, int, int]] = []

    def tick() -> None:
        t = time.monotonic_ns()
        if t < t0:
            return
        frame = int.from_bytes(spi.read(), "big")
        k = int((t - t0) // period_ns)  # the deadline this read answers
        reads.append((k, t))
        pending.append((k, t, frame))
        if len(pending) >= 80:
            slots = np.zeros(len(pending), dtype=SLOT_DTYPE)
            slots["index"] = [p[0] for p in pending]
            slots["t_ns"] = [p[1] for p in pending]
            slots["frame"] = [p[2] for p in pending]
            publisher.publish(ENCODER.to_rclpy(pipeline.process(slots, clock)))
            pending.clear()

    node.create_timer(period_ns * 1e-9, tick)
    sub_node, _tables = make_subscriber("bench_naive_listener")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(sub_node)
    cpu0 = time.process_time()
    end = time.monotonic_ns() + int(args.naive_duration * 1e9) + 50_000_000
    while time.monotonic_ns() < end:
        executor.spin_once(timeout_sec=0.01)
    cpu = time.process_time() - cpu0
    k = np.array([r[0] for r in reads])
    t = np.array([r[1] for r in reads])
    expected = int((end - t0) // period_ns)
    lateness_us = (t - (t0 + k * period_ns)) / 1e3
    answered = len(np.unique(k))  # deadlines with a read
    late = (expected - answered) + int(np.count_nonzero(lateness_us > period_ns / 2e3))
    figures(
        f"naive timer callback in the ROS executor, {args.naive_duration:g} s",
        late, expected, lateness_us, {"process": cpu},
    )  # fmt: skip
    executor.remove_node(node)
    node.destroy_node()
    sub_node.destroy_node()


def run_real_bitbang(chip: str, lines: str, seconds: float = 2.0) -> None:
    from legdrop_daq import as5311
    from legdrop_daq.encoder_backends import BitBangTransfer

    csn, clk, do = (int(x) for x in lines.split(","))
    with BitBangTransfer(chip, csn_line=csn, clk_line=clk, do_line=do) as bb:
        fmt = bb.frame_format()
        n, bad = 0, 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            frame = int.from_bytes(bb.read(), "big")
            bad += not fmt.lead_ok(frame) or bool(as5311.decode(fmt.word(frame)).flags)
            n += 1
        rate = n / (time.perf_counter() - start)
    print(f"GPIO bit-banging on {chip} lines {lines}: {rate:.0f} reads/s, {bad} flagged of {n}")


def run_bitbang(seconds: float = 1.0) -> None:
    import gpiod
    from gpiod.line import Direction, Value

    from legdrop_daq import as5311
    from legdrop_daq.as5311_emulator import EmulatedChip
    from legdrop_daq.encoder_backends import BitBangTransfer

    chip = EmulatedChip(lambda t: 0.0123, clock=time.perf_counter)
    calls = [0]

    class Lines:
        def __init__(self, config) -> None:
            for line, s in config.items():
                if s.direction == Direction.OUTPUT:
                    self.set_value(line, s.output_value)

        def set_value(self, line, value) -> None:
            calls[0] += 1
            (chip.set_csn if line == 5 else chip.set_clk)(1 if value == Value.ACTIVE else 0)

        def get_value(self, line):
            calls[0] += 1
            return Value.ACTIVE if chip.do() else Value.INACTIVE

        def release(self) -> None:
            pass

    bb = BitBangTransfer("/dev/gpiochip0", csn_line=5, clk_line=6, do_line=13,
                         request_lines=lambda path, consumer, config: Lines(config))  # fmt: skip
    fmt = bb.frame_format()
    n = 0
    calls[0] = 0
    end = time.perf_counter() + seconds
    start = time.perf_counter()
    while time.perf_counter() < end:
        frame = int.from_bytes(bb.read(), "big")
        n += 1
    rate = n / (time.perf_counter() - start)
    assert as5311.decode(fmt.word(frame)).flags == 0 and chip.timing_violations == 0
    print("GPIO bit-banging (code path, line request that costs nothing):")
    print(f"  {rate:.0f} reads/s on this machine; {calls[0] / n:.0f} line operations per read")
    print("  with libgpiod each operation is one ioctl: reads/s on a board ="
          " 1 / (operations per read x time of one gpiod set_value/get_value there)")  # fmt: skip
    del gpiod


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--naive-duration", type=float, default=10.0)
    parser.add_argument("--spin-s", type=float, default=50e-6)
    parser.add_argument("--rt-priority", type=int, default=0)
    parser.add_argument("--cpu", type=int, default=-1)
    parser.add_argument("--backend", default="emulated")
    parser.add_argument("--spi-mode", type=int, default=2)
    parser.add_argument("--bus", type=int, default=0)
    parser.add_argument("--device", type=int, default=0)
    parser.add_argument(
        "--gpio-chip", default="", help="also bit-bang a real chip, e.g. /dev/gpiochip0"
    )
    parser.add_argument("--gpio-lines", default="8,11,9", help="CSn,CLK,DO line numbers")
    args = parser.parse_args()

    from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env

    lease = reserve_domain_id()
    log_dir = tempfile.mkdtemp(prefix="legdrop-bench-roslog-")
    os.environ.update(sandbox_env(lease.domain_id, log_dir))
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from legdrop_daq.contract import BATCH_QOS, ENCODER, rclpy_qos

    def make_subscriber(name: str):
        node = Node(name)
        tables: list[np.ndarray] = []
        node.create_subscription(
            Float64MultiArray, ENCODER.topic, lambda m: tables.append(ENCODER.from_msg(m)),
            rclpy_qos(BATCH_QOS),
        )  # fmt: skip
        return node, tables

    print(f"start: {load()}, {os.cpu_count()} CPUs")
    rclpy.init()
    try:
        run_sampler(args, rclpy, make_subscriber)
        print(f"  ({load()})")
        run_naive(args, rclpy, make_subscriber)
        print(f"  ({load()})")
    finally:
        rclpy.try_shutdown()
        lease.release()
    run_bitbang()
    if args.gpio_chip:
        run_real_bitbang(args.gpio_chip, args.gpio_lines)
    print(f"end: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
