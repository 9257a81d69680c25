"""Encoder backends: ways to read the AS5311, behind one transfer interface.

A backend performs one read of the chip (CSn low, clock, CSn high) and
returns the bits it sampled on DO, MSB first, as bytes; its
:meth:`~Transfer.frame_format` says where the 18-bit word sits in them.
Everything above (decoding, unwrapping, sampling, the node) is the same code
for every backend:

- :class:`SpidevTransfer`: a Linux spidev device (/dev/spidevB.C) through the
  SPI_IOC_MESSAGE ioctl, optionally with CSn on a GPIO line
  (:class:`GpioLine`) where the controller's chip select cannot give the
  chip its 500 ns set-up time;
- :class:`BitBangTransfer`: CSn, CLK and DO on GPIO lines through libgpiod
  (Python bindings ``gpiod``, v2 API), for a board without a free SPI bus;
- :class:`legdrop_daq.encoder.emulator.EmulatedSpi`: the emulated chip.

The hardware edges are injectable (``ioctl``, ``request_lines``) so that tests
replace only the ioctl call and the GPIO line request, and run the rest of
the code as it runs on the Pi. Missing hardware raises
:class:`EncoderHardwareError` with one line that names the device and what
to check.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from legdrop_daq.encoder import as5311
from legdrop_daq.encoder.emulator import EmulatedChip, EmulatedSpi, SineMotion

__all__ = [
    "BACKENDS",
    "BackendConfig",
    "BitBangTransfer",
    "EncoderHardwareError",
    "GpioLine",
    "SpidevTransfer",
    "Transfer",
    "open_backend",
]

BACKENDS = ("spidev", "gpio", "emulated")


class EncoderHardwareError(RuntimeError):
    """The encoder hardware is missing, not permitted or refuses the settings."""


class Transfer(Protocol):
    """One AS5311 read on some bus."""

    #: What error messages and diagnostics call the device.
    device: str

    def read(self, magnitude: bool = False) -> bytes:
        """One read (``magnitude``: with CLK low at CSn): the DO samples, MSB first."""
        ...

    def frame_format(self, magnitude: bool = False) -> as5311.FrameFormat:
        """Where the word sits in the bytes :meth:`read` returns."""
        ...

    def close(self) -> None: ...


# --------------------------------------------------------------------------
# Linux spidev (include/uapi/linux/spi/spidev.h, spi.h)

SPI_CPHA = 0x01
SPI_CPOL = 0x02
SPI_NO_CS = 0x40

_IOC_WRITE = 1
_IOC_READ = 2
_SPI_IOC_MAGIC = ord("k")


def _ioc(direction: int, nr: int, size: int) -> int:
    # The asm-generic encoding (x86, ARM, arm64): dir 2 bits, size 14, type 8, nr 8.
    return (direction << 30) | (size << 16) | (_SPI_IOC_MAGIC << 8) | nr


class SpiIocTransfer(ctypes.Structure):
    """struct spi_ioc_transfer."""

    _fields_ = [
        ("tx_buf", ctypes.c_uint64),
        ("rx_buf", ctypes.c_uint64),
        ("len", ctypes.c_uint32),
        ("speed_hz", ctypes.c_uint32),
        ("delay_usecs", ctypes.c_uint16),
        ("bits_per_word", ctypes.c_uint8),
        ("cs_change", ctypes.c_uint8),
        ("tx_nbits", ctypes.c_uint8),
        ("rx_nbits", ctypes.c_uint8),
        ("word_delay_usecs", ctypes.c_uint8),
        ("pad", ctypes.c_uint8),
    ]


SPI_IOC_WR_MODE = _ioc(_IOC_WRITE, 1, 1)
SPI_IOC_WR_BITS_PER_WORD = _ioc(_IOC_WRITE, 3, 1)
SPI_IOC_WR_MAX_SPEED_HZ = _ioc(_IOC_WRITE, 4, 4)
SPI_IOC_MESSAGE_1 = _ioc(_IOC_WRITE, 0, ctypes.sizeof(SpiIocTransfer))


def _check_mode(mode: int) -> None:
    if mode not in (0, 1, 2, 3):
        raise ValueError(f"spi_mode must be 0, 1, 2 or 3, got {mode!r}")
    if as5311.clock_idles_low(mode):
        raise ValueError(
            f"spi_mode {mode} idles the clock low, so the AS5311 sends its field magnitude"
            " instead of the position; use spi_mode 2 (samples half a clock after the"
            " chip shifts, the datasheet's margin) or 3"
        )


class SpidevTransfer:
    """AS5311 reads on a spidev device, one SPI_IOC_MESSAGE ioctl per read."""

    def __init__(
        self,
        path: str,
        *,
        mode: int = 2,
        clock_hz: int = 1_000_000,
        csn: GpioLine | None = None,
        ioctl: Callable[..., Any] = fcntl.ioctl,
        nbytes: int = 3,
    ) -> None:
        _check_mode(mode)
        if not 0 < clock_hz <= as5311.MAX_CLOCK_HZ:
            raise ValueError(f"clock_hz must be in 1..{int(as5311.MAX_CLOCK_HZ)}, got {clock_hz}")
        self.device = path
        self.mode = mode
        self.clock_hz = int(clock_hz)
        self.nbytes = nbytes
        self._ioctl = ioctl
        self._csn = csn
        self._flags = SPI_NO_CS if csn is not None else 0
        self._current_mode: int | None = None
        try:
            self._fd = os.open(path, os.O_RDWR)
        except FileNotFoundError:
            raise EncoderHardwareError(
                f"no SPI device {path}: enable SPI (dtparam=spi=on in"
                " /boot/firmware/config.txt, then reboot) and check the bus and device"
                " parameters against ls /dev/spidev*"
            ) from None
        except PermissionError:
            raise EncoderHardwareError(
                f"no permission to open {path}: add the user to the spi group"
                " (sudo usermod -aG spi $USER, then log in again)"
            ) from None
        except OSError as exc:
            raise EncoderHardwareError(f"cannot open {path}: {exc.strerror}") from None
        self._rx = (ctypes.c_uint8 * nbytes)()
        self._tx = (ctypes.c_uint8 * nbytes)()
        self._message = SpiIocTransfer(
            tx_buf=ctypes.addressof(self._tx),
            rx_buf=ctypes.addressof(self._rx),
            len=nbytes,
            speed_hz=self.clock_hz,
            bits_per_word=8,
        )
        try:
            self._set(SPI_IOC_WR_BITS_PER_WORD, ctypes.c_uint8(8))
            self._set(SPI_IOC_WR_MAX_SPEED_HZ, ctypes.c_uint32(self.clock_hz))
            self._select_mode(mode)
        except EncoderHardwareError:
            os.close(self._fd)
            raise

    def _set(self, request: int, value: ctypes._SimpleCData) -> None:
        try:
            self._ioctl(self._fd, request, value)
        except OSError as exc:
            raise EncoderHardwareError(
                f"{self.device}: the SPI driver refuses mode {self.mode} at {self.clock_hz} Hz"
                f"{' without chip select' if self._flags else ''} ({exc.strerror or exc})"
            ) from None

    def _select_mode(self, mode: int) -> None:
        if mode == self._current_mode:
            return
        self._set(SPI_IOC_WR_MODE, ctypes.c_uint8(mode | self._flags))
        self._current_mode = mode
        if self._csn is not None:
            # The controller drives the clock to its new idle level only with a
            # transfer; do one with CSn high, so the chip sees the right level
            # when CSn falls.
            self._transfer()

    def _transfer(self) -> bytes:
        self._ioctl(self._fd, SPI_IOC_MESSAGE_1, self._message)
        return bytes(self._rx)

    def frame_format(self, magnitude: bool = False) -> as5311.FrameFormat:
        mode = as5311.magnitude_mode(self.mode) if magnitude else self.mode
        return as5311.frame_format(mode, self.nbytes)

    def read(self, magnitude: bool = False) -> bytes:
        self._select_mode(as5311.magnitude_mode(self.mode) if magnitude else self.mode)
        csn = self._csn
        if csn is None:
            return self._transfer()
        csn.set(0)
        # The ioctl takes microseconds before the first clock edge, more than
        # the 500 ns CSn-to-clock set-up time.
        try:
            return self._transfer()
        finally:
            csn.set(1)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        if self._csn is not None:
            self._csn.close()

    def __enter__(self) -> SpidevTransfer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# --------------------------------------------------------------------------
# GPIO lines through libgpiod (gpiod v2 API)


def _gpiod() -> Any:
    try:
        import gpiod
    except ImportError:
        raise EncoderHardwareError(
            "the GPIO options need the libgpiod Python bindings: pip install gpiod"
            " (or apt install python3-libgpiod, version 2)"
        ) from None
    return gpiod


def request_gpio_lines(
    chip: str,
    outputs: dict[int, int],
    inputs: tuple[int, ...] = (),
    *,
    request_lines: Callable[..., Any] | None = None,
) -> Any:
    """A libgpiod line request: ``outputs`` {line: initial level}, ``inputs``."""
    gpiod = _gpiod()
    direction, value = gpiod.line.Direction, gpiod.line.Value
    config: dict[int, Any] = {
        line: gpiod.LineSettings(
            direction=direction.OUTPUT, output_value=value.ACTIVE if level else value.INACTIVE
        )
        for line, level in outputs.items()
    }
    for line in inputs:
        config[line] = gpiod.LineSettings(direction=direction.INPUT)
    request = request_lines or gpiod.request_lines
    lines = ", ".join(str(line) for line in config)
    try:
        return request(chip, consumer="legdrop-as5311", config=config)
    except FileNotFoundError:
        raise EncoderHardwareError(
            f"no GPIO chip {chip}: check the gpio_chip parameter against ls /dev/gpiochip*"
        ) from None
    except PermissionError:
        raise EncoderHardwareError(
            f"no permission to use {chip}: add the user to the gpio group"
            " (sudo usermod -aG gpio $USER, then log in again)"
        ) from None
    except (OSError, ValueError) as exc:
        raise EncoderHardwareError(
            f"{chip}: cannot request line(s) {lines} ({exc}); check the line numbers and"
            " that no other program or driver (e.g. the SPI controller) holds them"
        ) from None


class GpioLine:
    """One output line (e.g. CSn for spidev)."""

    def __init__(
        self,
        chip: str,
        line: int,
        *,
        initial: int = 1,
        request_lines: Callable[..., Any] | None = None,
    ) -> None:
        value = _gpiod().line.Value
        self._request = request_gpio_lines(chip, {line: initial}, request_lines=request_lines)
        self._line = line
        self._levels = (value.INACTIVE, value.ACTIVE)

    def set(self, level: int) -> None:
        self._request.set_value(self._line, self._levels[level])

    def close(self) -> None:
        if self._request is not None:
            self._request.release()
            self._request = None


def _wait_until(t_ns: int, now: Callable[[], int] = time.perf_counter_ns) -> None:
    while now() < t_ns:
        pass


class BitBangTransfer:
    """AS5311 reads by toggling GPIO lines: SSI as the datasheet draws it.

    CLK idles high. A read: CSn low; after 500 ns sample DO (high, the
    leading bit); then 18 times: CLK low (the first one latches), CLK high
    (the chip shifts out the next bit), after 413 ns sample DO; CSn high. A
    magnitude read starts with CLK low. The frame has the layout of a 3-byte
    mode-2 SPI transfer (leading bit, word, 5 bits not clocked), so the same
    frame format applies.
    """

    def __init__(
        self,
        chip: str,
        *,
        csn_line: int,
        clk_line: int,
        do_line: int,
        request_lines: Callable[..., Any] | None = None,
    ) -> None:
        lines = (csn_line, clk_line, do_line)
        if len(set(lines)) != 3 or min(lines) < 0:
            raise ValueError(
                f"the gpio backend needs three different lines >= 0 for CSn, CLK and DO,"
                f" got csn_line={csn_line}, clk_line={clk_line}, do_line={do_line}"
            )
        self.device = f"{chip} lines CSn {csn_line}, CLK {clk_line}, DO {do_line}"
        self._request = request_gpio_lines(
            chip, {csn_line: 1, clk_line: 1}, (do_line,), request_lines=request_lines
        )
        self._csn, self._clk, self._do = csn_line, clk_line, do_line
        value = _gpiod().line.Value
        self._low, self._high = value.INACTIVE, value.ACTIVE
        self._format = as5311.FrameFormat(24, 1)

    def frame_format(self, magnitude: bool = False) -> as5311.FrameFormat:
        return self._format

    def read(self, magnitude: bool = False) -> bytes:
        req, csn, clk, do = self._request, self._csn, self._clk, self._do
        low, high = self._low, self._high
        now = time.perf_counter_ns
        setup_ns = int(as5311.CSN_TO_CLOCK_S * 1e9)
        valid_ns = int(as5311.DATA_VALID_S * 1e9) + 1
        half_ns = int(0.5e9 / as5311.MAX_CLOCK_HZ)
        if magnitude:
            req.set_value(clk, low)
        req.set_value(csn, low)
        t = now()
        _wait_until(t + setup_ns, now)
        frame = 1 if req.get_value(do) == high else 0
        if magnitude:
            req.set_value(clk, high)  # no shift before the latch
            _wait_until(now() + half_ns, now)
        for _ in range(as5311.WORD_BITS):
            req.set_value(clk, low)
            t = now()
            _wait_until(t + half_ns, now)
            req.set_value(clk, high)
            t = now()
            _wait_until(t + valid_ns, now)
            frame = (frame << 1) | (1 if req.get_value(do) == high else 0)
        req.set_value(csn, high)
        return (frame << 5).to_bytes(3, "big")

    def close(self) -> None:
        if self._request is not None:
            self._request.release()
            self._request = None

    def __enter__(self) -> BitBangTransfer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# --------------------------------------------------------------------------
# Configuration (picklable: the sampler process opens the backend itself)


@dataclass(frozen=True)
class BackendConfig:
    """What the sampler needs to open a backend (see the node's parameters)."""

    backend: str = "spidev"
    bus: int = 0
    device: int = 0
    clock_hz: int = 1_000_000
    spi_mode: int = 2
    gpio_chip: str = "/dev/gpiochip0"
    csn_line: int = -1  # spidev: -1 = the controller's chip select
    clk_line: int = -1
    do_line: int = -1
    motion: Callable[[float], float] = field(default_factory=SineMotion)
    emulated_time_offset_s: float = 0.0  # emulated chip's time = monotonic + this
    emulated_bit_error_rate: float = 0.0
    emulated_seed: int | None = None

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        if self.backend in ("spidev", "emulated"):
            _check_mode(self.spi_mode)
        if self.bus < 0 or self.device < 0:
            raise ValueError(f"bus and device must be >= 0, got {self.bus} and {self.device}")

    @property
    def spidev_path(self) -> str:
        return f"/dev/spidev{self.bus}.{self.device}"


def open_backend(
    config: BackendConfig,
    *,
    ioctl: Callable[..., Any] = fcntl.ioctl,
    request_lines: Callable[..., Any] | None = None,
) -> Transfer:
    """Open the backend ``config`` names (EncoderHardwareError when it is not there)."""
    if config.backend == "emulated":
        offset = config.emulated_time_offset_s
        chip = EmulatedChip(
            config.motion,
            clock=lambda: time.monotonic() + offset,
            bit_error_rate=config.emulated_bit_error_rate,
            seed=config.emulated_seed,
        )
        return EmulatedSpi(chip, config.spi_mode)
    if config.backend == "gpio":
        return BitBangTransfer(
            config.gpio_chip,
            csn_line=config.csn_line,
            clk_line=config.clk_line,
            do_line=config.do_line,
            request_lines=request_lines,
        )
    csn = None
    if config.csn_line >= 0:
        csn = GpioLine(config.gpio_chip, config.csn_line, request_lines=request_lines)
    try:
        return SpidevTransfer(
            config.spidev_path,
            mode=config.spi_mode,
            clock_hz=config.clock_hz,
            csn=csn,
            ioctl=ioctl,
        )
    except BaseException:
        if csn is not None:
            csn.close()
        raise
