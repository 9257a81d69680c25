"""The whole bench without hardware: simulated drops through the real nodes.

One module-scoped session (tests/emulated_session.py) runs, as a lab would
on a bench, four campaigns one after the other: 10 free and 10 slow drops
of spring_only and of hydraulic_1214H. For each, legdrop_sim.emulated_bench
drives the emulated AS5311 behind the real encoder_node and an Arduino
stand-in on a pty behind the real force_bridge_node (its crystal 80 ppm
fast and its micros() near the wrap), with condition_node; one
analysis_node process, told nothing but its defaults, runs through all
four. The test process listens to the batch streams and to the analysis's
results over DDS, and compares them with the simulator's truth. What holds
in every run is asserted here; the figures that scatter from run to run
(single drops against 1 %, the free drops' means, the fitted lag, E_impact)
are bench/emulated_accuracy.py's, with their measured spread.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from emulated_session import (
    CAMPAIGNS,
    composition,
    effective_energy_errors,
    first_contacts,
    force_lag_s,
    run_session,
)

from legdrop_daq.contract import ENCODER, FORCE

TRIALS = int(os.environ.get("LEGDROP_BENCH_TRIALS", "10"))
# four campaigns in real time: about five minutes
pytestmark = pytest.mark.timeout(1200)


@pytest.fixture(scope="module")
def session(ros, tmp_path_factory):
    return run_session(tmp_path_factory.mktemp("emulated_bench"), TRIALS)


@pytest.mark.parametrize(("setup", "mode"), CAMPAIGNS)
def test_every_sample_crossed_without_a_gap(session, setup, mode):
    for stream, rate in ((ENCODER, 8000.0), (FORCE, 1000.0)):
        health = session.health[(setup, mode, stream.name)]
        assert health.samples > 0
        assert health.gaps == 0 and health.duplicates == 0 and health.out_of_order == 0, (
            health.summary()
        )
        assert health.rate_hz == pytest.approx(rate, rel=2e-3)


@pytest.mark.parametrize(("setup", "mode"), CAMPAIGNS)
def test_every_drop_is_found_once(session, setup, mode):
    pairs = first_contacts(session, setup, mode)
    assert len(pairs) == TRIALS
    for truth, near in pairs:
        assert len(near) == 1, (truth.trial, len(near), session.logs["analysis_node"][-2000:])
        assert near[0]["setup"] == setup
        assert near[0]["mode"] == mode


@pytest.mark.parametrize("setup", ["spring_only", "hydraulic_1214H"])
def test_slow_drops_effective_energy_is_the_true_loop_within_two_percent(session, setup):
    # Slow drops change over a second: the force's lag hardly matters, so
    # what is left is the chain itself (every sample, calibration, stamps).
    # A drop whose samples the chain lost says so and is judged by that.
    errors = effective_energy_errors(session, setup, "slow", complete_only=True)
    assert len(errors) and np.abs(errors).max() < 0.02, errors


@pytest.mark.parametrize(("setup", "mode"), CAMPAIGNS)
def test_a_drop_whose_samples_the_chain_lost_says_so(session, setup, mode):
    lost = {
        (stream, g.stamp_before, g.stamp_after)
        for stream in (ENCODER, FORCE)
        for g in session.health[(setup, mode, stream.name)].gap_log
    }
    for truth, (got,) in first_contacts(session, setup, mode):
        inside = any(
            before < (truth.t_lift_off_s or truth.t_touch_down_s) + 0.02
            and after > truth.t_touch_down_s - 0.02
            for _, before, after in lost
        )
        if inside:
            assert got["samples_complete"] is False, (truth.trial, got["message"])


def test_composition_recovers_the_true_friction_within_2_mj(session):
    # E_cfriction is the slow drops' loop (DESIGN.md 2), which takes a press
    # slow enough for no viscous work. The simulated hand presses the
    # 1214H damper fast enough for 1.6 to 1.9 mJ of it in each slow loop,
    # which no loop can tell from friction: the truth is the free drops'
    # friction plus that (an upper bound: the loop is cut at the free
    # drops' compression).
    rows = composition(session)
    for setup in ("spring_only", "hydraulic_1214H"):
        free = session.truth[(setup, "free")]
        friction = np.mean([d.e_cfriction_j for d in free])
        press = np.mean([d.e_viscous_j for d in session.truth[(setup, "slow")]])
        row = rows[setup]
        print(f"{setup}: E_cfriction {row.e_cfriction.mean * 1e3:.2f} mJ, true"
              f" {friction * 1e3:.2f} mJ, the presses' viscous work"
              f" {press * 1e3:.2f} mJ")  # fmt: skip
        assert abs(row.e_cfriction.mean - (friction + press)) < 2e-3


def test_force_and_position_stay_aligned_across_the_two_device_clocks(session):
    # The stand-in's crystal runs 80 ppm fast and its micros() starts near the
    # wrap; the bridge maps its clock onto the node clock. Left untracked the
    # crystal alone would move the force 3 ms against the position over a
    # 40 s campaign. Per drop, the force samples at their stamps are matched
    # with the true ground force: the lag stays within the serial path's
    # latency (the frame's wire time is accounted for; what the pty and the
    # reader threads add is not known to the bridge), and it does not run
    # away over the campaign. Free drops only: a slow drop's force rises so
    # slowly that the ADC's steps, not the stamps, decide the best lag (half
    # a count over the slope: up to a millisecond).
    for key, (tables, ground_force) in session.forces.items():
        if key[1] != "free":
            continue
        force = np.concatenate(tables)
        force = force[force[:, 3] == 0]
        lags = []
        for truth in session.truth[key]:
            inside = (force[:, 1] > truth.t_touch_down_s - 0.02) & (
                force[:, 1] < truth.t_touch_down_s + 0.3
            )
            lags.append(force_lag_s(force[inside, 1], force[inside, 2], ground_force))
        lags = np.array(lags)
        print(f"{key}: lag per drop {np.round(lags * 1e6).astype(int).tolist()} us")
        # (on this machine 0.18 to 0.76 ms late over seven runs; untracked, the
        # crystal alone would have moved the last drops by 3 ms)
        assert np.all(np.abs(lags) < 1.5e-3), key
        assert lags.max() - lags.min() < 1.0e-3, key
