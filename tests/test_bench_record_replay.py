"""Record the emulated bench, replay it, analyse it offline: the same drops three times.

The emulated bench (real encoder_node, force_bridge_node and condition_node
behind emulated devices) runs about 30 s of drops while a live analysis_node
analyses them and legdrop-record records every topic. Then the bag is
replayed with legdrop-play (and /clock) into a fresh analysis_node started
with use_sim_time, and legdrop-analyze reads the same bag offline. All three
must give the same figures for every contact.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from written_digits import uncertainty_half_step

from legdrop_analysis.drop_messages import figures_of
from legdrop_daq.contract import DROP_TOPIC, RESULT_QOS, rclpy_qos
from legdrop_daq.ros_sandbox import spin_until
from legdrop_sim.emulated_bench import EmulatedBench, EmulatedBenchConfig

BIN = Path(sys.executable).parent
ENERGIES = ("e_effective_j", "e_loading_j", "e_return_j")
SAME = ("index", "bounce", "setup", "mode", "lifted_off")
#: Figures the live message rounds, with half its step (docs/analysis.md,
#: "Digits"): the live and the offline figures agree to that.
ROUNDED = {"t_touch_down_s": 0.5e-6, "t_lift_off_s": 0.5e-6, "max_compression_m": 0.5e-7,
           "peak_force_n": 0.5e-3, "contact_time_s": 0.5e-6, "touch_down_speed_mps": 0.5e-5,
           **dict.fromkeys(ENERGIES, 0.5e-6)}  # fmt: skip

pytestmark = pytest.mark.timeout(600)


def by_contact(figures):
    return {(f["index"], f["bounce"]): f for f in figures}


def assert_same(reference, other, what):
    assert set(other) == set(reference), what
    for key, want in reference.items():
        got = other[key]
        for name, half_step in ROUNDED.items():
            if want[name] is None:
                assert got[name] is None, (what, key, name)
            else:
                step = max(half_step, uncertainty_half_step(name, want, got))
                # (a stamp near 1.8e9 s is a float with 0.24 us steps)
                step += 2.0 * math.ulp(want[name])
                assert abs(got[name] - want[name]) <= step + 1e-12, (what, key, name)
        for name in SAME:
            assert got[name] == want[name], (what, key, name)


def test_live_replayed_and_offline_analyses_agree(make_node, launch, tmp_path):
    listener = make_node("legdrop_record_listener")
    live, replayed = [], []
    target = {"list": live}
    listener.create_subscription(
        DiagnosticArray, DROP_TOPIC, lambda m: target["list"].append(figures_of(m)),
        rclpy_qos(RESULT_QOS),
    )  # fmt: skip
    bag = tmp_path / "bench_bag"
    analysis = launch("analysis_node")
    recorder = launch("legdrop-record", str(bag))
    config = EmulatedBenchConfig(setup="hydraulic_1214H", mode="free", trials=5, seed=11)
    workdir = tmp_path / "bench"
    workdir.mkdir()
    with EmulatedBench(config, workdir=workdir) as bench:
        end = bench.end_time + 1.5
        spin_until([listener], lambda: time.time() > end or bench.failed() is not None, 120.0)
        assert bench.failed() is None
        trials = len(bench.campaign.drops)
    spin_until([listener], lambda: False, 1.5)
    assert recorder.stop() == 0, recorder.output()
    analysis.stop()
    assert len([f for f in live if f["bounce"] == 0]) == trials, analysis.output()

    # replay the inputs (not the live results, which are in the bag too)
    target["list"] = replayed
    fresh = launch("analysis_node", "--ros-args", "-p", "use_sim_time:=true")
    player = launch(
        "legdrop-play", str(bag), "--clock", "--wait-for-subscribers", "1", "--delay", "1.0",
        "--topics", "/legdrop/encoder/samples", "/legdrop/force/samples", "/legdrop/condition",
    )  # fmt: skip
    assert player.wait(timeout=180) == 0, player.output()
    spin_until([listener], lambda: len(replayed) >= len(live), 10.0)
    fresh.stop()

    offline = subprocess.run(
        [str(BIN / "legdrop-analyze"), str(bag), "--json", "--no-progress"],
        check=False, capture_output=True, text=True, env=dict(os.environ), timeout=300,
    )  # fmt: skip
    assert offline.returncode == 0, offline.stderr
    offline_drops = json.loads(offline.stdout)["drops"]

    reference = by_contact(live)
    assert_same(reference, by_contact(replayed), "replayed into a fresh node")
    assert_same(reference, by_contact(offline_drops), "offline from the bag")
