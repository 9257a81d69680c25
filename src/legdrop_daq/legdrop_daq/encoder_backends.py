"""Old import path of :mod:`legdrop_daq.encoder.backends` (the same module object)."""

import sys

from legdrop_daq.encoder import backends

sys.modules[__name__] = backends
