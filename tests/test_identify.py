"""The identified bench (legdrop_sim.identify, setups): its defaults against
the paper's figures on the model's truth, the parameter file it writes, and
the named setups' orifice settings."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from legdrop_sim.campaign import simulate_campaign
from legdrop_sim.config import (
    DEFAULTS,
    SimConfig,
    SimConfigError,
    config_from_parameters,
    load_parameter_file,
)
from legdrop_sim.identify import (
    PAPER_TABLE,
    TARGETS,
    identified_keys,
    parameter_file,
    provenance,
    table_tolerance_mj,
)
from legdrop_sim.measurements import composition, cut_loop, isolated_peak_force

BIN = Path(sys.executable).parent
CONFIG = SimConfig()


@pytest.fixture(scope="module")
def table():
    setups = [CONFIG.setup(*label.split("/")) for label in PAPER_TABLE]
    return composition(CONFIG, setups)


@pytest.mark.parametrize("label", list(PAPER_TABLE))
def test_the_default_bench_gives_the_papers_table_on_its_truth(table, label):
    row = table[label]
    got = (row.e_effective_j, row.e_cfriction_j, row.e_impact_j, row.e_viscous_j)
    for simulated, paper in zip(got, PAPER_TABLE[label], strict=True):
        assert abs(1e3 * simulated - paper) <= table_tolerance_mj(paper)


def test_the_default_1214h_gives_the_isolated_peaks_the_paper_measured():
    # 280 g striking the plate: about 45 N at 0.6 m/s, 65 N at 0.9 m/s
    assert isolated_peak_force(CONFIG, "b", 0.6) == pytest.approx(45.0, rel=0.1)
    assert isolated_peak_force(CONFIG, "b", 0.9) == pytest.approx(65.0, rel=0.1)


def test_a_cut_loop_is_the_area_up_to_c_star_of_both_branches():
    # a triangle-free case by hand: force 10 N loading, 4 N unloading, c to 0.05
    c = [0.0, 0.02, 0.04, 0.05, 0.04, 0.02, 0.0]
    f = [10.0, 10.0, 10.0, 10.0, 4.0, 4.0, 4.0]
    assert cut_loop(c, f, 0.03) == pytest.approx((10.0 - 4.0) * 0.03)
    assert cut_loop(c, f, 0.06) is None


def test_every_identified_figure_names_its_source_and_the_file_gives_it_back(tmp_path):
    assert all(provenance(k) for k in identified_keys())
    path = tmp_path / "identified.yaml"
    path.write_text(parameter_file(DEFAULTS))
    params = load_parameter_file(path)
    assert set(params) == set(identified_keys())
    assert params == {k: DEFAULTS[k] for k in identified_keys()}
    config_from_parameters(params)  # a file the simulator takes


def test_targets_fitted_and_checked_are_the_papers_figures():
    keys = [t.key for t in TARGETS]
    assert len(keys) == len(set(keys))
    fitted = {t.key for t in TARGETS if t.fitted}
    # the table's first two columns of each row are fitted; the rest follow
    for label in PAPER_TABLE:
        assert {f"{label}:E_effective", f"{label}:E_cfriction"} <= fitted
        assert f"{label}:E_viscous" not in fitted


def test_the_orifice_selects_the_setups_damper_and_the_condition_carries_it():
    dampers = {o: CONFIG.setup("hydraulic_1214H", o).damper for o in "abc"}
    assert dampers["a"].viscous_nspm > dampers["b"].viscous_nspm > dampers["c"].viscous_nspm
    assert CONFIG.setup("hydraulic_1214H") == CONFIG.setup("hydraulic_1214H", "c")
    assert CONFIG.setup("hydraulic_1210M").orifice == "b"
    assert CONFIG.setup("spring_only").orifice is None
    run = simulate_campaign("hydraulic_1214H", "free", trials=1, seed=2, orifice="a")
    assert run.condition.orifice == "a" and run.setup.damper == dampers["a"]


def test_stepping_through_the_orifices_steps_the_dissipation():
    # a closes the orifice furthest: the same drop loses most with it
    loops = [
        simulate_campaign("hydraulic_1214H", "free", trials=1, seed=3, orifice=o).drops[0]
        for o in "abc"
    ]
    assert loops[0].e_loop_j > loops[1].e_loop_j > loops[2].e_loop_j


def test_an_unknown_orifice_is_refused_with_the_setups_orifices():
    with pytest.raises(SimConfigError, match="hydraulic_1214H has orifices a, b, c, got 'z'"):
        CONFIG.setup("hydraulic_1214H", "z")
    with pytest.raises(SimConfigError, match="spring_only has no orifice settings"):
        CONFIG.setup("spring_only", "a")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["bag", "OUT", "--setup", "hydraulic_1214H", "--orifice", "z", "--mode", "free",
          "--trials", "1"], "has orifices a, b, c"),
        (["identify", "--check", "--params-file", "/nonexistent/sim.yaml"], "cannot read"),
    ],
)  # fmt: skip
def test_bad_orifices_and_files_are_one_line_and_exit_status_2(tmp_path, args, message):
    args = [str(tmp_path / a) if a == "OUT" else a for a in args]
    done = subprocess.run(
        [BIN / "legdrop-sim", *args], capture_output=True, text=True, env=dict(os.environ),
        timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1
