"""The paper's numerical study (DESIGN.md section 3): viscous against Coulomb damping.

Five damping sets: for f = 0.1 .. 0.5 the damper coefficient is calibrated
so that the drop from h0 dissipates E_D0 = m g f l0, once for a pure viscous
and once for a pure Coulomb damper. Both are then dropped from h0 - 2.5 cm
(step up: the ground came 2.5 cm closer) and h0 + 2.5 cm (step down), and
the change of dissipated energy is set against the change of total energy,
dE_D / dE_T, in percent (100 % would reject the perturbation in one contact).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from legdrop_sim.calibration import (
    DAMPER_KINDS,
    REFERENCE_HEIGHT_M,
    calibrate,
    damper_of,
)
from legdrop_sim.drop import DEFAULT_SETTINGS, SolverSettings, simulate_drop
from legdrop_sim.leg import Leg

#: Fractions f of m g l0 that the five damping sets dissipate from h0.
SET_FRACTIONS = (0.1, 0.2, 0.3, 0.4, 0.5)
#: Ground-level perturbation (m).
STEP_M = 0.025


@dataclass(frozen=True)
class StudyRow:
    """One damping set with one damper kind. Ratios are dE_D / dE_T in percent."""

    set: int
    fraction: float
    damper: str
    coefficient: float
    unit: str
    e_d0_j: float
    e_step_up_j: float
    e_step_down_j: float
    ratio_step_up: float
    ratio_step_down: float
    lifted_off_step_up: bool
    lifted_off_step_down: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "set": self.set,
            "f": self.fraction,
            "damper": self.damper,
            "coefficient": self.coefficient,
            "unit": self.unit,
            "e_d0_j": self.e_d0_j,
            "e_step_up_j": self.e_step_up_j,
            "e_step_down_j": self.e_step_down_j,
            "ratio_step_up": self.ratio_step_up,
            "ratio_step_down": self.ratio_step_down,
            "lifted_off_step_up": self.lifted_off_step_up,
            "lifted_off_step_down": self.lifted_off_step_down,
        }


def study_table(
    leg: Leg | None = None,
    settings: SolverSettings = DEFAULT_SETTINGS,
    height_m: float = REFERENCE_HEIGHT_M,
    step_m: float = STEP_M,
    fractions: tuple[float, ...] = SET_FRACTIONS,
) -> list[StudyRow]:
    """The study's rows: for each set, the viscous row, then the Coulomb row."""
    leg = leg or Leg()
    weight = leg.mass_kg * leg.gravity_mps2
    e_t0 = weight * height_m
    rows = []
    for number, f in enumerate(fractions, start=1):
        target = weight * f * leg.rest_length_m
        for kind in DAMPER_KINDS:
            cal = calibrate(target, kind, height_m, leg, settings)
            damper = damper_of(kind, cal.coefficient)
            up = simulate_drop(height_m - step_m, damper, leg, settings)
            down = simulate_drop(height_m + step_m, damper, leg, settings)
            e_d0 = cal.e_dissipated_j
            rows.append(
                StudyRow(
                    set=number,
                    fraction=f,
                    damper=kind,
                    coefficient=cal.coefficient,
                    unit=cal.unit,
                    e_d0_j=e_d0,
                    e_step_up_j=up.e_dissipated_j,
                    e_step_down_j=down.e_dissipated_j,
                    ratio_step_up=100.0 * (up.e_dissipated_j - e_d0) / (up.e_total_j - e_t0),
                    ratio_step_down=100.0 * (down.e_dissipated_j - e_d0) / (down.e_total_j - e_t0),
                    lifted_off_step_up=up.lifted_off,
                    lifted_off_step_down=down.lifted_off,
                )
            )
    return rows


def format_table(rows: list[StudyRow], leg: Leg | None = None) -> str:
    """The study table as text for a terminal, one line per set and damper."""
    leg = leg or Leg()
    lines = [
        "Damping sets at equal cost: E_D0 = m g f l0 dissipated from h0"
        f" (m = {leg.mass_kg:g} kg, l0 = {leg.rest_length_m * 100:.3f} cm)",
        "",
        f"{'set':>3} {'f':>4}  {'damper':<8} {'coefficient':>15}  {'E_D0':>8}"
        f"  {'E_D step up':>11}  {'E_D step down':>13}  {'dE_D/dE_T up':>12}"
        f"  {'dE_D/dE_T down':>14}",
    ]
    for row in rows:
        coefficient = f"{row.coefficient:.2f} {row.unit}"
        note = ""
        if not (row.lifted_off_step_up and row.lifted_off_step_down):
            note = "  (no lift-off: E_D to rest)"
        lines.append(
            f"{row.set:>3} {row.fraction:>4.1f}  {row.damper:<8} {coefficient:>15}"
            f"  {row.e_d0_j * 1e3:>5.1f} mJ  {row.e_step_up_j * 1e3:>8.1f} mJ"
            f"  {row.e_step_down_j * 1e3:>10.1f} mJ  {row.ratio_step_up:>10.1f} %"
            f"  {row.ratio_step_down:>12.1f} %{note}"
        )
    lines.append("")
    lines.append(
        "step up: dropped from h0 - 2.5 cm; step down: from h0 + 2.5 cm;"
        " 100 % rejects the perturbation in one contact"
    )
    return "\n".join(lines)
