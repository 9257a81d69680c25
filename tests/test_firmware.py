"""The Uno firmware, run in simavr: its frames, and end to end through the bridge node.

Needs the AVR toolchain and simavr (``make firmware`` installs them). Without
them these tests are skipped, unless LEGDROP_REQUIRE_FIRMWARE=1 (CI sets it):
then a missing toolchain fails them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
import tty
from pathlib import Path

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray

from legdrop_daq.contract import BATCH_QOS, FLAGS, FORCE, INDEX, STAMP, VALUE, rclpy_qos
from legdrop_daq.force_channel import ForceCalibration
from legdrop_daq.force_protocol import TYPE_SAMPLE, TYPE_STATUS, FrameParser

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "src" / "legdrop_daq" / "firmware"
ELF = FIRMWARE / "build" / "force_daq.elf"
HARNESS = FIRMWARE / "build" / "force_sim"
NEEDED = {
    "avr-gcc": lambda: shutil.which("avr-gcc"),
    "avr-libc": lambda: Path("/usr/lib/avr/include/avr/io.h").exists(),
    "arduino-core-avr": lambda: Path(
        "/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h"
    ).exists(),
    "libsimavr-dev": lambda: Path("/usr/include/simavr/sim_avr.h").exists(),
}


@pytest.fixture(scope="module")
def firmware() -> tuple[Path, Path]:
    """The firmware ELF and the simavr harness, built (make is incremental)."""
    missing = [name for name, present in NEEDED.items() if not present()]
    if missing:
        message = f"the firmware toolchain is not installed ({', '.join(missing)}): make firmware"
        if os.environ.get("LEGDROP_REQUIRE_FIRMWARE") == "1":
            pytest.fail(f"{message} (LEGDROP_REQUIRE_FIRMWARE=1: these tests must run)")
        pytest.skip(message)
    build = subprocess.run(
        ["make", "-C", str(FIRMWARE), "--no-print-directory", "all"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    return ELF, HARNESS


def adc_counts(mv: np.ndarray) -> np.ndarray:
    """The ATmega328P's conversion (datasheet): floor(1024 V / Vref), 0..1023."""
    return np.clip(np.floor(1024 * mv / 5000.0), 0, 1023)


def run_harness(firmware, seconds: float, wave: str) -> bytes:
    elf, harness = firmware
    result = subprocess.run(
        [str(harness), "--elf", str(elf), "--seconds", str(seconds), "--wave", wave],
        capture_output=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr.decode()
    return result.stdout


def parse(data: bytes):
    """The parser, seq, t_us and value of the samples, and each status
    frame with the sample frame sent before it."""
    parser = FrameParser()
    frames = parser.feed(data) + parser.flush()
    samples = [f for f in frames if f.frame_type == TYPE_SAMPLE]
    status = [
        (f, next(p for p in reversed(frames[:i]) if p.frame_type == TYPE_SAMPLE))
        for i, f in enumerate(frames)
        if f.frame_type == TYPE_STATUS
    ]
    seq = np.array([f.seq for f in samples])
    t_us = np.array([f.t_us for f in samples], dtype=np.int64)
    value = np.array([f.value for f in samples])
    return parser, seq, t_us, value, status


def test_the_firmware_sends_1000_frames_a_second_in_sequence_with_good_crcs(firmware):
    seconds = 3.0
    data = run_harness(firmware, seconds, "sine:2500:2400:0.5")
    parser, seq, t_us, value, status = parse(data)
    # Every byte belongs to a frame with a good CRC.
    assert (parser.crc_errors, parser.bytes_skipped, parser.rejected) == (0, 0, 0)
    assert parser.bytes_fed == len(data) == 12 * parser.delivered
    # One sample per millisecond of simulated time, numbered without a gap.
    assert abs(len(seq) - seconds * 1000) <= 2
    assert np.array_equal(seq, np.arange(len(seq)))
    rate = (len(t_us) - 1) / ((t_us[-1] - t_us[0]) * 1e-6)
    assert rate == pytest.approx(1000.0, abs=0.01)
    # micros() steps by 4 us; the timer's period is exact.
    assert set(np.unique(np.diff(t_us))) <= {996, 1000, 1004}
    # The ADC reads the waveform at the device's own time, within one count.
    t = t_us * 1e-6
    expected = adc_counts(2500 + 2400 * np.sin(2 * np.pi * 0.5 * t))
    assert np.max(np.abs(value - expected)) <= 1
    # A status frame each second: no overrun, the seq of the last sample sent.
    assert [round(f.t_us * 1e-6) for f, _ in status] == [1, 2]
    for frame, sent_before in status:
        assert frame.value == 0
        assert frame.seq == sent_before.seq
        assert 0 <= frame.t_us - sent_before.t_us < 2000


def test_the_adc_covers_the_full_range_and_clips_at_the_rails(firmware):
    data = run_harness(firmware, 1.6, "ramp:-500:5500:1.5")
    _, _, t_us, value, _ = parse(data)
    t = t_us * 1e-6
    mv = -500 + 6000 * ((t % 1.5) / 1.5)
    assert np.max(np.abs(value - adc_counts(mv))) <= 1
    assert value.min() == 0 and value.max() == 1023
    assert ForceCalibration.at_rail(value).sum() > 100


def test_firmware_in_simavr_through_a_pty_to_the_bridge_node(
    firmware, make_node, spin, launch, tmp_path
):
    elf, harness = firmware
    master, slave = os.openpty()
    tty.setraw(slave)
    link = tmp_path / "ttyUNO"
    link.symlink_to(os.ttyname(slave))
    os.close(slave)
    os.set_blocking(master, False)
    cal = ForceCalibration(newtons_per_volt=60.0, zero_n=1.0)
    tables: list[np.ndarray] = []
    node = make_node("firmware_listener")
    node.create_subscription(
        Float64MultiArray, FORCE.topic, lambda m: tables.append(FORCE.from_msg(m)),
        rclpy_qos(BATCH_QOS),
    )  # fmt: skip
    bridge = launch("force_bridge_node", "--ros-args", "-p", f"port:={link}",
                    "-p", f"newtons_per_volt:={cal.newtons_per_volt}",
                    "-p", f"zero_n:={cal.zero_n}")  # fmt: skip

    def port_open() -> bool:
        try:
            os.read(master, 1)
        except BlockingIOError:
            return True  # the bridge has the slave side open
        except OSError:
            return False
        return True

    assert spin([node], lambda: port_open() and node.count_publishers(FORCE.topic), 20.0)
    spin([node], lambda: False, 0.5)
    seconds = 4.0
    sim = subprocess.Popen(
        [str(harness), "--elf", str(elf), "--seconds", str(seconds), "--realtime",
         "--wave", "sine:2500:2400:0.5", "--out-fd", str(master)],
        pass_fds=(master,),
        stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        started = time.monotonic()
        assert spin([node], lambda: sim.poll() is not None, seconds + 20.0)
        wall = time.monotonic() - started
        assert sim.returncode == 0, sim.stderr.read().decode()
    finally:
        if sim.poll() is None:
            sim.kill()
        os.close(master)  # the device goes: the bridge delivers its last frame
    assert spin([node], lambda: sum(map(len, tables)) >= seconds * 1000 - 2, 10.0), bridge.output()
    table = np.concatenate(tables)
    FORCE.check(table)
    assert wall > seconds * 0.95  # simavr ran at the device's real pace

    # Every sample, in order, from the first the firmware took.
    assert np.array_equal(table[:, INDEX], np.arange(len(table)))
    assert abs(len(table) - seconds * 1000) <= 2
    assert not table[:, FLAGS].any()
    # In newtons, the waveform's counts within one count.
    counts = np.round((table[:, VALUE] + cal.zero_n) / cal.newtons_per_count)
    assert table[:, VALUE] == pytest.approx(cal.to_newtons(counts))
    stamps = table[:, STAMP]
    # The sample times: 1 kHz on the node's clock; the waveform from them.
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert rate == pytest.approx(1000.0, rel=0.01)
    t = (table[:, INDEX] + 1) * 1e-3  # the timer's n-th tick, in device seconds
    expected = adc_counts(2500 + 2400 * np.sin(2 * np.pi * 0.5 * t))
    assert np.max(np.abs(counts - expected)) <= 1
