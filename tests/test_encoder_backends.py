"""Encoder backends with only the hardware edge replaced: the spidev ioctl, the
GPIO line request. Behind both edges sits the emulated chip, clocked on its pins."""

from __future__ import annotations

import ctypes
import os
import time

import gpiod
import numpy as np
import pytest
from gpiod.line import Direction, Value

from legdrop_daq import as5311, encoder_backends
from legdrop_daq.as5311_emulator import EmulatedChip, spi_master_transfer
from legdrop_daq.encoder_backends import (
    BackendConfig,
    BitBangTransfer,
    EncoderHardwareError,
    SpidevTransfer,
    open_backend,
)

# The request numbers as the kernel header defines them for x86/ARM:
# _IOW('k', 0, char[32]) and friends, worked out by hand.
SPI_IOC_MESSAGE_1 = 0x40206B00
SPI_IOC_WR_MODE = 0x40016B01
SPI_IOC_WR_BITS_PER_WORD = 0x40016B03
SPI_IOC_WR_MAX_SPEED_HZ = 0x40046B04


class FakeSpiKernel:
    """The spidev driver: ioctl(fd, request, arg), clocking the chip's pins."""

    def __init__(self, chip: EmulatedChip) -> None:
        self.chip = chip
        self.mode: int | None = None
        self.speed_hz: int | None = None
        self.bits: int | None = None
        self.messages = 0
        self.t = chip.clock()

    def __call__(self, fd: int, request: int, arg) -> int:
        raw = bytes(arg)
        if request == SPI_IOC_WR_MODE:
            self.mode = raw[0]
        elif request == SPI_IOC_WR_BITS_PER_WORD:
            self.bits = raw[0]
        elif request == SPI_IOC_WR_MAX_SPEED_HZ:
            self.speed_hz = int.from_bytes(raw, "little")
        elif request == SPI_IOC_MESSAGE_1:
            assert len(raw) == 32
            message = encoder_backends.SpiIocTransfer.from_buffer_copy(raw)
            assert message.bits_per_word == 8
            self.t += 1e-3
            frame = spi_master_transfer(
                self.chip,
                self.mode & 0b11,
                8 * message.len,
                clock_hz=message.speed_hz,
                t0=self.t,
                drive_csn=not self.mode & encoder_backends.SPI_NO_CS,
            )
            data = frame.to_bytes(message.len, "big")
            ctypes.memmove(message.rx_buf, data, message.len)
            self.messages += 1
        else:
            raise OSError(22, "Invalid argument")
        return 0


class FakeLineRequest:
    """A gpiod LineRequest whose lines are the chip's CSn, CLK and DO pins."""

    def __init__(self, chip: EmulatedChip, config, pins: dict[int, str]) -> None:
        self.chip = chip
        self.pins = pins
        self.released = False
        self.calls = 0
        for line, settings in config.items():
            if settings.direction == Direction.OUTPUT:
                self.set_value(line, settings.output_value)
            else:
                assert pins[line] == "do"

    def set_value(self, line: int, value: Value) -> None:
        self.calls += 1
        level = 1 if value == Value.ACTIVE else 0
        {"csn": self.chip.set_csn, "clk": self.chip.set_clk}[self.pins[line]](level)

    def get_value(self, line: int) -> Value:
        self.calls += 1
        assert self.pins[line] == "do"
        return Value.ACTIVE if self.chip.do() else Value.INACTIVE

    def release(self) -> None:
        self.released = True


def chip_at(position_m: float, **kw) -> EmulatedChip:
    return EmulatedChip(lambda t: position_m, clock=time.perf_counter, **kw)


def expected_counts(position_m: float) -> int:
    return round((position_m % as5311.POLE_PAIR_M) / as5311.METRES_PER_COUNT) % 4096


@pytest.fixture
def device_file(tmp_path):
    path = tmp_path / "spidev0.0"
    path.write_bytes(b"")
    return str(path)


def test_ioctl_request_numbers_and_struct_are_the_kernels():
    assert ctypes.sizeof(encoder_backends.SpiIocTransfer) == 32
    assert encoder_backends.SPI_IOC_MESSAGE_1 == SPI_IOC_MESSAGE_1
    assert encoder_backends.SPI_IOC_WR_MODE == SPI_IOC_WR_MODE
    assert encoder_backends.SPI_IOC_WR_MAX_SPEED_HZ == SPI_IOC_WR_MAX_SPEED_HZ
    assert encoder_backends.SPI_IOC_WR_BITS_PER_WORD == SPI_IOC_WR_BITS_PER_WORD


@pytest.mark.parametrize("mode", [2, 3])
def test_spidev_reads_decode_to_the_chips_position(device_file, mode):
    chip = chip_at(0.0123)
    kernel = FakeSpiKernel(chip)
    with SpidevTransfer(device_file, mode=mode, clock_hz=1_000_000, ioctl=kernel) as spi:
        assert (kernel.mode, kernel.speed_hz, kernel.bits) == (mode, 1_000_000, 8)
        fmt = spi.frame_format()
        for _ in range(5):
            frame = int.from_bytes(spi.read(), "big")
            assert fmt.lead_ok(frame)
            reading = as5311.decode(fmt.word(frame))
            assert (reading.counts, reading.flags) == (expected_counts(0.0123), 0)
        magnitude = spi.read(magnitude=True)
        assert kernel.mode == as5311.magnitude_mode(mode)
        mag_fmt = spi.frame_format(magnitude=True)
        reading = as5311.decode(mag_fmt.word(int.from_bytes(magnitude, "big")), magnitude=True)
        assert reading.magnitude == 2000
        spi.read()
        assert kernel.mode == mode
    assert chip.timing_violations == 0


def test_spidev_with_gpio_chip_select_primes_the_clock_before_the_first_read(device_file):
    chip = chip_at(0.0007)
    kernel = FakeSpiKernel(chip)
    chip.set_clk(0, 0.0)  # the SPI controller has never driven SCLK
    requests = []

    def request_lines(path, consumer, config):
        requests.append(FakeLineRequest(chip, config, {17: "csn"}))
        return requests[-1]

    csn = encoder_backends.GpioLine("/dev/gpiochip0", 17, request_lines=request_lines)
    with SpidevTransfer(device_file, mode=2, csn=csn, ioctl=kernel) as spi:
        assert kernel.mode & encoder_backends.SPI_NO_CS
        assert kernel.messages == 1  # the priming transfer, CSn high
        fmt = spi.frame_format()
        for _ in range(3):
            frame = int.from_bytes(spi.read(), "big")
            reading = as5311.decode(fmt.word(frame))
            assert (reading.counts, reading.flags) == (expected_counts(0.0007), 0)
    assert requests[0].released


def test_without_priming_the_first_read_would_be_a_magnitude_read():
    # what the priming transfer prevents: CSn falls while SCLK is still low
    chip = chip_at(0.0007, magnitude=77)
    chip.set_clk(0, 0.0)
    chip.set_csn(0, 1.0)
    frame = spi_master_transfer(chip, 2, 24, t0=1.0 + 1e-6, drive_csn=False)
    assert as5311.decode(as5311.frame_format(2).word(frame)).counts == 77


def test_bit_banged_reads_give_position_and_magnitude_within_the_chips_timing():
    chip = chip_at(0.0311, magnitude=3210)
    pins = {5: "csn", 6: "clk", 13: "do"}
    made = []

    def request_lines(path, consumer, config):
        assert path == "/dev/gpiochip0" and consumer
        made.append(FakeLineRequest(chip, config, pins))
        return made[-1]

    with BitBangTransfer(
        "/dev/gpiochip0", csn_line=5, clk_line=6, do_line=13, request_lines=request_lines
    ) as bb:
        fmt = bb.frame_format()
        for _ in range(5):
            frame = int.from_bytes(bb.read(), "big")
            assert fmt.lead_ok(frame)
            reading = as5311.decode(fmt.word(frame))
            assert (reading.counts, reading.flags) == (expected_counts(0.0311), 0)
        frame = int.from_bytes(bb.read(magnitude=True), "big")
        assert as5311.decode(fmt.word(frame), magnitude=True).magnitude == 3210
        frame = int.from_bytes(bb.read(), "big")
        assert as5311.decode(fmt.word(frame)).counts == expected_counts(0.0311)
    assert chip.timing_violations == 0
    assert made[0].released


def test_a_missing_spi_device_is_one_line_naming_it():
    with pytest.raises(EncoderHardwareError) as err:
        open_backend(BackendConfig(backend="spidev", bus=7, device=1))
    message = str(err.value)
    assert "/dev/spidev7.1" in message and "dtparam=spi=on" in message
    assert "\n" not in message


def test_no_permission_on_the_spi_device_says_which_group(monkeypatch):
    def refuse(path, flags):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(EncoderHardwareError, match=r"/dev/spidev0\.0.*spi group"):
        open_backend(BackendConfig(backend="spidev"))


def test_a_refused_spi_mode_is_reported_with_the_device(device_file):
    def ioctl(fd, request, arg):
        if request == SPI_IOC_WR_MODE:
            raise OSError(22, "Invalid argument")
        return 0

    with pytest.raises(EncoderHardwareError, match="refuses mode 2"):
        SpidevTransfer(device_file, ioctl=ioctl)


def test_a_missing_gpio_chip_is_one_line_naming_it():
    config = BackendConfig(
        backend="gpio", gpio_chip="/dev/gpiochip9", csn_line=5, clk_line=6, do_line=13
    )
    with pytest.raises(EncoderHardwareError, match=r"no GPIO chip /dev/gpiochip9"):
        open_backend(config)  # the real gpiod.request_lines
    assert gpiod.__version__.startswith("2.")


def test_position_reads_refuse_modes_that_idle_the_clock_low():
    with pytest.raises(ValueError, match="magnitude instead of the position"):
        BackendConfig(backend="spidev", spi_mode=0)


def test_the_emulated_backend_reads_the_motion_on_the_given_time_base():
    soon = time.monotonic() + 1e5
    config = BackendConfig(backend="emulated", motion=lambda t: 0.001 * (t > soon))
    spi = open_backend(config)
    frame = int.from_bytes(spi.read(), "big")
    assert as5311.decode(spi.frame_format().word(frame)).counts == 0
    later = open_backend(BackendConfig(backend="emulated", motion=config.motion,
                                       emulated_time_offset_s=1e6))  # fmt: skip
    frame = int.from_bytes(later.read(), "big")
    assert as5311.decode(later.frame_format().word(frame)).counts == 2048


@pytest.mark.parametrize("mode", [2, 3])
def test_the_null_backend_answers_a_chip_at_rest_at_no_cost(mode):
    spi = open_backend(BackendConfig(backend="null", spi_mode=mode))
    fmt = spi.frame_format()
    first = spi.read()
    # mode 2 and 3: one leading high bit, then D11 .. parity, then low (docs/encoder.md)
    assert int.from_bytes(first, "big") == (1 << 23) | (as5311.encode_word(0) << 5)
    assert all(spi.read() == first for _ in range(100))
    assert fmt.lead_ok(int.from_bytes(first, "big"))
    magnitude = int.from_bytes(spi.read(magnitude=True), "big")
    reading = as5311.decode(spi.frame_format(magnitude=True).word(magnitude), magnitude=True)
    assert reading.valid and reading.magnitude is not None
    spi.close()


def test_a_trajectory_is_interpolated_linearly_and_held_at_its_ends():
    from legdrop_daq.encoder.emulator import TrajectoryMotion

    rng = np.random.default_rng(5)
    t = np.arange(0.0, 2.0, 1 / 50_000)  # a steady rate, as write_trajectory samples
    y = 0.01 * np.sin(7.0 * t) + 1e-4 * rng.normal(size=len(t))
    uneven = np.sort(rng.uniform(0.0, 2.0, 5000))
    for ts, ys in ((t, y), (uneven, np.cos(uneven))):
        motion = TrajectoryMotion(ts, ys, start_s=100.0)
        for when in np.concatenate([rng.uniform(99.0, 103.0, 2000), [100.0, 100.0 + ts[-1]]]):
            # within 1e-12 m (a count is 4.9e-7 m): the same line, rounded differently
            assert motion(when) == pytest.approx(np.interp(when - 100.0, ts, ys), abs=1e-12)
        assert motion(50.0) == ys[0] and motion(200.0) == ys[-1]
