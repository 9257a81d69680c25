# ROS 2 parameters of the simulated bench (figures from DESIGN.md 3).
#
#   ros2 run legdrop_daq condition_node --ros-args --params-file config/sim.yaml
#
# Each section is read by the node of that name in any namespace (the
# "/**/" in front: --ros-args -r __ns:=/bench2 too).

/**/condition_node:
  ros__parameters:
    setup: spring_only
    orifice: ""
    drop: free
    height_m: 0.14
    mass_kg: 0.408

# Test pattern on both batch topics (legdrop_sim.pattern).
/**/pattern_node:
  ros__parameters:
    encoder_rate_hz: 8000.0
    force_rate_hz: 1000.0
    batch_period_s: 0.01

# The simulated bench (legdrop_sim.sim_node): the paper's leg model, the
# bench's effects, the sensors and the named setups. Every figure here is
# also the code's default (legdrop_sim.config.PARAMETERS; tests keep them
# equal); README.md (legdrop_sim) says how the bench figures were chosen.
#   ros2 run legdrop_sim sim_node --ros-args --params-file config/sim.yaml -p setup:=diaphragm
/**/sim_node:
  ros__parameters:
    # the campaign
    setup: spring_only        # spring_only, diaphragm, hydraulic_1214H, hydraulic_1210M, overdamped
    mode: free                # free or slow
    trials: 10
    height_m: 0.14            # h0: foot clearance at release (free drops)
    seed: 0
    pause_s: 1.0              # the leg is held still before each drop
    rest_s: 0.5               # ... and rests on the plate before it is lifted back
    height_jitter_m: 0.001    # release height scatter between trials (RMS)
    max_fall_s: 3.0           # the hand catches a leg still bouncing after this long
    # the paper's leg (DESIGN.md 3): point mass on a two-segment leg, spring
    # and damper on the knee through pulleys
    mass_kg: 0.408            # drop mass, foot included
    gravity_mps2: 9.81
    spring_k_npm: 5900.0      # k
    thigh_m: 0.15             # L1
    shank_m: 0.15             # L2
    knee_rest_deg: 110.0      # beta0; l0 follows from the geometry (0.24575 m)
    spring_radius_m: 0.025    # rk
    damper_radius_m: 0.02     # rd
    # bench effects (0 = off)
    joint_friction_nm: 0.03   # Coulomb friction torque in the knee
    foot_mass_kg: 0.015       # unsprung foot; 0 = massless foot on a rigid plate
    pad_stiffness_npm: 10000.0  # a rubber foot pad: about 3 mm under 30 N
    pad_restitution: 0.5      # of the foot's impact on its pad, at 1.66 m/s
    stop_stiffness_npm: 20000.0
    stop_damping_ratio: 0.3
    # orifice dampers: F = c1 u + c2 u|u| at piston speed u, the setups' rate
    # (c1 + c2 * reference speed) holding at the piston speed of touch-down
    # from 14 cm; 0 = the paper's linear damper
    damper_reference_speed_mps: 0.385
    damper_laminar_speed_mps: 0.005
    # the hand (slow drops, lifting the leg back)
    slow_speed_mps: 0.03
    slow_press_m: 0.08        # compression a slow drop presses to
    slow_clearance_m: 0.02
    lift_speed_mps: 0.15
    hand_ramp_s: 0.1
    # sensors (0 / false = off)
    encoder_noise_m: 6.0e-07  # AS5311, RMS
    encoder_quantise: true
    encoder_internal_rate_hz: 10400.0
    encoder_speed_limit_mps: 2.3
    encoder_parity_error_rate: 0.0
    force_newtons_per_volt: 20.0   # amplifier gain
    force_zero_n: 5.0              # amplifier offset: 0.25 V at 0 N
    force_noise_n: 0.03
    force_quantise: true
    # streams
    encoder_rate_hz: 8000.0
    force_rate_hz: 1000.0
    batch_period_s: 0.01
    # the named setups' dampers: damping rate (N s/m, at damper_reference_speed_mps)
    # and Coulomb force dc (N)
    setups:
      spring_only: {viscous_nspm: 0.0, coulomb_n: 0.0}
      diaphragm: {viscous_nspm: 5.0, coulomb_n: 0.5}
      hydraulic_1214H: {viscous_nspm: 91.0, coulomb_n: 1.0}
      hydraulic_1210M: {viscous_nspm: 192.0, coulomb_n: 1.0}
      overdamped: {viscous_nspm: 3000.0, coulomb_n: 1.0}
    # sim_node only
    speed: 1.0                # > 1: faster than real time, publishing /clock
    start_time_s: 0.0         # stamp of the campaign start; 0 = the node clock at start
    wait_for_subscribers: 0
    dashboard_rate_hz: 100.0

/**/analysis_node:
  ros__parameters:
    mass_kg: 0.408
    filter_preset: ""         # "" = the spans below; "study" = 35 / 200
    encoder_span_samples: 9
    force_span_samples: 1
    contact_threshold_n: 0.0  # automatic
