"""A second drop generator, written apart from legdrop_sim, to check the analysis.

The analysis is judged against drops that neither its authors nor the
simulator's bench model made: the physics and every sensor model here are
written from DESIGN.md and the parts' datasheets, not from legdrop_sim.bench,
legdrop_sim.sensors or legdrop_sim.campaign, and only :mod:`scoring` (which
runs it) touches the analysis. One module per job:

- :mod:`second_bench.legs`: the paper's knee law (DESIGN.md 3), the 15 g
  foot's Hertzian rubber sole and the knee stop;
- :mod:`second_bench.motion`: free drops (massless foot, or the foot on its
  sole) and slow drops pressed by hand, with the truth of every contact from
  the physics;
- :mod:`second_bench.sensors`: the AS5311 read at 8 kHz (with or without its
  internal sample-and-hold, its clock off or drifting, counts, noise) and the
  1 kHz force channel (noise, 10-bit ADC, stamp lag, lost samples);
- :mod:`second_bench.campaign`: trials, rests, condition messages, in one
  timeline;
- :mod:`second_bench.bags`: rosbag2 bags (mcap, sqlite3) written with rosbags;
- :mod:`second_bench.scoring`: legdrop-analyze on a bag, its drops matched to
  the truths.
"""
