"""Old import path of :mod:`legdrop_daq.nodes.params` (the same module object)."""

import sys

from legdrop_daq.nodes import params

sys.modules[__name__] = params
