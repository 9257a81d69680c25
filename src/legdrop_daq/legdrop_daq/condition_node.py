"""Old import path of :mod:`legdrop_daq.nodes.condition_node` (the same module object)."""

import sys

from legdrop_daq.nodes import condition_node

sys.modules[__name__] = condition_node
