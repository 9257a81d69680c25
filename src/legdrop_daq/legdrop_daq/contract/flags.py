"""Flag bits of the batch streams (0 = good sample)."""

import enum


class EncoderFlag(enum.IntFlag):
    """Flag bits of legdrop/encoder/samples."""

    PARITY_ERROR = 1
    CORDIC_OVERFLOW = 2  # COF = 1
    LINEARITY_ALARM = 4  # LIN = 1
    FIELD_TOO_STRONG = 8  # MagINC
    FIELD_TOO_WEAK = 16  # MagDEC
    OFFSET_NOT_READY = 32  # OCF = 0: offset compensation not finished
    LATE = 64  # sample taken after its deadline


class ForceFlag(enum.IntFlag):
    """Flag bits of legdrop/force/samples."""

    SAMPLES_LOST = 1  # samples were lost before this one
    SATURATED = 2  # ADC at a rail
