"""pattern_node by its old import path: the node is :mod:`legdrop_sim.nodes.pattern_node`."""

from legdrop_sim.nodes.pattern_node import PatternNode, main

__all__ = ["PatternNode", "main"]
