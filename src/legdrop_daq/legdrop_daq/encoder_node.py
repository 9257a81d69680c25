"""Old import path of :mod:`legdrop_daq.nodes.encoder_node` (the same module object)."""

import sys

from legdrop_daq.nodes import encoder_node

sys.modules[__name__] = encoder_node
