"""legdrop/drop as PlotJuggler and Foxglove read it (tests/tool_models.py).

The messages are built from analyses of closed-form drops, serialised by
rclpy and read back from the CDR bytes with rosbags (as a bag reader or a
bridge would), then turned into the series and panels of the two tools.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, drop_sequence, feed, sample
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from tool_models import PlotJugglerData, foxglove_diagnostics, plotjuggler_diagnostics
from written_digits import uncertainty_half_step

from legdrop_analysis.drop_messages import (
    drop_message,
    figures_of,
    results_from_messages,
    to_rclpy,
)
from legdrop_analysis.drop_result import DropResult
from legdrop_analysis.figure_text import step_of
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser
from legdrop_daq.contract import Condition

TOPIC = "/legdrop/drop"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: Half the step of each kind of figure in the message (docs/analysis.md,
#: "Digits"), written out here rather than taken from the code.
HALF_STEP = {"_j": 0.5e-6, "_m": 0.5e-7, "_n": 0.5e-3, "_s": 0.5e-6, "_mps": 0.5e-5, "_bw": 0.5e-4}


def half_step(key: str, figures: dict | None = None) -> float:
    if figures and (step := uncertainty_half_step(key, figures)):
        return step
    if key in ("mass_kg", "height_m"):
        return 0.0  # the condition's own figures, not rounded
    if key == "touch_down_fit_rms_m":
        return 0.5e-9
    if key in {"impulse_n_s", "impulse_ns"}:
        return 0.5e-6
    for unit in ("_mps", "_bw", "_j", "_m", "_n", "_s"):
        if key.endswith(unit):
            return HALF_STEP[unit]
    return 0.0


@pytest.fixture(scope="module")
def results():
    """Two free drops of a damped leg, each with one bounce."""
    seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=2, bounces=1)
    encoder, force = sample(seq, Sensors(), np.random.default_rng(3))
    analyser = DropAnalyser(AnalysisSettings())
    analyser.set_condition(Condition(setup="hydraulic", drop="free", mass_kg=0.408, height_m=0.14))
    out = feed(analyser, encoder, force)
    assert [(r.index, r.bounce) for r in out] == [(1, 0), (1, 1), (2, 0), (2, 1)]
    return out, seq


def over_the_wire(result: DropResult):
    """The message as a foreign reader gets it: rclpy's CDR bytes, read by rosbags."""
    raw = serialize_message(to_rclpy(drop_message(result, {"stream_time_at_publish_s": 1.5})))
    return TYPESTORE.deserialize_cdr(raw, "diagnostic_msgs/msg/DiagnosticArray")


def test_plotjuggler_makes_one_number_series_per_figure_for_every_drop(results):
    drops, _ = results
    data = PlotJugglerData()
    for r in drops:
        plotjuggler_diagnostics(data, TOPIC, over_the_wire(r))
    prefix = f"{TOPIC}/hydraulic/legdrop drop"
    record = drops[0].as_dict()
    text_keys = {"setup", "orifice", "mode", "condition_drop", "touch_down_from",
                 "force_lag_from", "force_lag_fit_refused", "encoder_clock_from",
                 "samples_incomplete_why", "warnings", "summary"}  # fmt: skip
    # the record's level and message are the status's own: one series each
    assert [v for _, v in data.numbers[f"{prefix}/level"]] == [0.0, 0.0]
    assert f"{prefix}/level" not in data.texts
    assert [m for _, m in data.texts[f"{prefix}/message"]] == [r.summary for r in drops[::2]]
    for key, value in record.items():
        name = f"{prefix}/{key}"
        if key in ("level", "message"):
            continue
        if key in text_keys:
            assert name in data.texts, key
            assert name not in data.numbers, key
        else:
            # numbers, counts, booleans and missing figures alike: plottable
            assert isinstance(value, (int, float, bool)) or value is None, key
            assert name in data.numbers and name not in data.texts, key
            assert len(data.numbers[name]) == 2, key  # one point per drop, one series
    assert f"{prefix}/stream_time_at_publish_s" in data.numbers
    firsts = [r for r in drops if r.bounce == 0]
    # each drop's point sits at its touch-down, and carries its figures
    for key in ("e_effective_j", "e_loading_j", "max_compression_m", "peak_force_n",
                "peak_force_bw", "impulse_n_s", "contact_time_s",
                "touch_down_speed_mps"):  # fmt: skip
        points = data.numbers[f"{prefix}/{key}"]
        for (t, value), r in zip(points, firsts, strict=True):
            assert t == pytest.approx(r.figures["t_touch_down_s"], abs=1e-6)
            assert abs(value - r.figures[key]) <= half_step(key, r.figures) + 1e-12, key
    lifted = data.numbers[f"{prefix}/lifted_off"]
    assert [v for _, v in lifted] == [1.0, 1.0]
    # the bounces have a series of their own
    bounce = data.numbers[f"{TOPIC}/hydraulic/legdrop bounce/e_effective_j"]
    assert len(bounce) == 2
    assert data.numbers[f"{TOPIC}/header/stamp/sec"][0][1] == math.floor(
        firsts[0].figures["t_touch_down_s"]
    )


def test_a_figure_a_drop_does_not_have_stays_in_its_number_series():
    """No lift-off: E_effective does not exist, and PlotJuggler gets a gap (NaN), not text."""
    figures = {"index": 3, "bounce": 0, "setup": "diaphragm", "mode": "slow",
               "lifted_off": False, "e_effective_j": None, "e_loading_j": 0.0801234,
               "max_compression_m": 0.031, "peak_force_bw": 1.02,
               "t_touch_down_s": 12.5}  # fmt: skip
    result = DropResult(figures=figures, loop=None, warnings=["no lift-off"])
    data = PlotJugglerData()
    plotjuggler_diagnostics(data, TOPIC, over_the_wire(result))
    prefix = f"{TOPIC}/diaphragm/legdrop drop"
    ((_, e_eff),) = data.numbers[f"{prefix}/e_effective_j"]
    assert math.isnan(e_eff)
    assert data.numbers[f"{prefix}/lifted_off"] == [(12.5, 0.0)]
    assert data.numbers[f"{prefix}/level"] == [(12.5, 1.0)]
    ((_, message),) = data.texts[f"{prefix}/message"]
    assert message == "no lift-off, E_load 80.12 mJ, c_max 31.00 mm, 1.02 BW; no lift-off"


def test_foxglove_shows_each_setup_latest_drop_with_its_summary(results):
    drops, _ = results
    shown = {}
    for r in drops:
        for diagnostic in foxglove_diagnostics(over_the_wire(r)):
            shown[diagnostic.id] = diagnostic  # the panel keeps the latest per id
    assert set(shown) == {"|hydraulic|legdrop drop|", "|hydraulic|legdrop bounce|"}
    latest = shown["|hydraulic|legdrop drop|"]
    assert latest.display_name == "hydraulic: legdrop drop"
    assert latest.level == 0
    second = drops[2]
    match = re.fullmatch(
        r"E_eff (\d+\.\d+) \+- (\d+\.\d+) mJ, c_max (\d+\.\d\d) mm, (\d+\.\d\d) BW",
        latest.message,
    )
    assert match, latest.message
    u_mj = second.figures["e_effective_uncertainty_j"] * 1e3
    assert float(match[2]) == pytest.approx(u_mj, rel=0.05)  # two significant digits
    # the energy to the uncertainty's second digit
    assert float(match[1]) == pytest.approx(second.figures["e_effective_j"] * 1e3, abs=u_mj / 10)
    match = [None, match[1], match[3], match[4]]
    assert float(match[2]) == pytest.approx(second.figures["max_compression_m"] * 1e3, abs=0.005)
    assert float(match[3]) == pytest.approx(second.figures["peak_force_bw"], abs=0.005)
    assert latest.values["index"] == "2" and latest.values["lifted_off"] == "1"
    # the detail table holds the keys of the JSON and CSV records (level and
    # message are the status's own fields)
    record = set(second.as_dict()) - {"level", "message"}
    assert set(latest.values) == record | {"stream_time_at_publish_s"}


def test_the_summary_gives_the_digits_an_uncertainty_allows():
    figures = {"index": 1, "bounce": 0, "setup": "hydraulic_1214H", "lifted_off": True,
               "e_effective_j": 0.1502134, "e_effective_uncertainty_j": 0.00183,
               "max_compression_m": 0.0576123, "peak_force_bw": 4.71234,
               "t_touch_down_s": 3.0}  # fmt: skip
    message = drop_message(DropResult(figures=figures, loop=None))
    assert message.message == "E_eff 150.2 +- 1.8 mJ, c_max 57.61 mm, 4.71 BW"
    values = dict(message.values)
    assert values["e_effective_j"] == "0.1502"  # to the uncertainty's second digit
    assert values["max_compression_m"] == "0.0576123"  # no uncertainty: 0.1 um


def test_drops_read_back_from_the_wire_give_the_same_results(results):
    drops, seq = results
    loops = [r.loop.table() for r in drops]
    back = results_from_messages([over_the_wire(r) for r in drops], loops)
    for r, b in zip(drops, back, strict=True):
        assert (b.index, b.bounce) == (r.index, r.bounce)
        assert b.figures["lifted_off"] is True and b.level == r.level
        # written to the second digit of its uncertainty
        step = step_of("e_effective_j", r.figures)
        assert abs(b.figures["e_effective_j"] - r.figures["e_effective_j"]) <= step / 2 + 1e-12
        assert np.array_equal(b.loop.force_n, r.loop.force_n)
    # and the energies are still the closed-form ones
    for b, truth in zip(back, seq.truths, strict=True):
        assert b.figures["e_effective_j"] == pytest.approx(truth.energy, rel=0.01)


def test_bare_statuses_of_older_recordings_still_read_back():
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    old = DiagnosticStatus(name="drop 4", message="ok", hardware_id="spring_only")
    old.values = [KeyValue(key=k, value=v) for k, v in (
        ("index", "4"), ("bounce", "0"), ("lifted_off", "true"), ("e_effective_j", "none"),
        ("impulse_ns", "0.61"), ("work_loop_points", "0"))]  # fmt: skip
    figures = figures_of(old)
    assert figures["index"] == 4 and figures["lifted_off"] is True
    assert figures["e_effective_j"] is None
    (result,) = results_from_messages([old], [])
    assert result.warnings == [] and result.figures["impulse_ns"] == 0.61
