# ROS 2 parameters of the drop bench (figures from DESIGN.md).
#
#   ros2 run legdrop_daq condition_node --ros-args --params-file config/bench.yaml
#
# Each section is read by the node of that name in any namespace (the
# "/**/" in front: a bench started with --ros-args -r __ns:=/bench2 reads
# it too); a node ignores the other sections.

# The condition of the drops that follow (legdrop/condition). Change it
# between trials: ros2 param set /condition_node drop slow
/**/condition_node:
  ros__parameters:
    setup: spring_only        # spring_only, diaphragm, hydraulic_1214H, hydraulic_1210M
    orifice: ""               # damper orifice setting; empty for none
    drop: free                # free or slow
    height_m: 0.14            # foot clearance at release (reference experiments)
    mass_kg: 0.408            # drop mass

# AS5311 linear encoder on the Pi's SPI bus (DESIGN.md 1).
/**/encoder_node:
  ros__parameters:
    backend: spidev           # spidev, gpio or emulated
    bus: 0                    # /dev/spidev<bus>.<device>
    device: 0
    clock_hz: 1000000         # the AS5311 takes 0..1 MHz
    spi_mode: 2               # clock idles high, samples on falling edges (docs/encoder.md)
    csn_line: -1              # GPIO line for CSn; -1 = the SPI chip select (CE0)
    rate_hz: 8000.0
    batch_period_s: 0.01
    publish_period_s: 0.02    # the node wakes this often and publishes the batches due
    zero_offset_m: 0.0
    direction: 1              # +1 or -1: sign of hip height along the strip
    joint_name: slider
    dashboard_rate_hz: 100.0  # legdrop/encoder/joint_state; 0 = off
    # The sampler process (docs/bench-and-pi.md, "Raspberry Pi recipe"): core 3 isolated,
    # SCHED_FIFO priority, busy-wait the last 60 us before each deadline.
    rt_priority: 80
    cpu: 3
    spin_s: 0.00006
    # The node's own process: a larger share of a busy Pi (docs/bench-and-pi.md;
    # below 0 needs a nice limit in /etc/security/limits.d).
    nice: -10

# Arduino Uno force channel over USB serial (DESIGN.md 5).
/**/force_bridge_node:
  ros__parameters:
    port: /dev/ttyACM0
    baud: 250000
    adc_reference_v: 5.0      # Uno default reference (AVcc)
    # YOUR force sensor's calibration, newtons per volt at A0: not a figure
    # of the design, so it is not set here, and the node will not start
    # until you set it (here, or -p newtons_per_volt:=...).
    # newtons_per_volt: <yours>
    zero_n: 0.0               # force at 0 counts; ~/tare sets it
    tare_samples: 200         # samples ~/tare averages
    batch_period_s: 0.01
    publish_period_s: 0.02    # the node wakes this often and publishes the batches due
    dashboard_rate_hz: 100.0  # legdrop/force/wrench; 0 = off
    frame_id: force_plate     # legdrop/force/wrench header
    retry_period_s: 1.0       # a missing port is tried again this often
    open_timeout_s: 0.0       # > 0: exit if the port has not opened by then
    usb_latency_s: 0.0        # least USB latency beyond the frame's own bytes, if measured
    # The serial reader keeps the port's buffer empty on a busy Pi: its own
    # real-time priority (below the sampler's), and the node's share.
    reader_rt_priority: 70
    nice: -10

# Drop segmentation and work loops (DESIGN.md 2). Every parameter can be
# changed at run time: ros2 param set /analysis_node force_span_samples 5
/**/analysis_node:
  ros__parameters:
    mass_kg: 0.408            # body mass until legdrop/condition gives one
    # Moving-average spans in samples (docs/analysis.md: how they were
    # chosen and the bias of the original study's 35 / 200, which
    # filter_preset: study selects).
    filter_preset: ""         # "" = the spans below; "study" or "default"
    encoder_span_samples: 9   # 1.1 ms at 8 kHz
    force_span_samples: 1     # no smoothing: the integral averages the noise
    contact_threshold_n: 0.0  # 0 = max(0.1 body weight, 6 x force noise RMS)
    min_contact_s: 0.005      # shorter contacts are chatter
    min_flight_s: 0.015       # shorter dips do not end a contact (a foot rebounds at impact)
    slow_speed_mps: 0.3       # slower touch-downs are slow drops
    rest_s: 0.5               # at rest this long in contact: no lift-off
    max_contact_s: 10.0
    setup: ""                 # "" = from legdrop/condition
    orifice: ""
    mode: ""                  # "" = from the touch-down speed
    # The sensors' timing from the data (docs/analysis.md): the AS5311's
    # sample-and-hold (a number forces its rate, 0 = none) and the force
    # stamps' lag ("fixed" with force_lag_s, or "none").
    encoder_internal_rate_hz: auto
    force_alignment: fit
    include_flagged: false    # drops with lost samples stay out of composition
