"""Old import path of :mod:`legdrop_daq.force.arduino_standin` (the same module object)."""

import sys

from legdrop_daq.force import arduino_standin

if __name__ == "__main__":  # python -m legdrop_daq.arduino_standin
    sys.exit(arduino_standin.main())
sys.modules[__name__] = arduino_standin
