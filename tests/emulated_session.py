"""Campaigns through the emulated bench's real nodes, and their truth.

:func:`run_session` runs, one after the other, simulated campaigns through
legdrop_sim.emulated_bench (the emulated AS5311 behind the real
encoder_node, an Arduino stand-in on a pty behind the real
force_bridge_node, condition_node) with one analysis_node process running
through all of them told nothing but its defaults, and collects over DDS
what a lab would see: the batch streams, the legdrop/drop messages and
the work loops. The functions below compare them with the simulator's
truth. Used by tests/test_emulated_bench.py (what holds in every run) and
bench/emulated_accuracy.py (the figures that scatter from run to run).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray

from legdrop_analysis.composition import SetupComposition, compose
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


@dataclass
class Session:
    truth: dict = field(default_factory=dict)  # (setup, mode) -> [DropTruth], host clock
    health: dict = field(default_factory=dict)  # (setup, mode, stream) -> StreamHealth
    drops: list = field(default_factory=list)  # legdrop/drop messages in arrival order
    loops: list = field(default_factory=list)  # legdrop/work_loop tables in arrival order
    logs: dict = field(default_factory=dict)
    forces: dict = field(
        default_factory=dict
    )  # (setup, mode) -> ([tables], true force of host time)
    encoders: dict = field(default_factory=dict)  # (setup, mode) -> [encoder tables]
    conditions: dict = field(default_factory=dict)  # (setup, mode) -> the campaign's Condition
    hip_height: dict = field(default_factory=dict)  # (setup, mode) -> true hip height of host time


def run_session(tmp: Path, trials: int, campaigns: list[tuple[str, str]] = CAMPAIGNS) -> Session:
    """The campaigns through the real nodes (rclpy initialised by the caller).
    One function past 80 lines: the listener and the analysis node live
    across every campaign, and each campaign's bench starts and stops in it."""
    from rclpy.node import Node

    out = Session()
    log = open(tmp / "analysis_node.log", "wb")  # noqa: SIM115 - closed below
    # Told nothing: the encoder's clock and the force stamps' lag from the data.
    analysis = subprocess.Popen(
        [str(BIN / "analysis_node")], stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ)
    )
    node = Node("legdrop_bench_listener")
    current: dict[str, Any] = {"key": None}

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
        for seed, (setup, mode) in enumerate(campaigns, start=1):
            key = (setup, mode)
            for stream in (ENCODER, FORCE):
                out.health[(*key, stream.name)] = StreamHealth(stream)
            # (a lead of 20 s: on a busy machine the nodes take over 6 s to come up)
            config = EmulatedBenchConfig(
                setup=setup, mode=mode, trials=trials, seed=seed, lead_s=20.0
            )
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


def first_contacts(session: Session, setup: str, mode: str) -> list[tuple[Any, list[dict]]]:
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


def effective_energy_errors(
    session: Session, setup: str, mode: str, *, complete_only: bool = False, found_only=False
) -> np.ndarray:
    """E_effective / the true loop - 1 of each drop (found once each;
    ``found_only``: of the drops found once); ``complete_only``: of the
    drops whose samples were complete."""
    errors = []
    for truth, near in first_contacts(session, setup, mode):
        if found_only and len(near) != 1:
            continue
        (got,) = near
        if complete_only and not got.get("samples_complete", True):
            continue
        errors.append(got["e_effective_j"] / truth.e_loop_j - 1.0)
    return np.array(errors)


def composition(session: Session) -> dict[str, SetupComposition]:
    return {row.setup: row for row in compose(results_from_messages(session.drops, session.loops))}


def force_lag_s(t: np.ndarray, f: np.ndarray, ground_force) -> float:
    """The lag of force samples (t, f) against the true ground force: f(t)
    is the true force at t + lag (lag < 0: stamped late), on a 10 us grid."""
    lags = np.arange(-2e-3, 2e-3 + 1e-9, 1e-5)
    rms = [np.sqrt(np.mean((f - ground_force(t + lag)) ** 2)) for lag in lags]
    return float(lags[int(np.argmin(rms))])


def position_lag_s(t: np.ndarray, y: np.ndarray, hip_height) -> float:
    """The lag of position samples (t, y) against the true hip height, as
    force_lag_s (an offset of the positions is fitted alongside)."""
    lags = np.arange(-1e-3, 1e-3 + 1e-9, 5e-6)
    spread = []
    for lag in lags:
        r = y - hip_height(t + lag)
        spread.append(np.mean(np.abs(r - np.median(r))))
    return float(lags[int(np.argmin(spread))])


def lag_errors(session: Session, key: tuple[str, str]) -> tuple[np.ndarray, np.ndarray, int]:
    """Per free drop of campaign ``key``: the lag the analysis applied minus
    the true lag of the force stamps against the positions, the standard
    uncertainty it stated, and how many first contacts were fitted (drops
    not found once are left out).

    The true lag: the force's against the true ground force, less the
    positions' against the true hip height (a read returns the AS5311's
    latest internal sample, on average half its period older than the
    read, which the analysis puts right; the rest is the encoder node's
    stamps)."""
    half_internal = 0.5 / 10.4e3
    tables, ground_force = session.forces[key]
    force = np.concatenate(tables)
    force = force[force[:, 3] == 0]
    enc = np.concatenate(session.encoders[key])
    enc = enc[(enc[:, 3].astype(int) & ENCODER.unusable_flags) == 0]
    errors, stds, fitted = [], [], 0
    for truth, near in first_contacts(session, *key):
        if len(near) != 1:
            continue
        f_in = (force[:, 1] > truth.t_touch_down_s) & (force[:, 1] < truth.t_lift_off_s)
        e_in = (enc[:, 1] > truth.t_touch_down_s) & (enc[:, 1] < truth.t_lift_off_s)
        force_late = -force_lag_s(force[f_in, 1], force[f_in, 2], ground_force)
        position_late = -position_lag_s(enc[e_in, 1], enc[e_in, 2], session.hip_height[key])
        (got,) = near
        fitted += got["force_lag_fit_s"] is not None and got["force_lag_fit_refused"] is None
        errors.append(got["force_lag_s"] - (force_late - (position_late - half_internal)))
        stds.append(got["force_lag_std_s"] if got["force_lag_std_s"] is not None else np.nan)
    return np.array(errors), np.array(stds), fitted
