"""The simulated bench against the paper's composition table (DESIGN.md 2),
through the real pipeline: ``legdrop-sim bag`` writes free and slow drops of
each setup at its orifice, ``legdrop-analyze`` finds the table. Each entry
must be within 8 % or 5 mJ (the larger) of the paper's; bench/sim_composition.py
prints the same table with more trials."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
#: The paper's table, mJ: E_effective, E_cfriction, E_impact, E_viscous.
PAPER = {
    ("spring_only", ""): (91.0, 60.0, 31.0, 0.0),
    ("diaphragm", "c"): (100.0, 67.0, 31.0, 2.0),
    ("hydraulic_1214H", "c"): (150.0, 60.0, 31.0, 59.0),
    ("hydraulic_1210M", "b"): (401.0, 38.0, 31.0, 332.0),
}
KEYS = ("e_effective_j", "e_cfriction_j", "e_impact_j", "e_viscous_j")
TRIALS = 2


def _run(*args: object) -> str:
    done = subprocess.run(
        [str(a) for a in args], capture_output=True, text=True, env=dict(os.environ),
        timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def composition(tmp_path_factory):
    root = tmp_path_factory.mktemp("composition")
    bags = []
    for k, (setup, _) in enumerate(PAPER):
        for mode in ("free", "slow"):
            bag = root / f"{setup}_{mode}"
            # no --orifice: each setup's default is the orifice of the paper's table
            _run(BIN / "legdrop-sim", "bag", bag, "--setup", setup, "--mode", mode,
                 "--trials", TRIALS, "--seed", k)  # fmt: skip
            bags.append(bag)
    out = json.loads(_run(BIN / "legdrop-analyze", *bags, "--json", "--no-progress",
                          "--spring-only-setup", "spring_only"))  # fmt: skip
    return {(r["setup"], r["orifice"] or ""): r for r in out["composition"]}


def test_each_setup_is_analysed_at_the_orifice_of_the_papers_table(composition):
    assert set(composition) == set(PAPER)
    for row in composition.values():
        assert row["e_effective_n"] == TRIALS and row["e_cfriction_n"] == TRIALS
        assert not row["warnings"]


@pytest.mark.parametrize("setup", list(PAPER), ids=lambda s: "/".join(filter(None, s)))
def test_the_simulated_composition_is_the_papers_within_8_percent_or_5_mj(composition, setup):
    row = composition[setup]
    for key, paper in zip(KEYS, PAPER[setup], strict=True):
        simulated = 1e3 * row[key]
        assert abs(simulated - paper) <= max(0.08 * paper, 5.0), (key, simulated, paper)
