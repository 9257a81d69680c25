"""The simulated bench's answers to the paper's measurements, from the model's truth.

What :mod:`legdrop_sim.identify` fits and checks, without sensors, filters
or noise (so that a fit is deterministic and fast):

- :func:`composition`: the DESIGN.md 2 decomposition per setup, made the
  way the analysis makes it, from one free drop and one slow drop each:
  E_effective is the free drop's true work-loop area; E_cfriction the slow
  drop's true loop cut at c*, the free drop's maximum compression (the
  loading branch up to c*, the unloading branch from c*); E_impact the
  spring-only setup's E_effective minus its E_cfriction; E_viscous the rest.
  The peak ground force (in body weights) comes with it;
- :func:`isolated_drop`: the damper alone dropped onto the plate: its peak
  force, the rate of its law on the settling slope (as
  :class:`legdrop_sim.damper_model.DamperDropTruth` defines it), the energy
  the analysis reports for it (the loading work, m v^2 / 2 + m g c at the
  deepest point, for a damper that stays on the plate), the time from impact
  to peak force, and how long the force takes to settle.

The real pipeline (sensor models, ``legdrop-sim bag``, ``legdrop-analyze``)
measures the same figures within its own accuracy (bench/sim_composition.py).

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legdrop_sim.config import SimConfig
from legdrop_sim.damper_model import (
    ISOLATED_DAMPER,
    ISOLATED_MASS_KG,
    damper_body,
    simulate_damper_drop,
)
from legdrop_sim.fall import simulate_fall
from legdrop_sim.hand import hand_motion
from legdrop_sim.setups import Setup


class MeasurementError(ValueError):
    """A setup on which a measurement cannot be made (the message says why)."""


#: The paper's drop (DESIGN.md 2): foot clearance at release (m).
PAPER_HEIGHT_M = 0.14
#: The force of a settled isolated drop stays within this share of its peak
#: of its resting value (the settling time's definition here).
SETTLED_FRACTION = 0.1


@dataclass(frozen=True)
class LegFigures:
    """One setup's free and slow drop (energies in joules)."""

    e_effective_j: float
    e_slow_cut_j: float  # the slow loop cut at c*
    c_star_m: float
    peak_force_bw: float
    lifted_off: bool


@dataclass(frozen=True)
class Composition:
    """A setup's row of the DESIGN.md 2 table (joules) and its peak force."""

    e_effective_j: float
    e_cfriction_j: float
    e_impact_j: float
    e_viscous_j: float
    c_star_m: float
    peak_force_bw: float


def cut_loop(compression: np.ndarray, force: np.ndarray, c_star: float) -> float | None:
    """Loop area of a slow loop cut at ``c_star`` (the loading branch from the
    start to the first crossing of c*, the unloading branch from the last
    crossing back to the end, crossings interpolated); None if it never
    reaches c*."""
    c = np.asarray(compression, dtype=np.float64)
    f = np.asarray(force, dtype=np.float64)
    above = np.flatnonzero(c >= c_star)
    if not len(above) or above[0] == 0 or above[-1] == len(c) - 1:
        return None
    i, j = int(above[0]), int(above[-1])

    def crossing(k0: int, k1: int) -> float:
        w = (c_star - c[k0]) / (c[k1] - c[k0])
        return float(f[k0] + w * (f[k1] - f[k0]))

    load_c = np.append(c[:i], c_star)
    load_f = np.append(f[:i], crossing(i - 1, i))
    un_c = np.insert(c[j + 1 :], 0, c_star)
    un_f = np.insert(f[j + 1 :], 0, crossing(j + 1, j))
    return float(np.trapezoid(load_f, load_c) + np.trapezoid(un_f, un_c))


def leg_figures(config: SimConfig, setup: Setup) -> LegFigures:
    """The free drop from 14 cm and the slow press of ``setup`` (the
    campaign's motions at their nominal hand speed)."""
    leg, effects = config.leg, config.effects
    l0 = leg.rest_length_m
    fall = simulate_fall(
        leg, setup.damper, effects, l0 + PAPER_HEIGHT_M, max_fall_s=min(config.max_fall_s, 1.0)
    )
    first = fall.first_contact()
    if first is None or first.e_loop_j is None:
        raise MeasurementError(f"{setup.label}: the free drop does not lift off")
    top = l0 + config.slow_clearance_m
    hand = hand_motion(
        leg, setup.damper, effects, t0=0.0, hip_m=top, targets=[l0 - config.slow_press_m, top],
        speed_mps=config.slow_speed_mps, knee_length_m=l0, on_plate=False,
        ramp_s=config.hand_ramp_s,
    )  # fmt: skip
    press = hand.press_contact()
    if press is None or not press.lifted_off:
        raise MeasurementError(f"{setup.label}: the slow press does not leave the plate")
    inside = (hand.t >= press.t_touch_down_s) & (hand.t <= press.t_end_s)
    cut = cut_loop(
        press.hip_at_touch_down_m - hand.hip[inside], hand.force[inside], first.max_compression_m
    )
    if cut is None:
        raise MeasurementError(f"{setup.label}: the slow press does not reach c*")
    return LegFigures(
        e_effective_j=first.e_loop_j,
        e_slow_cut_j=cut,
        c_star_m=first.max_compression_m,
        peak_force_bw=first.peak_force_n / leg.weight_n,
        lifted_off=first.lifted_off,
    )


def composition(
    config: SimConfig, setups: list[Setup], spring_only: LegFigures | None = None
) -> dict[str, Composition]:
    """The DESIGN.md 2 rows of ``setups`` (by label); the spring-only setup's
    figures give E_impact (computed here unless given)."""
    reference = spring_only or leg_figures(config, config.setup("spring_only"))
    impact = reference.e_effective_j - reference.e_slow_cut_j
    out = {}
    for setup in setups:
        f = reference if setup.name == "spring_only" else leg_figures(config, setup)
        viscous = 0.0 if setup.name == "spring_only" else f.e_effective_j - f.e_slow_cut_j - impact
        out[setup.label] = Composition(
            e_effective_j=f.e_effective_j,
            e_cfriction_j=f.e_slow_cut_j,
            e_impact_j=impact,
            e_viscous_j=viscous,
            c_star_m=f.c_star_m,
            peak_force_bw=f.peak_force_bw,
        )
    return out


@dataclass(frozen=True)
class IsolatedFigures:
    """One drop of the damper alone."""

    impact_speed_mps: float
    peak_force_n: float
    rate_nspm: float
    e_dissipated_j: float  # the loading work, as the analysis reports it
    time_to_peak_s: float
    settling_s: float


def isolated_peak_force(
    config: SimConfig, orifice: str, impact_speed_mps: float, mass_kg: float = ISOLATED_MASS_KG
) -> float:
    """The peak force of the isolated damper at ``orifice`` striking the plate
    at ``impact_speed_mps`` (only the first milliseconds of the contact are
    followed: the peak comes within a fraction of one)."""
    g = config.leg.gravity_mps2
    setup = config.setup(ISOLATED_DAMPER[0], orifice)
    body = damper_body(setup.damper, config.effects, mass_kg)
    drop = simulate_damper_drop(body, impact_speed_mps**2 / (2.0 * g), max_contact_s=0.005)
    t_peak = drop.event_time("peak")
    if t_peak is None:
        raise MeasurementError(f"the isolated 1214H at {orifice} has no force peak in 5 ms")
    return float(drop.force(t_peak)[0])


def isolated_drop(
    config: SimConfig,
    orifice: str,
    *,
    height_m: float | None = None,
    impact_speed_mps: float | None = None,
    mass_kg: float = ISOLATED_MASS_KG,
) -> IsolatedFigures:
    """The isolated damper (:data:`ISOLATED_DAMPER` at ``orifice``) dropped
    from ``height_m``, or from the height that gives ``impact_speed_mps``."""
    g = config.leg.gravity_mps2
    if height_m is None:
        if impact_speed_mps is None:
            raise MeasurementError("an isolated drop needs a height or an impact speed")
        height_m = impact_speed_mps**2 / (2.0 * g)
    setup = config.setup(ISOLATED_DAMPER[0], orifice)
    body = damper_body(setup.damper, config.effects, mass_kg)
    drop = simulate_damper_drop(body, height_m, settle_s=0.5)
    truth = drop.truth()
    t = np.linspace(truth.t_touch_down_s, drop.t_end_s, 20001)
    force = drop.force(t)
    rest = float(force[-1])
    away = np.flatnonzero(np.abs(force - rest) > SETTLED_FRACTION * truth.peak_force_n)
    settled = float(t[away[-1]] - truth.t_touch_down_s) if len(away) else 0.0
    return IsolatedFigures(
        impact_speed_mps=math.sqrt(2.0 * g * height_m),
        peak_force_n=truth.peak_force_n,
        rate_nspm=truth.rate_nspm,
        e_dissipated_j=truth.e_loading_j,
        time_to_peak_s=truth.time_to_peak_s,
        settling_s=settled,
    )
