"""Old import path of :mod:`legdrop_daq.force.calibration` (the same module object)."""

import sys

from legdrop_daq.force import calibration

sys.modules[__name__] = calibration
