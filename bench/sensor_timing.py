#!/usr/bin/env python3
"""The sensors' timing found in the data: accuracy and cost.

Prints, with the analysis told nothing about the sensors (its defaults):

- clock: every first contact's E_effective against its truth, for encoders
  without a sample-and-hold, with a 10.4 kHz hold, and with the hold's clock
  8 % slow and 8 % fast; noise-free, massless foot; on two generators: the
  closed-form drops of tests/analytic_drops.py (truth from the energy
  balance) and the simulator (legdrop_sim, truth the true loop area). The
  target: within 1 % or 1.5 mJ, the larger, for every drop;
- lag: simulated free drops of every setup (the default bench: 15 g foot,
  sensor noise) with the force stamps put late by 0 and 0.3 ms, analysed
  with force_alignment none and fit: E_effective's mean and worst error
  against the true loop, and the pooled lag applied against the lag put on;
- cost: CPU time per contact of the encoder clock, the force lag and the
  rest of the analysis, in the same run (process time, so the machine's
  other load weighs less).

    .venv/bin/python bench/sensor_timing.py [--trials 5] [--only clock,lag,cost]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from analytic_drops import Leg, Sensors, drop_sequence, feed, sample  # noqa: E402

from legdrop_analysis import sensor_timing  # noqa: E402
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser  # noqa: E402
from legdrop_daq.contract import STAMP  # noqa: E402
from legdrop_sim.campaign import simulate_campaign  # noqa: E402
from legdrop_sim.config import config_from_parameters  # noqa: E402

STAMP0 = 1.7e9
NOMINAL = 10.4e3
ENCODERS = {"no hold": 0.0, "10.4 kHz hold": NOMINAL, "8 % slow": 0.92 * NOMINAL,
            "8 % fast": 1.08 * NOMINAL}  # fmt: skip
SETUPS = ("spring_only", "diaphragm", "hydraulic_1214H", "hydraulic_1210M")
LEGS = {"friction": Leg(k=2000.0, f0=1.5), "viscous": Leg(k=2000.0, d=10.0, f0=0.5),
        "strongly damped": Leg(k=2000.0, d=30.0, f0=1.5)}  # fmt: skip


def load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def first_contacts(results, truths_t_td):
    out = []
    for t_td in truths_t_td:
        near = [
            r for r in results if r.bounce == 0 and abs(r.figures["t_touch_down_s"] - t_td) < 0.05
        ]
        out.append(near[0] if len(near) == 1 else None)
    return out


def verdict(errors: np.ndarray, truth: np.ndarray) -> str:
    limit = np.maximum(0.01 * truth, 1.5e-3)
    worst = float(np.max(np.abs(errors) / limit))
    return f"worst {np.max(np.abs(errors)) * 1e3:.2f} mJ, {worst:.2f} of the limit"


def clock(trials: int) -> None:
    print(
        "\n## E_effective, analysis told nothing, noise-free, massless foot (every first contact)"
    )
    print("| generator | setup | encoder | drops | mean error | worst error | worst / limit |")
    print("|---|---|---|---|---|---|---|")
    clean = dict(encoder_noise_m=0.0, encoder_lsb_m=0.0, force_noise_n=0.0, force_lsb_n=0.0)
    for name, leg in LEGS.items():
        for label, rate in ENCODERS.items():
            seq = drop_sequence(leg, drops=trials, bounces=1)
            encoder, force = sample(seq, Sensors(encoder_internal_rate_hz=rate, **clean))
            results = feed(DropAnalyser(AnalysisSettings()), encoder, force)
            truths = [tr for tr in seq.truths if tr.bounce == 0]
            got = first_contacts(results, [STAMP0 + tr.t_td for tr in truths])
            pairs = zip(got, truths, strict=True)
            err = np.array([g.figures["e_effective_j"] - tr.energy for g, tr in pairs])
            true = np.array([tr.energy for tr in truths])
            row(f"closed form | {name}", label, err, true)
    for setup in SETUPS[:3]:
        for label, rate in ENCODERS.items():
            cfg = config_from_parameters({
                "foot_mass_kg": 0.0, "encoder_noise_m": 0.0, "force_noise_n": 0.0,
                "encoder_quantise": False, "force_quantise": False,
                "encoder_internal_rate_hz": rate,
            })  # fmt: skip
            run = simulate_campaign(setup, "free", trials=trials, height_m=0.14, seed=3, config=cfg)
            results = feed(
                DropAnalyser(AnalysisSettings(setup=setup)),
                run.encoder_table(STAMP0), run.force_table(STAMP0),
            )  # fmt: skip
            got = first_contacts(results, [STAMP0 + d.t_touch_down_s for d in run.drops])
            pairs = zip(got, run.drops, strict=True)
            err = np.array([g.figures["e_effective_j"] - d.e_loop_j for g, d in pairs])
            true = np.array([d.e_loop_j for d in run.drops])
            row(f"simulator | {setup}", label, err, true)


def row(what: str, label: str, err: np.ndarray, true: np.ndarray) -> None:
    limit = np.maximum(0.01 * true, 1.5e-3)
    print(f"| {what} | {label} | {len(err)} | {err.mean() * 1e3:+.2f} mJ |"
          f" {np.max(np.abs(err)) * 1e3:.2f} mJ | {np.max(np.abs(err) / limit):.2f} |")  # fmt: skip


def lagged(force: np.ndarray, lag_s: float) -> np.ndarray:
    out = force.copy()
    out[:, STAMP] += lag_s
    return out


def lag(trials: int) -> None:
    print("\n## force stamps put late, default bench (15 g foot, noise), free drops")
    print("## E_effective against the true loop: mean (worst); applied lag minus the lag put on")
    print("| setup | lag put on | none: E error | fit: E error | fit: lag error mean (worst) |"
          " fit: force_lag_std_s (last drop) |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for setup in SETUPS:
        run = simulate_campaign(setup, "free", trials=trials, height_m=0.14, seed=5)
        enc, frc = run.encoder_table(STAMP0), run.force_table(STAMP0)
        truth = np.array([d.e_loop_j for d in run.drops])
        t_td = [STAMP0 + d.t_touch_down_s for d in run.drops]
        for lag_s in (0.0, 300e-6):
            cells = []
            applied = std = None
            for mode in ("none", "fit"):
                settings = AnalysisSettings(setup=setup, force_alignment=mode)
                got = first_contacts(feed(DropAnalyser(settings), enc, lagged(frc, lag_s)), t_td)
                e = np.array([g.figures["e_effective_j"] for g in got])
                rel = e / truth - 1
                cells.append(f"{rel.mean() * 100:+.2f} % ({np.max(np.abs(rel)) * 100:.2f} %)")
                if mode == "fit":
                    applied = np.array([g.figures["force_lag_s"] for g in got]) - lag_s
                    std = got[-1].figures["force_lag_std_s"]
            print(f"| {setup} | {lag_s * 1e6:.0f} us | {cells[0]} | {cells[1]} |"
                  f" {applied.mean() * 1e6:+.1f} ({np.max(np.abs(applied)) * 1e6:.1f}) us |"
                  f" {std * 1e6 if std is not None else float('nan'):.1f} us |")  # fmt: skip


def cost(trials: int) -> None:
    print("\n## cost per contact (CPU), hydraulic_1214H free drops, each bouncing to rest")
    run = simulate_campaign("hydraulic_1214H", "free", trials=trials, height_m=0.14, seed=2)
    enc, frc = run.encoder_table(STAMP0), run.force_table(STAMP0)
    spent = {"clock": 0.0, "lag": 0.0, "noise": 0.0}

    def timed(name, f):
        def inner(*a, **k):
            start = time.process_time()
            try:
                return f(*a, **k)
            finally:
                spent[name] += time.process_time() - start

        return inner

    cls = sensor_timing.SensorTiming
    originals = (cls.encoder_clock, cls.force_lag, cls.flight_noise)
    cls.encoder_clock = timed("clock", cls.encoder_clock)
    cls.force_lag = timed("lag", cls.force_lag)
    cls.flight_noise = staticmethod(timed("noise", cls.flight_noise))
    try:
        cases = (
            (
                "encoder clock 0 (none), force_alignment none",
                dict(encoder_internal_rate_hz=0, force_alignment="none"),
            ),
            ("encoder clock auto, force_alignment none", dict(force_alignment="none")),
            ("defaults (auto, fit)", {}),
        )
        for label, kw in cases:
            for key in spent:
                spent[key] = 0.0
            start = time.process_time()
            results = feed(DropAnalyser(AnalysisSettings(setup="hydraulic_1214H", **kw)), enc, frc)
            total = time.process_time() - start
            n = len(results)
            rest = total - sum(spent.values())
            each = {key: value / n * 1e3 for key, value in spent.items()}
            print(f"- {label}: {total:.2f} s for {run.duration_s:.0f} s of data"
                  f" ({run.duration_s / total:.0f} x real time), {n} contacts; per contact"
                  f" clock {each['clock']:.2f} ms, lag {each['lag']:.2f} ms,"
                  f" noise {each['noise']:.2f} ms, the rest {rest / n * 1e3:.2f} ms")  # fmt: skip
    finally:
        cls.encoder_clock, cls.force_lag, cls.flight_noise = originals


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--only", default="clock,lag,cost")
    args = parser.parse_args()
    print(f"bench/sensor_timing.py --trials {args.trials} ({load()})")
    parts = args.only.split(",")
    if "clock" in parts:
        clock(args.trials)
    if "lag" in parts:
        lag(args.trials)
    if "cost" in parts:
        cost(max(args.trials, 10))
    print(f"\n({load()})")


if __name__ == "__main__":
    main()
