#!/usr/bin/env python3
"""Benchmark of the paper's model: the study table and the solver settings.

Prints, in one run:
- the time of the whole study table (ten calibrations and the twenty
  perturbed drops) with the default settings, best of a few runs;
- for the thirty drops of the table (each set's coefficient from h0 - 2.5 cm,
  h0 and h0 + 2.5 cm): the time per drop with the default settings and with
  the original study's (RK45, rtol = atol = 1e-5, max step 1e-5 s, flight
  integrated), their ratio, and the largest difference of dissipated energy
  between the two;
- the largest difference of the default settings from a converged
  reference (tolerances 1000 times tighter), over the same drops;
- the load average before and after (the machine is shared).

Targets: the table in under 2 s, at least 200 times faster per
drop than the original settings, differences below 0.01 mJ.

    .venv/bin/python bench/sim_table.py [--drops N]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

from legdrop_sim.calibration import damper_of
from legdrop_sim.drop import DEFAULT_SETTINGS, ORIGINAL_SETTINGS, simulate_drop
from legdrop_sim.study import STEP_M, format_table, study_table

H0 = 0.14


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--drops", type=int, default=30, help="drops timed with the original settings"
    )
    parser.add_argument("--repeat", type=int, default=5, help="runs of the whole table")
    args = parser.parse_args()
    print(f"load average before: {load()}")

    times = []
    for _ in range(args.repeat):
        start = time.perf_counter()
        rows = study_table()
        times.append(time.perf_counter() - start)
    print(format_table(rows))
    print()
    print(
        f"whole table, default settings ({DEFAULT_SETTINGS.method}, rtol {DEFAULT_SETTINGS.rtol:g},"
        f" atol {DEFAULT_SETTINGS.atol:g}): best {min(times):.3f} s, worst {max(times):.3f} s"
        f" of {args.repeat} runs (target < 2 s)"
    )

    drops = [(row, height) for row in rows for height in (H0 - STEP_M, H0, H0 + STEP_M)][
        : args.drops
    ]
    # the original settings with the flight in closed form: how much of the
    # speed-up is the closed-form flight, how much the integrator
    original_contact = dataclasses.replace(ORIGINAL_SETTINGS, analytic_flight=True)
    t_default = t_original = t_contact = 0.0
    worst_original = worst_converged = 0.0
    tight = DEFAULT_SETTINGS.tightened(1000.0)
    for row, height in drops:
        damper = damper_of(row.damper, row.coefficient)
        start = time.perf_counter()
        default = simulate_drop(height, damper)
        t_default += time.perf_counter() - start
        start = time.perf_counter()
        original = simulate_drop(height, damper, settings=ORIGINAL_SETTINGS)
        t_original += time.perf_counter() - start
        start = time.perf_counter()
        simulate_drop(height, damper, settings=original_contact)
        t_contact += time.perf_counter() - start
        converged = simulate_drop(height, damper, settings=tight)
        worst_original = max(worst_original, abs(default.e_dissipated_j - original.e_dissipated_j))
        worst_converged = max(
            worst_converged, abs(default.e_dissipated_j - converged.e_dissipated_j)
        )
    n = len(drops)
    per_default, per_original = t_default / n, t_original / n
    print(
        f"per drop over {n} drops of the table: default {per_default * 1e3:.2f} ms,"
        f" original settings (RK45, 1e-5, max step 1e-5 s) {per_original * 1e3:.0f} ms:"
        f" {per_original / per_default:.0f} times faster (target >= 200)"
    )
    print(
        f"  of which the closed-form flight: original settings with it take"
        f" {t_contact / n * 1e3:.0f} ms per drop ({t_contact / t_default:.0f} times the default)"
    )
    print(
        f"largest |E_D default - E_D original|:  {worst_original * 1e3:.2e} mJ (target < 0.01 mJ)"
    )
    print(
        f"largest |E_D default - E_D converged|: {worst_converged * 1e3:.2e} mJ"
        " (tolerances 1000 x tighter; target < 0.01 mJ)"
    )
    print(f"load average after: {load()}")


if __name__ == "__main__":
    main()
