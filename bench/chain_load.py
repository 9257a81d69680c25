"""The acquisition chain under load: emulated campaigns recorded, samples lost and where.

    .venv/bin/python bench/chain_load.py [--modes free slow] [--setup S] [--trials N]
                                         [--stress "--cpu 2 --io 1"] [--storage mcap]

Runs the emulated bench (the real encoder_node, force_bridge_node and
condition_node behind the emulated AS5311 and the Arduino stand-in) once per
mode, recorded by legdrop-record, with ``stress-ng`` beside it (default
``--cpu 2 --io 1``; ``--stress ""`` for none). For each campaign it prints
the load average and, for each stream, where samples went missing:

- force: frames the stand-in took but could not put into the pseudo-terminal
  (its buffer full: the bridge's reader did not keep up), samples the bridge
  found missing in the device's numbering (its /diagnostics ``lost``), and
  index gaps in the recorded bag (lost between the bridge and the bag);
- encoder: samples the sampler's ring lost (its /diagnostics) and index
  gaps in the recorded bag.

Exit status 0 when nothing was lost anywhere, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from legdrop_daq.contract import ENCODER, FORCE
from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env
from legdrop_sim.emulated_bench import EmulatedBench, EmulatedBenchConfig

BIN = Path(sys.executable).parent


def bag_streams(bag: Path) -> tuple[dict[str, np.ndarray], dict[str, dict[str, str]]]:
    """The batch streams' index and stamp columns ("encoder", "encoder_stamp", ...)
    and the last /diagnostics values per status name."""
    from rosbags.highlevel import AnyReader

    indices: dict[str, list[np.ndarray]] = {"encoder": [], "force": []}
    stamps: dict[str, list[np.ndarray]] = {"encoder": [], "force": []}
    diagnostics: dict[str, dict[str, str]] = {}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            for stream in (ENCODER, FORCE):
                if connection.topic.endswith(stream.topic):
                    table = stream.from_msg(msg)
                    indices[stream.name].append(table[:, 0])
                    stamps[stream.name].append(table[:, 1])
            if connection.topic == "/diagnostics":
                for status in msg.status:
                    diagnostics[status.name] = {kv.key: kv.value for kv in status.values}
    joined = {k: np.concatenate(v) if v else np.empty(0) for k, v in indices.items()}
    joined.update(
        {f"{k}_stamp": np.concatenate(v) if v else np.empty(0) for k, v in stamps.items()}
    )
    return joined, diagnostics


def gaps(index: np.ndarray) -> tuple[int, int]:
    """(samples missing, gaps) in a stream's index column."""
    if len(index) < 2:
        return 0, 0
    step = np.diff(index)
    holes = step[step > 1] - 1
    return int(holes.sum()), len(holes)


def diagnostic(diagnostics: dict[str, dict[str, str]], suffix: str, key: str) -> str:
    for name, values in diagnostics.items():
        if name.endswith(suffix):
            return values.get(key, "?")
    return "?"


def run_campaign(mode: str, args: argparse.Namespace, work: Path) -> bool:
    bag = work / f"bag_{mode}"
    log = (work / f"record_{mode}.log").open("wb")
    recorder = subprocess.Popen(
        [str(BIN / "legdrop-record"), str(bag), "--storage", args.storage,
         "--nice", str(args.nice)],
        stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    # the recorder first (a loaded machine takes many seconds to start it)
    deadline = time.monotonic() + 180.0
    while b"recording" not in (work / f"record_{mode}.log").read_bytes():
        if recorder.poll() is not None or time.monotonic() > deadline:
            print(f"  legdrop-record did not start: see {work / f'record_{mode}.log'}")
            return False
        time.sleep(0.1)
    config = EmulatedBenchConfig(
        setup=args.setup, mode=mode, trials=args.trials, seed=args.seed, node_nice=args.nice,
        lead_s=args.lead,
    )  # fmt: skip
    loads = [os.getloadavg()[0]]
    bench_dir = work / f"bench_{mode}"
    bench_dir.mkdir()
    with EmulatedBench(config, workdir=bench_dir) as bench:
        while time.time() < bench.end_time + 1.5:
            if bench.failed():
                print(f"  {bench.failed()} exited: see {bench_dir}")
                break
            time.sleep(1.0)
            loads.append(os.getloadavg()[0])
        standin = bench.standin
        assert standin is not None
        taken = standin.truth()
        # frames the stand-in took while the bridge had the port open
        listened = int(taken[:, 5].sum()) if len(taken) else 0
        window = (bench.t0, bench.end_time)
        dropped_bytes = standin.bytes_dropped
    time.sleep(1.0)
    recorder.send_signal(signal.SIGINT)
    try:
        recorder.wait(timeout=60)
    except subprocess.TimeoutExpired:
        recorder.kill()
    log.close()
    indices, diagnostics = bag_streams(bag)
    covers = {
        name: bool(len(stamp)) and stamp[0] <= window[0] and stamp[-1] >= window[1]
        for name in ("encoder", "force")
        for stamp in [indices[f"{name}_stamp"]]
    }
    says = {name: "covers" if ok else "DOES NOT cover" for name, ok in covers.items()}
    f_missing, f_gaps = gaps(indices["force"])
    e_missing, e_gaps = gaps(indices["encoder"])
    bridge_lost = diagnostic(diagnostics, ": force", "lost")
    encoder_lost = diagnostic(diagnostics, ": AS5311", "lost_total")
    print(
        f"{mode:5s} {args.setup}, {args.trials} trials, load average"
        f" {min(loads):.1f} to {max(loads):.1f} (stress: {args.stress or 'none'}),"
        f" nice {args.nice}"
    )
    print(
        f"  force:   {len(indices['force'])} samples in the bag; stand-in: {listened} taken"
        f" while the port was open, {dropped_bytes} bytes its pty could not take"
        f" (~{dropped_bytes // 12} frames); bridge: {bridge_lost} lost; bag: {f_missing}"
        f" missing in {f_gaps} gaps; the bag {says['force']} the campaign"
    )
    print(
        f"  encoder: {len(indices['encoder'])} samples in the bag; node: {encoder_lost} lost"
        f" in its ring, {diagnostic(diagnostics, ': AS5311', 'unwrap_jumps_total')} unwrap jumps;"
        f" bag: {e_missing} missing in {e_gaps} gaps; the bag {says['encoder']} the campaign"
    )
    lost = (
        not all(covers.values())
        or dropped_bytes
        or f_missing
        or e_missing
        or bridge_lost not in ("0", "?")
    )
    lost = lost or encoder_lost not in ("0", "?")
    return not lost


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--modes", nargs="+", choices=("free", "slow"), default=["free", "slow"])
    parser.add_argument("--setup", default="spring_only", help="the campaign's setup")
    parser.add_argument("--trials", type=int, default=3, help="drops per campaign")
    parser.add_argument("--seed", type=int, default=0, help="the campaign's seed")
    parser.add_argument(
        "--stress", default="--cpu 2 --io 1", help="stress-ng's arguments beside it; '' = none"
    )
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument(
        "--lead", type=float, default=20.0,
        help="seconds from starting the nodes to the campaign's start (on a loaded machine"
        " the encoder node takes several to start)",
    )  # fmt: skip
    parser.add_argument(
        "--nice", type=int, default=-10, help="niceness of the nodes and the recorder"
    )
    parser.add_argument("--keep", action="store_true", help="keep the bags and logs")
    args = parser.parse_args()
    lease = reserve_domain_id()
    work = Path(tempfile.mkdtemp(prefix="legdrop-chain-"))
    os.environ.update(sandbox_env(lease.domain_id, work / "ros_log"))
    stress = None
    if args.stress:
        if shutil.which("stress-ng") is None:
            print("chain_load: stress-ng is not installed (apt install stress-ng)", file=sys.stderr)
            return 2
        stress = subprocess.Popen(
            ["stress-ng", *shlex.split(args.stress)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        time.sleep(2.0)
    try:
        ok = all([run_campaign(mode, args, work) for mode in args.modes])
    finally:
        if stress is not None:
            stress.send_signal(signal.SIGINT)
            stress.wait(timeout=30)
        lease.release()
        if args.keep:
            print(f"bags and logs: {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    print("nothing lost" if ok else "SAMPLES LOST")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
