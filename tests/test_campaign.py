"""Campaigns (legdrop_sim.campaign): streams as the nodes publish them, next to the truth."""

from __future__ import annotations

import numpy as np
import pytest

from legdrop_daq import as5311
from legdrop_daq.contract import ENCODER, FORCE
from legdrop_sim.campaign import (
    CampaignBuilder,
    CampaignError,
    campaign_frames,
    simulate_campaign,
)
from legdrop_sim.config import SimConfig, SimConfigError, config_from_parameters
from legdrop_sim.drop import Damper, simulate_drop
from legdrop_sim.leg import Leg

LEG = Leg()
L0 = LEG.rest_length_m
G = 9.81


@pytest.fixture(scope="module")
def free():
    return simulate_campaign("hydraulic_1214H", "free", trials=2, height_m=0.14, seed=5)


@pytest.fixture(scope="module")
def slow():
    return simulate_campaign("hydraulic_1210M", "slow", trials=2, seed=5)


@pytest.mark.parametrize("name", ["free", "slow"])
def test_streams_are_whole_contract_tables_at_the_stream_rates(name, request):
    run = request.getfixturevalue(name)
    for stream, table in ((ENCODER, run.encoder), (FORCE, run.force)):
        stream.check(table)  # the contract accepts every row
        n = len(table)
        assert n == round(run.duration_s * stream.rate_hz)
        np.testing.assert_array_equal(table[:, 0], np.arange(n))
        np.testing.assert_array_equal(table[:, 1], np.arange(n) / stream.rate_hz)
    assert run.duration_s == pytest.approx(round(run.duration_s / 0.01) * 0.01, abs=1e-9)
    shifted = run.encoder_table(1.8e9)
    np.testing.assert_array_equal(shifted[:, 1], 1.8e9 + np.arange(len(shifted)) / 8000.0)


@pytest.mark.parametrize("name", ["free", "slow"])
def test_samples_are_the_true_signals_seen_through_the_sensors(name, request):
    run = request.getfixturevalue(name)
    enc, frc = run.encoder, run.force
    hip = run.hip_height(enc[:, 1])
    speed = np.max(np.abs(np.diff(hip))) * 8000.0
    # the chip's output is up to one internal period old, plus noise and a count
    bound = speed / as5311.INTERNAL_RATE_HZ + 6 * 0.6e-6 + as5311.METRES_PER_COUNT
    assert np.max(np.abs(enc[:, 2] - hip)) < bound
    per_count = run.config.force.calibration.newtons_per_count
    err = frc[:, 2] - run.ground_force(frc[:, 1])
    assert np.max(np.abs(err)) < per_count + 6 * 0.03
    assert abs(np.mean(err) + per_count / 2) < 0.01  # the ADC rounds down half a count


def test_free_drop_truth_matches_the_true_trajectory(free):
    for drop in free.drops:
        assert drop.mode == "free" and drop.lifted_off
        assert drop.e_total_j == pytest.approx(drop.mass_kg * G * drop.height_m)
        # touch-down: the hip at the height it had when the foot met the plate
        assert float(free.hip_height(drop.t_touch_down_s)[0]) == pytest.approx(
            drop.hip_at_touch_down_m, abs=1e-12
        )
        # free fall from release to touch-down
        fall = drop.t_touch_down_s - drop.t_start_s
        assert 0.5 * G * fall**2 == pytest.approx(drop.height_m, rel=1e-6)
        t = np.linspace(drop.t_touch_down_s, drop.t_lift_off_s, 20001)
        y = free.hip_height(t)
        assert drop.max_compression_m == pytest.approx(drop.hip_at_touch_down_m - y.min(), abs=1e-7)
        assert float(free.ground_force(drop.t_touch_down_s - 1e-4)[0]) == 0.0
        assert np.max(free.ground_force(t)) == pytest.approx(drop.peak_force_n, rel=1e-3)
        parts = drop.e_cfriction_j + drop.e_impact_j + drop.e_viscous_j
        assert drop.e_dissipated_j == pytest.approx(parts, abs=1e-12)
        assert drop.e_impact_loop_j == pytest.approx(
            drop.e_loop_j - drop.e_cfriction_j - drop.e_viscous_j, abs=1e-12
        )
        # the damper's viscous work and its return spring's energy, lost when
        # the cable goes slack: no more than the paper's model loses with the
        # same (linear) law, plus all the return spring holds at the deepest point
        damper = free.setup.damper
        linear = simulate_drop(0.14, Damper(viscous_nspm=damper.viscous_nspm)).e_dissipated_j
        flex = LEG.beta0 - float(LEG.knee_angle(L0 - drop.max_compression_m))
        held = LEG.damper_radius_m * flex * damper.return_n
        assert 0.0 < drop.e_viscous_j < linear + held
        assert drop.contacts >= 2


def test_slow_drop_truth_is_a_hand_speed_press_without_impact(slow):
    for drop in slow.drops:
        assert drop.mode == "slow" and drop.e_total_j is None and drop.height_m is None
        assert 0.02 < drop.touch_down_speed_mps < 0.04
        assert drop.e_impact_j == 0.0
        assert drop.max_compression_m == pytest.approx(0.08, abs=0.001)
        assert drop.e_loop_j == pytest.approx(drop.e_cfriction_j + drop.e_viscous_j, abs=2e-4)
        # at a few cm/s the 1210M's orifice still does some work, but friction dominates
        assert 0 < drop.e_viscous_j < drop.e_cfriction_j
        assert drop.t_touch_down_s < drop.t_mid_stance_s < drop.t_lift_off_s


def test_an_overdamped_setup_stops_without_lift_off():
    run = simulate_campaign("overdamped", "free", trials=1, seed=1)
    (drop,) = run.drops
    assert not drop.lifted_off
    assert drop.t_lift_off_s is None and drop.e_loop_j is None and drop.e_impact_loop_j is None
    assert drop.t_rest_s is not None and drop.contacts == 1
    # it lost its drop energy and then some, resting below l0
    assert drop.e_dissipated_j > drop.e_total_j


def test_same_seed_same_streams_other_seed_other_noise():
    a = simulate_campaign("diaphragm", "slow", trials=1, seed=11)
    b = simulate_campaign("diaphragm", "slow", trials=1, seed=11)
    c = simulate_campaign("diaphragm", "slow", trials=1, seed=12)
    np.testing.assert_array_equal(a.encoder, b.encoder)
    np.testing.assert_array_equal(a.force, b.force)
    assert a.drops == b.drops
    assert not np.array_equal(a.encoder[:, 2], c.encoder[:, 2])


def test_builder_trial_by_trial_gives_the_campaign(free):
    builder = CampaignBuilder("hydraulic_1214H", "free", 2, 0.14, seed=5)
    enc, frc = [], []
    while not builder.finished:
        builder.next_trial()
        # sample in two steps per trial, as a node would
        for until in (builder.simulated_until_s / 2, None):
            e, f = builder.sample(until)
            enc.append(e)
            frc.append(f)
    np.testing.assert_array_equal(np.concatenate(enc), free.encoder)
    np.testing.assert_array_equal(np.concatenate(frc), free.force)


def test_effects_switched_off_give_exact_samples_of_the_paper_model():
    config = config_from_parameters({
        "joint_friction_nm": 0.0, "foot_mass_kg": 0.0, "encoder_noise_m": 0.0,
        "encoder_quantise": False, "encoder_internal_rate_hz": 0.0, "force_noise_n": 0.0,
        "force_quantise": False, "height_jitter_m": 0.0, "max_fall_s": 0.5,
        "damper_reference_speed_mps": 0.0,
        # the paper's damper: linear, Coulomb part in flexion only, no return spring
        "setups.hydraulic_1214H.c.viscous_nspm": 91.0, "setups.hydraulic_1214H.c.coulomb_n": 1.0,
        "setups.hydraulic_1214H.c.return_n": 0.0,
    })  # fmt: skip
    run = simulate_campaign("hydraulic_1214H", "free", trials=1, config=config)
    (drop,) = run.drops

    paper = simulate_drop(0.14, Damper(viscous_nspm=91.0, coulomb_n=1.0))
    assert drop.e_loop_j == pytest.approx(paper.e_dissipated_j, abs=1e-7)
    assert drop.e_dissipated_j == pytest.approx(paper.e_dissipated_j, abs=1e-7)
    np.testing.assert_array_equal(run.encoder[:, 2], run.hip_height(run.encoder[:, 1]))
    np.testing.assert_array_equal(run.force[:, 2], run.ground_force(run.force[:, 1]))


def test_frames_cut_the_streams_into_batches_with_dashboards_and_status(free):
    frames = campaign_frames(free, t0=100.0)
    assert len(frames) == round(free.duration_s / 0.01)
    assert all(len(f.encoder) == 80 and len(f.force) == 10 for f in frames)
    np.testing.assert_array_equal(
        np.concatenate([f.encoder for f in frames]), free.encoder_table(100.0)
    )
    assert all(f.joint_state is not None for f in frames)
    statuses = [f for f in frames if f.status is not None]
    assert len(statuses) == int(free.duration_s)  # once a second
    assert statuses[0].status.stamp_s == pytest.approx(101.0)
    frame = frames[int(free.drops[0].t_mid_stance_s / 0.01) - 3]  # the leg compressing
    enc = frame.encoder
    slope = np.polyfit(enc[:, 1] - enc[0, 1], enc[:, 2], 1)[0]
    assert frame.joint_state.velocity_mps == pytest.approx(slope, rel=1e-6)
    assert frame.joint_state.position_m == enc[-1, 2]
    # the wrench: the largest force of each 10 ms window of stamps, at its stamp
    wrenches = np.array([(w.stamp_s, w.force_n) for f in frames for w in f.wrenches])
    force = free.force_table(100.0)
    windows = np.floor(force[:, 1] * 100.0)
    peaks = []
    for k in np.unique(windows)[:-1]:  # the last window is still open
        inside = force[windows == k]
        peaks.append(inside[np.argmax(np.abs(inside[:, 2])), 1:3])
    np.testing.assert_array_equal(wrenches, np.array(peaks))
    assert wrenches[:, 1].max() == force[:, 2].max()


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"setup": "hydraulic_9999"}, SimConfigError, "unknown setup"),
        ({"mode": "dropped"}, CampaignError, "mode must be one of free, slow"),
        ({"trials": 0}, CampaignError, "trials must be a whole number"),
        ({"height_m": -0.1}, CampaignError, "needs a height >= 0"),
        ({"mass_kg": 0.01}, CampaignError, "must exceed the foot mass"),
    ],
)
def test_bad_campaigns_are_refused_with_the_reason(kwargs, error, match):
    args = {"setup": "spring_only", "mode": "free", "trials": 1, "height_m": 0.1} | kwargs
    with pytest.raises(error, match=match):
        CampaignBuilder(
            args["setup"], args["mode"], args["trials"], args["height_m"],
            mass_kg=args.get("mass_kg"), config=SimConfig(),
        )  # fmt: skip


def test_unknown_or_bad_parameters_are_refused_by_name():
    with pytest.raises(SimConfigError, match="unknown simulator parameter"):
        config_from_parameters({"spring_k": 1.0})
    with pytest.raises(SimConfigError, match="joint_friction_nm must be >= 0"):
        config_from_parameters({"joint_friction_nm": -1.0})
    with pytest.raises(SimConfigError, match="encoder_quantise must be true or false"):
        config_from_parameters({"encoder_quantise": 1})
