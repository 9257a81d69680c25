# ROS 2 parameters of the simulated bench (figures from DESIGN.md 3).
#
#   ros2 run legdrop_daq condition_node --ros-args --params-file config/sim.yaml
#
# Each section is read by the node of that name. The sim node arrives with
# its issue (3); its section holds the model's figures already.

condition_node:
  ros__parameters:
    setup: spring_only
    orifice: ""
    drop: free
    height_m: 0.14
    mass_kg: 0.408

# Test pattern on both batch topics (legdrop_sim.pattern).
pattern_node:
  ros__parameters:
    encoder_rate_hz: 8000.0
    force_rate_hz: 1000.0
    batch_period_s: 0.01

# The paper's leg model: point mass on a two-segment leg, spring and damper
# on the knee through pulleys.
sim_node:
  ros__parameters:
    mass_kg: 0.408
    gravity_mps2: 9.81
    spring_k_npm: 5900.0      # k
    thigh_m: 0.15             # L1
    shank_m: 0.15             # L2
    knee_rest_deg: 110.0      # beta0; l0 follows from the geometry (0.24575 m)
    spring_radius_m: 0.025    # rk
    damper_radius_m: 0.02     # rd
    height_m: 0.14            # h0, reference drop height
    encoder_rate_hz: 8000.0
    force_rate_hz: 1000.0
    batch_period_s: 0.01

analysis_node:
  ros__parameters:
    mass_kg: 0.408
    filter_preset: ""         # "" = the spans below; "study" = 35 / 200
    encoder_span_samples: 9
    force_span_samples: 1
    contact_threshold_n: 0.0  # automatic
