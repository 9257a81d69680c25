"""The energies' uncertainty, term by term, against closed forms and Monte Carlo.

Each term of legdrop_analysis.uncertainty is checked on data it did not
make: the loop's linear weights against finite differences of the loop
itself; the force-noise term against the scatter of the same analytic drop
(tests/analytic_drops.py) analysed again with fresh noise; the onset time's
uncertainty against the scatter of the onset fit over fresh encoder noise;
the sampling term against the trapezoid's error over random sampling phases
of a pulse in closed form; the force zero against the mean of quantised
readings. The pooled checks over many drops (RMS of error / uncertainty)
are tests/test_unmodelled_benches.py's and bench/unmodelled_accuracy.py's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, contact_arrays, drop_sequence, feed, sample

from legdrop_analysis.alignment import LagFitSettings
from legdrop_analysis.composition import Stat, compose, shared_lag_part
from legdrop_analysis.drop_result import DropResult
from legdrop_analysis.filters import moving_average
from legdrop_analysis.loop_energies import LoopEnergies
from legdrop_analysis.loop_weights import loop_weights, moving_average_transpose
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser
from legdrop_analysis.touch_down import locate_onset, onset_time_std
from legdrop_analysis.uncertainty import (
    FIGURES,
    KINK_SPREAD,
    exact_time_step,
    measure_force_zero,
    reading_step,
    sampling_covariance,
    slope,
)
from legdrop_analysis.work_loop import compute_work_loop


@pytest.mark.parametrize(("lifted", "f_td"), [(True, None), (True, 0.0), (False, None)])
def test_loop_energies_are_the_loops_own_for_moved_ends_and_stamps(lifted, f_td):
    """The uncertainty's finite differences: LoopEnergies gives compute_work_loop's
    energies to the bit, with touch-down, the end and either stream's stamps
    moved (by steps that move samples across the ends too), at epoch stamps."""
    te, ye, tf, ff = contact_arrays()
    te, tf = te + 1.7e9, tf + 1.7e9
    fixed = dict(lifted_off=lifted, encoder_span=9, force_span=3, force_touch_down=f_td)
    fast = LoopEnergies(ye, ff, te=te, tf=tf, **fixed)
    for h in (0.0, 2e-6, -2e-6, 1e-4, -3e-4):
        for te_, tf_, t_td, t_end in (
            (te, tf, 1.7e9 + 1e-5 + h, 1.7e9 + 0.0698),
            (te, tf, 1.7e9 + 1e-5, 1.7e9 + 0.0698 + h),
            (te + h, tf, 1.7e9 + 1e-5, 1.7e9 + 0.0698),
            (te, tf - h, 1.7e9 + 1e-5 - h, 1.7e9 + 0.0698 - h),
        ):
            loop = compute_work_loop(
                te_, ye, tf_, ff, t_touch_down=t_td, y_touch_down=0.3, t_end=t_end, **fixed
            )
            end = loop.e_effective_j if lifted else loop.e_loading_j
            got = fast(te_, tf_, t_td, 0.3, t_end)
            assert got.tolist() == [loop.e_loading_j, end]
    assert np.isnan(fast(te, tf, 1.7e9 + 0.05, 0.3, 1.7e9 + 0.04)).all()  # ends before it starts


@pytest.mark.parametrize(
    ("lifted", "f_td", "spans"),
    [(True, None, (9, 1)), (True, 0.0, (9, 3)), (False, None, (1, 1)), (True, None, (35, 5))],
)
def test_loop_weights_are_the_derivatives_of_the_loop(lifted, f_td, spans):
    te, ye, tf, ff = contact_arrays()
    kw = dict(
        t_touch_down=1e-5, y_touch_down=0.3, t_end=0.0698, lifted_off=lifted,
        encoder_span=spans[0], force_span=spans[1], force_touch_down=f_td,
    )  # fmt: skip
    w = loop_weights(te, ye, tf, ff, **kw)

    def energies(te_, ye_, ff_):
        loop = compute_work_loop(te_, ye_, tf, ff_, **kw)
        end = loop.e_effective_j if lifted else loop.e_loading_j
        return np.array([loop.e_loading_j, end])

    cols = 2 if lifted else 1  # without lift-off only the loading work is a figure
    base = energies(te, ye, ff)
    for row, j in zip(w.force, w.force_index, strict=True):
        bumped = ff.copy()
        bumped[j] += 1.0  # the loop is linear in the force: an exact difference
        assert np.allclose((energies(te, ye, bumped) - base)[:cols], row[:cols], atol=1e-12)
    scale = np.abs(w.position).max()
    for row, i in list(zip(w.position, w.position_index, strict=True))[::5]:
        bumped = ye.copy()
        bumped[i] += 1e-9  # small against the noise: mid-stance stays where it is
        d = (energies(te, bumped, ff) - base) / 1e-9
        assert np.allclose(d[:cols], row[:cols], atol=1e-6 * scale)


@pytest.mark.parametrize("span", [1, 3, 9, 35])
def test_moving_average_transpose_is_the_transpose(span):
    rng = np.random.default_rng(span)
    x, w = rng.normal(size=50), rng.normal(size=50)
    assert np.dot(moving_average(x, span), w) == pytest.approx(
        np.dot(x, moving_average_transpose(w, span)), rel=1e-12
    )


def test_kink_spread_is_the_trapezoids_error_for_a_kink_at_a_uniform_place():
    # closed form of the area between a kinked line and its chord over one
    # interval, u (h - u) s / 2 for the kink at u: its spread over u uniform
    h, s = 1e-3, 4e4
    u = (np.arange(200000) + 0.5) / 200000 * h
    area = 0.5 * u * (h - u) * s
    assert area.std() / (s * h * h) == pytest.approx(KINK_SPREAD, rel=1e-4)


def test_sampling_term_against_the_trapezoids_error_over_random_phases():
    # Piecewise-linear pulses with kinks 2 to 3 ms apart (an interval holds at
    # most one) sampled at 1 kHz from random phases, the compression moving at
    # 1.5 m/s: the spread of the trapezoid's error over the phases against
    # the term's (mean) estimate, pooled over pulses of random heights.
    rate = 1.5
    rng = np.random.default_rng(30)
    te = np.arange(-4e-3, 14e-3, 1.25e-4)
    ye = 0.3 - rate * te
    errors, estimates = [], []
    for _ in range(100):
        knot_t = np.cumsum(np.concatenate(([0.0], rng.uniform(2e-3, 3e-3, 4))))
        knot_f = np.concatenate(([0.0], rng.uniform(5.0, 40.0, 3), [0.0]))
        t_fine = np.linspace(-1e-3, 13e-3, 140001)
        truth = np.trapezoid(np.interp(t_fine, knot_t, knot_f, left=0, right=0), t_fine) * rate
        for phase in rng.uniform(0.0, 1e-3, 20):
            tf = np.arange(-3e-3, 14e-3, 1e-3) + phase
            ff = np.interp(tf, knot_t, knot_f, left=0, right=0)
            t_td = float(tf[tf < 0][-1])  # a foot's pulse starts at the last flight sample
            kw = dict(
                t_touch_down=t_td, y_touch_down=0.3 - rate * t_td, t_end=12.5e-3,
                lifted_off=True, encoder_span=1, force_span=1, force_touch_down=0.0,
            )  # fmt: skip
            loop = compute_work_loop(te, ye, tf, ff, **kw)
            errors.append(loop.e_effective_j - truth)
            cov = sampling_covariance(loop_weights(te, ye, tf, ff, **kw), pulse=True)
            estimates.append(cov[1, 1])
    rms_error = math.sqrt(np.mean(np.square(errors)))
    assert abs(np.mean(errors)) < 0.1 * rms_error  # the uniform grid is unbiased
    assert math.sqrt(np.mean(estimates)) == pytest.approx(rms_error, rel=0.15)


@pytest.mark.parametrize("end", ["touch_down", "lift_off"])
def test_sampling_term_does_not_grow_when_an_end_falls_next_to_a_force_sample(end):
    # A smooth contact force (a sine on a step) at 1 kHz, smoothed over 5
    # samples: touch-down (or lift-off) put a fraction of a microsecond before
    # a force sample joins an extrapolated value to a smoothed one, whose
    # difference over that sliver is no kink of the force. The term must be
    # what it is with the end half an interval or more away.
    rate, contact = 1.0, 0.04
    te = np.arange(-5e-3, 50e-3, 1.25e-4)
    ye = 0.3 - rate * te
    tf = np.arange(-5e-3, 50e-3, 1e-3) + 0.3e-3
    inside = (tf > 0) & (tf < contact)
    ff = np.where(inside, 60.0 * np.sin(np.pi * np.clip(tf, 0, contact) / contact) + 5.0, 0.0)

    def sigma(gap: float) -> float:
        t_td, t_end = float(tf[inside][0]) - 0.6e-3, float(tf[inside][-1]) + 0.6e-3
        if end == "touch_down":
            t_td = float(tf[inside][0]) - gap
        else:
            t_end = float(tf[inside][-1]) + 1e-3 - gap
        kw = dict(
            t_touch_down=t_td, y_touch_down=0.3 - rate * t_td, t_end=t_end, lifted_off=True,
            encoder_span=1, force_span=5, force_touch_down=None,
        )  # fmt: skip
        return math.sqrt(sampling_covariance(loop_weights(te, ye, tf, ff, **kw), pulse=False)[1, 1])

    reference = [sigma(gap) for gap in (0.5e-3, 0.7e-3, 0.9e-3)]
    for gap in (0.2e-6, 2e-6, 40e-6):
        assert sigma(gap) == pytest.approx(np.mean(reference), rel=0.25), gap


def test_force_zero_of_noise_free_readings_is_known_to_a_step_over_sqrt_12():
    step = 0.0977
    rng = np.random.default_rng(4)
    errors, stds = [], []
    for true_zero in rng.uniform(-0.5, 0.5, 300):
        flight = np.floor(np.full(40, true_zero) / step) * step  # an ADC that truncates
        contact = np.floor(rng.uniform(0, 30, 60) / step) * step
        z = measure_force_zero(flight, contact)
        # the contact readings truncate by half a step on average: the zero
        # the loop needs is the flight's truncation minus that
        errors.append(z.zero_n - (true_zero - 0.5 * step))
        stds.append(z.std_n)
    assert reading_step(contact) == pytest.approx(step, rel=1e-9)
    assert np.std(errors) == pytest.approx(step / math.sqrt(12), rel=0.1)
    assert np.allclose(stds, step / math.sqrt(12), rtol=1e-6)


def test_force_zero_of_noisy_readings_is_the_means_standard_error():
    step, sigma, n = 0.0977, 0.15, 200
    rng = np.random.default_rng(5)
    errors, stds = [], []
    for true_zero in rng.uniform(-0.5, 0.5, 300):
        flight = np.floor((true_zero + rng.normal(0, sigma, n)) / step) * step
        z = measure_force_zero(flight, flight)
        errors.append(z.zero_n - (true_zero - 0.5 * step))
        stds.append(z.std_n)
    assert np.std(errors) == pytest.approx(np.mean(stds), rel=0.15)
    per_reading = math.hypot(sigma, step / math.sqrt(12))
    assert np.mean(stds) == pytest.approx(per_reading / math.sqrt(n), rel=0.1)


def test_reading_step_of_unquantised_readings_is_negligible():
    values = np.random.default_rng(6).normal(0.0, 1.0, 500)
    assert reading_step(values) < 1e-2


def test_onset_time_std_against_the_onset_fits_scatter_over_fresh_noise():
    # a flight parabola that bends at T by a step of the acceleration (a
    # damper's), read at 8 kHz with 0.6 um noise: the fitted onsets' spread
    # against the stated uncertainty, for a sharp and a gentle bend
    rng = np.random.default_rng(7)
    t = np.arange(-0.015, 0.006, 1 / 8000) + 2e-5
    for accel_step, jerk in ((50.0, 0.0), (0.0, 2e5)):
        u = np.clip(t, 0.0, None)
        y = 0.3 - 1.66 * t - 4.905 * t * t + 0.5 * accel_step * u * u + jerk * u**3 / 6
        onsets, stds = [], []
        for _ in range(60):
            noisy = y + rng.normal(0.0, 0.6e-6, len(t))
            onset = locate_onset(t, noisy, -0.003, 0.0005, flight_s=0.01, contact_s=0.004)
            onsets.append(onset.t)
            stds.append(
                onset_time_std(t, noisy, onset.t, flight_s=0.01, contact_s=0.004, noise_m=0.6e-6)
            )
        spread = float(np.std(onsets))
        assert np.mean(stds) == pytest.approx(spread, rel=0.35), (accel_step, spread, np.mean(stds))


def analytic_results(leg: Leg, sensors: Sensors, seed: int, seq=None, **settings):
    seq = seq or drop_sequence(leg, drops=1, bounces=0)
    encoder, force = sample(seq, sensors, np.random.default_rng(seed))
    s = AnalysisSettings(**{"encoder_internal_rate_hz": 0.0, **settings})
    results = feed(DropAnalyser(s), encoder, force)
    (first,) = [r for r in results if r.bounce == 0 and r.figures["mode"] == "free"]
    return seq, first


#: a damped analytic drop (its force steps at touch-down by d v + F0, about
#: 35 N of its 42 N peak) with only force noise: the encoder exact
DAMPED = Leg(k=2000.0, d=20.0, f0=2.0)
FORCE_NOISE_ONLY = Sensors(
    force_noise_n=0.3, force_lsb_n=0.0, encoder_noise_m=0.0, encoder_lsb_m=0.0,
    encoder_internal_rate_hz=0.0,
)  # fmt: skip


def test_force_noise_term_against_monte_carlo_of_the_same_drop():
    # The same analytic drop with fresh force noise each time: E_effective's
    # scatter against the stated force-noise part (which includes lift-off
    # moving with the last samples' noise). The force stamps are the true
    # times (no lag): the lag fit, which the noise moves too, is left out so
    # that only the force-noise term is judged (the lag's is the next test's).
    energies, parts = [], []
    seq = drop_sequence(DAMPED, drops=1, bounces=0)
    for seed in range(80):
        _, r = analytic_results(DAMPED, FORCE_NOISE_ONLY, seed, seq, force_alignment="none")
        energies.append(r.figures["e_effective_j"])
        parts.append(r.figures["e_effective_u_force_noise_j"])
    assert np.std(energies, ddof=1) == pytest.approx(np.mean(parts), rel=0.25)


def test_a_lag_fit_the_noise_moved_is_not_trusted_beyond_its_error():
    # The same drop with the default settings (the force lag fitted on its
    # one contact): its 42 N force, flat after a 35 N step, tells the lag
    # only to about 0.1 ms under 0.3 N of noise, and the fits scatter that
    # much (and lean late). No drop may come out beyond 3.5 of its stated
    # uncertainty without a warning saying why.
    seq = drop_sequence(DAMPED, drops=1, bounces=0)
    truth = seq.truths[0].energy
    lags, stds, accepted = [], [], 0
    for seed in range(80):
        _, r = analytic_results(DAMPED, FORCE_NOISE_ONLY, seed, seq)
        f = r.figures
        lags.append(f["force_lag_fit_s"])
        stds.append(f["force_lag_fit_std_s"])
        if f["force_lag_fit_refused"] is None:
            # used with the error it states, and that is weak: WARN
            accepted += 1
            assert f["force_lag_s"] == f["force_lag_fit_s"], f["force_lag_from"]
            assert any("force lag is poorly determined" in w for w in r.warnings), r.warnings
        if not r.warnings:
            error = f["e_effective_j"] - truth
            assert abs(error) < 3.5 * f["e_effective_uncertainty_j"], (seed, error)
    # The fits' stated errors come from the force's noise, not from how it
    # happened to fall: none claims a small fraction of their actual RMS
    # error about the true lag (0), and few come under the limit at which a
    # fit is used (a tenth of the force's sample interval, beyond which the
    # loop is not linear in the lag: here 150 us off moved it by 40 mJ); the
    # residuals' spread alone had let a 6-sigma-off fit through.
    rms_error = math.sqrt(np.mean(np.square(lags)))
    assert min(stds) > 0.25 * rms_error
    assert accepted == sum(std <= LagFitSettings().max_std_s for std in stds) < 10


def test_a_force_lag_wrong_beyond_its_error_is_warned_about():
    # Force stamps moved by a lag 0.3 ms too large: the contact then starts
    # before the true touch-down, where the positions cannot put it.
    seq = drop_sequence(DAMPED, drops=1, bounces=0)
    _, r = analytic_results(
        DAMPED, FORCE_NOISE_ONLY, 15, seq, force_alignment="fixed", force_lag_s=3e-4
    )
    assert any("out of step" in w for w in r.warnings)
    _, r = analytic_results(DAMPED, FORCE_NOISE_ONLY, 15, seq, force_alignment="none")
    assert not r.warnings


def test_every_drop_states_its_uncertainty_and_its_parts_add_up():
    seq, r = analytic_results(Leg(k=2000.0, d=20.0, f0=2.0), Sensors(), 8)
    f = r.figures
    for key in FIGURES:
        assert key in r.as_dict()
    parts = [f[k] for k in FIGURES if k.startswith("e_effective_u_")]
    assert math.sqrt(sum(p * p for p in parts)) == pytest.approx(f["e_effective_uncertainty_j"])
    # e_return = e_loading - e_effective: its variance is theirs less twice
    # their covariance, so it lies between the difference and the sum
    u_l, u_e, u_r = (f[f"e_{k}_uncertainty_j"] for k in ("loading", "effective", "return"))
    assert abs(u_l - u_e) - 1e-12 <= u_r <= u_l + u_e + 1e-12
    truth = seq.truths[0].energy
    assert abs(f["e_effective_j"] - truth) < 3.5 * f["e_effective_uncertainty_j"]


def test_composition_rows_carry_each_means_standard_error():
    assert Stat.of([1.0, 2.0, 4.0]).sem == pytest.approx(np.std([1, 2, 4], ddof=1) / math.sqrt(3))
    assert Stat.of([1.0]).sem is None
    leg = Leg(k=2000.0, d=20.0, f0=2.0)
    results = []
    for seed in range(3):
        # (no lag pooled: nothing the drops share, the scatter alone)
        _, r = analytic_results(leg, Sensors(), seed, force_alignment="none")
        r.figures["setup"] = "spring_only"
        results.append(r)
    (row,) = compose(results)
    values = [r.figures["e_effective_j"] for r in results]
    d = row.as_dict()
    assert d["e_effective_sem_j"] == pytest.approx(np.std(values, ddof=1) / math.sqrt(3))
    assert d["e_effective_std_j"] == pytest.approx(np.std(values, ddof=1))  # kept


def test_a_means_standard_error_keeps_what_the_drops_of_a_recording_share():
    values = [1.0, 2.0, 4.0]
    scatter = np.std(values, ddof=1) / math.sqrt(3)
    # drops 1 and 2 from one recording, 3 from another: the parts shared
    # within a recording add, recordings add in quadrature
    stat = Stat.of(values, [("a", 0.3), ("a", 0.3), ("b", 0.4)])
    common = math.sqrt(0.6**2 + 0.4**2) / 3
    assert stat.sem_shared == pytest.approx(common)
    assert stat.sem == pytest.approx(math.hypot(scatter, common))
    assert Stat.of(values).sem == pytest.approx(scatter)  # nothing shared


def test_the_shared_part_of_a_drop_is_its_lag_term_scaled_to_the_pooled_standard_error():
    r = DropResult(
        {"e_effective_u_force_lag_j": 2e-3, "force_lag_std_s": 40e-6,
         "force_lag_standard_error_s": 10e-6}, None,
    )  # fmt: skip
    assert shared_lag_part(r) == pytest.approx(0.5e-3)
    r.figures["force_lag_standard_error_s"] = None  # lag not pooled
    assert shared_lag_part(r) == 0.0


def test_a_time_step_moves_epoch_stamps_by_exactly_itself():
    t0 = 1.7e9 + np.array([0.0, 0.123456, 3.5, 200.25])
    h = exact_time_step(float(t0[0]))
    assert abs(h - 2e-6) < 0.2e-6
    assert np.all((t0 + h) - t0 == h) and np.all(t0 - (t0 - h) == h)
    # a quantity linear in a stamp's shift, differenced at the step: its slope
    # comes out as it is (2e-6 itself would move the stamps by 1.907e-6)
    rate = 3.0
    moved = lambda dt: np.full(2, rate * float((t0[1] + dt) - t0[1]))  # noqa: E731
    assert slope(moved, h) == pytest.approx(np.full(2, rate), rel=1e-12)
    assert slope(moved, 2e-6)[0] == pytest.approx(rate * 0.9537, rel=1e-3)
    assert exact_time_step(0.25) == pytest.approx(2e-6, rel=1e-9)  # fine spacing: as asked
