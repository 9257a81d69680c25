"""legdrop_daq: acquisition for the legdrop drop bench.

- :mod:`legdrop_daq.contract`: the topic contract (names, QoS, batches,
  flags, condition); it lives here because this package defines the data,
  and legdrop_sim and legdrop_analysis import it;
- :mod:`legdrop_daq.encoder`: the AS5311 encoder, without ROS;
- :mod:`legdrop_daq.force`: the Arduino force channel, without ROS;
- :mod:`legdrop_daq.nodes`: the ROS 2 nodes over those cores;
- :mod:`legdrop_daq.bag`: rosbag2 files, ``legdrop-record``, ``legdrop-play``;
- :mod:`legdrop_daq.ros_sandbox`: private ROS 2 sessions for tests and demos.

The modules' earlier flat paths (``legdrop_daq.as5311``,
``legdrop_daq.force_protocol``, ``legdrop_daq.encoder_backends``, ...) still
import: each is a small alias of the module's new place.
"""
