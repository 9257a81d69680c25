"""The analysis on the simulator's drops (legdrop_sim), against its truth.

The simulated bench carries sensor noise and quantisation, the AS5311's
10.4 kHz internal sampling, knee friction, orifice dampers and, by default,
an unsprung foot on a rubber pad. E_effective measures the area of the work
loop, so its truth is the loop area of the true signals, ``e_loop_j``; it
equals the dissipated energy ``e_dissipated_j`` only for a massless foot
(README.md, legdrop_sim: with a foot the plate also feels the foot being
stopped while the hip moves on). Issue 4 asks for E_effective within 1 % of
the truth and the composition within 2 mJ; where the signals do not allow
that, the tests hold what was measured and README.md (known limits) says
why:

- free drops with the foot: its impact pulse rises to its peak in about
  1 ms, between two 1 kHz force samples (single drops are off by several
  percent; the composition's means hold 2 mJ);
- undamped free drops: their loops (40 to 60 mJ) are within a few times the
  force channel's noise floor (computed here from the sensor model).
"""

from __future__ import annotations

import numpy as np
import pytest
from analytic_drops import feed

from legdrop_analysis.composition import compose
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser
from legdrop_sim.campaign import simulate_campaign
from legdrop_sim.config import config_from_parameters

STAMP0 = 1.7e9
MASSLESS_FOOT = config_from_parameters({"foot_mass_kg": 0.0})
DEFAULT_BENCH = config_from_parameters({})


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
    run, drops = analyse(setup, "free", trials=4, seed=21)
    err, loop = errors(run, drops)
    assert np.all(np.abs(err) < 0.01 * loop), 100 * err / loop
    for r, truth in zip(drops, run.drops, strict=True):
        f = r.figures
        assert f["mode"] == "free" and f["lifted_off"]
        # a massless foot: the loop area is the dissipated energy (and the
        # spring energy knee friction leaves in the leg, well below 0.1 %)
        assert truth.e_loop_j == pytest.approx(truth.e_dissipated_j, rel=1e-3)
        assert f["e_effective_j"] == pytest.approx(truth.e_dissipated_j, rel=0.01)
        assert f["t_touch_down_s"] - STAMP0 == pytest.approx(truth.t_touch_down_s, abs=1e-4)
        assert f["max_compression_m"] == pytest.approx(truth.max_compression_m, abs=3e-4)
        assert f["touch_down_speed_mps"] == pytest.approx(truth.touch_down_speed_mps, rel=0.01)


@pytest.mark.parametrize("setup", ["spring_only", "diaphragm"])
def test_undamped_free_drops_are_within_the_force_channels_noise_floor(setup):
    # Their loops are 40 (spring_only) and 60 mJ (diaphragm). The force
    # channel's noise (0.03 N) and 10-bit steps (0.1 N) alone scatter such a
    # loop by 0.55 mJ RMS, 1.4 and 0.9 % of it: 1 % per drop is beyond the
    # signals. Each drop within three times that floor, the mean within 1 %.
    run, drops = analyse(setup, "free", trials=5, seed=22)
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
        # the orifice damper does next to no work at hand speed (0.43 mJ of
        # 1210M's slow loop, a quarter of issue 4's 2 mJ; 16 mJ with the
        # paper's linear damper)
        assert truth.e_viscous_j < 0.5e-3
        assert truth.e_impact_j == 0.0


@pytest.mark.parametrize(
    ("setup", "mean", "worst"), [("spring_only", 0.03, 0.10), ("hydraulic_1214H", 0.02, 0.04)]
)
def test_free_drops_with_the_foot_are_off_by_the_unresolved_impact_pulse(setup, mean, worst):
    # The default foot's impact pulse peaks about 1 ms after touch-down, between
    # two force samples: E_effective misses or overstates that part of the
    # loop (README.md, known limits). Measured here: spring_only -8.0, +4.6,
    # +3.5, -3.6 %, hydraulic_1214H -2.7, +1.3, -2.6, +0.7 %; held at that,
    # so that a change shows.
    run, drops = analyse(setup, "free", trials=4, seed=24, config=DEFAULT_BENCH)
    err, loop = errors(run, drops)
    assert np.all(np.abs(err) < worst * loop), 100 * err / loop
    assert abs(err.mean()) < mean * loop.mean(), 100 * err / loop
    # the loop area is not the dissipated energy with a foot: it exceeds it by
    # about the foot's kinetic energy (README.md, legdrop_sim)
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


def test_composition_recovers_friction_impact_and_viscous_losses_within_2_mj():
    # massless foot: E_effective is within 1 % of the loop, so the composition
    # holds issue 4's 2 mJ for each part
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


def test_composition_with_the_foot_recovers_friction_and_impact_within_2_mj():
    # With the foot the slow drops (on the pad, no impact) still give the knee
    # friction (measured +0.28 and +0.35 mJ). E_impact carries the mean error
    # of the spring-only free drops, which scatter by several percent each
    # (the unresolved pulse): -0.97 mJ for these four trials, against the
    # impact the spring-only loop holds. (The damped setups' own loops hold
    # less impact, 32 against 39 mJ for hydraulic_1214H, which the method of
    # DESIGN.md 2 books as viscous: README.md, known limits.)
    rows, truths = _composition(DEFAULT_BENCH, ("spring_only", "diaphragm"), trials=4)
    impact = np.mean([d.e_impact_loop_j for d in truths["spring_only"]])
    for setup, drops in truths.items():
        row = rows[setup]
        assert row.e_cfriction.mean == pytest.approx(
            np.mean([d.e_cfriction_j for d in drops]), abs=2e-3
        )
        assert row.e_impact.mean == pytest.approx(impact, abs=2e-3)
