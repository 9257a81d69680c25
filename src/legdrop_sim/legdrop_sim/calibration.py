"""Calibration: the damper coefficient that makes a drop dissipate a given energy.

E_D grows monotonically with the damper coefficient (tests/test_drop.py),
from 0 with no damper towards E_T, where the leg no longer lifts off. The
coefficient is bracketed by growing an upper bound geometrically from
0 and then found with Brent's method (scipy.optimize.brentq). A drop that
does not lift off counts as "more than enough damping"; a target that only
a leg without lift-off could reach is refused, as is a target at or above
E_T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import brentq

from legdrop_sim.drop import (
    DEFAULT_SETTINGS,
    Damper,
    DropError,
    DropResult,
    SolverSettings,
    simulate_drop,
)
from legdrop_sim.leg import Leg

#: Reference drop height h0 (DESIGN.md 3).
REFERENCE_HEIGHT_M = 0.14
DAMPER_KINDS = ("viscous", "coulomb")
UNITS = {"viscous": "Ns/m", "coulomb": "N"}
#: First upper bound tried for each kind, and the growth factor of the bracket.
_FIRST_BOUND = {"viscous": 10.0, "coulomb": 2.0}
_GROWTH = 3.0
_MAX_GROWTH_STEPS = 40
#: A calibrated drop dissipates the target to within this (J).
ENERGY_TOLERANCE_J = 1e-9


class CalibrationError(ValueError):
    """A target the damper cannot reach, or a bad request (the message says which)."""


@dataclass(frozen=True)
class Calibration:
    """The coefficient found (in ``unit``) and the calibrated drop."""

    damper: str
    coefficient: float
    unit: str
    target_j: float
    height_m: float
    drop: DropResult
    evaluations: int

    @property
    def e_dissipated_j(self) -> float:
        return self.drop.e_dissipated_j

    def to_dict(self) -> dict[str, object]:
        return {
            "coefficient": self.coefficient,
            "unit": self.unit,
            "e_dissipated_j": self.e_dissipated_j,
            "damper": self.damper,
            "target_j": self.target_j,
            "height_m": self.height_m,
            "lifted_off": self.drop.lifted_off,
        }


def damper_of(kind: str, coefficient: float) -> Damper:
    """A pure viscous (Ns/m) or pure Coulomb (N) damper."""
    if kind == "viscous":
        return Damper(viscous_nspm=coefficient)
    if kind == "coulomb":
        return Damper(coulomb_n=coefficient)
    raise CalibrationError(f"calibrate: damper must be viscous or coulomb, got {kind!r}")


def calibrate(
    target_j: float,
    damper: str,
    height_m: float = REFERENCE_HEIGHT_M,
    leg: Leg | None = None,
    settings: SolverSettings = DEFAULT_SETTINGS,
) -> Calibration:
    """The ``damper`` ("viscous" or "coulomb") coefficient that makes a drop
    from ``height_m`` dissipate ``target_j`` before lift-off."""
    leg = leg or Leg()
    damper_of(damper, 0.0)  # checks the kind
    if isinstance(target_j, bool) or not isinstance(target_j, (int, float)):
        raise CalibrationError(f"calibrate: target energy must be a number, got {target_j!r}")
    if not math.isfinite(target_j) or target_j <= 0.0:
        raise CalibrationError(f"calibrate: target energy must be > 0 J, got {target_j!r}")
    if not math.isfinite(height_m) or height_m <= 0.0:
        raise CalibrationError(f"calibrate: height must be > 0 m, got {height_m!r}")
    e_total = leg.mass_kg * leg.gravity_mps2 * height_m
    if target_j >= e_total:
        raise CalibrationError(
            f"calibrate: a drop from {height_m:g} m has only E_T = {e_total * 1e3:.1f} mJ;"
            f" no damper dissipates {target_j * 1e3:.1f} mJ before lift-off"
        )
    evaluations = 0
    drops: dict[float, DropResult] = {}

    def excess(coefficient: float) -> float:
        nonlocal evaluations
        evaluations += 1
        try:
            result = simulate_drop(height_m, damper_of(damper, coefficient), leg, settings)
        except DropError as exc:
            raise CalibrationError(f"calibrate: {exc}") from None
        drops[coefficient] = result
        if not result.lifted_off:
            return e_total - target_j  # the supremum of E_D with lift-off
        return result.e_dissipated_j - target_j

    def most_with_lift_off() -> float:
        return max((d.e_dissipated_j for d in drops.values() if d.lifted_off), default=0.0)

    low, high = 0.0, _FIRST_BOUND[damper]
    for _ in range(_MAX_GROWTH_STEPS):
        if excess(high) > 0.0:
            break
        low, high = high, high * _GROWTH
    else:
        raise CalibrationError(
            f"calibrate: no {damper} coefficient up to {high:g} {UNITS[damper]}"
            f" dissipates {target_j * 1e3:.1f} mJ"
        )
    coefficient = float(brentq(excess, low, high, xtol=1e-10, rtol=1e-11, maxiter=200))
    result = drops.get(coefficient) or simulate_drop(
        height_m, damper_of(damper, coefficient), leg, settings
    )
    if not result.lifted_off or abs(result.e_dissipated_j - target_j) > ENERGY_TOLERANCE_J:
        raise CalibrationError(
            f"calibrate: the leg stops without lift-off before a {damper} damper dissipates"
            f" {target_j * 1e3:.1f} mJ from {height_m:g} m (the most it dissipated with"
            f" lift-off was {most_with_lift_off() * 1e3:.1f} mJ)"
        )
    return Calibration(
        damper=damper,
        coefficient=coefficient,
        unit=UNITS[damper],
        target_j=float(target_j),
        height_m=float(height_m),
        drop=result,
        evaluations=evaluations,
    )
