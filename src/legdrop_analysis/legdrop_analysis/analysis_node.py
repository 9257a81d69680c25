"""Old import path of :mod:`legdrop_analysis.nodes.analysis_node` (kept working).

The name is bound to that module itself, so everything it defines is
reachable here as before.
"""

import sys

from legdrop_analysis.nodes import analysis_node

sys.modules[__name__] = analysis_node
