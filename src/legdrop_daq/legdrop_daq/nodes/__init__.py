"""The acquisition's ROS 2 nodes: thin adapters over the encoder and force cores.

:mod:`.encoder_node`, :mod:`.force_bridge_node` and :mod:`.condition_node`
are the nodes; :mod:`.main` is every legdrop node's ``main()``;
:mod:`.params` declares parameters the way a bench user types them;
:mod:`.cdr` is the batches' CDR codec with rclpy's serialiser.
"""
