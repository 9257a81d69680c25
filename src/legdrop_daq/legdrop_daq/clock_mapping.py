"""Old import path of :mod:`legdrop_daq.force.clock_mapping` (the same module object)."""

import sys

from legdrop_daq.force import clock_mapping

sys.modules[__name__] = clock_mapping
