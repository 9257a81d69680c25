"""legdrop_sim: the leg model, sensor models and nodes that stand in for the bench.

Cores without ROS: ``leg`` (geometry, spring), ``drop`` (the paper's drop,
phase by phase), ``calibration``, ``study`` (the paper's table), ``bench``
(knee friction, unsprung foot, bounces, the hand), ``sensors`` (AS5311, force
channel), ``config`` (parameters and named setups), ``campaign`` (drops with
streams and truth: :func:`legdrop_sim.campaign.simulate_campaign`),
``publication`` (batches and dashboards as plain values). Adapters:
``messages`` (rclpy / rosbags messages), ``bag``, ``cli`` (legdrop-sim),
``sim_node``, ``pattern_node``.
"""
