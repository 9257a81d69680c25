"""Old import path of :mod:`legdrop_daq.force.protocol` (the same module object)."""

import sys

from legdrop_daq.force import protocol

sys.modules[__name__] = protocol
