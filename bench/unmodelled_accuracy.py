#!/usr/bin/env python3
"""Accuracy of legdrop-analyze on drops that legdrop_sim did not make.

The drops come from the second generator of the tests (tests/second_bench:
the paper's knee law with a massless foot, and a 15 g foot on a Hertzian
rubber sole; the AS5311 and the force channel modelled anew). Each setup's
campaign (free drops from 14 cm and slow drops) is sampled by every encoder
timing model, noise-free and noisy, written to a bag and analysed with
``legdrop-analyze BAG --json``, told nothing about the sensors. Prints, per
setup x encoder timing x noise, the error of each first contact's
E_effective against the loop area of the true signals: mean and worst (mJ
and % of the truth), and the RMS of error / stated uncertainty
(``e_effective_uncertainty_j``; "-" while the analysis does not report it).

    .venv/bin/python bench/unmodelled_accuracy.py [--trials 10] [--slow 3] [--seed 1]
        [--setups viscous,coulomb,...] [--timings no_hold,10.4kHz,...]
        [--noise off,on] [--lag-ms 0] [--storage mcap]

Nothing here is tuned: the generator's constants are physical choices
stated in tests/second_bench/legs.py and campaign.py.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from second_bench.bags import write_bag  # noqa: E402
from second_bench.campaign import SETUPS, Plan, build  # noqa: E402
from second_bench.scoring import Scored, analyze, match  # noqa: E402
from second_bench.sensors import TIMINGS, sensors  # noqa: E402


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=10, help="free drops per setup (default 10)")
    p.add_argument("--slow", type=int, default=3, help="slow drops per setup (default 3)")
    p.add_argument("--seed", type=int, default=1, help="campaign and sensor seed (default 1)")
    p.add_argument("--setups", default=",".join(SETUPS), help="comma-separated setups")
    p.add_argument("--timings", default=",".join(TIMINGS), help="comma-separated timings")
    p.add_argument("--noise", default="off,on", help="off, on or off,on (default)")
    p.add_argument("--lag-ms", type=float, default=0.0, help="force stamp lag, ms (default 0)")
    p.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    args = p.parse_args(argv)
    bad = [s for s in args.setups.split(",") if s not in SETUPS]
    bad += [t for t in args.timings.split(",") if t not in TIMINGS]
    bad += [n for n in args.noise.split(",") if n not in ("off", "on")]
    if bad or args.trials < 1 or args.slow < 0:
        p.error(f"unknown or bad value(s): {', '.join(bad) or 'trials/slow'}")
    return args


def stats(scored: list[Scored]) -> dict[str, str]:
    """Table cells of one row: n, mean and worst error, RMS of error / uncertainty."""
    found = [s for s in scored if s.error_j is not None]
    missing = len(scored) - len(found)
    if not found:
        return {"n": f"0 ({missing} missing)", "mean": "-", "worst": "-", "rms": "-", "warn": "-"}
    err = np.array([s.error_j for s in found])
    truth = np.array([s.truth.e_effective_j for s in found])
    worst = int(np.argmax(np.abs(err)))

    def cell(e_j: float, t_j: float) -> str:
        pct = f" ({100 * e_j / t_j:+.2f} %)" if abs(t_j) > 1e-3 else ""
        return f"{e_j * 1e3:+.2f}{pct}"

    unc = [s.uncertainty_j for s in found]
    rms = (
        f"{math.sqrt(np.mean((err / np.array(unc)) ** 2)):.2f}"
        if all(u is not None and u > 0 for u in unc)
        else "-"
    )
    warn = sum(1 for s in found if s.drop["level"] != "OK")
    return {
        "n": f"{len(found)}" + (f" ({missing} missing)" if missing else ""),
        "mean": cell(float(err.mean()), float(truth.mean())),
        "worst": cell(float(err[worst]), float(truth[worst])),
        "rms": rms,
        "warn": str(warn),
        "short": f"{err.mean() * 1e3:+.1f} / {err[worst] * 1e3:+.1f}",
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    started = time.monotonic()
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(
        f"{args.trials} free + {args.slow} slow drops per setup, seed {args.seed},"
        f" force lag {args.lag_ms} ms, {args.storage} bags; legdrop-analyze BAG --json"
    )
    print()
    print("| setup | drops | encoder | noise | n | mean error mJ (%) | worst mJ (%) |"
          " RMS err/u | WARN |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    workdir = Path(tempfile.mkdtemp(prefix="unmodelled-"))
    timings, noises = args.timings.split(","), args.noise.split(",")
    compact: dict[tuple[str, str], dict[str, str]] = {}
    for name in args.setups.split(","):
        plan = Plan((SETUPS[name],), free_trials=args.trials, slow_trials=args.slow, seed=args.seed)
        campaign = build(plan)
        for timing in timings:
            for noise in noises:
                enc, frc = sensors(timing, noisy=noise == "on", lag_s=args.lag_ms * 1e-3)
                noise_seed = args.seed + list(TIMINGS).index(timing)  # each timing its own noise
                recording = campaign.record(enc, frc, seed=noise_seed)
                bag = write_bag(
                    workdir / f"{name}-{timing}-{noise}", recording, storage=args.storage
                )
                drops = analyze(bag)["drops"]
                shutil.rmtree(bag)
                for mode in ("free", "slow"):
                    truths = campaign.first_contacts(mode)
                    if not truths:
                        continue
                    row = stats(match(truths, drops))
                    if mode == "free":
                        compact.setdefault((name, noise), {})[timing] = row.get("short", "-")
                    print(
                        f"| {name} | {mode} | {timing} | {noise} | {row['n']} | {row['mean']}"
                        f" | {row['worst']} | {row['rms']} | {row['warn']} |",
                        flush=True,
                    )
    shutil.rmtree(workdir, ignore_errors=True)
    print()
    print("free drops' first contacts, mean / worst error of E_effective (mJ):")
    print()
    print("| setup | noise | " + " | ".join(timings) + " |")
    print("|---|---|" + "---|" * len(timings))
    for (name, noise), cells in compact.items():
        print(f"| {name} | {noise} | " + " | ".join(cells[t] for t in timings) + " |")
    print()
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())};"
          f" {time.monotonic() - started:.0f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
