"""legdrop-analyze on benches nobody modelled: the second generator's drops.

Bags of tests/second_bench (the paper's knee law with a massless foot, and
a 15 g foot on a rubber sole; the AS5311 without a sample-and-hold, with one
at 10.4 kHz, with its clock 8 % slow, 8 % fast or drifting; the force
channel's 10-bit ADC, noise, lag and lost samples) analysed by
``legdrop-analyze BAG --json``, told nothing about the sensors, against the
truth of the physics. The targets are the specification's: E_effective of
every first contact within 1 % or 1.5 mJ (the larger) noise-free, setup
means within that with noise, every drop within its stated uncertainty.
A check the analysis does not meet yet is a strict expected failure whose
reason holds the figure measured: the mark goes the day it passes.
The many-drop statistics are bench/unmodelled_accuracy.py's.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from second_bench.bags import write_bag
from second_bench.campaign import SETUPS, STAMP0, Campaign, Plan, build
from second_bench.scoring import UNCERTAINTY, Scored, analyze, match
from second_bench.sensors import TIMINGS, sensors

MASSLESS = ("viscous", "coulomb", "spring_only")
FEET = ("foot_viscous", "foot_spring_only")
NOISY = (*MASSLESS, "foot_viscous")
TRIALS = 3
#: Free drops per setup behind a noisy setup mean. One noisy drop scatters
#: by about 1.8 mJ from the force channel's noise alone (0.15 N RMS at 1 kHz
#: over the loop: its `e_effective_u_force_noise_j`), so a mean of three
#: trials has a standard error near 1.05 mJ whatever the analysis does, and
#: within 1.5 mJ on three trials tests the noise draw, not the analysis.
#: Sixteen bring it to about 0.5 mJ: the mean then tests the bias, on two
#: campaigns (their own drops and noise).
MEAN_TRIALS = 16
MEAN_SEEDS = (7, 1)
ENERGIES = ("e_effective_j", "e_loading_j", "e_return_j")


class Bench:
    """Campaigns and their analysed bags, made once per test run."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self._campaigns: dict[tuple[str, ...], Campaign] = {}
        self._analysed: dict[tuple, dict] = {}

    def campaign(self, setups: tuple[str, ...], trials: int = TRIALS, seed: int = 7) -> Campaign:
        key = (*setups, str(trials), str(seed))
        if key not in self._campaigns:
            plan = Plan(
                tuple(SETUPS[s] for s in setups), free_trials=trials, slow_trials=0, seed=seed
            )
            self._campaigns[key] = build(plan)
        return self._campaigns[key]

    def analysed(
        self, setups: tuple[str, ...], timing: str, *, noisy: bool, lag_s: float = 0.0,
        trials: int = TRIALS, seed: int = 7,
    ):  # fmt: skip
        """(campaign, legdrop-analyze's JSON) of the setups' bag, recorded with these sensors."""
        key = (setups, timing, noisy, lag_s, trials, seed)
        if key not in self._analysed:
            campaign = self.campaign(setups, trials, seed)
            # each timing and campaign its own noise
            noise_seed = 11 + list(TIMINGS).index(timing) + 100 * (seed != 7)
            recording = campaign.record(*sensors(timing, noisy=noisy, lag_s=lag_s), seed=noise_seed)
            name = f"{'-'.join(setups)}-{timing}-{'noisy' if noisy else 'clean'}-{lag_s}-{trials}"
            name += f"-{seed}"
            storage = "sqlite3" if noisy else "mcap"
            bag = write_bag(self.folder / name, recording, storage=storage)
            self._analysed[key] = (campaign, analyze(bag))
        return self._analysed[key]

    def scored(self, setups, timing, *, noisy, setup=None, lag_s=0.0, trials=TRIALS, seed=7):
        campaign, out = self.analysed(
            setups, timing, noisy=noisy, lag_s=lag_s, trials=trials, seed=seed
        )
        truths = [t for t in campaign.first_contacts() if setup in (None, t.setup)]
        return match(truths, out["drops"])


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Bench:
    return Bench(tmp_path_factory.mktemp("unmodelled"))


def report(scored: list[Scored]) -> str:
    return "; ".join(s.describe() for s in scored)


def xfail(reason: str):
    return pytest.mark.xfail(strict=True, reason=reason)


#: The checks the analysis does not meet today (with its defaults: the
#: encoder's clock and the force lag found in the data), with the figures
#: these tests measured: each trial's error of E_effective, or the setup's
#: mean error, as "group[id]": "figure". None of the setup means at
#: present; the noisy foot's lag below.
NOT_MET: dict[str, str] = {}


def case(group: str, *values, id: str):
    """A parameter set, a strict expected failure when NOT_MET lists it."""
    reason = NOT_MET.get(f"{group}[{id}]")
    return pytest.param(*values, id=id, marks=[xfail(reason)] if reason else [])


# ------------------------------------------------------------ noise-free


NOISE_FREE_CASES = [
    case("clean", leg, timing, id=f"{leg}-{timing}") for leg in MASSLESS for timing in TIMINGS
]


@pytest.mark.parametrize(("leg", "timing"), NOISE_FREE_CASES)
def test_noise_free_massless_first_contacts_within_1_percent_or_1_5_mJ(bench, leg, timing):
    scored = bench.scored(MASSLESS, timing, noisy=False, setup=leg)
    assert len(scored) == TRIALS
    assert all(s.within() for s in scored), report(scored)


LAG_CASES = [
    case("lag", leg, lag, id=f"{leg}-{lag * 1e3:.1f}ms")
    for leg in ("viscous", "coulomb")
    for lag in (0.2e-3, 0.8e-3)
]


@pytest.mark.parametrize(("leg", "lag_s"), LAG_CASES)
def test_noise_free_first_contacts_within_1_percent_or_1_5_mJ_with_lagging_force_stamps(
    bench, leg, lag_s
):
    scored = bench.scored(MASSLESS, "10.4kHz", noisy=False, setup=leg, lag_s=lag_s)
    assert all(s.within() for s in scored), report(scored)


#: "Within its stated uncertainty": the stated figure is one standard
#: uncertainty, so a drop is held within the expanded uncertainty of
#: coverage factor 2 (about 95 % for an honest one), and the foot's drops
#: together to an RMS of error / uncertainty of at most 1.4, as the noisy
#: drops are.
COVERAGE = 2.0


FOOT_CASES = [
    case("foot", foot, timing, id=f"{foot}-{timing}") for foot in FEET for timing in TIMINGS
]


@pytest.mark.parametrize(("foot", "timing"), FOOT_CASES)
def test_noise_free_foot_on_its_sole_within_its_stated_uncertainty(bench, foot, timing):
    scored = bench.scored(FEET, timing, noisy=False, setup=foot)
    assert len(scored) == TRIALS
    for s in scored:
        assert s.uncertainty_j, f"no {UNCERTAINTY} ({timing}: {report(scored)})"
        assert abs(s.error_j) <= COVERAGE * s.uncertainty_j, (
            timing, s.describe(), s.uncertainty_j,
        )  # fmt: skip


@pytest.mark.parametrize("foot", FEET)
def test_noise_free_foot_within_its_stated_uncertainty_with_lagging_force_stamps(bench, foot):
    # A foot's contact tells the lag less than a massless one (its first
    # 25 ms ring on the sole and are left out of the fit): each fit states
    # 50 to 100 us, and the drops before the pool knows the lag well carry
    # that in their uncertainty.
    scored = bench.scored(FEET, "10.4kHz", noisy=False, setup=foot, lag_s=0.8e-3)
    assert len(scored) == TRIALS
    for s in scored:
        assert s.uncertainty_j, f"no {UNCERTAINTY}: {report(scored)}"
        assert abs(s.error_j) <= COVERAGE * s.uncertainty_j, (s.describe(), s.uncertainty_j)


@pytest.mark.parametrize("foot", FEET)
def test_noise_free_foot_error_over_uncertainty_has_an_rms_of_at_most_1_4(bench, foot):
    ratios = [
        s.error_j / s.uncertainty_j
        for timing in TIMINGS
        for s in bench.scored(FEET, timing, noisy=False, setup=foot)
        if s.uncertainty_j
    ]
    assert len(ratios) == TRIALS * len(TIMINGS), f"{len(ratios)} drops with an uncertainty"
    rms = math.sqrt(float(np.mean(np.square(ratios))))
    assert rms <= 1.4, f"RMS of error / uncertainty {rms:.2f} over {len(ratios)} drops"


# ----------------------------------------------------------------- noisy


def noisy_scored(
    bench: Bench, setup: str, timing: str, trials: int = TRIALS, seed: int = 7
) -> list[Scored]:
    setups = MASSLESS if setup in MASSLESS else FEET
    return bench.scored(setups, timing, noisy=True, setup=setup, trials=trials, seed=seed)


NOISY_MEAN_CASES = [
    case("mean", setup, timing, seed, id=f"{setup}-{timing}-seed{seed}")
    for seed in MEAN_SEEDS
    for setup in NOISY
    for timing in TIMINGS
]


@pytest.mark.campaign
@pytest.mark.parametrize(("setup", "timing", "seed"), NOISY_MEAN_CASES)
def test_noisy_setup_mean_within_1_percent_or_1_5_mJ(bench, setup, timing, seed):
    scored = noisy_scored(bench, setup, timing, MEAN_TRIALS, seed)
    errors = [s.error_j for s in scored]
    assert len(errors) == MEAN_TRIALS and None not in errors, report(scored)
    truth = float(np.mean([s.truth.e_effective_j for s in scored]))
    mean_error = float(np.mean(errors))
    assert abs(mean_error) <= max(0.01 * abs(truth), 1.5e-3), (
        f"mean error {mean_error * 1e3:+.2f} mJ of {truth * 1e3:.1f} mJ: {report(scored)}"
    )


@pytest.mark.campaign
def test_noisy_composition_rows_are_within_3_5_of_their_stated_standard_errors(bench):
    """Each setup mean of the test above against the composition row's
    standard error (its scatter and the recording's shared lag), and their
    RMS over every setup x encoder x campaign."""
    ratios, beyond = [], []
    for seed in MEAN_SEEDS:
        for setup in NOISY:
            for timing in TIMINGS:
                setups = MASSLESS if setup in MASSLESS else FEET
                _, out = bench.analysed(setups, timing, noisy=True, trials=MEAN_TRIALS, seed=seed)
                (row,) = [r for r in out["composition"] if r["setup"] == setup]
                scored = noisy_scored(bench, setup, timing, MEAN_TRIALS, seed)
                counted = [s for s in scored if s.drop["samples_complete"] and s.drop["lifted_off"]]
                assert row["e_effective_n"] == len(counted), row
                truth = float(np.mean([s.truth.e_effective_j for s in counted]))
                ratio = (row["e_effective_j"] - truth) / row["e_effective_sem_j"]
                ratios.append(ratio)
                if abs(ratio) > 3.5:
                    beyond.append(f"{setup}-{timing}-seed{seed}: {ratio:+.2f}")
    rms = math.sqrt(float(np.mean(np.square(ratios))))
    assert not beyond, f"{beyond} (RMS {rms:.2f})"
    assert 0.5 <= rms <= 1.4, f"RMS of error / standard error {rms:.2f} over {len(ratios)}"


@xfail(
    "a noisy foot's fits state 100 to 350 us, over the 100 us from which a fit is used:"
    " its lag is never measured and every drop keeps force_lag_s (WARN), -34.5 to -42.8 mJ off"
)
def test_noisy_foot_with_lagging_force_stamps_has_its_lag_measured(bench):
    # With the force's noise a foot's contact tells the lag a quarter of
    # what a massless one does (its first 25 ms ring on the sole and stay
    # out of the fit); a recording of them should still come to know it.
    scored = bench.scored(FEET, "10.4kHz", noisy=True, lag_s=0.8e-3)
    assert len(scored) == TRIALS * len(FEET)
    applied = [s for s in scored if s.drop["force_lag_s"] != 0.0]
    assert len(applied) >= len(scored) // 2, report(scored)
    for s in applied:
        assert abs(s.error_j) <= 3.5 * s.uncertainty_j, (s.describe(), s.uncertainty_j)


def all_noisy(bench: Bench) -> list[Scored]:
    return [s for setup in NOISY for timing in TIMINGS for s in noisy_scored(bench, setup, timing)]


def test_noisy_drops_within_3_5_of_their_stated_uncertainty(bench):
    for s in all_noisy(bench):
        assert s.uncertainty_j is not None, f"no {UNCERTAINTY}: {s.describe()}"
        assert abs(s.error_j) <= 3.5 * s.uncertainty_j, (s.describe(), s.uncertainty_j)


@pytest.mark.campaign
def test_noisy_error_over_uncertainty_has_an_rms_between_0_7_and_1_4(bench):
    # Over the sixteen-trial campaigns: the drops of one recording share
    # the error of its pooled lag (its largest part for the first drops),
    # so the few recordings of the three-trial campaign are few draws of
    # it, and their RMS scatters far more than their number of drops says
    # (0.53 there with the lag's uncertainty honest: each drop's lag error
    # within 2.3 of its stated uncertainty, most within 0.6).
    scored = [
        s
        for seed in MEAN_SEEDS
        for setup in NOISY
        for timing in TIMINGS
        for s in noisy_scored(bench, setup, timing, MEAN_TRIALS, seed)
    ]
    assert all(s.uncertainty_j for s in scored), f"no {UNCERTAINTY}"
    ratio = np.array([s.error_j / s.uncertainty_j for s in scored])
    rms = math.sqrt(float(np.mean(ratio**2)))
    assert 0.7 <= rms <= 1.4, f"RMS of error / uncertainty {rms:.2f} over {len(ratio)} drops"


# --------------------------------------------------------- lost samples


@pytest.fixture(scope="module")
def lossy(tmp_path_factory):
    """A viscous session whose second free drop loses 40 ms of force and
    third 10 ms of encoder samples inside their contacts, and whose first
    slow drop 40 ms of force at its deepest: (campaign, JSON)."""
    campaign = build(Plan((SETUPS["viscous"],), free_trials=3, slow_trials=2, seed=7))
    free, slow = campaign.first_contacts("free"), campaign.first_contacts("slow")
    recording = campaign.record(
        *sensors("10.4kHz", noisy=False),
        seed=11,
        force_gaps=((free[1].t_touch_down_s + 0.03, 0.04), (slow[0].t_mid_stance_s, 0.04)),
        encoder_gaps=((free[2].t_touch_down_s + 0.05, 0.01),),
    )
    bag = write_bag(tmp_path_factory.mktemp("lossy") / "bag", recording)
    return campaign, analyze(bag)


def test_drop_with_lost_samples_inside_its_contact_is_reported_warn(lossy):
    campaign, out = lossy
    scored = match(campaign.first_contacts("free") + campaign.first_contacts("slow"), out["drops"])
    levels = [s.drop["level"] for s in scored]
    assert levels == ["OK", "WARN", "WARN", "WARN", "OK"], report(scored)
    for k in (1, 2, 3):
        assert "lost" in scored[k].drop["message"], scored[k].drop["message"]


def test_drop_with_lost_samples_is_left_out_of_the_composition(lossy):
    campaign, out = lossy
    scored = match(campaign.first_contacts("free"), out["drops"])
    (row,) = [r for r in out["composition"] if r["setup"] == "viscous"]
    assert row["e_effective_n"] == 1 and row["e_cfriction_n"] == 1, row
    assert row["e_effective_j"] == scored[0].drop["e_effective_j"]


# ---------------------------------------------- the command and the node


def test_the_command_reads_mcap_and_sqlite3_alike(bench, tmp_path):
    campaign = bench.campaign(MASSLESS)
    recording = campaign.record(*sensors("drift", noisy=True), seed=2)
    outs = [
        analyze(write_bag(tmp_path / storage, recording, storage=storage), subprocess=True)
        for storage in ("mcap", "sqlite3")
    ]
    drops = [[{k: v for k, v in d.items() if k != "bag"} for d in out["drops"]] for out in outs]
    assert len(drops[0]) == 2 * TRIALS * len(MASSLESS) and drops[0] == drops[1]


def figures_of_message(msg) -> dict:
    from legdrop_analysis.drop_messages import figures_of

    return figures_of(msg.status[0] if hasattr(msg, "status") else msg)


def test_live_node_gives_the_figures_of_legdrop_analyze_within_0_1_mJ(make_node, launch, tmp_path):
    from legdrop_daq.contract import DROP_TOPIC, RESULT_QOS, rclpy_qos, topic_spec
    from legdrop_daq.record import message_class
    from legdrop_daq.ros_sandbox import spin_until

    campaign = build(Plan((SETUPS["coulomb"],), free_trials=2, slow_trials=1, seed=5))
    recording = campaign.record(*sensors("slow8", noisy=True), seed=3)
    bag = write_bag(tmp_path / "bag", recording)
    offline = analyze(bag, subprocess=True)["drops"]
    assert len(offline) == 5  # two free drops of two contacts, one slow drop
    listener = make_node("unmodelled_listener")
    live: list[dict] = []
    listener.create_subscription(
        message_class(topic_spec(DROP_TOPIC).msgtype), DROP_TOPIC,
        lambda m: live.append(figures_of_message(m)), rclpy_qos(RESULT_QOS),
    )  # fmt: skip
    node = launch("analysis_node", "--ros-args", "-p", "use_sim_time:=true")
    started = time.monotonic()
    player = launch(
        "legdrop-play", str(bag), "--clock", "--wait-for-subscribers", "1", "--delay", "1.0"
    )
    spin_until([listener], lambda: player.process.poll() is not None, 120.0)
    assert player.wait(timeout=5) == 0, player.output()
    spin_until([listener], lambda: len(live) >= len(offline), 15.0)
    node.stop()
    assert len(live) == len(offline), (node.output(), time.monotonic() - started)
    by_time = {round(d["t_touch_down_s"] - STAMP0, 3): d for d in live}
    for want in offline:
        got = by_time[round(want["t_touch_down_s"] - STAMP0, 3)]
        assert got["bounce"] == want["bounce"] and got["mode"] == want["mode"]
        for key in ENERGIES:
            if want[key] is None:
                assert got[key] is None
            else:
                assert abs(got[key] - want[key]) <= 1e-4, (key, got[key], want[key])
