"""The analysis on the simulator's drops (legdrop_sim), against its truth.

The simulated bench carries sensor noise and quantisation, the AS5311's
10.4 kHz internal sampling, knee friction, orifice dampers and, by default,
an unsprung foot on a rubber pad. E_effective measures the area of the work
loop, so its truth is the loop area of the true signals, ``e_loop_j``; it
equals the dissipated energy ``e_dissipated_j`` only for a massless foot
(docs/simulator.md: with a foot the plate also feels the foot being
stopped while the hip moves on). The analysis is to give E_effective within
1 % of the truth and the composition within 2 mJ; where the signals do not allow
that, the tests hold what the signals allow and analysis-accuracy.md says
why:

- free drops with the foot: its impact pulse lasts a few milliseconds,
  which a 1 kHz force channel samples at a different phase each drop: a
  drop is off by part of the work the pulse holds, which is of the order of
  the foot's kinetic energy at touch-down (bounded by it here);
- free drops with small loops (the undamped setups, the weakly damped
  hydraulic_1214H at its orifice c): within a few times the force channel's
  noise floor (computed here from the sensor model) where that exceeds 1 %.
"""

from __future__ import annotations

import numpy as np
import pytest
from analytic_drops import feed

from legdrop_analysis.composition import compose
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser
from legdrop_sim.campaign import simulate_campaign
from legdrop_sim.config import config_from_parameters
from legdrop_sim.dynamics import LegDynamics

STAMP0 = 1.7e9
MASSLESS_FOOT = config_from_parameters({"foot_mass_kg": 0.0})
DEFAULT_BENCH = config_from_parameters({})


def slow_viscous_bound_j(run) -> float:
    """The most a slow press's viscous damper can do: its law's force at the
    fastest piston speed of the press (rd times the largest lever at the
    hand's fastest speed) over the piston's travel down and up."""
    cfg = run.config
    leg = cfg.leg
    law = cfg.effects.damper_law(run.setup.damper)
    c_max = max(d.max_compression_m for d in run.drops)
    speed = leg.damper_radius_m * float(leg.lever(leg.rest_length_m)) * 1.1 * cfg.slow_speed_mps
    flex = leg.beta0 - float(leg.knee_angle(leg.rest_length_m - c_max))
    return float(law.force(speed)) * 2.0 * leg.damper_radius_m * flex


def analyse(setup: str, mode: str, trials: int, seed: int, config=MASSLESS_FOOT, **settings):
    run = simulate_campaign(
        setup, mode, trials=trials, height_m=0.14 if mode == "free" else None,
        seed=seed, config=config,
    )  # fmt: skip
    analyser = DropAnalyser(AnalysisSettings(setup=setup, **settings))
    results = feed(analyser, run.encoder_table(STAMP0), run.force_table(STAMP0))
    first = [r for r in results if r.bounce == 0]
    assert len(first) == len(run.drops), [r.message for r in results]
    return run, first


def errors(run, drops, truth="e_loop_j"):
    e = np.array([r.figures["e_effective_j"] for r in drops])
    t = np.array([getattr(d, truth) for d in run.drops])
    return e - t, t


def noise_floor_j(run, drop) -> float:
    """RMS of E_effective that the force channel's noise and quantisation alone
    give (from the sensor model, not the analysis): the loop is a sum of the
    force samples weighted by the compression steps around them."""
    force = run.config.force
    sigma_f = np.hypot(force.noise_n, force.calibration.newtons_per_count / np.sqrt(12.0))
    tf = run.force[:, 1]
    inside = (tf > drop.t_touch_down_s) & (tf < drop.t_lift_off_s)
    c = np.concatenate(([0.0], drop.hip_at_touch_down_m - run.hip_height(tf[inside]), [0.0]))
    weights = 0.5 * (c[2:] - c[:-2])
    return float(sigma_f * np.sqrt(np.sum(weights * weights)))


@pytest.mark.parametrize("setup", ["hydraulic_1214H", "hydraulic_1210M"])
def test_damped_free_drops_with_a_massless_foot_are_within_1_percent(setup):
    # (or three times the force channel's noise floor, where that is more:
    # hydraulic_1214H's loop at orifice c is 125 mJ, its floor 0.5 mJ)
    run, drops = analyse(setup, "free", trials=4, seed=21)
    err, loop = errors(run, drops)
    floor = np.array([noise_floor_j(run, d) for d in run.drops])
    assert np.all(np.abs(err) < np.maximum(0.01 * loop, 3.0 * floor)), (100 * err / loop, floor)
    assert abs(err.mean()) < 0.01 * loop.mean()
    leg = run.config.leg
    dynamics = LegDynamics(leg, run.setup.damper, run.config.effects)
    for r, truth, fl in zip(drops, run.drops, floor, strict=True):
        f = r.figures
        assert f["mode"] == "free" and f["lifted_off"]
        # a massless foot: the loop area is the dissipated energy and what
        # the springs hold more at lift-off than at touch-down (friction
        # leaves the knee a little flexed; a return spring's cable may be taut)
        y_td, y_lo = truth.hip_at_touch_down_m, float(run.hip_height(truth.t_lift_off_s)[0])
        knee = float(leg.spring_energy(y_lo) - leg.spring_energy(y_td))
        left = truth.e_loop_j - truth.e_dissipated_j
        low, high = knee - dynamics.return_energy(y_td), knee + dynamics.return_energy(y_lo)
        assert low - 1e-7 < left < high + 1e-7
        assert abs(left) < 0.005 * truth.e_loop_j
        assert f["e_effective_j"] == pytest.approx(
            truth.e_dissipated_j, abs=max(0.01 * truth.e_loop_j, 3.0 * fl) + left
        )
        # touch-down from the kink in the hip's motion: within 0.1 ms, or the
        # time its acceleration step a = F / m takes to move the hip by the
        # encoder's noise, sqrt(2 sigma / a), where the step is small
        step = float(run.ground_force(truth.t_touch_down_s + 2.5e-4)[0]) / truth.mass_kg
        kink_s = np.sqrt(2.0 * run.config.encoder.noise_m / step)
        td_s = max(1e-4, kink_s)
        assert f["t_touch_down_s"] - STAMP0 == pytest.approx(truth.t_touch_down_s, abs=td_s)
        # (compression counts from the hip at the touch-down found)
        c_tol = 3e-4 + truth.touch_down_speed_mps * (td_s - 1e-4)
        assert f["max_compression_m"] == pytest.approx(truth.max_compression_m, abs=c_tol)
        assert f["touch_down_speed_mps"] == pytest.approx(truth.touch_down_speed_mps, rel=0.01)


@pytest.mark.parametrize("setup", ["spring_only", "diaphragm"])
def test_undamped_free_drops_are_within_the_force_channels_noise_floor(setup):
    # Their loops are 40 (spring_only) and 60 mJ (diaphragm). The force
    # channel's noise (0.03 N) and 10-bit steps (0.1 N) alone scatter such a
    # loop by 0.55 mJ RMS, 1.4 and 0.9 % of it: 1 % per drop is beyond the
    # signals. Each drop within three times that floor, the mean within 1 %.
    # The force stamps as they are (the simulated bench has no lag): a lag
    # fitted from the recording moves every drop alike by its own error,
    # which test_alignment.py and the uncertainty tests judge.
    run, drops = analyse(setup, "free", trials=5, seed=22, force_alignment="none")
    err, loop = errors(run, drops)
    floor = np.array([noise_floor_j(run, d) for d in run.drops])
    assert np.all(floor > 0.003 * loop)  # the floor is not negligible against 1 %
    assert np.all(np.abs(err) < np.maximum(0.01 * loop, 3.0 * floor)), (100 * err / loop, floor)
    assert abs(err.mean()) < 0.01 * loop.mean()


@pytest.mark.parametrize("setup", ["spring_only", "hydraulic_1210M"])
def test_slow_drops_are_within_1_percent_with_the_foot_too(setup):
    # A slow drop has no impact; the default bench, foot and pad included.
    run, drops = analyse(setup, "slow", trials=3, seed=23, config=DEFAULT_BENCH)
    err, loop = errors(run, drops)
    assert np.all(np.abs(err) < 0.01 * loop), 100 * err / loop
    for r, truth in zip(drops, run.drops, strict=True):
        assert r.figures["mode"] == "slow"
        # the orifice damper does next to no work at hand speed: no more than
        # its force at the fastest piston speed of the press over the piston's
        # travel down and up, well below the 2 mJ the composition is held to
        assert truth.e_viscous_j <= slow_viscous_bound_j(run) < 2e-3
        assert truth.e_impact_j == 0.0


@pytest.mark.parametrize("setup", ["spring_only", "hydraulic_1214H"])
def test_free_drops_with_the_foot_are_off_by_the_unresolved_impact_pulse(setup):
    # The default foot's impact pulse lasts a few milliseconds, a few 1 kHz
    # force samples: E_effective misses or overstates part of the work the
    # pulse holds, which is about the foot's kinetic energy at touch-down
    # (the loop's excess over the dissipated energy, below). Each drop is
    # within half of that, the mean of four within a quarter.
    run, drops = analyse(setup, "free", trials=4, seed=24, config=DEFAULT_BENCH)
    err, _ = errors(run, drops)
    foot = np.array([
        0.5 * run.config.effects.foot_mass_kg * d.touch_down_speed_mps**2 for d in run.drops
    ])  # fmt: skip
    assert np.all(np.abs(err) < 0.5 * foot), (1e3 * err, 1e3 * foot)
    assert abs(err.mean()) < 0.25 * foot.mean(), (1e3 * err, 1e3 * foot)
    # the loop area is not the dissipated energy with a foot: it exceeds it by
    # about the foot's kinetic energy (docs/simulator.md)
    for truth in run.drops:
        foot = 0.5 * run.config.effects.foot_mass_kg * truth.touch_down_speed_mps**2
        assert 0.5 * foot < truth.e_loop_j - truth.e_dissipated_j < 1.2 * foot


def _composition(config, setups, trials=4):
    results, truths = [], {}
    for setup in setups:
        run, free = analyse(setup, "free", trials=trials, seed=24, config=config)
        _, slow = analyse(setup, "slow", trials=3, seed=25, config=config)
        results += free + slow
        truths[setup] = run.drops
    return {row.setup: row for row in compose(results)}, truths


@pytest.mark.campaign  # a composition table over simulated campaigns: make test-bench
def test_composition_recovers_friction_impact_and_viscous_losses_within_2_mj():
    # massless foot: E_effective is within 1 % of the loop, so the composition
    # holds 2 mJ for each part
    rows, truths = _composition(MASSLESS_FOOT, ("spring_only", "diaphragm", "hydraulic_1214H"))
    impact = np.mean([d.e_impact_loop_j for d in truths["spring_only"]])
    for setup, drops in truths.items():
        row = rows[setup]
        assert row.e_cfriction.mean == pytest.approx(
            np.mean([d.e_cfriction_j for d in drops]), abs=2e-3
        )
        assert row.e_impact.mean == pytest.approx(impact, abs=2e-3)
        assert row.e_viscous.mean == pytest.approx(
            np.mean([d.e_viscous_j for d in drops]), abs=2e-3
        )


@pytest.mark.campaign  # a composition table over simulated campaigns: make test-bench
def test_composition_with_the_foot_recovers_friction_and_impact_within_2_mj():
    # With the foot the slow drops (on the pad, no impact) still give the knee
    # friction within 2 mJ. E_impact carries the mean error of the spring-only
    # free drops, which the unresolved pulse scatters (the test above): it is
    # held to the same quarter of the foot's kinetic energy as their mean.
    # (The damped setups' own loops hold less impact than spring_only's, which
    # the method of DESIGN.md 2 books as viscous: analysis-accuracy.md.)
    rows, truths = _composition(DEFAULT_BENCH, ("spring_only", "diaphragm"), trials=4)
    impact = np.mean([d.e_impact_loop_j for d in truths["spring_only"]])
    foot = np.mean([
        0.5 * DEFAULT_BENCH.effects.foot_mass_kg * d.touch_down_speed_mps**2
        for d in truths["spring_only"]
    ])  # fmt: skip
    for setup, drops in truths.items():
        row = rows[setup]
        assert row.e_cfriction.mean == pytest.approx(
            np.mean([d.e_cfriction_j for d in drops]), abs=2e-3
        )
        assert row.e_impact.mean == pytest.approx(impact, abs=0.25 * foot)
