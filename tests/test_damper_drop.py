"""The isolated damper drop (DESIGN.md 2) against the simulator's truth.

legdrop_sim.damper_drop drops the damper alone onto the plate (a series
compliance, the damping law, seal friction, an end stop); the analysis
(DropAnalyser, then legdrop_analysis.damper.fit_damper, as legdrop-analyze
--damper-setup does) must give back the law's rate, the time to peak force
and the dissipated energy. Every expected figure comes from the body's
parameters, the simulation's truth or an analytic argument.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from analytic_drops import feed

from legdrop_analysis.damper import fit_damper
from legdrop_analysis.offline import analyze_bags
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser
from legdrop_sim.bag import write_bag
from legdrop_sim.config import SimConfig, config_from_parameters
from legdrop_sim.damper_drop import (
    DAMPER_SETUP,
    DamperBody,
    apparent_rate_nspm,
    resampled,
    simulate_damper_campaign,
    simulate_damper_drop,
)

STAMP0 = 1.7e9
BIN = Path(sys.executable).parent
IDEAL = config_from_parameters(
    {
        "encoder_noise_m": 0.0,
        "encoder_quantise": False,
        "encoder_internal_rate_hz": 0.0,
        "force_noise_n": 0.0,
        "force_quantise": False,
    }
)
BODY = DamperBody()  # 0.3 kg, linear 91 N s/m, 1 N seal friction, k_s = 1e7 N/m


@pytest.fixture(scope="module")
def campaign():
    return simulate_damper_campaign(BODY, trials=3, height_m=0.05, seed=3)


def analyse(run, internal_rate_hz):
    """DropAnalyser on the campaign's streams, then the damper fit as
    legdrop-analyze --damper-setup makes it (offline._drop)."""
    analyser = DropAnalyser(
        AnalysisSettings(encoder_internal_rate_hz=internal_rate_hz, damper_setups=(DAMPER_SETUP,))
    )
    analyser.set_condition(run.condition)
    results = feed(analyser, run.encoder_table(STAMP0), run.force_table(STAMP0))
    first = [r for r in results if r.bounce == 0]
    assert len(first) == len(run.drops), [r.message for r in results]
    fits = [
        fit_damper(
            r.loop,
            mass_kg=r.figures["mass_kg"],
            touch_down_speed_mps=r.figures["touch_down_speed_mps"],
        )
        for r in first
    ]
    return first, fits


def loop_tolerance(truth, h: float = 1e-3) -> float:
    """Relative error the work loop's area may carry on a damper drop, from an
    exponential settling F = F0 exp(-t / tau), v = v0 exp(-t / tau) (tau =
    m / rate) sampled every h: between samples the loop's force is linear,
    a chord that lies above the curve by h^2 / (12 tau^2) of it on average;
    from touch-down to the first sample (delta after it) the force is a line
    from the value at touch-down of the least-squares line through the
    first three samples; its excess over the curve, weighted by the speed,
    is taken at its worst over delta in (0, h]."""
    tau = truth.mass_kg / truth.apparent_rate_nspm
    f0, v0 = truth.peak_force_n, truth.touch_down_speed_mps
    worst = 0.0
    for delta in np.linspace(h / 50, h, 50):
        ts = delta + h * np.arange(3)
        fs = f0 * np.exp(-ts / tau)
        f_td = np.polyfit(ts, fs, 1)[1]
        t = np.linspace(0.0, delta, 201)
        excess = (f_td + (fs[0] - f_td) * t / delta - f0 * np.exp(-t / tau)) * v0 * np.exp(-t / tau)
        worst = max(worst, abs(float(np.sum(0.5 * (excess[1:] + excess[:-1]) * np.diff(t)))))
    return h**2 / (12 * tau**2) + worst / truth.e_dissipated_j


def rate_sigma(run, truth) -> float:
    """Relative standard deviation of the fitted rate that the sensor noise
    explains (from the sensor models and the truth, not from the fit): the
    speed at each force sample is the slope of a cubic through about eight
    reads in +- 0.5 ms, each with the encoder's noise and quantisation; the
    force carries its noise and the ADC step; the slope of F against v over
    n samples spread as the true settling spreads them has the variance
    (sigma_F^2 + rate^2 sigma_v^2) / sum (v - mean v)^2."""
    enc, frc = run.config.encoder, run.config.force
    sigma_c = math.hypot(enc.noise_m, 0.488e-6 / math.sqrt(12))
    sigma_f = math.hypot(frc.noise_n, frc.calibration.newtons_per_count / math.sqrt(12))
    half = 0.5e-3
    tau = np.arange(-half, half + 1e-12, 1 / run.config.encoder_rate_hz) / half
    a = np.vander(tau, 4, increasing=True)
    sigma_v = math.sqrt(np.linalg.inv(a.T @ a)[1, 1]) * sigma_c / half
    t = np.arange(truth.t_peak_force_s, truth.t_settled_s, 1 / run.config.force_rate_hz)
    v = -(run.hip_height(t + 1e-7) - run.hip_height(t - 1e-7)) / 2e-7
    spread = float(np.sum((v - v.mean()) ** 2))
    rate = truth.apparent_rate_nspm
    return math.sqrt((sigma_f**2 + rate**2 * sigma_v**2) / spread) / rate


def test_the_books_of_a_damper_drop_balance():
    drop = simulate_damper_drop(BODY, 0.05)
    truth = drop.truth()
    # mechanical energy (kinetic, potential, springs) plus what the states
    # integrated of each part's power stays zero all along
    assert drop.energy_error_j < 1e-6
    # the damper's power integrated afresh from the dense solution (viscous
    # law times speed, seal friction times |speed|) against the states
    # (Simpson's rule on each solver step, halves at the step's midpoint)
    knots = np.unique(np.concatenate([p.sol.ts for p in drop.phases[1:]]))
    t = np.sort(np.concatenate((knots, 0.5 * (knots[1:] + knots[:-1]))))
    s = drop.states(t)
    u = np.array([BODY.piston_speed(f, d)[0] for f, d in zip(drop.force(t), s[:, 2], strict=True)])
    p_visc, p_coul = BODY.law.force(u) * u, BODY.coulomb_n * np.abs(u)
    h = t[2::2] - t[:-2:2]
    quad = [float(np.sum(h / 6 * (p[:-2:2] + 4 * p[1::2] + p[2::2]))) for p in (p_visc, p_coul)]
    assert quad[0] == pytest.approx(truth.e_viscous_j, abs=1e-6)
    assert quad[1] == pytest.approx(truth.e_cfriction_j, abs=1e-6)
    # energy balance at rest: what was lost is m g (fall) less what springs hold
    end = drop.states(drop.t_end_s)
    balance = float(-drop.mechanical_j(end)[0])
    assert truth.e_dissipated_j == pytest.approx(balance, abs=1e-6)
    # analytic figures: touch-down speed, creep speed under the body's weight
    # (law^-1(m g - f_c)), the stroke, and the slow root the settling follows
    assert truth.touch_down_speed_mps == pytest.approx(math.sqrt(2 * 9.81 * 0.05), rel=1e-9)
    creep = (BODY.weight_n - BODY.coulomb_n) / BODY.law.linear_nspm
    t_mid = 0.5 * (truth.t_settled_s + truth.t_bottom_s)
    v_mid = -np.diff(drop.height([t_mid - 1e-6, t_mid + 1e-6]))[0] / 2e-6
    assert v_mid == pytest.approx(creep, rel=1e-4)
    assert float(end[0, 2]) == pytest.approx(BODY.stroke_m, abs=1e-4)
    # on the settling slope F against the *body's* speed has the slope -m r
    tt = np.linspace(truth.t_peak_force_s + 2e-4, truth.t_settled_s, 500)
    v = -(drop.height(tt + 1e-7) - drop.height(tt - 1e-7)) / 2e-7
    slope = np.polyfit(v, drop.force(tt), 1)[0]
    assert slope == pytest.approx(apparent_rate_nspm(BODY), rel=1e-4)
    assert apparent_rate_nspm(BODY) / BODY.law.linear_nspm - 1 == pytest.approx(
        BODY.law.linear_nspm**2 / (BODY.mass_kg * BODY.contact_stiffness_npm), rel=0.02
    )


def test_ideal_sensors_give_the_linear_rate_and_the_energy_within_one_percent(campaign):
    run = resampled(campaign, IDEAL)
    results, fits = analyse(run, internal_rate_hz=0.0)
    for truth, result, fit in zip(run.drops, results, fits, strict=True):
        assert fit.rate_nspm == pytest.approx(truth.rate_nspm, rel=0.01)
        # closer still to the rate the body's speed sees through the compliance
        # (c (1 + c^2 / (m k_s)), 0.28 % above c here)
        assert fit.rate_nspm == pytest.approx(truth.apparent_rate_nspm, rel=0.001)
        assert fit.offset_n == pytest.approx(truth.coulomb_n, abs=0.05)
        # the body's books give the dissipated energy (the end stop's spring
        # holds (m g)^2 / (2 k_b), 22 uJ, at rest: 0.01 %)
        assert fit.e_balance_j == pytest.approx(truth.e_dissipated_j, rel=0.01)
        assert fit.e_balance_j == pytest.approx(truth.e_dissipated_j, rel=0.002)
        # the loop's area, within what its 1 kHz force explains
        assert fit.e_dissipated_j == pytest.approx(truth.e_dissipated_j, rel=loop_tolerance(truth))
        # the peak comes within one force period (1 ms) of touch-down
        assert truth.time_to_peak_s < 1e-3
        assert 0.0 <= fit.time_to_peak_s <= truth.time_to_peak_s + 1e-3
        assert result.figures["setup"] == DAMPER_SETUP
        assert result.figures["touch_down_from"] == "position"


def test_default_sensors_give_the_rate_within_the_noise_it_explains(campaign):
    _, fits = analyse(campaign, internal_rate_hz=10400.0)
    for truth, fit in zip(campaign.drops, fits, strict=True):
        sigma = rate_sigma(campaign, truth)
        assert 0.001 < sigma < 0.004  # about 0.2 %: the speed's noise dominates
        assert fit.rate_nspm == pytest.approx(truth.apparent_rate_nspm, rel=4 * sigma)
        assert fit.e_balance_j == pytest.approx(truth.e_dissipated_j, rel=0.01)
        assert fit.e_dissipated_j == pytest.approx(truth.e_dissipated_j, rel=loop_tolerance(truth))


def test_the_fit_does_not_depend_on_the_filter_spans(campaign):
    # the fit takes raw samples: the study's spans (35 / 200) change the loop,
    # not the rate
    analyser = DropAnalyser(
        AnalysisSettings(
            encoder_span=35,
            force_span=200,
            damper_setups=(DAMPER_SETUP,),
            encoder_internal_rate_hz=10400.0,  # as the comparison below
        )
    )
    analyser.set_condition(campaign.condition)
    results = feed(analyser, campaign.encoder_table(STAMP0), campaign.force_table(STAMP0))
    _, fits = analyse(campaign, internal_rate_hz=10400.0)
    first = [r for r in results if r.bounce == 0]
    for r, fit in zip(first, fits, strict=True):
        assert fit_damper(r.loop).rate_nspm == pytest.approx(fit.rate_nspm, rel=1e-9)


def test_legdrop_analyze_reports_the_rate_of_a_simulated_damper_bag(campaign, tmp_path):
    write_bag(campaign, tmp_path / "damper", t0=STAMP0)
    done = subprocess.run(
        [BIN / "legdrop-analyze", tmp_path / "damper", "--json", "--damper-setup", DAMPER_SETUP],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    drops = [d for d in json.loads(done.stdout)["drops"] if d["bounce"] == 0]
    assert len(drops) == len(campaign.drops)
    for truth, d in zip(campaign.drops, drops, strict=True):
        assert d["setup"] == DAMPER_SETUP
        tolerance = 4 * rate_sigma(campaign, truth)
        assert d["damper_rate_nspm"] == pytest.approx(truth.apparent_rate_nspm, rel=tolerance)
        assert d["damper_e_balance_j"] == pytest.approx(truth.e_dissipated_j, rel=0.01)
        assert d["damper_time_to_peak_s"] <= truth.time_to_peak_s + 1e-3


def test_the_fit_follows_the_compliance_as_the_analysis_predicts():
    # a load cell of 1e6 N/m: the body's speed sees c (1 + c^2 / (m k_s)),
    # 2.9 % above c; the fit must find that, not c
    body = DamperBody(contact_stiffness_npm=1e6)
    run = resampled(simulate_damper_campaign(body, trials=2, height_m=0.05, seed=5), IDEAL)
    _, fits = analyse(run, internal_rate_hz=0.0)
    for truth, fit in zip(run.drops, fits, strict=True):
        assert truth.apparent_rate_nspm / truth.rate_nspm - 1 > 0.025
        assert fit.rate_nspm == pytest.approx(truth.apparent_rate_nspm, rel=0.005)


def test_a_drop_that_saturates_the_force_channel_is_reported(tmp_path):
    # from 15 cm the peak, about c v_TD = 91 * 1.72 = 156 N, is beyond the
    # default channel's 95 N rail: the fit runs without it and says so
    run = simulate_damper_campaign(BODY, trials=1, height_m=0.15, seed=2)
    assert run.drops[0].peak_force_n > run.config.force.amplifier.to_newtons(1024)
    write_bag(run, tmp_path / "hard", t0=STAMP0)
    report = analyze_bags(
        [tmp_path / "hard"], AnalysisSettings(damper_setups=(DAMPER_SETUP,)),
        damper_setups=[DAMPER_SETUP],
    )  # fmt: skip
    (drop,) = [d for d in report.drops if d.result.bounce == 0]
    assert drop.damper is not None
    assert any("flagged force sample" in w for w in drop.result.warnings)


def test_legdrop_sim_writes_a_damper_bag_that_legdrop_analyze_fits(tmp_path):
    bag, truth_file = tmp_path / "alone", tmp_path / "truth.json"
    sim = [BIN / "legdrop-sim", "bag", bag, "--setup", DAMPER_SETUP, "--mode", "free"]
    done = subprocess.run(
        [*sim, "--trials", "1", "--seed", "4", "--truth", truth_file, "--start", str(STAMP0)],
        capture_output=True, text=True, env=dict(os.environ), timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    (truth,) = json.loads(truth_file.read_text())
    # the damper the paper characterised alone: the 1214H at its medium orifice
    config = SimConfig()
    law = config.effects.damper_law(config.setup("hydraulic_1214H", "b").damper)
    assert truth["setup"] == DAMPER_SETUP and truth["rate_nspm"] == law.linear_nspm
    assert truth["mass_kg"] == 0.28
    assert truth["height_m"] == pytest.approx(0.05, abs=0.005)  # the damper's default height
    done = subprocess.run(
        [BIN / "legdrop-analyze", bag, "--json", "--damper-setup", DAMPER_SETUP],
        capture_output=True, text=True, env=dict(os.environ), timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    (drop,) = [d for d in json.loads(done.stdout)["drops"] if d["bounce"] == 0]
    # 1 %: above four times the 0.21 % the default sensors' noise explains (above)
    assert drop["damper_rate_nspm"] == pytest.approx(truth["apparent_rate_nspm"], rel=0.01)
    assert drop["damper_e_balance_j"] == pytest.approx(truth["e_loading_j"], rel=0.01)
    slow = subprocess.run(
        [*sim, "--trials", "1", "--mode", "slow"],
        capture_output=True, text=True, env=dict(os.environ), timeout=60, check=False,
    )  # fmt: skip
    assert slow.returncode == 2 and "free drops" in slow.stderr


def test_the_live_node_takes_the_damper_setups_as_the_offline_command_does():
    from legdrop_analysis.analysis_node import _PARAMETERS, settings_from_parameters

    values = {name: default for name, (default, _, _) in _PARAMETERS.items()}
    assert settings_from_parameters(values).damper_setups == ()
    values["damper_setups"] = f" {DAMPER_SETUP}, other ,"
    assert settings_from_parameters(values).damper_setups == (DAMPER_SETUP, "other")
    values["damper_setups"] = 3
    with pytest.raises(ValueError, match="damper_setups"):
        settings_from_parameters(values)
