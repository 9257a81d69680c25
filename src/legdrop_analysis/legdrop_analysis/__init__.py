"""legdrop_analysis: stream checks, drop segmentation, filters and work-loop energies."""
