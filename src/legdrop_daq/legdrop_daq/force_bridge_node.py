"""Old import path of :mod:`legdrop_daq.nodes.force_bridge_node` (the same module object)."""

import sys

from legdrop_daq.nodes import force_bridge_node

sys.modules[__name__] = force_bridge_node
