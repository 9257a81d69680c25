"""legdrop_sim: the leg model, sensor models and nodes that stand in for the bench.

Cores without ROS: ``leg`` (geometry, spring), ``drop`` (the paper's drop,
phase by phase), ``piecewise`` (phases of solve_ivp ended by events),
``calibration``, ``study`` (the paper's table); the bench around the leg:
``effects`` (its parameters), ``dynamics`` (the two-body leg), ``fall`` (a
free fall through its bounces), ``hand`` (the leg moved by hand),
``truth`` (the true figures of a drop); ``damper_model`` and
``damper_campaign`` (the damper alone); ``sensors`` (AS5311, force
channel), ``setups`` (the named setups at their orifices), ``config``
(parameters), ``measurements`` and ``identify`` (the bench's answers to the
paper's measurements, and its parameters fitted to them), ``timeline`` and
``campaign`` (drops with streams and truth:
:func:`legdrop_sim.campaign.simulate_campaign`), ``publication`` (batches
and dashboards as plain values). Adapters: ``messages`` (rclpy / rosbags
messages), ``bag``, ``cli`` (legdrop-sim), ``emulated_bench``, and the nodes
in ``legdrop_sim.nodes`` (``sim_node``, ``pattern_node``). ``bench`` and
``damper_drop`` re-export their parts by the old import paths.
"""
