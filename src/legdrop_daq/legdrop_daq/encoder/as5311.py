"""ams AS5311 magnetic linear encoder: the chip's facts (DESIGN.md section 1).

One place for the figures of the datasheet that the reader (legdrop_daq),
its emulated chip and the simulator's sensor model (legdrop_sim) all use,
and for what follows from them: decoding the 18-bit serial word
(:func:`decode`, :func:`decode_words`), finding the word in the bits an SPI
host samples (:func:`frame_format`, derived from the interface's timing),
and counting pole pairs (:class:`Unwrapper`). Plain Python and numpy.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from legdrop_daq.contract import EncoderFlag

#: Length of one magnetic pole pair of the strip.
POLE_PAIR_M = 2.0e-3
#: Absolute resolution inside one pole pair (12 bits).
COUNTS_PER_POLE_PAIR = 4096
#: One count: 2.0 mm / 4096 = 0.488 um.
METRES_PER_COUNT = POLE_PAIR_M / COUNTS_PER_POLE_PAIR
#: Bits of one synchronous serial read: D11..D0, OCF, COF, LIN, MagINC, MagDEC, parity.
WORD_BITS = 18
#: The chip's internal sampling rate ("about 10.4 kHz").
INTERNAL_RATE_HZ = 10.4e3
#: Fastest motion the absolute output follows.
MAX_TRACKING_SPEED_MPS = 2.3
#: Serial clock limit.
MAX_CLOCK_HZ = 1.0e6
#: CSn falling to the first clock edge, at least.
CSN_TO_CLOCK_S = 500e-9
#: CSn high between two reads, at least.
CSN_HIGH_S = 500e-9
#: Data valid at most this long after a rising clock edge.
DATA_VALID_S = 413e-9
#: Unwrapping assumes less travel than this between two consecutive reads.
UNWRAP_LIMIT_M = POLE_PAIR_M / 2

# --------------------------------------------------------------------------
# The 18-bit serial word, MSB first: D11..D0, OCF, COF, LIN, MagINC, MagDEC,
# even parity. Bit numbers below count from the last bit sent (parity = 0).

POSITION_SHIFT = 6
POSITION_MASK = COUNTS_PER_POLE_PAIR - 1
OCF_BIT = 1 << 5
COF_BIT = 1 << 4
LIN_BIT = 1 << 3
MAG_INC_BIT = 1 << 2
MAG_DEC_BIT = 1 << 1
PARITY_BIT = 1 << 0
WORD_MASK = (1 << WORD_BITS) - 1

#: Status bit of the word -> the contract's encoder flag it sets (OCF sets
#: its flag when it is 0: offset compensation not finished).
_STATUS_FLAGS = (
    (COF_BIT, EncoderFlag.CORDIC_OVERFLOW),
    (LIN_BIT, EncoderFlag.LINEARITY_ALARM),
    (MAG_INC_BIT, EncoderFlag.FIELD_TOO_STRONG),
    (MAG_DEC_BIT, EncoderFlag.FIELD_TOO_WEAK),
)

#: Flags after which D11..D0 is not a position to use: the datasheet's
#: "valid when OCF = 1, COF = 0, LIN = 0 and parity holds". A LIN read keeps
#: its value in the stream (the datasheet: "may still be used"), flagged.
INVALID_FLAGS = (
    EncoderFlag.PARITY_ERROR | EncoderFlag.CORDIC_OVERFLOW | EncoderFlag.OFFSET_NOT_READY
)

#: The flag the unwrapper sets on a read whose step from the previous read is
#: more than the chip can move (see :class:`Unwrapper`). LIN is the contract
#: bit whose meaning is "value present, but may be wrong"; the node counts
#: these separately as unwrap jumps in its diagnostics.
JUMP_FLAG = EncoderFlag.LINEARITY_ALARM


class MagnetState(enum.Enum):
    """The datasheet's red / yellow / green indication of the magnet's field."""

    OK = "OK"  # green, or the dynamic "distance changing" states
    WARN = "WARN"  # yellow (MagINC and MagDEC), or LIN alone
    ERROR = "ERROR"  # red (MagINC, MagDEC and LIN), or COF


def parity_ok(word: int) -> bool:
    """True when the 18 bits hold an even number of ones."""
    return bin(word & WORD_MASK).count("1") % 2 == 0


def encode_word(value: int, *, ocf: bool = True, cof: bool = False, lin: bool = False,
                mag_inc: bool = False, mag_dec: bool = False) -> int:  # fmt: skip
    """The 18-bit word the chip sends for ``value`` (position or magnitude) and
    these status bits, with its even parity bit."""
    if not 0 <= value <= POSITION_MASK:
        raise ValueError(f"AS5311 value must be 0..{POSITION_MASK}, got {value}")
    word = value << POSITION_SHIFT
    for bit, on in ((OCF_BIT, ocf), (COF_BIT, cof), (LIN_BIT, lin),
                    (MAG_INC_BIT, mag_inc), (MAG_DEC_BIT, mag_dec)):  # fmt: skip
        if on:
            word |= bit
    if not parity_ok(word):
        word |= PARITY_BIT
    return word


@dataclass(frozen=True)
class Reading:
    """One decoded read.

    ``value`` is D11..D0: the position inside the pole pair in counts for a
    position read (CLK high at CSn falling), the field magnitude for a
    magnitude read (CLK low). ``flags`` are the contract's encoder flags
    (0 = good). With a parity error no bit of the word can be trusted, so the
    flags are PARITY_ERROR alone.
    """

    value: int
    flags: EncoderFlag
    is_magnitude: bool = False

    @property
    def counts(self) -> int | None:
        """Position in counts (0..4095), or None for a magnitude read."""
        return None if self.is_magnitude else self.value

    @property
    def magnitude(self) -> int | None:
        """Field magnitude (0..4095), or None for a position read."""
        return self.value if self.is_magnitude else None

    @property
    def valid(self) -> bool:
        """OCF = 1, COF = 0, LIN = 0 and the parity holds."""
        bad = INVALID_FLAGS | EncoderFlag.LINEARITY_ALARM
        return not self.flags & bad

    @property
    def magnet(self) -> MagnetState:
        return magnet_state(int(self.flags))


def status_flags(word: int) -> EncoderFlag:
    """The contract's encoder flags of an 18-bit word."""
    if not parity_ok(word):
        return EncoderFlag.PARITY_ERROR
    flags = EncoderFlag(0)
    if not word & OCF_BIT:
        flags |= EncoderFlag.OFFSET_NOT_READY
    for bit, flag in _STATUS_FLAGS:
        if word & bit:
            flags |= flag
    return flags


def decode(word: int, *, magnitude: bool = False) -> Reading:
    """Decode an 18-bit word (``magnitude=True`` for a read with CLK low at CSn)."""
    if not 0 <= word <= WORD_MASK:
        raise ValueError(f"an AS5311 word has {WORD_BITS} bits, got {word:#x}")
    return Reading(
        value=(word >> POSITION_SHIFT) & POSITION_MASK,
        flags=status_flags(word),
        is_magnitude=magnitude,
    )


def magnet_state(flags: int) -> MagnetState:
    """Red / yellow / green of one read's flags (datasheet status table)."""
    if flags & EncoderFlag.PARITY_ERROR:
        return MagnetState.OK  # says nothing about the magnet
    inc = bool(flags & EncoderFlag.FIELD_TOO_STRONG)
    dec = bool(flags & EncoderFlag.FIELD_TOO_WEAK)
    lin = bool(flags & EncoderFlag.LINEARITY_ALARM)
    if flags & EncoderFlag.CORDIC_OVERFLOW or (inc and dec and lin):
        return MagnetState.ERROR
    if (inc and dec) or lin:
        return MagnetState.WARN
    return MagnetState.OK


def decode_words(words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`decode` of position words: (counts int64, flags int64)."""
    w = np.asarray(words, dtype=np.int64) & WORD_MASK
    ones = w ^ (w >> 16)
    ones ^= ones >> 8
    ones ^= ones >> 4
    ones ^= ones >> 2
    ones ^= ones >> 1
    parity_error = (ones & 1).astype(bool)
    flags = np.where(w & OCF_BIT, 0, int(EncoderFlag.OFFSET_NOT_READY))
    for bit, flag in _STATUS_FLAGS:
        flags |= np.where(w & bit, int(flag), 0)
    flags = np.where(parity_error, int(EncoderFlag.PARITY_ERROR), flags)
    return (w >> POSITION_SHIFT) & POSITION_MASK, flags.astype(np.int64)


# --------------------------------------------------------------------------
# From the bits a host samples to the word.
#
# What the chip does on its pins (datasheet, SSI section):
#   - CSn falling: DO leaves tri-state and goes high;
#   - the first falling CLK edge after CSn fell latches the word into the
#     output shift register (position if CLK was high when CSn fell,
#     magnitude if it was low);
#   - each rising CLK edge after that shifts out the next bit, D11 first,
#     valid at most 413 ns after the edge.
# What an SPI host does in mode (CPOL, CPHA): the clock idles at CPOL; each
# of its 8 * nbytes cycles has a leading and a trailing edge; it samples on
# the leading edge when CPHA = 0, on the trailing edge when CPHA = 1. A
# sample taken on the very edge on which the chip shifts sees the bit from
# before the edge (the chip's output changes after the edge).
#
# :func:`sampled_bits` walks these edges. In mode 2 (clock idles high,
# sampling on falling edges) the first sample, on the latching edge, sees
# DO's high level from CSn; D11 comes with the second: one leading bit, and
# in a 3-byte transfer 24 - 1 - 18 = 5 bits after the word, so the word is
# (frame >> 5) & 0x3FFFF. Mode 2 samples half a clock after the chip shifts
# (500 ns at 1 MHz > 413 ns), which is the margin the datasheet guarantees.
# Mode 3 samples on the rising edges, on which the chip shifts: the same
# shift of 5 as long as DO holds its old bit past the edge, which the
# datasheet does not specify (readers that see 6 have lost that race).
# Modes 0 and 1 idle the clock low, so the chip sends the magnitude.

#: Marks in :func:`sampled_bits`: DO's level from CSn before the first shift.
LEAD = 0


def clock_idles_low(mode: int) -> bool:
    """True for SPI modes 0 and 1 (CPOL = 0): the chip then sends the magnitude."""
    return not mode & 0b10


def magnitude_mode(mode: int) -> int:
    """The SPI mode for magnitude reads that samples on the same clock edges
    as position reads in ``mode`` (2 <-> 1, 3 <-> 0)."""
    return mode ^ 0b11


def sampled_bits(mode: int, nbits: int) -> tuple[int, ...]:
    """Which chip output each of the host's ``nbits`` samples sees in SPI ``mode``.

    0 (:data:`LEAD`) is DO's high level from CSn falling, k = 1..18 the k-th
    bit of the word (D11 first), k > 18 whatever follows the word.
    """
    if mode not in (0, 1, 2, 3):
        raise ValueError(f"SPI mode must be 0, 1, 2 or 3, got {mode!r}")
    cpol, cpha = bool(mode & 0b10), bool(mode & 0b01)
    leading_is_falling = cpol
    latched = False
    shifted = 0  # bits shifted out so far; DO shows LEAD until the first shift
    seen: list[int] = []
    for _ in range(nbits):
        for leading in (True, False):
            falling = leading == leading_is_falling
            if leading != cpha:  # the sampling edge of this cycle
                seen.append(shifted)  # the level from before the edge
            if falling and not latched:
                latched = True
            elif not falling and latched:
                shifted += 1
    return tuple(seen)


@dataclass(frozen=True)
class FrameFormat:
    """Where the word sits in a frame of ``nbits`` sampled bits (MSB first)."""

    nbits: int
    lead: int  # samples before D11, each of which must see DO high

    def __post_init__(self) -> None:
        if self.nbits < self.lead + WORD_BITS:
            raise ValueError(
                f"a frame of {self.nbits} bits cannot hold {self.lead} leading bit(s)"
                f" and the {WORD_BITS}-bit word"
            )

    @property
    def shift(self) -> int:
        """Bits after the word: word = (frame >> shift) & 0x3FFFF."""
        return self.nbits - self.lead - WORD_BITS

    def word(self, frame: int) -> int:
        return (frame >> self.shift) & WORD_MASK

    def lead_ok(self, frame: int) -> bool:
        """The leading samples saw DO high (a stuck-low or unconnected DO does not)."""
        lead_mask = (1 << self.lead) - 1
        return (frame >> (self.nbits - self.lead)) & lead_mask == lead_mask

    def words(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised (words, lead_ok) of an array of frames."""
        f = np.asarray(frames, dtype=np.int64)
        lead_mask = (1 << self.lead) - 1
        lead_ok = (f >> (self.nbits - self.lead)) & lead_mask == lead_mask
        return (f >> self.shift) & WORD_MASK, lead_ok


def frame_format(mode: int, nbytes: int = 3) -> FrameFormat:
    """The frame format of an ``nbytes`` SPI transfer in ``mode``, from :func:`sampled_bits`."""
    seen = sampled_bits(mode, 8 * nbytes)
    lead = seen.index(1) if 1 in seen else len(seen)
    fmt = FrameFormat(8 * nbytes, lead)
    expected = (LEAD,) * lead + tuple(range(1, WORD_BITS + 1))
    if seen[: lead + WORD_BITS] != expected:
        raise ValueError(f"SPI mode {mode}: the samples do not see the word in order: {seen}")
    return fmt


def word_from_bytes(data: bytes, mode: int) -> int:
    """The 18-bit word of the bytes of an SPI transfer in ``mode`` (MSB first)."""
    return frame_format(mode, len(data)).word(int.from_bytes(data, "big"))


# --------------------------------------------------------------------------
# Unwrapping: pole-pair counting to a position along the strip.


class Unwrapper:
    """Counts pole-pair wrap-arounds of a stream of position reads.

    Between two consecutive valid reads the magnet is taken to have moved by
    the step between their counts that is shorter than half a pole pair
    (DESIGN.md 1). The chip's absolute output moves at most
    :data:`MAX_TRACKING_SPEED_MPS`, so a step larger than that speed allows
    over the time between the two reads (times ``margin``, plus
    ``noise_counts``) cannot be a true motion: the read is flagged with
    :data:`JUMP_FLAG` and kept at the shorter step (never silently taken
    as good). A true travel of more than a pole pair minus that limit aliases
    to a plausible step and cannot be told from one; at 8 kHz the limit is
    about 0.37 mm, so travel between about 0.37 and 1.63 mm between two reads
    is caught.

    After a stall (more than ``predict_after_s`` between two valid reads: a
    busy machine, a run of invalid reads) the magnet may have travelled more
    than half a pole pair: at 1.7 m/s that takes 0.6 ms. Then the wrap count
    is chosen nearest to the position predicted from the velocity of the
    reads before the stall (the hip's velocity is continuous; in free fall
    the prediction is off by g dt^2 / 2, 0.5 mm after 10 ms), and the read
    is flagged when it is further from the prediction than an acceleration
    of ``max_accel_mps2`` (10 g; the bench's peak force is 6.3 body weights)
    explains, or than the speed limit allows.

    Invalid reads (parity error, COF, OCF not ready) are skipped: they
    neither move nor reset the count. The first valid read gives strip
    position counts * 0.488 um, inside the first pole pair.
    """

    _HISTORY = 64  # reads kept for the velocity before a stall

    def __init__(
        self,
        *,
        max_speed_mps: float = MAX_TRACKING_SPEED_MPS,
        margin: float = 1.25,
        noise_counts: int = 16,
        predict_after_s: float = 250e-6,
        max_accel_mps2: float = 100.0,
        velocity_window_s: float = 2e-3,
    ) -> None:
        self.max_counts_per_s = max_speed_mps * margin / METRES_PER_COUNT
        self.noise_counts = noise_counts
        self.predict_after_s = predict_after_s
        self.max_accel_counts = max_accel_mps2 / METRES_PER_COUNT
        self.velocity_window_s = velocity_window_s
        self.last_counts: int | None = None  # unwrapped counts of the last valid read
        self.last_time_s: float = 0.0
        self._hist_t = np.empty(0)
        self._hist_c = np.empty(0)
        self.jumps = 0
        self.predicted = 0  # reads unwrapped by prediction after a stall

    def push(
        self, counts: np.ndarray, times_s: np.ndarray, valid: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Unwrap a block of reads: (strip positions in counts as float64, NaN
        where not valid; jump mask)."""
        counts = np.asarray(counts, dtype=np.int64)
        times_s = np.asarray(times_s, dtype=np.float64)
        valid = np.asarray(valid, dtype=bool)
        strip = np.full(len(counts), np.nan)
        jump = np.zeros(len(counts), dtype=bool)
        idx = np.flatnonzero(valid)
        if not len(idx):
            return strip, jump
        c = counts[idx]
        t = times_s[idx]
        if self.last_counts is None:
            base, prev_c, prev_t = int(c[0]), c[:1], t[:1]
        else:
            base = self.last_counts
            prev_c = np.array([self.last_counts % COUNTS_PER_POLE_PAIR])
            prev_t = np.array([self.last_time_s])
        step = np.diff(np.concatenate((prev_c, c)))
        half = COUNTS_PER_POLE_PAIR // 2
        step = (step + half) % COUNTS_PER_POLE_PAIR - half
        dt = np.diff(np.concatenate((prev_t, t)))
        # The chip's output moves in steps of its internal period, so two reads
        # a few us apart (caught up after a stall) may differ by a whole period.
        span = np.maximum(np.abs(dt), 1.0 / INTERNAL_RATE_HZ)
        limit = np.minimum(span * self.max_counts_per_s + self.noise_counts, half - 1)
        jumped = np.abs(step) > limit
        absolute = base + np.cumsum(step)
        if self.last_counts is not None or len(c) > 1:
            stalls = np.flatnonzero(dt > self.predict_after_s)
            if self.last_counts is None:
                stalls = stalls[stalls > 0]  # the very first read has nothing before it
            for k in stalls:
                self._predict(k, c=c, t=t, dt=dt, absolute=absolute, jumped=jumped)
        strip[idx] = absolute
        jump[idx] = jumped
        self.last_counts = int(absolute[-1])
        self.last_time_s = float(t[-1])
        self._hist_t = np.concatenate((self._hist_t, t))[-self._HISTORY :]
        self._hist_c = np.concatenate((self._hist_c, absolute.astype(np.float64)))[-self._HISTORY :]
        self.jumps += int(jumped.sum())
        return strip, jump

    def _predict(
        self,
        k: int,
        *,
        c: np.ndarray,
        t: np.ndarray,
        dt: np.ndarray,
        absolute: np.ndarray,
        jumped: np.ndarray,
    ) -> None:
        """Re-unwrap read ``k`` (after a stall) from the velocity before it; shift
        the reads after it with it."""
        hist_t = np.concatenate((self._hist_t, t[:k]))[-self._HISTORY :]
        hist_c = np.concatenate((self._hist_c, absolute[:k].astype(np.float64)))[-self._HISTORY :]
        # Least squares over the last velocity_window_s: the chip holds each of
        # its samples for ~96 us, and reads caught up after a stall come in a
        # burst, so two reads alone say little about the speed.
        # (If the window holds too short a span, after repeated stalls, the
        # whole history is used.)
        recent = hist_t >= hist_t[-1] - self.velocity_window_s
        if hist_t[-1] - hist_t[recent][0] < 0.25 * self.velocity_window_s:
            recent[:] = True
        ht, hc = hist_t[recent], hist_c[recent]
        previous = hc[-1]
        velocity = 0.0
        if len(ht) > 2 and ht[-1] > ht[0]:
            tm = ht - ht.mean()
            velocity = float(np.dot(tm, hc - hc.mean()) / np.dot(tm, tm))
        predicted = previous + velocity * dt[k]
        half = COUNTS_PER_POLE_PAIR // 2
        offset = (int(c[k]) - round(predicted) + half) % COUNTS_PER_POLE_PAIR - half
        chosen = round(predicted) + offset
        absolute[k:] += chosen - absolute[k]
        self.predicted += 1
        # what the prediction cannot know: acceleration over the stall, the
        # chip holding its sample up to one internal period, and the error of
        # the velocity (a few percent over the window)
        accel_limit = (
            0.5 * self.max_accel_counts * dt[k] ** 2
            + abs(velocity) * (1.0 / INTERNAL_RATE_HZ + 0.05 * dt[k])
            + self.noise_counts
        )
        speed_limit = dt[k] * self.max_counts_per_s + self.noise_counts
        jumped[k] = abs(offset) > min(accel_limit, half - 1) or abs(chosen - previous) > speed_limit
