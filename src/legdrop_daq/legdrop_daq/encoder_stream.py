"""Old import path of :mod:`legdrop_daq.encoder.stream` (the same module object)."""

import sys

from legdrop_daq.encoder import stream

sys.modules[__name__] = stream
