"""Bags that survive their writer: a real SIGKILL, a real file-size limit.

The bag writer (legdrop_daq.bag.files.BagWriter) and legdrop-record are
killed with SIGKILL while they write, and run under a file-size limit
(RLIMIT_FSIZE, set with prlimit): what is left is read by the mcap and
sqlite3 libraries as they are, by legdrop-play and by legdrop-analyze, and
holds everything handed to the writer up to 0.5 s before the kill.
"""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader

from legdrop_daq.bag.salvage import SalvagedBag

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
LOSS_BOUND_S = 0.5

#: A child that writes 10 ms encoder batches into a bag as fast as a live
#: stream comes, and says on stdout the stamp of each one it handed over.
WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from legdrop_daq.bag.files import BagWriter, typestore
    from legdrop_daq.contract import ENCODER
    path, storage = sys.argv[1], sys.argv[2]
    ts = typestore()
    with BagWriter(path, storage) as bag:
        k = 0
        while True:
            stamp = time.time_ns()
            table = np.zeros((80, 4))
            table[:, 0] = np.arange(80 * k, 80 * (k + 1))
            table[:, 1] = stamp * 1e-9
            bag.write(ENCODER.topic, stamp, ENCODER.to_rosbags(table, ts))
            print(k, stamp, flush=True)
            k += 1
            time.sleep(0.01)
    """
)


def mcap_messages(path: Path) -> list[int]:
    """Log times of the messages the mcap library reads in a file without its
    summary (it stops with an error at a cut last record)."""
    times = []
    with path.open("rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=False).records:
                if type(record).__name__ == "Message":
                    times.append(record.log_time)
        except Exception:  # the cut record at the end of a killed file
            pass
    return times


def sqlite_messages(path: Path) -> list[int]:
    """Timestamps of the committed messages, read by Python's sqlite3 module
    (which rolls back the transaction the kill left open)."""
    with sqlite3.connect(path) as db:
        return [t for (t,) in db.execute("SELECT timestamp FROM messages ORDER BY id")]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_writer_killed_loses_at_most_half_a_second(tmp_path, storage):
    bag = tmp_path / "bag"
    child = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(bag), storage],
        stdout=subprocess.PIPE, text=True, env=dict(os.environ),
    )  # fmt: skip
    handed: list[int] = []
    assert child.stdout is not None
    deadline = time.monotonic() + 60.0
    while len(handed) < 150 and time.monotonic() < deadline:  # 1.5 s of batches at least
        handed.append(int(child.stdout.readline().split()[1]))
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    handed += [int(line.split()[1]) for line in child.stdout.read().splitlines() if line.strip()]
    assert len(handed) >= 150, "the writer did not get going"
    assert not (bag / "metadata.yaml").exists()  # killed: nothing closed it

    (data,) = bag.glob("*.mcap" if storage == "mcap" else "*.db3")
    stored = mcap_messages(data) if storage == "mcap" else sqlite_messages(data)
    assert stored == handed[: len(stored)]  # what is there is what was handed, in order
    lost_s = (handed[-1] - stored[-1]) * 1e-9
    assert lost_s <= LOSS_BOUND_S, f"{len(handed) - len(stored)} batches, {lost_s:.2f} s lost"

    salvaged = SalvagedBag(bag)
    assert [t for _, t, _ in salvaged.messages()] == stored
    assert not salvaged.closed
    assert "not closed" in salvaged.report()


def record_under_pattern(tmp_path: Path, *record_args: str, prefix: tuple[str, ...] = ()):
    """legdrop-record (behind ``prefix``, e.g. prlimit) with the pattern node
    publishing both batch streams; returns (recorder, pattern, bag)."""
    bag = tmp_path / "bag"
    env = dict(os.environ)
    recorder = subprocess.Popen(
        [*prefix, str(BIN / "legdrop-record"), str(bag), *record_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    pattern = subprocess.Popen(
        [str(BIN / "pattern_node"), "--ros-args", "-p", "duration_s:=60.0",
         "-p", "wait_for_subscribers:=1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
    )  # fmt: skip
    return recorder, pattern, bag


def _encoder_batches(bag: Path) -> int:
    """Encoder batches a recorder has brought to the bag's file so far."""
    if not list(bag.glob("*.*")):
        return 0
    try:
        return sum(
            1 for c, _, _ in SalvagedBag(bag).messages() if c.topic.endswith("encoder/samples")
        )
    except Exception:  # the file is being created
        return 0


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_legdrop_record_killed_keeps_all_but_its_last_half_second(tmp_path, storage):
    recorder, pattern, bag = record_under_pattern(tmp_path, "--storage", storage)
    try:
        # 4 s after the first batch has reached the bag (the pattern waits for
        # the recorder; on a busy machine discovery alone may take seconds)
        deadline = time.monotonic() + 90.0
        while not _encoder_batches(bag) and time.monotonic() < deadline:
            time.sleep(0.1)
        start = time.monotonic()
        while time.monotonic() < start + 4.0 and pattern.poll() is None:
            time.sleep(0.1)
        killed_at = time.time_ns()
        recorder.kill()
        recorder.wait()
    finally:
        stop(recorder)
        stop(pattern)
    salvaged = SalvagedBag(bag)
    batches = [t for c, t, _ in salvaged.messages() if c.topic.endswith("encoder/samples")]
    assert len(batches) > 200
    # stamps are receive times on the recorder's clock; the pattern's batches come
    # every 10 ms, so the newest one in the bag shows what the kill took away
    assert (killed_at - batches[-1]) * 1e-9 <= LOSS_BOUND_S + 0.05

    # legdrop-play and legdrop-analyze read it and say what is missing
    play = subprocess.run(
        [str(BIN / "legdrop-play"), str(bag), "--rate", "50", "--delay", "0",
         "--topics", "/legdrop/force/samples"],
        check=False, capture_output=True, text=True, env=dict(os.environ), timeout=120,
    )  # fmt: skip
    assert play.returncode == 0, play.stdout + play.stderr
    assert "legdrop-play: published" in play.stdout and "not closed" in play.stdout
    analyze = subprocess.run(
        [str(BIN / "legdrop-analyze"), str(bag), "--no-progress"],
        check=False, capture_output=True, text=True, env=dict(os.environ), timeout=120,
    )  # fmt: skip
    assert "not in it" in analyze.stderr and "Traceback" not in analyze.stderr


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_full_file_system_ends_the_recording_in_one_line_with_the_bag_closed(tmp_path, storage):
    limit = 1_500_000  # bytes: a few seconds of the pattern's streams
    recorder, pattern, bag = record_under_pattern(
        tmp_path, "--storage", storage, prefix=("prlimit", f"--fsize={limit}")
    )
    try:
        out, err = recorder.communicate(timeout=120)
    finally:
        stop(recorder)
        stop(pattern)
    assert recorder.returncode == 1
    lines = [line for line in err.splitlines() if "legdrop-record:" in line]
    assert len(lines) == 1, err
    assert "file-size limit" in lines[0] and "the bag holds what came before" in lines[0]
    assert "Traceback" not in err and "OSError" not in err
    (data,) = bag.glob("*.mcap" if storage == "mcap" else "*.db3")
    assert data.stat().st_size <= limit
    # closed: metadata.yaml and (mcap) the summary; rosbags reads it as any bag
    assert (bag / "metadata.yaml").is_file()
    with AnyReader([bag]) as reader:
        in_bag = {c.topic: c.msgcount for c in reader.connections}
        assert sum(1 for _ in reader.messages()) == sum(in_bag.values())
    # the summary is printed, and says what the bag holds
    summary = dict(re.findall(r"  (/\S+): \d+ received, (\d+) in the bag", out))
    assert {t: int(n) for t, n in summary.items() if int(n)} == {
        t: n for t, n in in_bag.items() if n
    }
    assert in_bag["/legdrop/encoder/samples"] > 100
