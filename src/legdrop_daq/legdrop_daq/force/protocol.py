"""The force serial protocol (Arduino -> host) of DESIGN.md section 5, in one place.

The firmware (``firmware/force_daq/force_protocol.h``, checked against this
module by the tests), the bridge node, the Arduino stand-in and the tests all
follow what is written here.

250000 baud 8N1. One 12-byte frame per sample, little-endian::

    offset size field
    0      2    sync 0xA5 0x5A
    2      1    type: 0x01 sample, 0x02 status
    3      2    seq, uint16: +1 per sample taken, wraps; a status frame repeats
                the seq of the last sample sent
    5      4    t_us, uint32: device micros() at conversion start (status: when
                sent), wraps every 71.6 minutes
    9      2    value: sample = ADC counts 0..1023; status = overrun count
    11     1    CRC-8 (polynomial 0x07, init 0x00, no reflection) over bytes 2..10

The firmware numbers every sample it takes, so a sample it had to drop (its
ring buffer full) leaves a gap in seq, as does a frame lost on the link.

Two steps on the host:

- :class:`FrameParser` turns bytes, in chunks split anywhere, into the frames
  as they are on the wire, and resynchronises on the sync word after damage;
- :class:`FrameUnwrapper` turns seq and t_us into monotonic 64-bit sample
  indices and device microseconds, and counts gaps and device restarts.

The parser delivers a frame only when it is intact beyond what CRC-8 can
tell: the rules, and what remains undetectable, are in docs/force-channel.md,
"How the parser decides that a frame is intact".
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

from legdrop_daq.force.calibration import ADC_MAX_COUNT

# --------------------------------------------------------------------------
# The wire format (these names and values are mirrored in force_protocol.h)

SYNC = b"\xa5\x5a"
SYNC0, SYNC1 = SYNC
FRAME_SIZE = 12
TYPE_SAMPLE = 0x01
TYPE_STATUS = 0x02
FRAME_TYPES = (TYPE_SAMPLE, TYPE_STATUS)
CRC8_POLY = 0x07
CRC8_INIT = 0x00
BAUD = 250_000
#: 8N1: a start bit, eight data bits, a stop bit.
BITS_PER_BYTE = 10
#: The firmware's sample period (timer 1 at 1 kHz) and status period.
SAMPLE_RATE_HZ = 1000
SAMPLE_PERIOD_US = 1000
STATUS_PERIOD_US = 1_000_000
#: Slots of the firmware's ring buffer (a power of two; it holds one sample fewer).
RING_SIZE = 64
SEQ_MODULUS = 1 << 16
TIME_MODULUS = 1 << 32

#: One ADC conversion of the Uno: 13 ADC clocks at 16 MHz / 128 = 104 us.
ADC_CONVERSION_US = 13 * 128 // 16

# --------------------------------------------------------------------------
# Stream structure the parser checks

#: Largest deviation of a sample's t_us from t_us of the last sample plus a
#: whole number of periods. Both come from the same crystal: the deviation
#: is the timer interrupt's latency and micros()'s 4 us step, a few us.
TIME_TOLERANCE_US = 100
#: Largest gap (in samples) over which a frame still continues the stream.
#: Below the 65536 at which seq would be ambiguous.
MAX_GAP_SAMPLES = 30_000
#: Largest gap between a held candidate and the frame that confirms it.
MAX_LOCK_GAP_SAMPLES = 64
#: A status frame is sent after the last sample it names; the firmware's
#: ring buffer bounds how long after.
STATUS_MAX_LAG_US = (RING_SIZE + 2) * SAMPLE_PERIOD_US
_CANDIDATES = 8
#: How far after a frame the parser looks for a displaced tail (rule 5).
_MAX_INSERTED = 32


class ProtocolError(ValueError):
    """A value cannot be put on the wire (out of the field's range)."""


class Frame(NamedTuple):
    """One frame as it is on the wire (seq and t_us wrap)."""

    frame_type: int
    seq: int
    t_us: int
    value: int


def _crc8_table(poly: int) -> bytes:
    table = bytearray(256)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[byte] = crc
    return bytes(table)


_CRC_TABLE = _crc8_table(CRC8_POLY)
#: Two bytes at a time: _CRC_TABLE16[(crc << 8) ^ (b0 << 8 | b1)] is the CRC
#: after b0 then b1.
_CRC_TABLE16 = bytes(_CRC_TABLE[_CRC_TABLE[w >> 8] ^ (w & 0xFF)] for w in range(1 << 16))
_CRC_WORDS = struct.Struct(">5H")  # bytes 2..11 of a frame as big-endian pairs


def crc8(data: Iterable[int] | bytes, crc: int = CRC8_INIT) -> int:
    """CRC-8 of ``data``: polynomial 0x07, init 0x00, no reflection, no final xor.

    (The "CRC-8/SMBUS" of the CRC catalogues: crc8(b"123456789") == 0xF4.)
    """
    table = _CRC_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc


_BODY = struct.Struct("<BHIH")  # type, seq, t_us, value: bytes 2..10


def _crc_at(buf: bytearray, p: int) -> int:
    """CRC-8 of bytes 2..11 of the frame at p: 0 when its CRC byte is right."""
    table = _CRC_TABLE
    crc = 0
    for i in range(p + 2, p + FRAME_SIZE):
        crc = table[crc ^ buf[i]]
    return crc


def encode_frame(frame_type: int, seq: int, t_us: int, value: int) -> bytes:
    """The 12 bytes of one frame; seq and t_us are taken modulo their range.

    Raises :class:`ProtocolError` for an unknown type or a value that does
    not fit (a sample's value must be ADC counts 0..1023).
    """
    if frame_type not in FRAME_TYPES:
        raise ProtocolError(f"frame type {frame_type!r} is neither sample (1) nor status (2)")
    limit = ADC_MAX_COUNT if frame_type == TYPE_SAMPLE else 0xFFFF
    if not 0 <= value <= limit:
        raise ProtocolError(f"frame value {value!r} is outside 0..{limit}")
    body = _BODY.pack(frame_type, seq % SEQ_MODULUS, t_us % TIME_MODULUS, value)
    return SYNC + body + bytes((crc8(body),))


def frame_latency_us(baud: int = BAUD) -> float:
    """Device time from a sample's t_us to its frame's last byte on the wire.

    The conversion (104 us) and the frame's own 12 bytes at ``baud``; the
    USB-serial path adds its own latency on top.
    """
    return ADC_CONVERSION_US + FRAME_SIZE * BITS_PER_BYTE * 1e6 / baud


def sample_follows(seq0: int, t0: int, seq: int, t_us: int, max_gap: int) -> int:
    """How many periods sample (seq, t_us) comes after sample (seq0, t0), or 0
    if it does not continue it (1 = the next sample)."""
    dt = (t_us - t0) & 0xFFFFFFFF
    n = (dt + SAMPLE_PERIOD_US // 2) // SAMPLE_PERIOD_US
    if n < 1 or n > max_gap or abs(dt - n * SAMPLE_PERIOD_US) > TIME_TOLERANCE_US:
        return 0
    return n if (seq0 + n) & 0xFFFF == seq else 0


def status_follows(seq0: int, t0: int, seq: int, t_us: int, max_gap: int) -> bool:
    """True if a status frame (seq, t_us) fits after sample (seq0, t0)."""
    ds = (seq - seq0) & 0xFFFF
    if ds > max_gap:
        return False
    lag = ((t_us - t0) & 0xFFFFFFFF) - ds * SAMPLE_PERIOD_US
    return -TIME_TOLERANCE_US <= lag <= STATUS_MAX_LAG_US


class _Candidate(NamedTuple):
    frame: Frame
    offset: int  # position of its first byte in the whole stream


class FrameParser:
    """Bytes (in chunks split anywhere) -> intact frames, in stream order.

    ``feed(data)`` returns the frames that ``data`` completed; a frame is
    returned once the byte after it has arrived (to see that the next frame
    does not start inside it), or at :meth:`flush` (end of the stream: the
    port closed). See the module's documentation for the checks.

    Counters (bytes and frames that were not delivered):

    - ``crc_errors``: positions holding the sync word whose 12 bytes fail the
      CRC: every one outside the delivered frames (the parser looks inside
      everything it does not deliver, and a frame held as a candidate is
      searched too before it is confirmed);
    - ``rejected``: CRC-valid frames refused by the structure checks (unknown
      type, value out of range, overlapped by the next frame, not continuing
      the stream);
    - ``bytes_skipped``: bytes that are not part of a delivered frame;
    - ``resyncs``: times a frame was delivered after skipped bytes, i.e.
      places where the parser lost the frame boundaries and found them again;
    - ``discontinuities``: times the stream locked on frames that do not
      continue the previous ones (a device restart, or more than
      MAX_GAP_SAMPLES lost).

    ``delivered`` counts frames returned, ``bytes_fed`` bytes given; always
    ``bytes_fed == bytes_skipped + 12 * delivered + pending_bytes()``.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._pos = 0  # first byte of _buf not yet decided
        self._base = 0  # stream offset of _buf[0]
        self._anchor: tuple[int, int] | None = None  # seq, t_us of the last delivered sample
        self._last_end = 0  # stream offset just after the last delivered frame
        #: Stream offsets (bytes fed before them) just after the last byte of
        #: each sample frame the last feed delivered: where each was complete
        #: on the wire, which can be a chunk before the one that confirmed it.
        self.sample_ends: list[int] = []
        self._candidates: deque[_Candidate] = deque()
        self.crc_errors = 0
        self.rejected = 0
        self.bytes_skipped = 0
        self.resyncs = 0
        self.discontinuities = 0
        self.delivered = 0
        self.bytes_fed = 0

    @property
    def locked(self) -> bool:
        """True once frames that continue each other have been delivered."""
        return self._anchor is not None

    def pending_bytes(self) -> int:
        """Bytes received but not yet decided (the end of the data)."""
        return len(self._buf) - self._pos

    def feed(self, data: bytes) -> list[Frame]:
        """The frames that ``data`` completes, in stream order."""
        self.bytes_fed += len(data)
        self.sample_ends = []
        self._buf += data
        out: list[Frame] = []
        self._scan(out, final=False)
        if self._pos > 4096:
            del self._buf[: self._pos]
            self._base += self._pos
            self._pos = 0
        return out

    def flush(self) -> list[Frame]:
        """End of the stream (the port closed): decide what is left.

        The last frame is delivered if it is intact and continues the stream;
        incomplete bytes and unconfirmed candidates are skipped. Then the
        parser starts afresh on the next bytes but keeps its place in the
        stream, so frames that continue it (a device that kept running while
        the port was away) need no new lock.
        """
        out: list[Frame] = []
        self.sample_ends = []
        self._scan(out, final=True)
        self._skip(len(self._buf) - self._pos)
        self._base += len(self._buf)
        self._buf = bytearray()
        self._pos = 0
        self._drop_candidates()
        # The next bytes start a new stream: a frame at its start is no resync.
        self._last_end = self._base
        return out

    def reset(self) -> None:
        """Forget the stream entirely (counters are kept)."""
        self.flush()
        self._anchor = None

    # ----------------------------------------------------------------------

    def _skip(self, n: int) -> None:
        self.bytes_skipped += n

    def _scan(self, out: list[Frame], final: bool) -> None:
        """The parser's inner loop over its buffer: sync search, header, CRC and
        resynchronisation. One function past 80 lines because it runs for every byte
        of the stream and its locals are its speed."""
        buf = self._buf
        n = len(buf)
        pos = self._pos
        t16 = _CRC_TABLE16
        words = _CRC_WORDS.unpack_from
        unpack = _BODY.unpack_from
        find = buf.find
        append = out.append
        sample_ends = self.sample_ends
        base = self._base
        while True:
            p = find(SYNC, pos)
            if p < 0:
                # Keep a last 0xA5: it may be the first half of a sync word.
                keep = n - 1 if n > pos and buf[n - 1] == SYNC0 and not final else n
                self.bytes_skipped += keep - pos
                pos = keep
                break
            if p > pos:
                self.bytes_skipped += p - pos
                pos = p
            end = p + FRAME_SIZE
            if end + 1 > n and not (final and end <= n):
                break  # wait for the frame and the byte after it
            # CRC-8 of bytes 2..11, two bytes per table look-up: 0 if intact.
            w0, w1, w2, w3, w4 = words(buf, p + 2)
            crc = t16[(t16[(t16[(t16[(t16[w0] << 8) ^ w1] << 8) ^ w2] << 8) ^ w3] << 8) ^ w4]
            if crc:
                self.crc_errors += 1
                self.bytes_skipped += 1
                pos = p + 1
                continue
            frame_type, seq, t_us, value = unpack(buf, p + 2)
            anchor = self._anchor
            if (
                frame_type == TYPE_SAMPLE
                and anchor is not None
                and value <= ADC_MAX_COUNT
                and seq == (anchor[0] + 1) & 0xFFFF
                and abs(((t_us - anchor[1]) & 0xFFFFFFFF) - SAMPLE_PERIOD_US) <= TIME_TOLERANCE_US
                and find(SYNC, p + 2, end + 1) < 0
                and buf[end : end + 2] == SYNC
                and not self._candidates
            ):
                # The next sample of a locked stream, nothing inside it: the
                # checks below would all pass.
                if base + p != self._last_end:
                    self.resyncs += 1
                self._last_end = base + end
                sample_ends.append(base + end)
                self._anchor = (seq, t_us)
                self.delivered += 1
                append(Frame(frame_type, seq, t_us, value))
                pos = end
                continue
            if frame_type not in FRAME_TYPES or (
                frame_type == TYPE_SAMPLE and value > ADC_MAX_COUNT
            ):
                self.rejected += 1
                self.bytes_skipped += 1
                pos = p + 1
                continue
            overlap = self._overlapped(p, final)
            if overlap is None:
                break  # wait for the bytes of the frame that may start inside
            if not overlap and buf[end : end + 2] != SYNC:
                overlap = self._unconfirmed(p, frame_type, final)
                if overlap is None:
                    break  # wait for the bytes after it
            if overlap:
                self.rejected += 1
                self.bytes_skipped += 1
                pos = p + 1
                continue
            if self._judge(Frame(frame_type, seq, t_us, value), base + p, out):
                pos = end
            else:  # held as a candidate, or refused: look inside it too
                self.bytes_skipped += 1
                pos = p + 1
        self._pos = pos

    def _overlapped(self, p: int, final: bool) -> bool | None:
        """Does a valid frame start inside the frame at p? None: not known yet."""
        buf = self._buf
        n = len(buf)
        q = buf.find(SYNC, p + 2, p + FRAME_SIZE + 1)
        while q >= 0:
            if q + FRAME_SIZE > n:
                if not final:
                    return None
            elif _crc_at(buf, q) == 0:
                frame_type, seq, t_us, _ = _BODY.unpack_from(buf, q + 2)
                anchor = self._anchor
                if frame_type in FRAME_TYPES and (
                    anchor is None
                    or (
                        sample_follows(*anchor, seq, t_us, MAX_GAP_SAMPLES)
                        if frame_type == TYPE_SAMPLE
                        else status_follows(*anchor, seq, t_us, MAX_GAP_SAMPLES)
                    )
                ):
                    return True
            q = buf.find(SYNC, q + 1, p + FRAME_SIZE + 1)
        return False

    def _unconfirmed(self, p: int, frame_type: int, final: bool) -> bool | None:
        """A frame at p not followed by a sync word: refuse it (True) if its
        first bytes with those just before the next sync word make another
        valid frame (bytes were inserted into its value). None: not known
        until more bytes come."""
        buf = self._buf
        n = len(buf)
        end = p + FRAME_SIZE
        if end + 2 > n:
            return None if not final else False
        q = buf.find(SYNC, end + 1, end + _MAX_INSERTED + 2)
        if q < 0:
            return None if not final and n < end + _MAX_INSERTED + 2 else False
        own = bytes(buf[p + 2 : end])
        limit = ADC_MAX_COUNT if frame_type == TYPE_SAMPLE else 0xFFFF
        for j in (9, 10):  # the insertion began at the value's first or second byte
            other = bytes(buf[p + 2 : p + j]) + bytes(buf[q - (FRAME_SIZE - j) : q])
            if other != own and crc8(other) == 0 and other[7] | other[8] << 8 <= limit:
                return True
        return False

    def _judge(self, frame: Frame, offset: int, out: list[Frame]) -> bool:
        """Deliver, hold or refuse a frame that passed the checks of its own
        bytes; True if it was delivered (its bytes are taken)."""
        anchor = self._anchor
        sample = frame.frame_type == TYPE_SAMPLE
        if anchor is not None:
            follows = (
                sample_follows(*anchor, frame.seq, frame.t_us, MAX_GAP_SAMPLES)
                if sample
                else status_follows(*anchor, frame.seq, frame.t_us, MAX_GAP_SAMPLES)
            )
            if follows:
                self._drop_candidates()  # all of them older than this frame
                self._deliver(frame, offset, out)
                return True
        if sample:
            for candidate in self._candidates:
                c = candidate.frame
                if (
                    c.frame_type == TYPE_SAMPLE
                    and offset >= candidate.offset + FRAME_SIZE
                    and sample_follows(c.seq, c.t_us, frame.seq, frame.t_us, MAX_LOCK_GAP_SAMPLES)
                ):
                    self._lock(candidate, frame, offset, out)
                    return True
        if len(self._candidates) == _CANDIDATES:
            self._candidates.popleft()
            self.rejected += 1
        self._candidates.append(_Candidate(frame, offset))
        return False

    def _lock(self, first: _Candidate, frame: Frame, offset: int, out: list[Frame]) -> None:
        """Two sample frames that agree lock the stream: deliver the held one,
        the held status frames that fit with it (before it: naming the sample
        just before it; after it: naming it), and the new one."""
        c = first.frame
        before = ((c.seq - 1) & 0xFFFF, (c.t_us - SAMPLE_PERIOD_US) & 0xFFFFFFFF)
        keep = []
        for held in self._candidates:
            h = held.frame
            if h.frame_type != TYPE_STATUS:
                continue
            if held.offset + FRAME_SIZE <= first.offset:
                fits = status_follows(*before, h.seq, h.t_us, 0)
            elif first.offset + FRAME_SIZE <= held.offset and held.offset + FRAME_SIZE <= offset:
                fits = status_follows(c.seq, c.t_us, h.seq, h.t_us, MAX_LOCK_GAP_SAMPLES)
            else:
                fits = False
            if fits and (not keep or held.offset >= keep[-1].offset + FRAME_SIZE):
                keep.append(held)
        self.rejected += len(self._candidates) - 1 - len(keep)
        self._candidates.clear()
        if self._anchor is not None:
            self.discontinuities += 1
        for held in sorted([first, *keep], key=lambda h: h.offset):
            # Its bytes were counted as skipped while the scan went on.
            self.bytes_skipped -= FRAME_SIZE
            self._deliver(held.frame, held.offset, out)
        self._deliver(frame, offset, out)

    def _drop_candidates(self) -> None:
        self.rejected += len(self._candidates)
        self._candidates.clear()

    def _deliver(self, frame: Frame, offset: int, out: list[Frame]) -> None:
        if offset != self._last_end:
            self.resyncs += 1
        self._last_end = offset + FRAME_SIZE
        if frame.frame_type == TYPE_SAMPLE:
            self._anchor = (frame.seq, frame.t_us)
            self.sample_ends.append(offset + FRAME_SIZE)
        self.delivered += 1
        out.append(frame)


# --------------------------------------------------------------------------
# Unwrapping


@dataclass(frozen=True)
class UnwrappedSample:
    """A sample frame with monotonic 64-bit index and device time.

    - index: sample number, +1 per sample the device took;
    - t_us: device microseconds, monotonic (wraps of micros() removed);
    - value: ADC counts;
    - lost: samples missing just before this one (0 if none, or unknown);
    - restart: the device's numbering restarted here (a reset or a long
      outage): how many samples were lost is not known from the device.
    """

    index: int
    t_us: int
    value: int
    lost: int = 0
    restart: bool = False


class FrameUnwrapper:
    """Monotonic 64-bit sample index and device time from wrapping seq and t_us.

    seq wraps every 65.536 s and micros() every 71.6 minutes. The number of
    periods between two samples is taken from t_us (which spans the longer
    time) and checked against seq; a sample that does not continue the last
    one (the device restarted) starts a new stretch of device time: its index
    is the last index + 1, ``restart`` is set, and its t_us is the last
    t_us + one period (device time says nothing about the gap).

    Status frames carry the firmware's overrun count: ``overruns`` is the
    latest one seen (since the device's last start).
    """

    def __init__(self, max_gap: int = (TIME_MODULUS // SAMPLE_PERIOD_US) - 1) -> None:
        self.max_gap = max_gap
        self._last: tuple[int, int, int, int] | None = None  # seq, t, index, t64
        self.samples = 0
        self.gaps = 0
        self.lost = 0
        self.restarts = 0
        self.overruns = 0
        self.status_frames = 0

    def push(self, frame: Frame) -> UnwrappedSample | None:
        """The unwrapped sample of a sample frame; None for a status frame."""
        if frame.frame_type == TYPE_STATUS:
            self.status_frames += 1
            self.overruns = frame.value
            return None
        self.samples += 1
        last = self._last
        if last is None:
            sample = UnwrappedSample(frame.seq, frame.t_us, frame.value)
        else:
            seq0, t0, index0, t64 = last
            n = sample_follows(seq0, t0, frame.seq, frame.t_us, self.max_gap)
            if n:
                dt = (frame.t_us - t0) & 0xFFFFFFFF
                sample = UnwrappedSample(index0 + n, t64 + dt, frame.value, lost=n - 1)
                if n > 1:
                    self.gaps += 1
                    self.lost += n - 1
            else:
                self.restarts += 1
                self.overruns = 0
                sample = UnwrappedSample(
                    index0 + 1, t64 + SAMPLE_PERIOD_US, frame.value, restart=True
                )
        self._last = (frame.seq, frame.t_us, sample.index, sample.t_us)
        return sample
