"""The analysis on the simulator's drops (legdrop_sim), against its truth.

The simulated bench carries sensor noise and quantisation, the AS5311's
10.4 kHz internal sampling, knee friction and, by default, an unsprung foot
that rings on a compliant pad at impact. The foot's impact is a force pulse
of about 2 ms that the 1 kHz force samples do not resolve, and the loop area
then exceeds the dissipated energy by about m_foot v^2 / 2 (README.md,
legdrop_sim): these tests use the massless foot (``foot_mass_kg = 0``),
where the loop area is the dissipated energy, except where said. What the
analysis gives with the foot is measured and stated in README.md.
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


@pytest.mark.parametrize("setup", ["hydraulic_1214H", "hydraulic_1210M"])
def test_damped_free_drops_are_within_1_percent_of_the_dissipated_energy(setup):
    run, drops = analyse(setup, "free", trials=4, seed=21)
    for r, truth in zip(drops, run.drops, strict=True):
        f = r.figures
        assert f["mode"] == "free" and f["lifted_off"]
        assert f["e_effective_j"] == pytest.approx(truth.e_dissipated_j, rel=0.01)
        assert f["t_touch_down_s"] - STAMP0 == pytest.approx(truth.t_touch_down_s, abs=1e-4)
        assert f["max_compression_m"] == pytest.approx(truth.max_compression_m, abs=3e-4)
        assert f["touch_down_speed_mps"] == pytest.approx(truth.touch_down_speed_mps, rel=0.01)


@pytest.mark.parametrize("setup", ["spring_only", "diaphragm"])
def test_undamped_free_drops_on_average_within_1_percent(setup):
    # Without a damper's force step, touch-down is located less sharply
    # (README.md, known limits): single drops were measured up to 3 % off
    # (spring_only), the mean of the trials within 0.3 %.
    run, drops = analyse(setup, "free", trials=5, seed=22)
    e = np.array([r.figures["e_effective_j"] for r in drops])
    truth = np.array([d.e_dissipated_j for d in run.drops])
    assert e.mean() == pytest.approx(truth.mean(), rel=0.01)
    assert np.all(np.abs(e - truth) / truth < 0.035)


@pytest.mark.parametrize("setup", ["spring_only", "hydraulic_1210M"])
def test_slow_drops_are_within_1_percent_with_the_foot_too(setup):
    # A slow drop has no impact: the default bench, foot included.
    run, drops = analyse(setup, "slow", trials=3, seed=23, config=None)
    for r, truth in zip(drops, run.drops, strict=True):
        assert r.figures["mode"] == "slow"
        assert r.figures["e_effective_j"] == pytest.approx(truth.e_dissipated_j, rel=0.01)


def test_composition_recovers_the_friction_and_impact_losses_within_2_mj():
    results, truths = [], {}
    for setup in ("spring_only", "diaphragm"):
        run, free = analyse(setup, "free", trials=4, seed=24)
        _, slow = analyse(setup, "slow", trials=3, seed=25)
        results += free + slow
        truths[setup] = run.drops
    rows = {row.setup: row for row in compose(results)}
    for setup, drops in truths.items():
        row = rows[setup]
        friction = np.mean([d.e_cfriction_j for d in drops])
        impact = np.mean([d.e_impact_j for d in drops])  # 0: massless foot
        viscous = np.mean([d.e_viscous_j for d in drops])
        assert row.e_cfriction.mean == pytest.approx(friction, abs=2e-3)
        assert row.e_impact.mean == pytest.approx(impact, abs=2e-3)
        assert row.e_viscous.mean == pytest.approx(viscous, abs=2e-3)
