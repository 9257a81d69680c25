"""Isolated damper drops, by their old import path.

The physics is in :mod:`legdrop_sim.damper_model`, campaigns of such drops
in :mod:`legdrop_sim.damper_campaign`; this module re-exports both so that
``from legdrop_sim.damper_drop import ...`` keeps working.
"""

from legdrop_sim.damper_campaign import damper_setup, resampled, simulate_damper_campaign
from legdrop_sim.damper_model import (
    DAMPER_SETUP,
    ISOLATED_DAMPER,
    ISOLATED_MASS_KG,
    SETTLING_END_FRACTION,
    DamperBody,
    DamperDrop,
    DamperDropError,
    DamperDropTruth,
    apparent_rate_nspm,
    damper_body,
    simulate_damper_drop,
)

__all__ = [
    "DAMPER_SETUP", "ISOLATED_DAMPER", "ISOLATED_MASS_KG", "SETTLING_END_FRACTION", "DamperBody",
    "DamperDrop", "DamperDropError", "DamperDropTruth", "apparent_rate_nspm", "damper_body",
    "damper_setup", "resampled", "simulate_damper_campaign", "simulate_damper_drop",
]  # fmt: skip
