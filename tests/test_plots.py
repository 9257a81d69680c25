"""Figures for a paper (legdrop_analysis.plots): what each one shows and says."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
from analytic_drops import Leg, Sensors, drop_sequence, feed, sample, slow_press_sequence

from legdrop_analysis.composition import compose
from legdrop_analysis.damper import DamperFit
from legdrop_analysis.offline import AnalysedDrop
from legdrop_analysis.plots import (
    PNG_DPI,
    composition_figure,
    damper_figure,
    grf_figure,
    work_loop_figure,
    write_plots,
)
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser
from legdrop_daq.contract import Condition

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def analysed(leg, setup, slow=False, seed=1):
    seq = (slow_press_sequence(leg, presses=2, depth=0.03, speed=0.02) if slow
           else drop_sequence(leg, drops=3, bounces=0))  # fmt: skip
    encoder, force = sample(seq, Sensors(), np.random.default_rng(seed))
    analyser = DropAnalyser(AnalysisSettings())
    analyser.set_condition(Condition(setup=setup, drop="slow" if slow else "free", mass_kg=0.408,
                                     height_m=None if slow else 0.14))  # fmt: skip
    return [AnalysedDrop("bag", "", r) for r in feed(analyser, encoder, force)]


@pytest.fixture(scope="module")
def drops():
    out = []
    for setup, leg in (("spring_only", Leg(k=2000.0, f0=1.5)),
                       ("hydraulic", Leg(k=2000.0, d=10.0, f0=1.5))):  # fmt: skip
        out += analysed(leg, setup) + analysed(leg, setup, slow=True)
    return out


def legend_texts(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_work_loops_have_a_legend_a_labelled_mean_and_band_and_units(drops):
    free = [d for d in drops if d.result.figures["setup"] == "hydraulic"
            and d.result.figures["mode"] == "free"]  # fmt: skip
    slow = [d for d in drops if d.result.figures["setup"] == "hydraulic"
            and d.result.figures["mode"] == "slow"]  # fmt: skip
    fig = work_loop_figure(plt, "hydraulic", free, slow)
    (ax,) = fig.axes
    texts = legend_texts(ax)
    assert "free drops (n = 3)" in texts and "slow drops (n = 2)" in texts
    assert "mean of the free drops" in texts
    assert "mean ± 1 SD over the trials (n = 3)" in texts
    energy = np.mean([d.result.figures["e_effective_j"] for d in free]) * 1e3
    assert any(t.startswith("$E_{effective}$ = ") and f"{energy:.1f}" in t for t in texts)
    assert ax.get_xlabel() == "compression (mm)"
    assert ax.get_ylabel() == "vertical ground reaction force (N)"
    plt.close(fig)


def test_grf_and_impulse_end_at_the_drops_impulse(drops):
    free = [d for d in drops if d.result.figures["setup"] == "spring_only"
            and d.result.figures["mode"] == "free"]  # fmt: skip
    fig = grf_figure(plt, "spring_only", free)
    top, bottom = fig.axes
    assert top.get_ylabel() == "vertical ground reaction force (N)"
    assert bottom.get_ylabel() == "impulse (N s)"
    assert bottom.get_xlabel() == "time since touch-down (ms)"
    assert "mean ± 1 SD over the trials (n = 3)" in legend_texts(bottom)
    # each trial's running impulse ends at the drop's impulse_n_s
    for line, d in zip(bottom.get_lines(), free, strict=False):
        assert line.get_ydata()[-1] == pytest.approx(d.result.figures["impulse_n_s"], rel=1e-9)
    plt.close(fig)


def test_the_damper_figure_draws_each_fit_with_its_rate():
    v = np.linspace(0.05, 0.8, 12)
    fits = []
    for k, rate in enumerate((90.0, 92.0)):
        fit = DamperFit(rate, 1.0, 0.999, 12, 0.004, 75.0, 0.05, 0.05, v, rate * v + 1.0)
        drop = AnalysedDrop("bag", "", _result(k + 1), fit)
        fits.append(drop)
    fig = damper_figure(plt, "damper_only", fits)
    (ax,) = fig.axes
    assert ax.get_xlabel() == "piston speed (m/s)" and ax.get_ylabel() == "damper force (N)"
    assert "91.0 ± 1.4 N s/m (n = 2)" in ax.get_title()
    assert any("c = 92.0 N s/m" in t for t in legend_texts(ax))
    plt.close(fig)


def test_composition_bars_stack_to_the_effective_energy(drops):
    rows = compose([d.result for d in drops])
    fig = composition_figure(plt, rows)
    (ax,) = fig.axes
    hydraulic = next(r for r in rows if r.setup == "hydraulic")
    k = [r.setup for r in rows].index("hydraulic")
    # the three parts of one setup's stack (one bar per part per setup)
    bars = [p for p in ax.patches if abs(p.get_x() + p.get_width() / 2 - (k - 0.15)) < 1e-9]
    assert len(bars) == 3
    assert sum(b.get_height() for b in bars) == pytest.approx(hydraulic.e_effective.mean * 1e3)
    assert ax.get_ylabel() == "energy per drop (mJ)"
    texts = legend_texts(ax)
    assert any("E_{viscous}" in t for t in texts)
    assert "$E_{effective}$, mean ± 1 SD over the trials" in texts
    plt.close(fig)


def test_write_plots_gives_png_and_pdf_of_every_figure(drops, tmp_path):
    paths = write_plots(tmp_path, drops, compose([d.result for d in drops]))
    names = sorted(p.name for p in paths)
    stems = ["composition", "hydraulic_grf", "hydraulic_work_loops", "spring_only_grf",
             "spring_only_work_loops"]  # fmt: skip
    assert names == sorted(f"{s}.{ext}" for s in stems for ext in ("pdf", "png"))
    assert PNG_DPI >= 200


def _result(index):
    from legdrop_analysis.drop_result import DropResult

    return DropResult(figures={"index": index, "bounce": 0, "setup": "damper_only"}, loop=None)
