"""The whole bench without hardware (issue 7): simulated drops through the real nodes.

One module-scoped session runs, as a lab would on a bench, four campaigns
one after the other: 10 free and 10 slow drops of spring_only and of
hydraulic_1214H. For each, legdrop_sim.emulated_bench drives the emulated
AS5311 behind the real encoder_node and an Arduino stand-in on a pty behind
the real force_bridge_node (its crystal 80 ppm fast and its micros() near
the wrap), with condition_node; one analysis_node process runs through all
four. The test process listens to the batch streams and to the analysis's
results over DDS, and compares them with the simulator's truth.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray

from legdrop_analysis.composition import compose
from legdrop_analysis.drop_messages import figures_of, results_from_messages
from legdrop_analysis.stream_health import StreamHealth
from legdrop_daq.contract import (
    BATCH_QOS,
    DROP_TOPIC,
    ENCODER,
    FORCE,
    RESULT_QOS,
    WORK_LOOP,
    WORK_LOOP_TOPIC,
    rclpy_qos,
)
from legdrop_daq.ros_sandbox import spin_until
from legdrop_sim.emulated_bench import EmulatedBench, EmulatedBenchConfig

BIN = Path(sys.executable).parent
CAMPAIGNS = [
    ("spring_only", "free"),
    ("spring_only", "slow"),
    ("hydraulic_1214H", "free"),
    ("hydraulic_1214H", "slow"),
]
TRIALS = int(os.environ.get("LEGDROP_BENCH_TRIALS", "10"))
# four campaigns in real time: about five minutes
pytestmark = pytest.mark.timeout(1200)


class Session:
    def __init__(self) -> None:
        self.truth = {}  # (setup, mode) -> [DropTruth] on the host clock
        self.health = {}  # (setup, mode, stream) -> StreamHealth
        self.drops = []  # legdrop/drop messages in arrival order
        self.loops = []  # legdrop/work_loop tables in arrival order
        self.logs = {}
        self.forces = {}  # (setup, mode) -> ([force tables], true ground force of host time)
        self.encoders = {}  # (setup, mode) -> [encoder tables]
        self.conditions = {}  # (setup, mode) -> the campaign's Condition
        self.hip_height = {}  # (setup, mode) -> true hip height of host time


@pytest.fixture(scope="module")
def session(ros, tmp_path_factory):
    from rclpy.node import Node

    tmp = tmp_path_factory.mktemp("emulated_bench")
    out = Session()
    log = open(tmp / "analysis_node.log", "wb")  # noqa: SIM115 - closed below
    # The force stamps' lag taken out by the fit of F = m (y'' + g) (README,
    # "The lag of the force stamps"): the emulated serial path's lag is not
    # known beforehand, as a real USB path's is not.
    analysis = subprocess.Popen(
        [str(BIN / "analysis_node"), "--ros-args", "-p", "force_alignment:=fit"],
        stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ),
    )  # fmt: skip
    node = Node("legdrop_bench_listener")
    current = {"key": None}

    def on_batch(stream, msg):
        key = current["key"]
        if key is not None:
            table = stream.from_msg(msg)
            out.health[(*key, stream.name)].update(table)
            if stream is FORCE:
                out.forces[key][0].append(table)
            else:
                out.encoders[key].append(table)

    for stream in (ENCODER, FORCE):
        node.create_subscription(
            Float64MultiArray, stream.topic, lambda m, s=stream: on_batch(s, m),
            rclpy_qos(BATCH_QOS),
        )  # fmt: skip
    node.create_subscription(DiagnosticArray, DROP_TOPIC, out.drops.append, rclpy_qos(RESULT_QOS))
    node.create_subscription(
        Float64MultiArray, WORK_LOOP_TOPIC, lambda m: out.loops.append(WORK_LOOP.from_msg(m)),
        rclpy_qos(RESULT_QOS),
    )  # fmt: skip
    try:
        for seed, (setup, mode) in enumerate(CAMPAIGNS, start=1):
            key = (setup, mode)
            for stream in (ENCODER, FORCE):
                out.health[(*key, stream.name)] = StreamHealth(stream)
            config = EmulatedBenchConfig(setup=setup, mode=mode, trials=TRIALS, seed=seed)
            workdir = tmp / f"{setup}-{mode}"
            workdir.mkdir()
            bench = EmulatedBench(config, workdir=workdir)
            bench.start()
            try:
                out.forces[key] = ([], bench.ground_force)
                out.hip_height[key] = bench.hip_height
                out.encoders[key] = []
                out.conditions[key] = bench.campaign.condition
                out.truth[key] = bench.truth
                current["key"] = key
                end = bench.end_time + 1.5
                spin_until(
                    [node],
                    lambda end=end, bench=bench: time.time() > end or bench.failed() is not None,
                    end - time.time() + 10,
                )
                failed = bench.failed()
                assert failed is None, (workdir / f"{failed}.log").read_text()[-3000:]
            finally:
                # Stop the nodes while listening: at Ctrl-C the encoder node
                # publishes what its ring still holds, and it belongs to this
                # campaign.
                stopper = threading.Thread(target=bench.stop)
                stopper.start()
                spin_until([node], lambda stopper=stopper: not stopper.is_alive(), 60.0)
                spin_until([node], lambda: False, 1.0)
                current["key"] = None
            for name in ("encoder_node", "force_bridge_node"):
                out.logs[(*key, name)] = (workdir / f"{name}.log").read_text()
        # the last results come within the analysis's look-ahead
        spin_until([node], lambda: False, 2.0)
    finally:
        node.destroy_node()
        analysis.send_signal(signal.SIGINT)
        try:
            analysis.wait(timeout=15)
        except subprocess.TimeoutExpired:
            analysis.kill()
        log.close()
    out.logs["analysis_node"] = (tmp / "analysis_node.log").read_text()
    return out


def first_contacts(session, setup, mode):
    """(truth, figures) of each simulated drop, matched by touch-down time."""
    results = [figures_of(m) for m in session.drops]
    pairs = []
    for truth in session.truth[(setup, mode)]:
        near = [
            f for f in results
            if f["bounce"] == 0 and abs(f["t_touch_down_s"] - truth.t_touch_down_s) < 0.05
        ]  # fmt: skip
        pairs.append((truth, near))
    return pairs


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


# What the chain does not meet yet (issue 7 asks for E_effective within 1 %):
# single drops. With the force stamps' lag fitted out by the analysis
# (force_alignment fit; the emulated serial path makes the stamps 0.2 to
# 0.5 ms late) the campaign means come within 1 %, but single free drops
# scatter by several percent: the 15 g foot's impact pulse is not resolved
# at 1 kHz and the force channel's noise is close to 1 % of an undamped loop
# (README.md, known limits; the simulator alone, without the serial path:
# spring_only -3.3 % mean, 6.3 % worst), and the fit's own scatter (tens of
# microseconds) moves a spring-only loop by about 0.5 % per 10 us. Measured
# (four runs, 2026-12-13): spring_only free mean +0.17 to -2.57 %, worst
# drop 9.3 to 15.5 %; hydraulic_1214H free within 0.43 %, worst 2.7 to
# 3.6 %; slow drops worst 0.8 to 1.7 %.
NOT_MET = pytest.mark.xfail(
    reason="not met yet for single drops: the foot's impact pulse at 1 kHz and the force"
    " channel's noise (see the comment above)",
    strict=False,
)


#: How far the applied lag may be from the true one, as the median over a
#: campaign's drops: the fit's scatter on simulated drops (within 100 us per
#: contact, tests/test_alignment.py). Single drops stray further: the
#: emulated lag wanders from drop to drop (up to 0.3 ms between neighbours)
#: and the analysis applies the median of the last five contacts, a drop's
#: and its predecessors' bounces. Measured over four runs (seven campaigns):
#: RMS 54 to 84 us and worst 152 to 220 us in six, and in one an RMS of
#: 266 us from a single drop 824 us off.
LAG_MEDIAN_TOLERANCE_S = 100e-6


@NOT_MET
@pytest.mark.parametrize(("setup", "mode"), CAMPAIGNS)
def test_effective_energy_is_the_true_loop_within_one_percent(session, setup, mode):
    errors = effective_energy_errors(session, setup, mode)
    assert np.abs(errors).max() < 0.01


@pytest.mark.parametrize("setup", ["spring_only", "hydraulic_1214H"])
def test_slow_drops_effective_energy_is_the_true_loop_within_two_percent(session, setup):
    # Slow drops change over a second: the force's lag hardly matters, so
    # what is left is the chain itself (every sample, calibration, stamps).
    errors = effective_energy_errors(session, setup, "slow")
    assert np.abs(errors).max() < 0.02


# Not yet held on this shared 2-core machine: in six full runs the fit took
# the lag out (means within 2.6 %, median lag error under 100 us), in the
# seventh (a clean CI run) it left most of it in (means -13 and -6.5 %,
# median lag error 157 us, every drop's fitted lag short of the true one).
# Why is not known yet.
FIT_NOT_HELD = pytest.mark.xfail(
    reason="not yet held: in one of seven runs the lag fit left most of the lag in"
    " (see the comment above)",
    strict=False,
)


@FIT_NOT_HELD
@pytest.mark.parametrize("setup", ["spring_only", "hydraulic_1214H"])
def test_free_drops_effective_energy_is_the_true_loop_on_average(session, setup):
    # A guard of the lag fit in the chain, not issue 7's 1 %: with the lag
    # fitted out the mean came to +0.17, +0.57, -1.53 and -2.57 % (spring_only)
    # and +0.25, -0.43, -0.25 and -0.42 % (hydraulic_1214H) in four runs; ten drops
    # that scatter by several percent each, and the fit's scatter (10 us is
    # 0.5 mJ of a spring-only loop), leave a spring-only mean uncertain by
    # more than 1 %. With the lag left in, the mean was -25 to +9 %
    # (spring_only) and -8 to -6 % (hydraulic_1214H).
    errors = effective_energy_errors(session, setup, "free")
    assert abs(errors.mean()) < 0.05


def effective_energy_errors(session, setup, mode):
    errors = []
    for truth, near in first_contacts(session, setup, mode):
        (got,) = near
        errors.append(got["e_effective_j"] / truth.e_loop_j - 1.0)
    errors = np.array(errors)
    print(f"{setup} {mode}: E_effective / true loop - 1: mean {errors.mean() * 100:+.2f} %,"
          f" worst {np.abs(errors).max() * 100:.2f} %")  # fmt: skip
    return errors


def composition(session):
    return {row.setup: row for row in compose(results_from_messages(session.drops, session.loops))}


def test_composition_recovers_the_true_friction_within_2_mj(session):
    rows = composition(session)
    for setup in ("spring_only", "hydraulic_1214H"):
        free = session.truth[(setup, "free")]
        friction = np.mean([d.e_cfriction_j for d in free])
        row = rows[setup]
        print(f"{setup}: E_cfriction {row.e_cfriction.mean * 1e3:.2f} mJ, true"
              f" {friction * 1e3:.2f} mJ")  # fmt: skip
        assert abs(row.e_cfriction.mean - friction) < 2e-3


# Met in four runs (0.14, 0.05, 1.22 and 1.99 mJ off) but not held: E_impact is
# the spring-only free drops' mean less the slow ones', and that mean moves
# by about 1 mJ from run to run (the lag fit's scatter, above).
@pytest.mark.xfail(
    reason="met in four runs, not yet held: the spring-only free mean moves by about"
    " 1 mJ from run to run (see the comment above)",
    strict=False,
)
def test_composition_recovers_the_true_impact_within_2_mj(session):
    impact = np.mean([d.e_impact_loop_j for d in session.truth[("spring_only", "free")]])
    got = composition(session)["spring_only"].e_impact.mean
    print(f"E_impact {got * 1e3:.2f} mJ, true {impact * 1e3:.2f} mJ")
    assert abs(got - impact) < 2e-3


def force_lag_s(t, f, ground_force):
    """The lag of force samples (t, f) against the true ground force: f(t)
    is the true force at t + lag (lag < 0: stamped late), on a 10 us grid."""
    lags = np.arange(-2e-3, 2e-3 + 1e-9, 1e-5)
    rms = [np.sqrt(np.mean((f - ground_force(t + lag)) ** 2)) for lag in lags]
    return float(lags[int(np.argmin(rms))])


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


def position_lag_s(t, y, hip_height):
    """The lag of position samples (t, y) against the true hip height, as
    force_lag_s (an offset of the positions is fitted alongside)."""
    lags = np.arange(-1e-3, 1e-3 + 1e-9, 5e-6)
    spread = []
    for lag in lags:
        r = y - hip_height(t + lag)
        spread.append(np.mean(np.abs(r - np.median(r))))
    return float(lags[int(np.argmin(spread))])


@FIT_NOT_HELD
def test_the_analysis_finds_the_lag_between_force_and_position(session):
    # The true lag of the force stamps against the positions, per free drop:
    # the force's against the true ground force, less the positions' against
    # the true hip height (a read returns the AS5311's latest internal
    # sample: on average half its period, 48 us, older than the read, which
    # the analysis puts right; the rest is the encoder node's stamps).
    half_internal = 0.5 / 10.4e3
    results = [figures_of(m) for m in session.drops]
    for key, (tables, ground_force) in session.forces.items():
        if key[1] != "free":
            continue
        force = np.concatenate(tables)
        force = force[force[:, 3] == 0]
        enc = np.concatenate(session.encoders[key])
        enc = enc[(enc[:, 3].astype(int) & ENCODER.unusable_flags) == 0]
        errors, fitted = [], 0
        for truth in session.truth[key]:
            f_in = (force[:, 1] > truth.t_touch_down_s) & (force[:, 1] < truth.t_lift_off_s)
            e_in = (enc[:, 1] > truth.t_touch_down_s) & (enc[:, 1] < truth.t_lift_off_s)
            force_late = -force_lag_s(force[f_in, 1], force[f_in, 2], ground_force)
            position_late = -position_lag_s(enc[e_in, 1], enc[e_in, 2], session.hip_height[key])
            true_lag = force_late - (position_late - half_internal)
            (got,) = [
                f for f in results
                if f["bounce"] == 0 and abs(f["t_touch_down_s"] - truth.t_touch_down_s) < 0.05
            ]  # fmt: skip
            fitted += got["force_lag_fit_refused"] is None
            errors.append(got["force_lag_s"] - true_lag)
        errors = np.array(errors)
        per_drop = np.round(errors * 1e6).astype(int).tolist()
        print(f"{key}: applied lag minus true, per drop {per_drop} us;"
              f" {fitted} of {len(errors)} first contacts fitted")  # fmt: skip
        assert np.median(np.abs(errors)) < LAG_MEDIAN_TOLERANCE_S, key
