"""config/plotjuggler_bench.xml: a layout PlotJuggler loads, whose every curve is a
series that PlotJuggler makes of our messages (tests/tool_models.py)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from tool_models import (
    PlotJugglerData,
    plotjuggler_diagnostics,
    plotjuggler_generic,
    plotjuggler_joint_state,
)

from legdrop_analysis.drop_messages import drop_message, to_rclpy
from legdrop_analysis.drop_result import DropResult
from legdrop_daq.contract import LEG_JOINT, SLIDER_JOINT

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "config" / "plotjuggler_bench.xml"


@pytest.fixture(scope="module")
def layout() -> ET.Element:
    return ET.parse(LAYOUT).getroot()


def plots(layout: ET.Element) -> list[ET.Element]:
    return list(layout.iter("plot"))


def test_the_layout_has_the_shape_plotjuggler_loads(layout):
    assert layout.tag == "root"
    (widget,) = layout.findall("tabbed_widget")
    assert widget.get("name") == "Main Window" and widget.get("parent") == "main_window"
    tabs = widget.findall("Tab")
    assert [t.get("tab_name") for t in tabs] == ["live", "drops"]
    for tab in tabs:
        assert tab.get("containers") == "1"
        (container,) = tab.findall("Container")
        (top,) = list(container)
        assert top.tag == "DockSplitter"
    for splitter in layout.iter("DockSplitter"):
        children = list(splitter)
        assert splitter.get("orientation") in ("-", "|")
        assert int(splitter.get("count")) == len(children)
        sizes = [float(x) for x in splitter.get("sizes").split(";")]
        assert len(sizes) == len(children) and sum(sizes) == pytest.approx(1.0, abs=1e-5)
        assert all(c.tag in ("DockSplitter", "DockArea") for c in children)
    for area in layout.iter("DockArea"):
        (plot,) = list(area)
        assert plot.tag == "plot"
    for plot in plots(layout):
        assert plot.get("mode") in ("TimeSeries", "XYPlot")
        assert plot.get("style") in ("Lines", "LinesAndDots", "Dots", "Sticks", "Steps")
        curves = plot.findall("curve")
        assert curves
        for curve in curves:
            assert curve.get("name") and re.fullmatch(r"#[0-9a-f]{6}", curve.get("color"))
            # an XY curve names its two series; a time series only itself
            xy = curve.get("curve_x") is not None and curve.get("curve_y") is not None
            assert xy == (plot.get("mode") == "XYPlot")
    streamer = layout.find("previouslyLoaded_Streamer")
    assert streamer is not None and streamer.get("name") == "ROS2 Topic Subscriber"


def series_of_our_messages(setups: set[str]) -> PlotJugglerData:
    """What PlotJuggler's ROS 2 parsers make of one message of each topic."""
    data = PlotJugglerData()
    wrench = WrenchStamped()
    wrench.header.stamp.sec, wrench.header.frame_id = 10, "force_plate"
    wrench.wrench.force.z = 21.8
    plotjuggler_generic(data, "/legdrop/force/wrench", wrench)
    joint = JointState(name=[SLIDER_JOINT], position=[0.3], velocity=[-1.6])
    joint.header.stamp.sec = 10
    plotjuggler_joint_state(data, "/legdrop/encoder/joint_state", joint)
    contact = JointState(name=[LEG_JOINT], position=[0.01], velocity=[1.2], effort=[15.0])
    contact.header.stamp.sec = 10
    plotjuggler_joint_state(data, "/legdrop/contact", contact)
    for setup in setups:
        figures = {"index": 1, "bounce": 0, "setup": setup, "mode": "free", "lifted_off": True,
                   "e_effective_j": 0.15, "e_loading_j": 0.5, "max_compression_m": 0.05,
                   "peak_force_bw": 4.7, "t_touch_down_s": 10.0}  # fmt: skip
        message = to_rclpy(drop_message(DropResult(figures=figures, loop=None)))
        plotjuggler_diagnostics(data, "/legdrop/drop", message)
    return data


def test_every_curve_is_a_series_of_our_messages(layout):
    names = []
    for plot in plots(layout):
        for curve in plot.findall("curve"):
            names += [curve.get("curve_x"), curve.get("curve_y")] if curve.get("curve_x") else [
                curve.get("name")]  # fmt: skip
    setups = {n.split("/")[3] for n in names if n.startswith("/legdrop/drop/")}
    # the setups of the bench's parameter file
    bench = (ROOT / "config" / "bench.yaml").read_text()
    assert setups == set(re.search(r"setup: spring_only\s+# (.*)", bench)[1].split(", "))
    data = series_of_our_messages(setups)
    missing = [n for n in names if n not in data.numbers]
    assert not missing, missing
    # the force, the position, the live loop and the drops' energies are all there
    assert "/legdrop/force/wrench/wrench/force/z" in names
    assert "/legdrop/encoder/joint_state/slider/position" in names
    assert {"/legdrop/contact/leg/position", "/legdrop/contact/leg/effort"} <= set(names)
    assert "/legdrop/drop/hydraulic_1214H/legdrop drop/e_effective_j" in names


def test_the_subscriber_takes_the_topics_the_curves_need_at_their_header_stamps(layout):
    plugin = next(p for p in layout.iter("plugin") if p.get("ID") == "ROS2 Topic Subscriber")
    topics = set(plugin.find("selected_topics").get("value").split(";"))
    used = set()
    for curve in layout.iter("curve"):
        for name in filter(None, (curve.get("name"), curve.get("curve_x"), curve.get("curve_y"))):
            if name.startswith("/legdrop/"):
                (topic,) = [t for t in topics if name.startswith(t + "/")]
                used.add(topic)
    assert used == topics
    assert plugin.find("use_header_stamp").get("value") == "true"
