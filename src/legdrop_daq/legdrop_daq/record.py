"""Old import path of :mod:`legdrop_daq.bag.record` (the same module object)."""

import sys

from legdrop_daq.bag import record

sys.modules[__name__] = record
