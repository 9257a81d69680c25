"""The lag of the force stamps against the position, from the data (legdrop_analysis.alignment).

The truth here is always a lag put in by the test: the force stamps of a
drop whose two streams agree are moved by a known amount, and the fit must
find that amount; the energies analysed with the lag taken out must be those
of the drop without it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, drop_sequence, feed, sample, slow_press_sequence

from legdrop_analysis.alignment import (
    AlignmentError,
    estimate_force_lag,
    local_acceleration,
)
from legdrop_analysis.analysis_node import settings_from_parameters
from legdrop_analysis.lag_pool import LagPool
from legdrop_analysis.local_fit import acceleration_kernel, hidden_steps
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser, SettingsError
from legdrop_daq.contract import STAMP, VALUE
from legdrop_sim.campaign import simulate_campaign

G = 9.81
STAMP0 = 1.7e9
DAMPED = Leg(k=2000.0, d=8.0, f0=1.5)


def _lagged(table: np.ndarray, lag_s: float) -> np.ndarray:
    out = table.copy()
    out[:, STAMP] += lag_s
    return out


def _first_contacts(results):
    return [r for r in results if r.bounce == 0 and r.loop is not None]


# -- the acceleration from positions ----------------------------------------


def test_free_fall_acceleration_is_exact_over_irregular_reads_and_holes():
    # A local quadratic reproduces a quadratic motion whatever the sample
    # times: reads at 8 kHz with jitter, holes of up to 2.5 ms (late reads).
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 0.2, 1 / 8000) + rng.uniform(0, 60e-6, 1600)
    for start in (0.03, 0.08, 0.13):
        t = t[(t < start) | (t > start + 0.0025)]
    y = 0.4 + 0.3 * t - 0.5 * G * t * t
    times, acc = local_acceleration(t, y, 4e-3, max_gap_s=3e-3)
    assert len(times) > 1000
    np.testing.assert_allclose(acc, -G, atol=1e-6)


def test_no_acceleration_where_the_window_spans_a_long_hole():
    t = np.arange(0.0, 0.1, 1 / 8000)
    t = t[(t < 0.05) | (t > 0.055)]  # 5 ms without reads
    y = -0.5 * G * t * t
    h = 4e-3
    times, acc = local_acceleration(t, y, h, max_gap_s=1e-3)
    before, after = t[t < 0.05][-1], t[t > 0.055][0]
    # none from a window that holds reads on both sides of the hole ...
    assert not np.any((times > after - h) & (times < before + h))
    # ... while the windows that end at it still give one (all exact here)
    assert np.any((times > before - h) & (times < after - h))
    assert np.any(times > 0.06) and np.any(times < 0.045)
    np.testing.assert_allclose(acc, -G, atol=1e-6)


def test_positions_must_increase():
    with pytest.raises(AlignmentError, match="increase"):
        local_acceleration(np.array([0.0, 1e-4, 1e-4, 2e-4, 3e-4, 4e-4]), np.zeros(6), 4e-3)


# -- the lag of a contact ------------------------------------------------------


@pytest.mark.parametrize("lag_s", [-400e-6, 0.0, 250e-6, 700e-6])
def test_the_lag_put_on_analytic_drops_is_found(lag_s):
    # Point mass on a damped linear leg: F = m (y'' + g) holds exactly.
    seq = drop_sequence(DAMPED, drops=3, bounces=0)
    encoder, force = sample(seq, Sensors(), np.random.default_rng(5))
    force = _lagged(force, lag_s)
    te, ye = encoder[:, STAMP] - STAMP0, encoder[:, VALUE]
    tf, ff = force[:, STAMP] - STAMP0, force[:, VALUE]
    # the reads return the AS5311's internal samples: put them at those times
    internal = Sensors().encoder_internal_phase_s
    period = 1 / Sensors().encoder_internal_rate_hz
    te = internal + np.floor((te - internal) / period) * period
    keep = np.concatenate(([True], np.diff(te) > 0))
    te, ye = te[keep], ye[keep]
    errors = []
    for truth in seq.truths:
        inside = (tf > truth.t_td + lag_s) & (tf < truth.t_lo + lag_s)
        fit = estimate_force_lag(
            te, ye, tf, ff, t_first=tf[inside][0], t_last=tf[inside][-1], mass_kg=DAMPED.m
        )
        assert fit.ok, fit.reason
        assert fit.mass_kg == pytest.approx(DAMPED.m, rel=0.02)
        errors.append(fit.lag_s - lag_s)
        # the standard error the fit states covers its error
        assert abs(fit.lag_s - lag_s) < 4 * fit.std_s + 5e-6
    # a 1 kHz force resolves its lag to a few microseconds on a clean drop
    assert np.max(np.abs(errors)) < 20e-6, errors


def test_a_friction_step_under_the_force_noise_does_not_move_the_lag():
    # Friction reversing at mid-stance steps the force by 2 F0 = 4 N; under
    # 0.3 N of noise the force's own differences cannot show it, and 1 kHz
    # samples cannot place it within their interval as the 8 kHz positions
    # do: left in, it leant the fits of this drop 190 +- 15 us late (mean of
    # 30 noises, true lag 0). Found in the raw residual, its neighbourhood
    # is left out and the fits scatter about the true lag.
    leg = Leg(k=2000.0, d=20.0, f0=2.0)
    sensors = Sensors(force_noise_n=0.3, force_lsb_n=0.0, encoder_noise_m=0.0,
                      encoder_lsb_m=0.0, encoder_internal_rate_hz=0.0)  # fmt: skip
    seq = drop_sequence(leg, drops=1, bounces=0)
    (truth,) = seq.truths
    lags = []
    for seed in range(30):
        encoder, force = sample(seq, sensors, np.random.default_rng(seed))
        te, ye = encoder[:, STAMP] - STAMP0, encoder[:, VALUE]
        tf, ff = force[:, STAMP] - STAMP0, force[:, VALUE]
        inside = (tf > truth.t_td) & (tf < truth.t_lo)
        fit = estimate_force_lag(
            te, ye, tf, ff, t_first=tf[inside][0], t_last=tf[inside][-1], mass_kg=leg.m
        )
        lags.append(fit.lag_s)
    standard_error = np.std(lags, ddof=1) / math.sqrt(len(lags))
    assert abs(np.mean(lags)) < 3.0 * standard_error, (np.mean(lags), standard_error)


def test_hidden_steps_finds_a_step_far_under_what_the_samples_differences_show():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 0.06, 1e-3)
    found_any = 0
    for trial in range(20):
        noise = rng.normal(0.0, 1.0, len(t))
        # white noise alone: nothing beyond 5 sigma
        found_any += len(hidden_steps(t, noise, 1.0, half_width_s=4e-3, degree=2, sigmas=5.0))
        # a step of 14 sigma between two samples (matched, about 7 sigma; the
        # force's third differences need 36 at their 8-sigma threshold), in a residual
        # that has the smoothing's pattern: the raw step minus its smoothed self
        ts = 0.0301 + 0.0007 * trial / 20
        r = noise + 14.0 * ((t > ts) - _smoothed_step(t - ts, 4e-3))
        (got,) = hidden_steps(t, r, 1.0, half_width_s=4e-3, degree=2, sigmas=5.0)
        assert abs(got - ts) < 1e-3
    assert found_any <= 1


def _smoothed_step(dt: np.ndarray, half_width_s: float) -> np.ndarray:
    """A unit step at 0 smoothed by the acceleration's kernel (its cumulative)."""
    u, kernel = acceleration_kernel(2)
    cumulative = np.cumsum(kernel) / np.sum(kernel)
    return np.interp(dt / half_width_s, u, cumulative)


def test_a_slow_press_is_refused():
    seq = slow_press_sequence(DAMPED, presses=1)
    encoder, force = sample(seq, Sensors(), np.random.default_rng(2))
    truth = seq.truths[0]
    tf = force[:, STAMP] - STAMP0
    te = encoder[:, STAMP] - STAMP0
    inside = tf > truth.t_td
    fit = estimate_force_lag(
        te, encoder[:, VALUE], tf, force[:, VALUE],
        t_first=tf[inside][0], t_last=tf[inside][0] + 1.0, mass_kg=DAMPED.m,
    )  # fmt: skip
    assert not fit.ok
    assert fit.reason


def test_the_pool_weights_fits_by_their_errors_and_leaves_refusals_out():
    pool = LagPool()
    assert pool.estimate() is None
    empty = np.zeros(0)
    refused = estimate_force_lag(empty, empty, empty, empty, t_first=0, t_last=0, mass_kg=0.4)
    pool.add(refused)  # no force sample
    assert pool.estimate() is None and pool.refused == 1
    pool.add(_accepted(100e-6, 10e-6))
    pool.add(_accepted(130e-6, 20e-6))
    got = pool.estimate()
    # inverse-variance weights 1/100 and 1/400 us^-2: a mean of
    # (100 * 4 + 130) / 5 = 106 us, off the two by 6 and 24 us, so
    # chi2 = (6 / 10)^2 + (24 / 20)^2 = 1.8 for one degree of freedom; the
    # excess over 1 is a spread tau^2 = 0.8 / (w1 + w2 - (w1^2 + w2^2) / (w1 + w2)),
    # and the weights become 1 / (s^2 + tau^2)
    w1, w2 = 1 / 10e-6**2, 1 / 20e-6**2
    tau2 = 0.8 / (w1 + w2 - (w1 * w1 + w2 * w2) / (w1 + w2))
    v1, v2 = 1 / (10e-6**2 + tau2), 1 / (20e-6**2 + tau2)
    assert got.chi2_per_dof == pytest.approx(1.8)
    assert got.spread_s == pytest.approx(math.sqrt(tau2))
    assert got.lag_s == pytest.approx((100e-6 * v1 + 130e-6 * v2) / (v1 + v2))
    assert got.standard_error_s == pytest.approx(1 / math.sqrt(v1 + v2))
    assert got.std_s == pytest.approx(math.hypot(got.standard_error_s, got.spread_s))
    assert got.fits == 2 and got.left_out == 0


def test_the_pool_leaves_out_a_fit_far_outside_the_rest():
    pool = LagPool()
    for lag in (100e-6, 104e-6, 98e-6, 102e-6, 101e-6):
        pool.add(_accepted(lag, 5e-6))
    pool.add(_accepted(900e-6, 5e-6))
    got = pool.estimate()
    assert got.left_out == 1 and got.fits == 5
    assert got.lag_s == pytest.approx(101e-6, abs=1e-6)
    # the last two only, as force_lag_history = 2 asks
    assert pool.estimate(last=2).fits + pool.estimate(last=2).left_out == 2


def _accepted(lag: float, std: float = 1e-5):
    from legdrop_analysis.alignment import LagFit

    return LagFit(lag, std, 0.4, 4.0, 0.05, 50, True)


# -- in the analysis -------------------------------------------------------------


def _campaign(setup: str, mode: str = "free", trials: int = 4, seed: int = 11):
    run = simulate_campaign(
        setup, mode, trials=trials, height_m=0.14 if mode == "free" else None, seed=seed
    )
    return run, run.encoder_table(STAMP0), run.force_table(STAMP0)


def _analysed(encoder, force, **settings):
    return _first_contacts(feed(DropAnalyser(AnalysisSettings(**settings)), encoder, force))


@pytest.mark.parametrize("setup", ["spring_only", "hydraulic_1214H"])
def test_fit_takes_out_a_lag_of_the_force_stamps(setup):
    run, encoder, force = _campaign(setup)
    lag = 400e-6
    reference = _analysed(encoder, force, setup=setup, force_alignment="none")  # no lag
    lagged = _analysed(encoder, _lagged(force, lag), setup=setup, force_alignment="none")
    aligned = _analysed(encoder, _lagged(force, lag), setup=setup, force_alignment="fit")
    assert len(reference) == len(lagged) == len(aligned) == len(run.drops)
    e_ref = np.array([r.figures["e_effective_j"] for r in reference])
    e_lagged = np.array([r.figures["e_effective_j"] for r in lagged])
    e_aligned = np.array([r.figures["e_effective_j"] for r in aligned])
    applied = np.array([r.figures["force_lag_s"] for r in aligned])
    # 0.4 ms of lag moves a loop by several percent (spring_only by tens) ...
    assert np.all(np.abs(e_lagged / e_ref - 1) > 0.04)
    # ... the fit finds it to tens of microseconds, and the energies come back
    np.testing.assert_allclose(applied, lag, atol=80e-6)
    # (once ten fits agree, only one contact in ten is fitted)
    own = np.array([r.figures["force_lag_fit_s"] for r in aligned])
    own = own[own != None].astype(float)  # noqa: E711 - the figures' None
    assert len(own) >= 2
    np.testing.assert_allclose(own, lag, atol=100e-6)
    np.testing.assert_allclose(e_aligned, e_ref, rtol=0.03)
    # The pooled lag is one value for the recording, with its stated standard
    # uncertainty: it is within three of them of the lag put on, and the
    # energies' mean within what that uncertainty moves them by (the loops'
    # sensitivity to the lag measured here, from the drops with it left in).
    std = np.array([r.figures["force_lag_std_s"] for r in aligned])
    assert np.all(np.abs(applied - lag) <= 3 * std + 5e-6), (applied - lag, std)
    sensitivity = np.abs(e_lagged / e_ref - 1) / lag  # per second of lag
    allowed = 3 * float(np.mean(sensitivity * std)) + 0.002
    assert abs(np.mean(e_aligned / e_ref - 1)) < min(allowed, 0.03)
    assert all(r.figures["force_lag_from"].startswith("fit: ") for r in aligned)


def test_fixed_moves_every_force_stamp_by_the_lag_given():
    _, encoder, force = _campaign("hydraulic_1214H", trials=2)
    lag = -250e-6
    reference = _analysed(encoder, force, setup="hydraulic_1214H", force_alignment="none")
    fixed = _analysed(
        encoder, _lagged(force, lag), setup="hydraulic_1214H",
        force_alignment="fixed", force_lag_s=lag,
    )  # fmt: skip
    assert len(fixed) == len(reference) == 2
    for a, b in zip(fixed, reference, strict=True):
        assert a.figures["force_lag_s"] == lag and a.figures["force_lag_from"] == "fixed"
        # (the stamps near 1.7e9 s carry 0.24 us steps: the shift and back rounds)
        assert a.figures["e_effective_j"] == pytest.approx(b.figures["e_effective_j"], rel=1e-4)
        assert a.figures["t_touch_down_s"] == pytest.approx(b.figures["t_touch_down_s"], abs=1e-6)


def test_slow_drops_take_the_lag_of_the_free_drops_before_them():
    _, enc_free, frc_free = _campaign("hydraulic_1214H", trials=2)
    _, enc_slow, frc_slow = _campaign("hydraulic_1214H", "slow", trials=1, seed=12)
    shift = enc_free[-1, STAMP] - enc_slow[0, STAMP] + 1.0
    enc_slow = enc_slow.copy()
    frc_slow = frc_slow.copy()
    enc_slow[:, STAMP] += shift
    frc_slow[:, STAMP] += shift
    enc_slow[:, 0] += enc_free[-1, 0] + 1
    frc_slow[:, 0] += frc_free[-1, 0] + 1
    lag = 300e-6
    analyser = DropAnalyser(AnalysisSettings(setup="hydraulic_1214H", force_alignment="fit"))
    results = feed(
        analyser,
        np.concatenate((enc_free, enc_slow)),
        _lagged(np.concatenate((frc_free, frc_slow)), lag),
    )
    contacts = [r for r in results if r.loop is not None]
    modes = [r.figures["mode"] for r in _first_contacts(results)]
    assert modes == ["free", "free", "slow"]
    slow, before = contacts[-1], contacts[-2]  # the press, the free drops' last bounce
    # a press has no lag to fit: its fit is refused, or not made (the pool
    # already holds enough free contacts' fits)
    assert slow.figures["force_lag_fit_refused"] or slow.figures["force_lag_fit_s"] is None
    # the running median of the free contacts' fits, unchanged by the press
    assert slow.figures["force_lag_s"] == before.figures["force_lag_s"]
    assert slow.figures["force_lag_s"] == pytest.approx(lag, abs=60e-6)


def test_live_batches_and_a_whole_recording_give_the_same_lag_and_energies():
    _, encoder, force = _campaign("diaphragm", trials=2)
    force = _lagged(force, 350e-6)
    results = []
    for period in (0.01, 0.037):
        analyser = DropAnalyser(AnalysisSettings(setup="diaphragm", force_alignment="fit"))
        results.append(_first_contacts(feed(analyser, encoder, force, period_s=period)))
    for a, b in zip(*results, strict=True):
        assert a.figures["force_lag_s"] == b.figures["force_lag_s"]
        assert a.figures["e_effective_j"] == pytest.approx(b.figures["e_effective_j"], abs=1e-9)


def test_bad_alignment_settings_are_named():
    with pytest.raises(SettingsError, match="force_alignment"):
        AnalysisSettings(force_alignment="auto")
    with pytest.raises(SettingsError, match="force_lag_s"):
        AnalysisSettings(force_lag_s=0.5)
    with pytest.raises(SettingsError, match="force_lag_history"):
        AnalysisSettings(force_lag_history=-1)


def test_the_node_parameters_reach_the_settings():
    from legdrop_analysis.analysis_node import _PARAMETERS

    values = {name: default for name, (default, _, _) in _PARAMETERS.items()}
    values.update(force_alignment="fixed", force_lag_s=-3e-4, force_lag_history=7)
    settings = settings_from_parameters(values)
    assert settings.force_alignment == "fixed"
    assert settings.force_lag_s == -3e-4
    assert settings.force_lag_history == 7
    values["force_alignment"] = "sometimes"
    with pytest.raises(SettingsError, match="force_alignment"):
        settings_from_parameters(values)


def test_the_lag_reaches_the_drop_message_and_reads_back():
    from legdrop_analysis.drop_messages import drop_message, figures_of, to_rclpy

    _, encoder, force = _campaign("hydraulic_1214H", trials=1)
    (result,) = _analysed(encoder, _lagged(force, 200e-6), setup="hydraulic_1214H",
                          force_alignment="fit")  # fmt: skip
    back = figures_of(to_rclpy(drop_message(result)))
    # written to 1 us, 0.1 us and 0.01 g (docs/analysis.md, "Digits")
    for key, step in (("force_lag_s", 1e-6), ("force_lag_fit_s", 1e-6),
                      ("force_lag_fit_std_s", 1e-7), ("force_lag_fit_mass_kg", 1e-5)):  # fmt: skip
        assert abs(back[key] - result.figures[key]) <= step / 2 + 1e-15, key
    assert back["force_lag_from"] == "fit: 1 contact(s) pooled"
    assert back["encoder_clock_from"] == result.figures["encoder_clock_from"]
    # one contact: the pooled lag is its own fit, with its standard error
    assert result.figures["force_lag_std_s"] == pytest.approx(
        result.figures["force_lag_fit_std_s"], rel=1e-9
    )
    assert back["force_lag_fit_refused"] is None
    assert result.as_dict()["force_lag_s"] == result.figures["force_lag_s"]
