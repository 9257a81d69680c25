"""ams AS5311 magnetic linear encoder: the chip's facts (DESIGN.md section 1).

One place for the figures of the datasheet that the reader (legdrop_daq),
its emulated chip and the simulator's sensor model (legdrop_sim) all use.
"""

from __future__ import annotations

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
