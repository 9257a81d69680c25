"""Old import path of :mod:`legdrop_daq.bag.play` (the same module object)."""

import sys

from legdrop_daq.bag import play

sys.modules[__name__] = play
