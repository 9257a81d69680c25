#!/usr/bin/env python3
"""Speed of the analysis, offline and live, on a 100-drop bag.

1. Writes a bag (mcap) of DROPS drops at 8 kHz + 1 kHz, each drop one free
   fall from 14 cm with one bounce, caught by a hand and held.
2. Offline, in this process (CPU times, best of --repeat): reading and
   deserialising every message with rosbags alone (the baseline), the
   analysis's own reading alone, then legdrop-analyze's whole analysis
   (offline.analyze_bags): samples per second and the factor over real time.
3. Live: starts analysis_node as its own process, replays LIVE_S seconds of
   the bag into it over DDS at real time, and measures the node's CPU share
   (from /proc) and, per drop, the latency of its legdrop/drop message: in
   stream time (stamp the node had reached when it published, minus lift-off)
   and in wall time (arrival minus the moment the replay had published the
   data up to lift-off plus the look-ahead).

The drops come from legdrop_sim (hydraulic_1214H free drops from 14 cm,
each bouncing until the leg rests, then lifted back by hand: the
simulator's campaign), or with ``--source closed-form`` from the
closed-form leg of tests/analytic_drops.py (one bounce per drop, a denser
bag).

    .venv/bin/python bench/analyze_bag.py [--drops 100] [--live-s 20] [--source sim]
                                          [--keep-bag DIR]  # reuse the bag next time

Note the machine's load average (printed): the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from analytic_drops import Leg, Sensors, drop_sequence, sample  # noqa: E402
from bag_tools import write_bag  # noqa: E402

from legdrop_analysis.offline import analyze_bags  # noqa: E402
from legdrop_analysis.segmentation import AnalysisSettings  # noqa: E402
from legdrop_daq.contract import Condition  # noqa: E402
from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env  # noqa: E402

CONDITION = Condition(setup="hydraulic", drop="free", mass_kg=0.408, height_m=0.14)


def load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def build_bag(folder: Path, drops: int, source: str = "sim") -> tuple[Path, float, int]:
    if source == "sim":
        from legdrop_sim.campaign import simulate_campaign

        run = simulate_campaign("hydraulic_1214H", "free", trials=drops, height_m=0.14, seed=1)
        encoder, force = run.encoder_table(1.7e9), run.force_table(1.7e9)
        condition = run.condition
        data_s = run.duration_s
    else:
        seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=drops, bounces=1)
        encoder, force = sample(seq, Sensors(), np.random.default_rng(1))
        condition = CONDITION
        data_s = seq.t_end - seq.pieces[0][0]
    path = write_bag(folder / "bench", encoder, force, condition=condition)
    return path, data_s, len(encoder) + len(force)


def reuse_bag(folder: Path, drops: int, source: str) -> tuple[Path, float, int]:
    """The bag of ``folder`` if it was written for these arguments, else a new one."""
    stamp = folder / "bench-args.json"
    wanted = {"drops": drops, "source": source}
    if stamp.exists() and json.loads(stamp.read_text()).get("args") == wanted:
        saved = json.loads(stamp.read_text())
        print(f"reusing the {drops}-drop bag in {folder}", flush=True)
        return folder / "bench", saved["data_s"], saved["samples"]
    print(f"writing a {drops}-drop bag ...", flush=True)
    if (folder / "bench").exists():
        shutil.rmtree(folder / "bench")
    path, data_s, samples = build_bag(folder, drops, source)
    stamp.write_text(json.dumps({"args": wanted, "data_s": data_s, "samples": samples}))
    return path, data_s, samples


def read_only(path: Path) -> float:
    """CPU time to read and deserialise every message with rosbags alone."""
    from rosbags.highlevel import AnyReader

    start = time.process_time()
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    return time.process_time() - start


def read_ours(path: Path) -> float:
    """CPU time of the analysis's own reading: every message located, none analysed."""
    from legdrop_analysis.bag_input import BagReader

    start = time.process_time()
    with BagReader(path) as reader:
        for _ in reader.runs(reader.contents().topics):
            pass
    return time.process_time() - start


def offline(path: Path, data_s: float, samples: int, repeat: int, alignment: str) -> None:
    """Best-of-``repeat`` CPU times (a shared machine's other load costs wall time, not CPU)."""
    baseline = min(read_only(path) for _ in range(repeat))
    ours = min(read_ours(path) for _ in range(repeat))
    times, cpu = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        report = analyze_bags([path], AnalysisSettings(force_alignment=alignment))
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
        assert not report.errors, report.errors
    best = min(cpu)
    contacts = len(report.drops)
    print(
        f"offline: {contacts} contacts, {samples} samples, {data_s:.1f} s of data,"
        f" force_alignment {alignment} ({load()})"
    )
    print(
        f"  rosbags alone, reading and deserialising every message (best of {repeat}):"
        f" {baseline:.2f} s CPU ({data_s / baseline:.0f} x real time)"
    )
    print(
        f"  the analysis's reading alone (every message located, none analysed):"
        f" {ours:.2f} s CPU ({data_s / ours:.0f} x real time)"
    )
    print(
        f"  whole analysis, best of {repeat}: {best:.2f} s CPU ({samples / best / 1e6:.2f} M"
        f" samples/s, {data_s / best:.0f} x real time; its reading {100 * ours / best:.0f} %,"
        f" rosbags alone would be {100 * baseline / best:.0f} % of it)"
    )
    print(
        f"  wall time: best {min(times):.2f} s ({data_s / min(times):.0f} x real time),"
        f" median {float(np.median(times)):.2f} s"
    )


def live(
    path: Path, live_s: float, alignment: str, node_params: tuple[str, ...] = ()
) -> dict[str, float]:
    """Replay into a live analysis_node (see the module doc); prints and
    returns its CPU share (% of a core) and the number of contacts."""
    from rosbags.highlevel import AnyReader

    with reserve_domain_id() as lease, tempfile.TemporaryDirectory() as logs:
        os.environ.update(sandbox_env(lease.domain_id, logs))
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float64MultiArray, String

        from legdrop_daq.contract import (
            BATCH_QOS,
            CONDITION_QOS,
            CONDITION_TOPIC,
            DROP_TOPIC,
            ENCODER,
            FORCE,
            RESULT_QOS,
            rclpy_qos,
        )

        node_proc = subprocess.Popen(
            [str(Path(sys.executable).parent / "analysis_node"), "--ros-args", "-p",
             f"force_alignment:={alignment}", *node_params],
            env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        rclpy.init()
        player = rclpy.create_node("legdrop_bench_player")
        pubs = {
            "encoder": player.create_publisher(Float64MultiArray, ENCODER.topic,
                                               rclpy_qos(BATCH_QOS)),
            "force": player.create_publisher(Float64MultiArray, FORCE.topic,
                                             rclpy_qos(BATCH_QOS)),
            "condition": player.create_publisher(String, CONDITION_TOPIC,
                                                 rclpy_qos(CONDITION_QOS)),
        }  # fmt: skip
        arrivals: list[tuple[float, dict[str, str]]] = []
        player.create_subscription(
            DiagnosticArray, DROP_TOPIC,
            lambda m: arrivals.append(
                (time.monotonic(), {kv.key: kv.value for kv in m.status[0].values})
            ),
            rclpy_qos(RESULT_QOS),
        )  # fmt: skip
        executor = SingleThreadedExecutor()
        executor.add_node(player)
        messages = []
        with AnyReader([path]) as reader:
            t_first = None
            for conn, stamp, raw in reader.messages():
                t_first = stamp if t_first is None else t_first
                if (stamp - t_first) * 1e-9 > live_s:
                    break
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic.endswith("encoder/samples"):
                    out = ENCODER.to_rclpy(ENCODER.from_msg(msg))
                    messages.append((stamp, "encoder", out, float(ENCODER.from_msg(msg)[-1, 1])))
                elif conn.topic.endswith("force/samples"):
                    out = FORCE.to_rclpy(FORCE.from_msg(msg))
                    messages.append((stamp, "force", out, float(FORCE.from_msg(msg)[-1, 1])))
                else:
                    messages.append((stamp, "condition", String(data=msg.data), None))
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(
            p.get_subscription_count() for p in pubs.values()
        ):
            executor.spin_once(timeout_sec=0.05)
        settle = time.monotonic() + 2.0
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)

        def cpu() -> float:
            fields = Path(f"/proc/{node_proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

        published: list[tuple[float, float]] = []  # (wall, newest stamp of both streams)
        newest = {"encoder": -np.inf, "force": -np.inf}
        cpu0, wall0 = cpu(), time.monotonic()
        t0 = messages[0][0]
        for stamp, role, msg, last in messages:
            due = wall0 + (stamp - t0) * 1e-9
            while True:
                now = time.monotonic()
                if now >= due:
                    break
                executor.spin_once(timeout_sec=min(0.005, due - now))
            pubs[role].publish(msg)
            if last is not None:
                newest[role] = last
                published.append((time.monotonic(), min(newest.values())))
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
        cpu1, wall1 = cpu(), time.monotonic()
        node_proc.terminate()
        node_proc.wait(timeout=10)
        executor.shutdown()
        player.destroy_node()
        rclpy.try_shutdown()

    lookahead = AnalysisSettings().lookahead_s
    stream_lat, wall_lat = [], []
    walls = np.array([w for w, _ in published])
    covered = np.array([c for _, c in published])
    for arrival, values in arrivals:
        if values.get("t_lift_off_s", "nan") in ("nan", "none"):  # no lift-off
            continue
        t_lo = float(values["t_lift_off_s"])
        stream_lat.append(float(values["stream_time_at_publish_s"]) - t_lo)
        k = int(np.searchsorted(covered, t_lo + lookahead))
        if k < len(walls):
            wall_lat.append(arrival - walls[k])
    share = 100 * (cpu1 - cpu0) / (wall1 - wall0)
    print(f"live ({live_s:.0f} s of data at real time, {len(arrivals)} contacts; {load()}):")
    print(f"  analysis_node CPU: {share:.1f} % of one core")
    if stream_lat:
        print(
            f"  latency after lift-off, stream time: median {1e3 * np.median(stream_lat):.1f} ms,"
            f" max {1e3 * max(stream_lat):.1f} ms (look-ahead {1e3 * lookahead:.0f} ms)"
        )
    if wall_lat:
        print(
            f"  latency after lift-off + look-ahead were published, wall time: median"
            f" {1e3 * np.median(wall_lat):.1f} ms, max {1e3 * max(wall_lat):.1f} ms"
        )
    return {"cpu_share": share, "contacts": float(len(arrivals))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drops", type=int, default=100)
    parser.add_argument("--live-s", type=float, default=20.0)
    parser.add_argument("--repeat", type=int, default=3, help="offline runs (best and median)")
    parser.add_argument(
        "--source",
        choices=["sim", "closed-form"],
        default="sim",
        help="drops of legdrop_sim (hydraulic_1214H, bouncing until rest) or the closed-form leg",
    )
    parser.add_argument(
        "--force-alignment", choices=["none", "fixed", "fit"],
        default=AnalysisSettings().force_alignment,
        help="the analysis's force_alignment (docs/analysis.md: the lag of the force stamps;"
        " default: the analysis's own)",
    )  # fmt: skip
    parser.add_argument(
        "--keep-bag", type=Path, help="write the bag into this folder and keep it (or reuse it)"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="legdrop-bench-") as tmp:
        folder = args.keep_bag or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        path, data_s, samples = reuse_bag(folder, args.drops, args.source)
        offline(path, data_s, samples, args.repeat, args.force_alignment)
        if args.live_s > 0:
            live(path, args.live_s, args.force_alignment)
    return 0


if __name__ == "__main__":
    sys.exit(main())
