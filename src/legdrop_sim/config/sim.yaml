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

# The simulated bench (legdrop_sim.nodes.sim_node): the paper's leg model, the
# bench's effects, the sensors and the named setups. Every figure here is
# also the code's default (legdrop_sim.config.PARAMETERS; tests keep them
# equal). The bench's unknowns are identified from the paper's measurements
# (`legdrop-sim identify` fits them and prints each target beside the model;
# docs/simulator.md): the comment beside each says where it comes from.
#   ros2 run legdrop_sim sim_node --ros-args --params-file config/sim.yaml -p setup:=diaphragm
/**/sim_node:
  ros__parameters:
    # the campaign
    setup: spring_only        # spring_only, diaphragm, hydraulic_1214H, hydraulic_1210M, overdamped
    orifice: ""               # "" = the one of the paper's table: diaphragm c, 1214H c, 1210M b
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
    joint_friction_nm: 0.0468 # knee friction: fitted to spring_only's E_effective 91, E_cfriction 60 mJ
    foot_mass_kg: 0.0118      # unsprung foot: fitted to the same; 0 = massless foot on a rigid plate
    pad_stiffness_npm: 10000.0  # not identified (no figure holds it): a rubber pad, 3 mm under 30 N
    pad_restitution: 0.5      # not identified: soft rubber, the foot's impact at 1.66 m/s
    stop_stiffness_npm: 20000.0 # not identified: the knee's stop
    stop_damping_ratio: 0.3
    # dampers: F = c1 u + c2 u|u| at piston speed u; a setup's rate (its
    # least-squares slope over 0 .. the reference speed, the piston speed at
    # touch-down from 14 cm) and orifice_share set c1 and c2; 0 = the paper's
    # linear damper
    damper_reference_speed_mps: 0.385
    damper_laminar_speed_mps: 0.005  # the shape of dampers that give no orifice_share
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
    # the named setups' dampers at their orifice settings (legdrop_sim.setups):
    # viscous_nspm (N s/m, at damper_reference_speed_mps), orifice_share
    # (0 linear .. 1 orifice), coulomb_n (seal, N), return_n (return spring at
    # full extension, N; 0 = none: the cable goes slack as the knee extends)
    # and return_npm (its stiffness, N/m)
    setups:
      spring_only: {viscous_nspm: 0.0, orifice_share: 0.0, coulomb_n: 0.0, return_n: 0.0, return_npm: 0.0}
      diaphragm:
        c:
          viscous_nspm: 0.767     # fitted to diaphragm/c's E_effective 100, E_cfriction 67 mJ
          orifice_share: 0.987    # air through an orifice: the bench's orifice shape
          coulomb_n: 0.579        # fitted to the same (the diaphragm's hysteresis)
          return_n: 0.0           # no air spring: the table cannot tell one from the seal
          return_npm: 0.0
      hydraulic_1214H:
        a:
          viscous_nspm: 192.0     # the isolated drops' upper settling rate, 192 N s/m
          orifice_share: 0.0      # linear: the isolated peaks rise no faster than the speed
          coulomb_n: 0.122        # the isolated peaks' force at zero speed (5.02 N), split ...
          return_n: 4.9           # ... into seal and return spring by 1214H/c's row
          return_npm: 0.0         # not in the data: a constant force
        b:
          viscous_nspm: 67.3      # fitted to the isolated peaks, 45 N at 0.6, 65 N at 0.9 m/s
          orifice_share: 0.0
          coulomb_n: 0.122
          return_n: 4.9
          return_npm: 0.0
        c:
          viscous_nspm: 10.5      # fitted to hydraulic_1214H/c's E_effective 150, E_cfriction 60 mJ
          orifice_share: 0.0
          coulomb_n: 0.122
          return_n: 4.9
          return_npm: 0.0
      hydraulic_1210M:
        b:
          viscous_nspm: 231.0     # fitted to hydraulic_1210M/b's E_effective 401, E_cfriction 38 mJ
          orifice_share: 1.0      # a pure orifice: its slow drops hold no room for viscous work
          coulomb_n: 0.0          # fitted to the same (at its bound: no seal friction)
          return_n: 4.9           # the 1214H's (a damper of the same kind)
          return_npm: 0.0
      overdamped: {viscous_nspm: 3000.0, orifice_share: 0.987, coulomb_n: 1.0, return_n: 0.0, return_npm: 0.0}  # not the paper's: stops without lift-off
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
