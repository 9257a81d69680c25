"""Old import path of :mod:`legdrop_daq.encoder.as5311` (the same module object)."""

import sys

from legdrop_daq.encoder import as5311

sys.modules[__name__] = as5311
