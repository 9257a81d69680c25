"""sim_node by its old import path: the node is :mod:`legdrop_sim.nodes.sim_node`."""

from legdrop_sim.nodes.sim_node import SimNode, main

__all__ = ["SimNode", "main"]
