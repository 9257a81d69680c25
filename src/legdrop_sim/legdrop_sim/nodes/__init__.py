"""The simulator's ROS 2 nodes: thin adapters over the plain modules of legdrop_sim.

``sim_node`` publishes a simulated campaign on the hardware topics;
``pattern_node`` a test pattern on both batch topics.
"""
