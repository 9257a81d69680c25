"""Old import path of :mod:`legdrop_daq.encoder.sampler` (the same module object)."""

import sys

from legdrop_daq.encoder import sampler

sys.modules[__name__] = sampler
