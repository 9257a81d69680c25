"""Old import path of :mod:`legdrop_daq.force.bridge` (the same module object)."""

import sys

from legdrop_daq.force import bridge

sys.modules[__name__] = bridge
