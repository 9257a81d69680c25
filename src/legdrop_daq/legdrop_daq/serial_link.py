"""Old import path of :mod:`legdrop_daq.force.serial_link` (the same module object)."""

import sys

from legdrop_daq.force import serial_link

sys.modules[__name__] = serial_link
