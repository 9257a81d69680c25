#!/usr/bin/env python3
"""Accuracy through the emulated bench's real nodes, run after run.

Runs the campaigns of tests/test_emulated_bench.py (10 free and 10 slow
drops of spring_only and hydraulic_1214H through the emulated AS5311, the
Arduino stand-in on a pty, the real encoder, force bridge and analysis
nodes over DDS; the analysis told nothing) ``--runs`` times and prints,
per run and over the runs, what scatters from run to run and so is not
asserted by the test:

- E_effective of each first contact against the simulator's true loop:
  the mean and the worst drop per campaign (target: every drop within 1 %;
  free means within 5 %), drops with incomplete samples left out and
  counted;
- the lag applied to the force stamps against their true lag per free
  drop: RMS, median and worst, the uncertainty the analysis stated, and
  how many first contacts were fitted (target: median within 100 us);
- the composition: E_cfriction and E_impact against the truth (target: 2 mJ).

    .venv/bin/python bench/emulated_accuracy.py [--runs 3] [--trials 10]

Each run takes about five minutes of real time; the machine's load average
is printed with every run (the emulated serial path and the sampler feel it).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from legdrop_daq.ros_sandbox import reserve_domain_id, sandbox_env  # noqa: E402


def load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def one_run(trials: int, folder: Path) -> dict[str, float]:
    from emulated_session import (
        CAMPAIGNS,
        composition,
        effective_energy_errors,
        first_contacts,
        lag_errors,
        run_session,
    )

    session = run_session(folder, trials)
    figures: dict[str, float] = {}
    for setup, mode in CAMPAIGNS:
        pairs = first_contacts(session, setup, mode)
        found = sum(len(near) == 1 for _, near in pairs)
        errors = effective_energy_errors(session, setup, mode, complete_only=True, found_only=True)
        left = found - len(errors)
        key = f"{setup} {mode}"
        if not len(errors):
            print(f"  {key}: {found} of {len(pairs)} drops found, none with complete samples")
            continue
        figures[f"{key} mean %"] = float(errors.mean() * 100)
        figures[f"{key} worst %"] = float(np.abs(errors).max() * 100)
        print(f"  {key}: {found} of {len(pairs)} drops found, {left} with incomplete samples;"
              f" E_effective / true loop - 1: mean {errors.mean() * 100:+.2f} %,"
              f" worst {np.abs(errors).max() * 100:.2f} %")  # fmt: skip
        if mode == "free":
            lag, std, fitted = lag_errors(session, (setup, mode))
            if not len(lag):
                continue
            figures[f"{key} lag median us"] = float(np.median(np.abs(lag)) * 1e6)
            figures[f"{key} lag worst us"] = float(np.abs(lag).max() * 1e6)
            print(f"    lag applied minus true: RMS {np.sqrt(np.mean(lag**2)) * 1e6:.0f} us,"
                  f" median |.| {np.median(np.abs(lag)) * 1e6:.0f} us, worst"
                  f" {np.abs(lag).max() * 1e6:.0f} us; stated uncertainty median"
                  f" {np.nanmedian(std) * 1e6:.0f} us; within 3 stated:"
                  f" {int(np.sum(np.abs(lag) <= 3 * std))} of {len(lag)};"
                  f" {fitted} first contacts fitted")  # fmt: skip
    rows = composition(session)
    for setup in ("spring_only", "hydraulic_1214H"):
        free = session.truth[(setup, "free")]
        friction = float(np.mean([d.e_cfriction_j for d in free]))
        row = rows.get(setup)
        if row is None or row.e_cfriction.mean is None:
            print(f"  {setup}: no E_cfriction")
            continue
        figures[f"{setup} E_cfriction error mJ"] = (row.e_cfriction.mean - friction) * 1e3
        print(f"  {setup}: E_cfriction {row.e_cfriction.mean * 1e3:.2f} mJ, true"
              f" {friction * 1e3:.2f} mJ; left out {len(row.left_out)}")  # fmt: skip
    impact = float(np.mean([d.e_impact_loop_j for d in session.truth[("spring_only", "free")]]))
    got = rows["spring_only"].e_impact.mean if "spring_only" in rows else None
    if got is None:
        print("  no E_impact")
        return figures
    figures["E_impact error mJ"] = (got - impact) * 1e3
    print(f"  E_impact {got * 1e3:.2f} mJ, true {impact * 1e3:.2f} mJ")
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--trials", type=int, default=10)
    args = parser.parse_args()
    lease = reserve_domain_id()
    log_dir = tempfile.mkdtemp(prefix="legdrop-bench-roslog-")
    os.environ.update(sandbox_env(lease.domain_id, log_dir))
    import rclpy

    rclpy.init()
    runs = []
    try:
        for k in range(args.runs):
            print(f"run {k + 1} of {args.runs} ({load()}):", flush=True)
            with tempfile.TemporaryDirectory(prefix="legdrop-emulated-") as folder:
                runs.append(one_run(args.trials, Path(folder)))
            print(f"  ({load()})", flush=True)
    finally:
        rclpy.try_shutdown()
        lease.release()
    print(f"\nover {len(runs)} run(s): min .. max")
    for key in sorted({k for r in runs for k in r}):
        values = [r[key] for r in runs if key in r]
        print(f"  {key}: {min(values):+.2f} .. {max(values):+.2f}")


if __name__ == "__main__":
    main()
