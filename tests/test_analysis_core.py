"""The analysis core on cases whose answers are known without the code under test."""

from __future__ import annotations

import math

import numpy as np
import pytest
from analytic_drops import (
    L0,
    G,
    Leg,
    Sensors,
    drop_sequence,
    feed,
    sample,
    slow_cut_truth,
    slow_press_sequence,
)

from legdrop_analysis.composition import compose, cut_loop
from legdrop_analysis.damper import fit_damper
from legdrop_analysis.envelopes import envelope, loop_envelope, time_envelope
from legdrop_analysis.filters import (
    STUDY,
    FilterError,
    FilterSpans,
    moving_average,
    moving_average_segments,
    preset,
)
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser, SettingsError
from legdrop_analysis.touch_down import force_rise_start, force_zero_crossing, locate_onset
from legdrop_analysis.work_loop import compute_work_loop
from legdrop_daq.contract import Condition, EncoderFlag, ForceFlag

STAMP0 = Sensors().stamp0
NOISE_FREE = Sensors(encoder_noise_m=0, encoder_lsb_m=0, force_noise_n=0, force_lsb_n=0)


# ------------------------------------------------------------------- filters


def test_moving_average_shrinks_symmetrically_at_the_ends():
    x = np.array([1.0, 2.0, 3.0, 10.0, 0.0])
    # span 3: ends unfiltered, inside the mean of three (by hand)
    assert moving_average(x, 3) == pytest.approx([1, 2, 5, 13 / 3, 0])
    # span 5: the middle sample averages all five, its neighbours three
    assert moving_average(x, 5) == pytest.approx([1, 2, 16 / 5, 13 / 3, 0])


def test_moving_average_keeps_a_straight_line_also_at_the_ends():
    x = 0.3 + 0.01 * np.arange(50)
    for span in (1, 3, 35, 200):
        assert moving_average(x, span) == pytest.approx(x, abs=1e-15)


def test_even_span_is_taken_as_the_odd_span_below_it():
    x = np.random.default_rng(0).normal(size=40)
    assert np.array_equal(moving_average(x, 4), moving_average(x, 3))


def test_segments_are_filtered_on_their_own_so_a_step_is_not_smeared():
    x = np.r_[np.zeros(10), np.full(10, 20.0)]
    whole = moving_average(x, 5)
    split = moving_average_segments(x, 5, [10])
    assert whole[9] == pytest.approx(8.0)  # the step leaks into the flight
    assert np.array_equal(split, x)


def test_filter_settings_are_checked():
    assert moving_average(np.array([]), 5).size == 0
    with pytest.raises(FilterError):
        moving_average(np.ones(3), 0)
    with pytest.raises(FilterError):
        FilterSpans(encoder=0, force=3)
    assert preset("study") == STUDY == FilterSpans(35, 200)
    with pytest.raises(FilterError, match="unknown filter preset"):
        preset("matlab")


# ------------------------------------------------------ touch-down, lift-off


@pytest.mark.parametrize("phase", [0.0, 0.21, 0.5, 0.77, 0.999])
def test_onset_of_a_step_in_acceleration_is_located_between_samples(phase):
    # Constant-acceleration flight, then a +49 m/s^2 step (20 N on 0.408 kg).
    dt = 1 / 8000
    t_td = 1.7e9 + 0.05 + phase * dt
    t = 1.7e9 + np.arange(0, 0.1, dt)
    u = np.clip(t - t_td, 0, None)
    y = 0.30 - 1.66 * (t - t_td) - 0.5 * G * (t - t_td) ** 2 + 0.5 * 49.0 * u**2 + 3000 * u**3 / 6
    onset = locate_onset(t, y, t_td - 0.0021, t_td + 0.0007)
    assert onset.t == pytest.approx(t_td, abs=1e-6)
    assert onset.v == pytest.approx(-1.66 - G * 0.0, abs=1e-4)
    assert onset.y == pytest.approx(0.30, abs=1e-8)
    assert onset.accel_flight == pytest.approx(-G, rel=1e-4)
    assert onset.accel_step == pytest.approx(49.0, rel=1e-3)


def test_onset_with_too_few_samples_says_so():
    from legdrop_analysis.touch_down import OnsetError

    t = 1.7e9 + np.arange(5) / 8000
    with pytest.raises(OnsetError, match="too few position samples"):
        locate_onset(t, np.zeros(5), t[1], t[2])


def test_force_zero_crossing_of_a_falling_line():
    t = np.array([0.0, 0.001, 0.002])
    assert force_zero_crossing(t, 6.0 - 3000.0 * t) == pytest.approx(0.002)
    assert force_zero_crossing(t, np.array([1.0, 1.0, 1.0])) == 0.002


@pytest.mark.parametrize("start", [0.0001, 0.0005, 0.00099])
def test_force_rising_from_zero_between_samples_is_traced_back_to_its_start(start):
    t = np.array([0.001, 0.002, 0.003])  # the sample before is at 0
    line = 8000.0 * (t - start)
    assert force_rise_start(t, line, 0.0) == pytest.approx(start, abs=1e-12)
    parabola = 9000.0 * (t - start) - 1.5e6 * (t - start) ** 2  # an impact pulse's rise
    assert force_rise_start(t, parabola, 0.0) == pytest.approx(start, abs=1e-12)
    # a force that steps at touch-down (a damper) extrapolates to zero before
    # the last flight sample: no start in the interval
    assert force_rise_start(t, 20.0 + 2000.0 * (t - start), 0.0) is None
    # two samples: the line
    assert force_rise_start(t[:2], line[:2], 0.0) == pytest.approx(start, abs=1e-12)


# --------------------------------------------------------- work-loop energies


def _loop_samples(c_of_t, f_of_t, t_end, enc_phase, force_phase):
    te = enc_phase + np.arange(-0.01, t_end + 0.01, 1 / 8000)
    tf = force_phase + np.arange(-0.01, t_end + 0.01, 1 / 1000)
    return te, L0 - c_of_t(te), tf, f_of_t(tf)


def _rectangle(f1, f2, cmax):
    """c rises at 1 m/s to cmax and dwells 8 ms, while F changes from f1 to
    f2 in the middle of the dwell; c returns to 0 at F = f2 and dwells 8 ms
    while F falls to 0 at lift-off: the area is (f1 - f2) cmax exactly. (F
    is constant wherever c bends, by more than the filter windows, so
    sampling and smoothing both lose nothing.)"""
    t1 = cmax
    t2 = t1 + 0.008
    t3 = t2 + cmax
    t4 = t3 + 0.008

    def c(t):
        return np.interp(t, [0, t1, t2, t3, t4], [0, cmax, cmax, 0, 0], left=0, right=0)

    def f(t):
        inside = (t > 0) & (t < t4)
        knots = [0, t1 + 0.003, t1 + 0.005, t3 + 0.003, t4]
        return np.where(inside, np.interp(t, knots, [f1, f1, f2, f2, 0]), 0.0)

    return c, f, t4


@pytest.mark.parametrize("force_phase", [0.0001, 0.00025, 0.0005, 0.00075, 0.00099])
def test_rectangular_loop_with_a_step_anywhere_between_force_samples_gives_its_area(
    force_phase,
):
    f1, f2, cmax = 20.0, 5.0, 0.02
    c, f, t_end = _rectangle(f1, f2, cmax)
    te, ye, tf, ff = _loop_samples(c, f, t_end, 0.3 / 8000, force_phase)
    exact = (f1 - f2) * cmax  # 0.3 J
    for spans in ((1, 1), (9, 3)):
        loop = compute_work_loop(
            te,
            ye,
            tf,
            ff,
            t_touch_down=0.0,
            y_touch_down=L0,
            t_end=t_end,
            lifted_off=True,
            encoder_span=spans[0],
            force_span=spans[1],
        )
        assert loop.e_effective_j == pytest.approx(exact, abs=1e-9)
        assert loop.e_loading_j == pytest.approx(f1 * cmax, abs=1e-6)
        assert loop.e_return_j == pytest.approx(f2 * cmax, abs=1e-6)
        assert loop.force_touch_down_n == pytest.approx(f1)
    # The plain trapezoid from the last zero sample to the first contact
    # sample errs by up to F_step * v * dt / 2 = 10 mJ here.
    inside = (tf >= tf[tf < 0][-1]) & (tf <= t_end)
    naive = np.sum(0.5 * (ff[inside][1:] + ff[inside][:-1]) * np.diff(c(tf[inside])))
    assert abs(naive - exact) > 1e-4 or force_phase == 0.001


def test_triangular_loop_gives_its_area():
    # Load along F = K c to (C, K C), dwell, unload along a line to (c_lo, 0).
    k_lin, cmax, c_lo = 1000.0, 0.02, 0.005
    t1, t2 = cmax, cmax + 0.004
    t3 = t2 + (cmax - c_lo)
    # (F follows c exactly, so the corners of c cost nothing)

    def c(t):
        return np.interp(t, [0, t1, t2, t3], [0, cmax, cmax, c_lo], left=0, right=c_lo)

    def f(t):
        cc = c(t)
        load = t <= t2
        unload = k_lin * cmax * (cc - c_lo) / (cmax - c_lo)
        return np.where((t > 0) & (t < t3), np.where(load, k_lin * cc, unload), 0.0)

    # corners on sample times of both streams: piecewise-linear signals
    # sampled at their corners are reconstructed exactly
    te, ye, tf, ff = _loop_samples(c, f, t3, 0.0, 0.0)
    loop = compute_work_loop(
        te,
        ye,
        tf,
        ff,
        t_touch_down=0.0,
        y_touch_down=L0,
        t_end=t3,
        lifted_off=True,
        encoder_span=1,
        force_span=1,
    )
    assert loop.e_effective_j == pytest.approx(0.5 * c_lo * k_lin * cmax, abs=1e-9)
    assert loop.max_compression_m == pytest.approx(cmax, abs=1e-9)
    assert loop.compression_end_m == pytest.approx(c_lo, abs=1e-9)


def _analyse(leg, sensors=NOISE_FREE, seed=1, settings=None, slow=False, **seq_kw):
    seq = slow_press_sequence(leg, **seq_kw) if slow else drop_sequence(leg, **seq_kw)
    rng = np.random.default_rng(seed)
    s = Sensors(**sensors.__dict__)
    s.encoder_phase_s = rng.uniform(0, 1 / 8000)
    s.force_phase_s = rng.uniform(0, 1e-3)
    encoder, force = sample(seq, s, rng)
    analyser = DropAnalyser(settings or AnalysisSettings())
    return seq, feed(analyser, encoder, force), analyser, (encoder, force)


def test_lossless_spring_loop_gives_zero():
    seq, results, _, _ = _analyse(Leg(k=2000.0), drops=2, bounces=1)
    assert len(results) == len(seq.truths) == 4
    for r, truth in zip(results, seq.truths, strict=True):
        assert truth.energy == pytest.approx(0.0, abs=1e-12)
        assert r.figures["e_loading_j"] == pytest.approx(truth.e_loading, rel=0.01)
        # 1.5 mJ of a loading work of ~660 mJ (0.2 %). The encoder's 10.4 kHz
        # internal clock is found to +-4.8 us, sometimes one 9.6 us interval
        # off (see estimate_internal_phase), and the loop shifts by 0.07 mJ
        # per microsecond of misalignment; without the internal clock found
        # the same loop is 7 mJ off.
        assert abs(r.figures["e_effective_j"]) < 1.5e-3


@pytest.mark.parametrize(
    "leg",
    [Leg(k=2000.0, f0=1.5), Leg(k=2000.0, d=10.0, f0=1.5), Leg(k=2000.0, d=30.0, f0=0.5)],
    ids=["coulomb", "viscous+coulomb", "strong viscous"],
)
def test_energies_of_closed_form_drops_match_the_energy_balance(leg):
    # spans 1 and the stamps as they are: the integration itself (the
    # filters' bias and the lag fit are judged elsewhere)
    settings = AnalysisSettings(encoder_span=1, force_span=1, force_alignment="none")
    seq, results, _, _ = _analyse(leg, drops=2, bounces=1, settings=settings)
    assert [(r.index, r.bounce) for r in results] == [(1, 0), (1, 1), (2, 0), (2, 1)]
    for r, truth in zip(results, seq.truths, strict=True):
        f = r.figures
        assert r.warnings == []
        assert f["lifted_off"] and f["mode"] == "free"
        assert f["e_effective_j"] == pytest.approx(truth.energy, rel=0.006)
        assert f["e_loading_j"] - f["e_return_j"] == pytest.approx(f["e_effective_j"], abs=1e-12)
        assert f["t_touch_down_s"] - STAMP0 == pytest.approx(truth.t_td, abs=5e-5)
        assert f["t_lift_off_s"] - STAMP0 == pytest.approx(truth.t_lo, abs=5e-5)
        assert f["touch_down_speed_mps"] == pytest.approx(truth.v_td, rel=1e-3)
        assert f["lift_off_speed_mps"] == pytest.approx(truth.v_lo, rel=1e-2)
        assert f["max_compression_m"] == pytest.approx(truth.c_max, abs=5e-5)
        assert f["peak_force_n"] == pytest.approx(truth.peak_force, rel=0.01)
        assert f["peak_force_bw"] == pytest.approx(truth.peak_force / (0.408 * G), rel=0.01)
        assert f["impulse_n_s"] == pytest.approx(truth.impulse, rel=0.005)
        assert f["contact_time_s"] == pytest.approx(truth.t_lo - truth.t_td, abs=5e-5)


def test_energies_with_sensor_noise_and_quantisation_stay_within_one_percent():
    leg = Leg(k=2000.0, d=10.0, f0=1.5)
    seq, results, analyser, _ = _analyse(leg, sensors=Sensors(), drops=4, bounces=0, seed=5)
    assert analyser.noise_rms_n == pytest.approx(0.05, rel=0.5)
    for r, truth in zip(results, seq.truths, strict=True):
        assert r.figures["e_effective_j"] == pytest.approx(truth.energy, rel=0.01)


# ----------------------------------------------------------------- segmentation


def test_results_do_not_depend_on_batch_boundaries_or_interleaving():
    leg = Leg(k=2000.0, d=10.0, f0=1.5)
    _, reference, _, (encoder, force) = _analyse(leg, sensors=Sensors(), drops=2, bounces=1)
    for period in (0.003, 0.05):
        other = feed(DropAnalyser(AnalysisSettings()), encoder, force, period_s=period)
        assert [r.as_dict() for r in other] == [r.as_dict() for r in reference]
    # all the encoder first, then all the force
    analyser = DropAnalyser(AnalysisSettings())
    late = analyser.add_encoder(encoder) + analyser.add_force(force) + analyser.finish()
    assert [r.as_dict() for r in late] == [r.as_dict() for r in reference]


def test_chatter_is_not_a_contact_and_a_dip_does_not_split_one():
    leg = Leg(k=2000.0, f0=1.5)
    seq = drop_sequence(leg, drops=1, bounces=0)
    encoder, force = sample(seq, NOISE_FREE)
    t = force[:, 1] - STAMP0
    truth = seq.truths[0]
    # a 2 ms spike during the hold before the drop, and a 2 ms dip to zero mid-contact
    force[(t > 0.1) & (t < 0.102), 2] = 5.0
    mid = truth.t_td + 0.3 * (truth.t_lo - truth.t_td)
    force[(t > mid) & (t < mid + 0.002), 2] = 0.0
    analyser = DropAnalyser(AnalysisSettings())
    results = feed(analyser, encoder, force)
    assert len(results) == 1
    assert analyser.chatter == 1
    # (the positions are timed to within the encoder clock's phase: up to
    # sqrt(3) of its standard uncertainty)
    clock = math.sqrt(3) * results[0].figures["encoder_clock_phase_std_s"]
    assert results[0].figures["t_touch_down_s"] - STAMP0 == pytest.approx(
        truth.t_td, abs=3e-5 + clock
    )


def test_no_lift_off_reports_the_loading_work_and_no_loop_area():
    leg = Leg(k=500.0, d=40.0, f0=4.5)
    seq, results, _, _ = _analyse(leg, drops=1, bounces=0)
    truth = seq.truths[0]
    assert not truth.lifted_off
    assert len(results) == 1
    r = results[0].as_dict()
    assert r["lifted_off"] is False
    assert r["e_effective_j"] is None and r["e_return_j"] is None
    assert r["contact_time_s"] is None
    assert r["e_loading_j"] == pytest.approx(truth.e_loading, rel=0.005)
    assert r["level"] == "WARN" and "no lift-off" in r["message"]


def test_slow_drop_is_told_from_its_touch_down_speed_and_gives_its_loop():
    leg = Leg(k=2000.0, f0=1.5)
    seq, results, _, _ = _analyse(leg, slow=True, presses=1, speed=0.02)
    (r,) = results
    truth = seq.truths[0]
    assert r.figures["mode"] == "slow"
    assert r.figures["touch_down_speed_mps"] == pytest.approx(0.02, rel=0.02)
    assert r.figures["e_effective_j"] == pytest.approx(truth.energy, abs=2e-4)
    assert r.figures["max_compression_m"] == pytest.approx(truth.c_max, abs=1e-4)


def test_gaps_duplicates_and_flagged_samples_are_counted_and_attached_to_the_drop():
    leg = Leg(k=2000.0, d=10.0, f0=1.5)
    seq = drop_sequence(leg, drops=2, bounces=0)
    encoder, force = sample(seq, NOISE_FREE)
    truth = seq.truths[0]
    te, tf = encoder[:, 1] - STAMP0, force[:, 1] - STAMP0
    in_contact_e = np.flatnonzero((te > truth.t_td + 0.01) & (te < truth.t_td + 0.02))
    in_contact_f = np.flatnonzero((tf > truth.t_td + 0.01) & (tf < truth.t_lo - 0.01))
    encoder = np.delete(encoder, in_contact_e[:5], axis=0)  # a gap of 5
    encoder[in_contact_e[20], 3] = float(EncoderFlag.PARITY_ERROR)
    encoder[in_contact_e[20], 2] = np.nan  # a parity error carries no position
    # a late read keeps its position and stamp: counted by the health, used
    encoder[in_contact_e[30], 3] = float(EncoderFlag.LATE)
    force[in_contact_f[3], 3] = float(ForceFlag.SATURATED)
    force = np.insert(force, in_contact_f[8], force[in_contact_f[8]], axis=0)  # a duplicate
    analyser = DropAnalyser(AnalysisSettings())
    results = feed(analyser, encoder, force)
    first, second = (r.as_dict() for r in results)
    assert first["encoder_gaps"] == 1 and first["encoder_missing"] == 5
    assert first["encoder_flagged"] == 1 and first["force_flagged"] == 1
    assert first["level"] == "WARN" and "samples lost" in first["message"]
    assert second["level"] == "OK"
    assert analyser.force.health.duplicates == 1
    assert analyser.encoder.health.flagged == 2
    # the energies survive a few missing samples
    assert first["e_effective_j"] == pytest.approx(truth.energy, rel=0.005)


def test_a_jump_back_in_time_resets_the_analysis_with_a_note():
    leg = Leg(k=2000.0, d=10.0, f0=1.5)
    _, _, _, (encoder, force) = _analyse(leg, drops=1, bounces=0)
    analyser = DropAnalyser(AnalysisSettings())
    results = feed(analyser, encoder, force)
    results2 = feed(analyser, encoder, force)  # a looped replay
    assert analyser.resets == 1
    assert "jumped back" in analyser.notes[0]
    assert len(results) == len(results2) == 1
    assert results2[0].index == 2  # drop numbers go on
    assert results2[0].figures["e_effective_j"] == results[0].figures["e_effective_j"]


def test_setup_comes_from_the_condition_unless_a_setting_overrides_it():
    leg = Leg(k=2000.0, d=10.0, f0=1.5)
    seq = drop_sequence(leg, drops=1, bounces=0)
    encoder, force = sample(seq, NOISE_FREE)
    analyser = DropAnalyser(AnalysisSettings())
    analyser.set_condition(
        Condition(setup="hydraulic_1214H", drop="free", mass_kg=0.5, height_m=0.14, orifice="2")
    )
    r = feed(analyser, encoder, force)[0].as_dict()
    assert (r["setup"], r["orifice"], r["mass_kg"]) == ("hydraulic_1214H", "2", 0.5)
    assert r["peak_force_bw"] == pytest.approx(r["peak_force_n"] / (0.5 * G))
    analyser = DropAnalyser(AnalysisSettings(setup="bench_b", mode="slow"))
    r = feed(analyser, encoder, force)[0].as_dict()
    assert (r["setup"], r["mode"]) == ("bench_b", "slow")


def test_settings_out_of_range_are_refused_with_their_name():
    with pytest.raises(SettingsError, match="mass_kg"):
        AnalysisSettings(mass_kg=0)
    with pytest.raises(SettingsError, match="mode"):
        AnalysisSettings(mode="fast")
    with pytest.raises(SettingsError, match="release_fraction"):
        AnalysisSettings(release_fraction=1.5)


# --------------------------------------------------- composition, envelopes


def test_cut_loop_of_a_hand_built_loop():
    # loading F = 10 + 1000 c up to 0.03, unloading F = 1000 c - 10 from 0.03 to 0.01
    c_load = np.linspace(0, 0.03, 31)
    c_un = np.linspace(0.03, 0.01, 21)
    c = np.r_[c_load, c_un]
    f = np.r_[10 + 1000 * c_load, 1000 * c_un - 10]
    # cut at 0.02: loading 0..0.02 and unloading 0.02..0.01
    expected = (10 * 0.02 + 500 * 0.02**2) - (500 * (0.02**2 - 0.01**2) - 10 * 0.01)
    assert cut_loop(c, f, 0.02) == pytest.approx(expected, abs=1e-12)
    assert cut_loop(c, f, 0.031) is None


def test_composition_recovers_friction_and_viscous_losses_of_closed_form_drops():
    spring = Leg(k=2000.0, f0=1.5)
    damper = Leg(k=2000.0, d=10.0, f0=1.5)
    speed = 0.01
    results = []
    truths = {}
    for name, leg in (("spring_only", spring), ("hydraulic", damper)):
        settings = AnalysisSettings(setup=name)
        free_seq, free, _, _ = _analyse(
            leg, sensors=Sensors(), drops=3, bounces=0, settings=settings
        )
        _, slow, _, _ = _analyse(
            leg,
            sensors=Sensors(),
            slow=True,
            presses=2,
            depth=0.03,
            speed=speed,
            settings=settings,
            seed=2,
        )
        assert [r.figures["mode"] for r in free + slow] == ["free"] * 3 + ["slow"] * 2
        results += free + slow
        truths[name] = free_seq.truths[0]
    rows = {row.setup: row for row in compose(results)}
    for name, leg in (("spring_only", spring), ("hydraulic", damper)):
        row, truth = rows[name], truths[name]
        assert row.e_effective.n == 3 and row.e_cfriction.n == 2
        assert row.c_star_m == pytest.approx(truth.c_max, abs=3e-4)
        # the cut slow loop, in closed form at the measured c*
        cut = slow_cut_truth(leg, row.c_star_m, speed)
        assert row.e_cfriction.mean == pytest.approx(cut, abs=3e-4)
        assert row.e_effective.mean == pytest.approx(truth.energy, rel=0.01)
    # Without a damper the cut loop is the free drop's friction loss: F0
    # along the path plus the spring energy friction leaves in the leg.
    truth = truths["spring_only"]
    friction = spring.f0 * (2 * truth.c_max - truth.c_lo) + 0.5 * spring.k * truth.c_lo**2
    assert rows["spring_only"].e_cfriction.mean == pytest.approx(friction, abs=2e-3)
    assert rows["spring_only"].e_impact.mean == pytest.approx(0.0, abs=2e-3)  # no foot mass
    assert rows["spring_only"].e_viscous.mean == 0.0
    # the damper's viscous loss, less what it also dissipates at the slow speed
    viscous = truths["hydraulic"].energy - slow_cut_truth(damper, truths["hydraulic"].c_max, speed)
    assert rows["hydraulic"].e_viscous.mean == pytest.approx(viscous, abs=3e-3)
    assert rows["hydraulic"].e_viscous.std > 0


def test_a_slow_drop_short_of_c_star_is_left_out_with_a_warning():
    leg = Leg(k=2000.0, f0=1.5)
    _, free, _, _ = _analyse(leg, drops=1, bounces=0)
    _, slow, _, _ = _analyse(leg, slow=True, presses=1, depth=0.01, speed=0.02)
    (row,) = compose(free + slow)
    assert row.e_cfriction.n == 0
    assert "less than c*" in row.warnings[0]


def test_envelope_of_shifted_curves_has_their_mean_and_spread():
    x = np.linspace(0, 1, 50)
    curves = [(x + 0.01 * d, 2 * x + d) for d in (-1.0, 0.0, 1.0)]
    env = envelope(curves, points=20)
    assert env.grid[0] == pytest.approx(0.01) and env.grid[-1] == pytest.approx(0.99)
    assert env.mean == pytest.approx(2 * env.grid)
    # at a grid point the curves are 2 g + 0.98 d
    assert env.std == pytest.approx(np.full(20, 0.98))
    assert env.n == 3


def test_loop_and_time_envelopes_of_repeated_drops():
    _, results, _, _ = _analyse(
        Leg(k=2000.0, d=10.0, f0=1.5), sensors=Sensors(), drops=3, bounces=0
    )
    loops = [r.loop for r in results]
    loading, unloading = loop_envelope(loops)
    assert loading.n == 3 and loading.grid[0] == pytest.approx(0.0, abs=1e-4)
    assert np.median(loading.std) < 0.2  # the same drop three times, with noise
    assert np.all(loading.mean[-10:] > unloading.mean[-10:])  # loading above unloading
    env = time_envelope(loops)
    assert env.mean.max() == pytest.approx(max(lp.peak_force_n for lp in loops), rel=0.02)


def test_damper_rate_is_recovered_on_the_settling_slope():
    # Damper alone: the force rises to its peak in 24 ms (compliance), then
    # settles along F = b v + f_c as the piston slows down.
    b, f_c, t_peak, v0, tau = 150.0, 2.0, 0.024, 1.0, 0.05

    def speed(t):
        return np.where(t < t_peak, v0, v0 * np.exp(-(t - t_peak) / tau))

    def c_of_t(t):
        tt = np.clip(t, 0, None)
        return np.where(
            tt < t_peak, v0 * tt, v0 * t_peak + v0 * tau * (1 - np.exp(-(tt - t_peak) / tau))
        )

    def f_of_t(t):
        peak = b * v0 + f_c
        return np.where(t <= 0, 0.0, np.where(t < t_peak, peak * t / t_peak, b * speed(t) + f_c))

    t_end = t_peak + 3 * tau
    te, ye, tf, ff = _loop_samples(c_of_t, f_of_t, t_end, 0.0, 0.0004)
    loop = compute_work_loop(
        te,
        ye,
        tf,
        ff,
        t_touch_down=0.0,
        y_touch_down=L0,
        t_end=t_end,
        lifted_off=False,
        encoder_span=1,
        force_span=1,
    )
    fit = fit_damper(loop)
    assert fit.rate_nspm == pytest.approx(b, rel=0.01)
    assert fit.offset_n == pytest.approx(f_c, abs=0.2)
    assert fit.time_to_peak_s == pytest.approx(t_peak, abs=1e-3)
    assert fit.e_dissipated_j == loop.e_loading_j
