"""Old import path of :mod:`legdrop_daq.bag.files` (the same module object)."""

import sys

from legdrop_daq.bag import files

sys.modules[__name__] = files
