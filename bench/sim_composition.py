#!/usr/bin/env python3
"""The simulated bench against the paper, through the real pipeline.

For each setup of the paper's composition table (DESIGN.md 2) at its
orifice, free drops from 14 cm and slow drops, ``--trials`` each, are
written with ``legdrop-sim bag`` and analysed together with
``legdrop-analyze --spring-only-setup spring_only --json``; the table it
finds is printed beside the paper's, with each entry's residual and
whether it is within 8 % or 5 mJ (the larger). Then the isolated 1214H
(``legdrop-sim bag --setup damper_only``, 280 g, analysed with
``--damper-setup damper_only``) at its orifices: peak force, fitted rate
and energy beside the paper's figures. The load average is printed
before and after (the timings of a shared machine vary; the figures do
not depend on them).

    .venv/bin/python bench/sim_composition.py [--trials 3] [--seed 1] [--keep DIR]

The parameters are the simulator's defaults (identified by
``legdrop-sim identify`` on the model's truth); nothing here is tuned.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
#: (setup, orifice) of the paper's table and its row (mJ): E_effective,
#: E_cfriction, E_impact, E_viscous.
PAPER = {
    ("spring_only", ""): (91.0, 60.0, 31.0, 0.0),
    ("diaphragm", "c"): (100.0, 67.0, 31.0, 2.0),
    ("hydraulic_1214H", "c"): (150.0, 60.0, 31.0, 59.0),
    ("hydraulic_1210M", "b"): (401.0, 38.0, 31.0, 332.0),
}
KEYS = ("e_effective_j", "e_cfriction_j", "e_impact_j", "e_viscous_j")
#: The isolated 1214H (280 g): (orifice, height m) -> the paper's figures.
ISOLATED = {
    ("b", 0.03): "about 45 N at 0.6 m/s, 56 mJ",
    ("b", 0.07): "about 65 N at 0.9 m/s, 116 mJ",
    ("a", 0.05): "91 to 192 N s/m over the settings, 89 to 81 mJ",
    ("b", 0.05): "91 to 192 N s/m over the settings, 89 to 81 mJ",
    ("c", 0.05): "91 to 192 N s/m over the settings, 89 to 81 mJ",
}


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def run(*args: object, timeout: float = 900) -> str:
    done = subprocess.run(
        [str(a) for a in args], capture_output=True, text=True, timeout=timeout, check=False
    )
    if done.returncode != 0:
        raise SystemExit(f"{args[0]} failed ({done.returncode}): {done.stderr.strip()}")
    return done.stdout


def tolerance_mj(paper: float) -> float:
    return max(0.08 * abs(paper), 5.0)


def composition_table(workdir: Path, trials: int, seed: int) -> tuple[list[str], bool]:
    bags = []
    for (setup, orifice), _ in PAPER.items():
        for mode in ("free", "slow"):
            bag = workdir / f"{setup}_{orifice or 'none'}_{mode}"
            extra = ["--orifice", orifice] if orifice else []
            run(BIN / "legdrop-sim", "bag", bag, "--setup", setup, *extra, "--mode", mode,
                "--trials", trials, "--seed", seed)  # fmt: skip
            bags.append(bag)
    out = json.loads(run(BIN / "legdrop-analyze", *bags, "--json", "--no-progress",
                         "--spring-only-setup", "spring_only"))  # fmt: skip
    rows = {(r["setup"], r["orifice"] or ""): r for r in out["composition"]}
    lines = [
        f"{'setup':22} {'':12} {'E_effective':>16} {'E_cfriction':>16} {'E_impact':>16}"
        f" {'E_viscous':>16}   (mJ; simulated +- std over {trials} trials / paper)"
    ]
    ok = True
    for (setup, orifice), paper in PAPER.items():
        row = rows[(setup, orifice)]
        label = setup + (f"/{orifice}" if orifice else "")
        sim_cells, res_cells = [], []
        for key, p in zip(KEYS, paper, strict=True):
            mean, std = row[key], row[key.replace("_j", "_std_j")]
            value = 1e3 * mean
            within = abs(value - p) <= tolerance_mj(p)
            ok &= within
            sim_cells.append(f"{value:6.1f} +-{1e3 * (std or 0.0):4.1f} /{p:4.0f}")
            res_cells.append(f"{value - p:+6.1f}{'' if within else ' !'}".rjust(16))
        lines.append(f"{label:22} {'simulated':12} " + " ".join(c.rjust(16) for c in sim_cells))
        lines.append(f"{'':22} {'residual':12} " + " ".join(res_cells))
        if row["warnings"]:
            lines.append(f"{'':22} warnings: {'; '.join(row['warnings'])}")
    lines.append("('!': outside 8 % or 5 mJ of the paper's figure, the larger)")
    return lines, ok


def isolated_table(workdir: Path, trials: int, seed: int) -> list[str]:
    lines = [
        f"{'orifice':8} {'height':>7} {'v_TD':>9} {'peak':>9} {'rate':>12} {'energy':>10}   paper"
    ]
    for (orifice, height), paper in ISOLATED.items():
        bag = workdir / f"damper_{orifice}_{round(height * 100)}cm"
        truth = workdir / f"{bag.name}.json"
        run(BIN / "legdrop-sim", "bag", bag, "--setup", "damper_only", "--orifice", orifice,
            "--mode", "free", "--trials", trials, "--height", height, "--seed", seed,
            "--truth", truth)  # fmt: skip
        out = json.loads(run(BIN / "legdrop-analyze", bag, "--json", "--no-progress",
                             "--damper-setup", "damper_only"))  # fmt: skip
        drops = [d for d in out["drops"] if d["bounce"] == 0 and d.get("damper_rate_nspm")]
        speeds = [t["touch_down_speed_mps"] for t in json.loads(truth.read_text())]

        def mean(key: str, ds: list = drops) -> float:
            return sum(d[key] for d in ds) / len(ds) if ds else math.nan

        v_td = sum(speeds) / len(speeds)
        if not drops:
            firsts = [d for d in out["drops"] if d["bounce"] == 0]
            why = "; ".join(sorted({d["message"] for d in firsts}))
            lines.append(f"{orifice:8} {100 * height:5.1f}cm {v_td:5.2f} m/s  no damper fit"
                         f" ({why or 'no settling slope'})   {paper}")  # fmt: skip
            continue
        clipped = any("flagged force sample" in d["message"] for d in drops)
        lines.append(
            f"{orifice:8} {100 * height:5.1f}cm {v_td:5.2f} m/s"
            f" {mean('peak_force_n'):7.1f} N {mean('damper_rate_nspm'):7.1f} N s/m"
            f" {1e3 * mean('damper_e_dissipated_j'):7.1f} mJ   {paper}"
            + ("  (the peak beyond the force channel's rail)" if clipped else "")
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3, help="drops per setup and mode")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--keep", type=Path, help="keep the bags in this (new) folder")
    args = parser.parse_args()
    print(f"load average before: {load()}")
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="legdrop-composition-") as tmp:
        workdir = args.keep or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        lines, ok = composition_table(workdir, args.trials, args.seed)
        print("\n".join(lines))
        print()
        print("The isolated 1214H, 280 g (free fall from the height; the analysis's figures):")
        print("\n".join(isolated_table(workdir, args.trials, args.seed)))
    print(f"\n{time.monotonic() - started:.0f} s; load average after: {load()}")
    print("composition: every entry within 8 % or 5 mJ" if ok else "composition: NOT all within")


if __name__ == "__main__":
    main()
