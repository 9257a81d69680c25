"""Old import path of :mod:`legdrop_daq.encoder.emulator` (the same module object)."""

import sys

from legdrop_daq.encoder import emulator

sys.modules[__name__] = emulator
