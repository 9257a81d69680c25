"""The ROS 2 nodes of legdrop_analysis: thin adapters around the plain modules."""
