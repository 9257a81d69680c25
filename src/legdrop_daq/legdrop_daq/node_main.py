"""Old import path of :mod:`legdrop_daq.nodes.main` (the same module object)."""

import sys

from legdrop_daq.nodes import main

sys.modules[__name__] = main
