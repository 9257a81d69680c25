"""How many digits a drop record's energy is written with, from the docs'
rule (docs/analysis.md, "Digits"), not from legdrop_analysis.figure_text:
an energy that has an uncertainty is written to that uncertainty's second
significant digit."""

from __future__ import annotations

import math


def uncertainty_half_step(key: str, *records: dict) -> float:
    """Half the step energy ``key`` is written to, from the largest of its
    uncertainties in ``records`` (``e_effective_j`` -> ``e_effective_uncertainty_j``);
    0 for a key that is not an energy or has no uncertainty there."""
    if not key.endswith("_j"):
        return 0.0
    name = key[: -len("_j")] + "_uncertainty_j"
    us = [u for u in (r.get(name) for r in records) if u]
    return 0.5 * 10.0 ** (math.floor(math.log10(max(us))) - 1) if us else 0.0
