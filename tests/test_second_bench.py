"""The second drop generator (tests/second_bench) checked against closed forms,
an energy balance, the paper's model as legdrop_sim integrates it, and bag
readers we did not write (mcap, rosbags)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from second_bench.bags import (
    CONDITION_TOPIC,
    ENCODER_TOPIC,
    FORCE_TOPIC,
    LABELS,
    read_tables,
    write_bag,
)
from second_bench.campaign import SETUPS, STAMP0, Plan, build
from second_bench.legs import DROP_MASS_KG, Foot, G, Knee
from second_bench.motion import (
    evaluate,
    foot_equations,
    foot_free_drop,
    massless_free_drop,
    slow_drop,
)
from second_bench.sensors import (
    LOST_BEFORE,
    SATURATED,
    EncoderModel,
    ForceModel,
    encoder_table,
    force_table,
    sensors,
)

LEGS = {"viscous": Knee(viscous_nspm=50.0), "coulomb": Knee(coulomb_n=15.0), "spring": Knee()}


@pytest.mark.parametrize("name", LEGS)
def test_massless_drop_agrees_with_the_papers_model_integrated_by_legdrop_sim(name):
    from legdrop_sim.drop import Damper, simulate_drop

    knee = LEGS[name]
    mine = massless_free_drop(knee, 0.14, 0.0, bounces=0).truths[0]
    theirs = simulate_drop(0.14, Damper(knee.viscous_nspm, knee.coulomb_n))
    assert mine.e_dissipated_j == pytest.approx(theirs.e_dissipated_j, abs=1e-8)
    assert mine.max_compression_m == pytest.approx(theirs.max_compression_m, abs=1e-9)
    assert mine.t_touch_down_s == pytest.approx(theirs.t_touch_down_s, abs=1e-12)
    assert mine.t_lift_off_s == pytest.approx(theirs.t_lift_off_s, abs=1e-8)
    assert mine.peak_force_n == pytest.approx(theirs.peak_force_n, rel=1e-6)


@pytest.mark.parametrize("name", LEGS)
def test_massless_loop_area_is_the_energy_the_contact_dissipated(name):
    knee = LEGS[name]
    for truth in massless_free_drop(knee, 0.14, 2.0, bounces=1).truths:
        m, v_td, v_lo = DROP_MASS_KG, truth.touch_down_speed_mps, truth.lift_off_speed_mps
        # the loop integral carried in the state against the hip's kinetic energy
        assert truth.e_effective_j == pytest.approx(0.5 * m * (v_td**2 - v_lo**2), abs=1e-9)
        assert truth.e_loading_j == pytest.approx(
            0.5 * m * v_td**2 + m * G * truth.max_compression_m, abs=1e-9
        )
        assert truth.e_return_j == pytest.approx(
            0.5 * m * v_lo**2 + m * G * truth.max_compression_m, abs=1e-9
        )
    first = massless_free_drop(knee, 0.14, 2.0, bounces=0).truths[0]
    assert first.touch_down_speed_mps == pytest.approx(math.sqrt(2 * G * 0.14), rel=1e-12)


def test_slow_loop_of_a_coulomb_knee_is_its_damper_work_and_a_spring_loses_nothing():
    knee = LEGS["coulomb"]
    l0 = knee.rest_length_m
    truth = slow_drop(knee, None, 0.0, above_m=0.02, depth_m=0.07, down_s=1.0, up_s=1.2).truths[0]
    for c_star in (0.02, 0.05, 0.07):
        # dc rd (beta0 - beta), beta from the law of cosines with L1 = L2 = 0.15 m
        beta = math.acos(1.0 - (l0 - c_star) ** 2 / (2 * 0.15**2))
        closed = knee.coulomb_n * knee.damper_radius_m * (math.radians(110.0) - beta)
        assert truth.loop_cut_j(c_star) == pytest.approx(closed, abs=1e-9)
    assert truth.loop_cut_j(0.0701) is None
    spring = slow_drop(Knee(), None, 0.0, above_m=0.02, depth_m=0.07, down_s=1.0, up_s=1.2)
    assert abs(spring.truths[0].e_effective_j) < 1e-9
    assert spring.truths[0].e_loading_j == pytest.approx(
        # the spring's energy at c_max: the integral of k rk^2 (beta0 - beta) d(beta)
        0.5 * 5900.0 * 0.025**2 * (math.radians(110.0) - float(Knee().angle(l0 - 0.07))) ** 2,
        rel=1e-8,
    )


def test_the_sole_is_the_rubber_its_docstring_says():
    foot = Foot()
    depth = (16.0 / foot.sole_stiffness) ** (2 / 3)
    assert depth == pytest.approx(0.85e-3, abs=0.01e-3)

    # the foot alone dropped on its sole at the reference speed: restitution
    def rhs(t, s):
        return [s[1], foot.sole_force_at(-s[0], -s[1]) / foot.mass_kg - G]

    def leaves(t, s):
        return s[0] if t > 0 else -1.0

    leaves.terminal, leaves.direction = True, 1.0
    sol = solve_ivp(rhs, (0, 0.05), [0.0, -1.657], rtol=1e-11, atol=1e-14, events=leaves)
    restitution = sol.y_events[0][0][1] / 1.657
    assert restitution == pytest.approx(0.77, abs=0.005)
    assert sol.t_events[0][0] == pytest.approx(2.7e-3, abs=0.05e-3)


def test_foot_and_leg_lose_no_energy_without_damping():
    knee = Knee()
    foot = Foot(sole_damping_spm=0.0, stop_damping_ratio=0.0)
    mh = DROP_MASS_KG - foot.mass_kg
    rhs = foot_equations(knee, foot, mh)
    v = -1.657
    sol = solve_ivp(rhs, (0, 0.15), [knee.rest_length_m, v, 0.0, v, 0.0], method="DOP853",
                    rtol=1e-11, atol=1e-14, dense_output=True)  # fmt: skip
    t = np.linspace(0, 0.15, 3001)
    yh, vh, yf, vf, _ = sol.sol(t)
    length = yh - yf
    beta0 = math.radians(knee.knee_rest_deg)
    spring = (
        0.5 * 5900.0 * 0.025**2 * (beta0 - knee.angle(np.minimum(length, knee.rest_length_m))) ** 2
    )
    stop = 0.5 * foot.stop_stiffness_npm * np.maximum(length - knee.rest_length_m, 0.0) ** 2
    sole = 0.4 * foot.sole_stiffness * np.maximum(-yf, 0.0) ** 2.5
    energy = 0.5 * (mh * vh**2 + foot.mass_kg * vf**2) + G * (mh * yh + foot.mass_kg * yf)
    total = energy + spring + stop + sole
    assert np.ptp(total) < 1e-8
    assert np.ptp(sole) > 0.01 and np.ptp(spring) > 0.1  # the sole and the knee did work


def test_foot_drop_loop_exceeds_what_it_dissipated_and_contacts_end_on_the_plate():
    motion = foot_free_drop(Knee(viscous_nspm=50.0), Foot(), 0.14, 1.0, bounces=1)
    first = motion.truths[0]
    assert first.e_effective_j > first.e_dissipated_j > 0.0
    # the plate feels the foot being stopped: about its kinetic energy at touch-down more
    assert first.e_effective_j - first.e_dissipated_j < 0.5 * 0.015 * 1.657**2
    t = np.linspace(first.t_touch_down_s - 0.01, first.t_lift_off_s + 0.01, 20001)
    force = evaluate(motion.pieces, t)[1]
    inside = (t > first.t_touch_down_s) & (t < first.t_lift_off_s)
    assert force[~inside].max() == 0.0 and force[inside].max() > 30.0


def test_hold_returns_the_latest_internal_sample_and_its_clock_can_drift():
    reads = EncoderModel(internal_rate_hz=0).read_times(2.0)
    assert np.allclose(np.diff(reads), 1 / 8000.0)
    for f0, f1 in ((10.4e3, None), (9568.0, None), (11232.0, None), (9984.0, 10816.0)):
        model = EncoderModel(internal_rate_hz=f0, internal_rate_end_hz=f1, internal_phase=0.37)
        t_value, sample = model.value_times(reads)
        rate_at = f0 + ((f1 or f0) - f0) * (reads - reads[0]) / (reads[-1] - reads[0])
        lag = reads - t_value
        assert lag.min() >= -1e-12 and np.all(lag < 1.0 / rate_at + 1e-9)
        # sample n lies at phase n: a linear rate's mean over an interval is its midpoint's
        mid = 0.5 * (t_value[1:] + t_value[:-1])
        rate_mid = f0 + ((f1 or f0) - f0) * (mid - reads[0]) / (reads[-1] - reads[0])
        phase_steps = np.diff(t_value) * rate_mid
        assert np.allclose(phase_steps, np.diff(sample), rtol=0, atol=1e-6)
    # slower than the reads: reads of one internal sample repeat its value, noise included
    slow = EncoderModel(internal_rate_hz=5000.0, noise_m=1e-5)
    table = encoder_table(
        slow, lambda t: 0.2 + 0 * t, 0.1, stamp0=0.0, rng=np.random.default_rng(1)
    )
    _, sample = slow.value_times(slow.read_times(0.1))
    same = np.diff(sample) == 0
    assert same.any() and np.all(np.diff(table[:, 2])[same] == 0.0)
    assert np.any(np.diff(table[:, 2])[~same] != 0.0)


def test_encoder_counts_its_steps_from_its_own_zero():
    model = EncoderModel(internal_rate_hz=0)
    table = encoder_table(
        model, lambda t: 0.25 + 0.01 * t, 1.0, stamp0=100.0, rng=np.random.default_rng(0)
    )
    counts = table[:, 2] / model.lsb_m
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    truth = 0.25 + 0.01 * (table[:, 1] - 100.0) + model.zero_m
    below = (truth - table[:, 2]) / model.lsb_m  # floor: from 0 to 1 count below the truth
    assert below.min() > -1e-9 and below.max() < 1 + 1e-9
    assert np.array_equal(table[:, 0], np.arange(len(table))) and not table[:, 3].any()


def test_force_channel_quantises_saturates_and_stamps_with_its_lag():
    model = ForceModel(lag_s=0.0005)
    steps = np.array([0.0, 1.0, 50.0, 95.0, -12.0])
    table = force_table(model, lambda t: steps[np.minimum((t * 10).astype(int), 4)], 0.5,
                        stamp0=10.0, rng=np.random.default_rng(0))  # fmt: skip
    lsb = 20.0 * 5.0 / 1024
    by_step = [table[(table[:, 1] - 10.0 - 0.0005) // 0.1 == k] for k in range(5)]
    assert by_step[0][0, 2] == pytest.approx(102 * lsb - 10.0)  # floor(0.5 V * 1024 / 5 V) = 102
    assert by_step[1][0, 2] == pytest.approx(math.floor(0.55 * 1024 / 5) * lsb - 10.0)
    assert by_step[3][0, 2] == pytest.approx(1023 * lsb - 10.0) and by_step[3][0, 3] == SATURATED
    assert by_step[4][0, 2] == pytest.approx(-10.0) and by_step[4][0, 3] == SATURATED
    assert not by_step[2][:, 3].any()
    assert np.allclose(np.diff(table[:, 1]), 0.001) and table[0, 1] == pytest.approx(
        10.0 + 0.00041 + 0.0005
    )


def test_lost_samples_jump_the_index_and_flag_the_next_force_sample():
    rng = np.random.default_rng(0)
    force = force_table(
        ForceModel(), lambda t: 0 * t, 1.0, stamp0=0.0, rng=rng, gaps=((0.3, 0.04),)
    )
    jump = np.flatnonzero(np.diff(force[:, 0]) > 1)
    assert len(jump) == 1 and force[jump[0] + 1, 0] - force[jump[0], 0] == 41
    assert force[jump[0] + 1, 3] == LOST_BEFORE and np.count_nonzero(force[:, 3]) == 1
    enc = encoder_table(EncoderModel(), lambda t: 0.3 + 0 * t, 1.0, stamp0=0.0, rng=rng,
                        gaps=((0.5, 0.01),))  # fmt: skip
    jump = np.flatnonzero(np.diff(enc[:, 0]) > 1)
    assert len(jump) == 1 and enc[jump[0] + 1, 0] - enc[jump[0], 0] == 81
    assert not enc[:, 3].any()  # the encoder's flags have no bit for it: the index says it


@pytest.fixture(scope="module")
def small_campaign():
    return build(Plan((SETUPS["viscous"], SETUPS["coulomb"]), free_trials=2, slow_trials=1, seed=3))


def test_campaign_hip_is_continuous_and_force_only_in_contacts(small_campaign):
    camp = small_campaign
    for a, b in zip(camp.pieces, camp.pieces[1:], strict=False):
        assert b.t0 == pytest.approx(a.t1, abs=1e-12)
        end, start = a.signal(np.array([a.t1]))[0][0], b.signal(np.array([b.t0]))[0][0]
        assert abs(end - start) < 1e-8, (a.t1, end, start)
    t = np.arange(0.0, camp.t_end, 1e-4)
    force = camp.hip_and_force(t)[1]
    inside = np.zeros(len(t), dtype=bool)
    for truth in camp.truths:
        inside |= (t >= truth.t_touch_down_s) & (t <= truth.t_lift_off_s)
    assert np.all(force[~inside] == 0.0) and np.all(force[inside] >= 0.0)
    assert len(camp.truths) == 2 * (2 * 2 + 1)  # per setup: 2 free drops of 2 contacts, 1 slow


def test_campaign_conditions_lead_their_drops(small_campaign):
    camp = small_campaign
    texts = [json.loads(text) for _, text in camp.conditions]
    assert [(c["setup"], c["drop"]) for c in texts] == [
        ("viscous", "free"), ("viscous", "slow"), ("coulomb", "free"), ("coulomb", "slow"),
    ]  # fmt: skip
    assert set(texts[0]) == {"setup", "orifice", "drop", "height_m", "mass_kg"}
    times = [t for t, _ in camp.conditions]
    for truth in camp.first_contacts("free") + camp.first_contacts("slow"):
        k = sum(1 for t in times if t < truth.t_touch_down_s) - 1
        assert (texts[k]["setup"], texts[k]["drop"]) == (truth.setup, truth.mode)
    heights = [tr.touch_down_speed_mps**2 / (2 * G) for tr in camp.first_contacts("free")]
    assert all(abs(h - 0.14) <= 0.003 + 1e-9 for h in heights) and len(set(heights)) == 4


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bags_read_back_with_other_readers_as_the_contract_says(small_campaign, tmp_path, storage):
    from legdrop_daq.contract import ENCODER, FORCE, parse_condition

    rec = small_campaign.record(*sensors("10.4kHz", noisy=True), seed=5)
    bag = write_bag(tmp_path / "bag", rec, storage=storage)
    back = read_tables(bag)
    assert np.array_equal(back[ENCODER_TOPIC], rec.encoder)
    assert np.array_equal(back[FORCE_TOPIC], rec.force)
    assert [text for _, text in back[CONDITION_TOPIC]] == [text for _, text in rec.conditions]
    for _, text in back[CONDITION_TOPIC]:
        parse_condition(text)
    if storage == "mcap":
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        (path,) = bag.glob("*.mcap")
        tables = {ENCODER_TOPIC: [], FORCE_TOPIC: []}
        with open(path, "rb") as handle:
            items = list(
                make_reader(handle, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
            )
        for _, channel, message, msg in items:
            topic = channel.topic
            if topic in tables:
                dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
                n = dims[0][1]
                assert dims == [("sample", n, 4 * n), (LABELS[topic], 4, 4)]
                stream = ENCODER if topic == ENCODER_TOPIC else FORCE
                table = stream.from_msg(msg)  # the shared contract accepts the layout
                assert abs(message.log_time * 1e-9 - table[-1, 1]) < 0.005
                tables[topic].append(table)
        assert np.array_equal(np.concatenate(tables[ENCODER_TOPIC]), rec.encoder)
        assert np.array_equal(np.concatenate(tables[FORCE_TOPIC]), rec.force)
    assert rec.encoder[0, 1] == pytest.approx(STAMP0, abs=1e-3)
