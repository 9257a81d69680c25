"""Node parameters: range and type checked, typos named, start-only ones read-only."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from legdrop_daq.nodes.encoder_node import EncoderNode
from legdrop_daq.nodes.force_bridge_node import ForceBridgeNode
from legdrop_daq.nodes.params import (
    declare_float,
    declare_int,
    declare_string,
    warn_unknown_parameters,
)


def test_a_parameter_the_node_does_not_have_is_named_with_the_nearest_one(make_node):
    node = make_node(
        "legdrop_param_test",
        parameter_overrides=[
            Parameter("encoder_span", value=35),
            Parameter("encoder_span_samples", value=9),
        ],
    )
    node.declare_parameter("encoder_span_samples", 9)
    assert warn_unknown_parameters(node) == ["encoder_span"]


def test_analysis_node_warns_about_a_mistyped_parameter(launch):
    node = launch("analysis_node", "--ros-args", "-p", "encoder_span:=35")
    try:
        import time

        deadline = time.monotonic() + 60.0
        while "analysing drops" not in node.output() and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        node.stop()
    assert (
        "parameter 'encoder_span' is not a parameter of analysis_node and is ignored;"
        " did you mean encoder_span_samples?"
    ) in node.output()


def test_start_only_parameters_of_the_encoder_node_are_read_only(make_node):
    # (make_node's teardown destroys the node: its drain stops, then its sampler)
    node = make_node(EncoderNode, parameter_overrides=[Parameter("backend", value="emulated")])
    (result,) = node.set_parameters([Parameter("rate_hz", value=4000.0)])
    assert not result.successful
    assert "read-only" in result.reason
    assert node.get_parameter("rate_hz").value == 8000.0
    (result,) = node.set_parameters([Parameter("zero_offset_m", value=0.01)])
    assert result.successful  # this one acts at run time


def test_start_only_parameters_of_the_force_bridge_are_read_only(make_node, tmp_path):
    node = make_node(
        ForceBridgeNode,
        parameter_overrides=[
            Parameter("port", value=str(tmp_path / "none")),
            Parameter("newtons_per_volt", value=50.0),
        ],
    )
    try:
        (result,) = node.set_parameters([Parameter("baud", value=9600)])
        assert not result.successful and "read-only" in result.reason
        (result,) = node.set_parameters([Parameter("zero_n", value=1.5)])
        assert result.successful
    finally:
        node.link.stop()


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["-p", "setup:=spring_only"], "a free drop needs height_m"),
        (["-p", "setup:=spring_only", "-p", "height_m:=-1.0"], "height_m must be >= 0"),
        (["-p", "setup:=spring_only", "-p", "height_m:=0.1", "-p", "mass_kg:=nan"], "finite"),
    ],
)
def test_condition_node_refuses_a_free_drop_without_its_height_in_one_line(launch, args, says):
    node = launch("condition_node", "--ros-args", *args)
    assert node.wait(timeout=60) == 2
    lines = [line for line in node.output().splitlines() if line.strip()]
    assert len(lines) == 1 and says in lines[0], node.output()


@pytest.mark.parametrize(
    ("executable", "args", "says"),
    [
        ("encoder_node", ["-p", "backend:=emulated", "-p", "rt_priority:=120"], "<= 99"),
        ("encoder_node", ["-p", "backend:=laser"], "must be one of"),
        ("encoder_node", ["-p", "backend:=emulated", "-p", "rate_hz:=fast"], "rate_hz"),
        ("force_bridge_node", ["-p", "newtons_per_volt:=10.0", "-p", "baud:=0"], ">= 1"),
        ("force_bridge_node", ["-p", "newtons_per_volt:=10.0", "-p", "nice:=-30"], ">= -20"),
        ("pattern_node", ["-p", "duration_s:=-1.0"], ">= 0"),
        (
            "encoder_node",
            ["-p", "backend:=emulated", "-p", "publish_period_s:=0.005"],
            "must not be shorter than batch_period_s",
        ),
        (
            "force_bridge_node",
            ["-p", "newtons_per_volt:=10.0", "-p", "publish_period_s:=0.005"],
            "must not be shorter than batch_period_s",
        ),
    ],
)
def test_a_bad_parameter_value_stops_the_node_in_one_line(launch, executable, args, says):
    node = launch(executable, "--ros-args", *args)
    assert node.wait(timeout=60) == 2
    output = node.output()
    assert says in output and "Traceback" not in output, output
    assert len([line for line in output.splitlines() if line.strip()]) == 1, output


class _Declares:
    """A node whose parameters are one of each helper's kind."""

    def __init__(self, make_node, overrides):
        self.node = make_node("legdrop_param_fuzz", parameter_overrides=overrides)

    def declare(self):
        node = self.node
        return (
            declare_float(node, "period_s", 1.0, minimum=0.0, maximum=10.0),
            declare_int(node, "count", 3, minimum=1, maximum=99),
            declare_string(node, "mode", "a", choices=("a", "b")),
        )


values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**63), 2**63 - 1),
    st.booleans(),
    st.text(max_size=8),
)


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(name=st.sampled_from(["period_s", "count", "mode"]), value=values)
def test_a_declared_parameter_is_in_range_or_refused_with_its_name(make_node, name, value):
    try:
        overrides = [Parameter(name, value=value)]
    except Exception:  # a value rclpy itself cannot carry
        return
    holder = _Declares(make_node, overrides)
    try:
        period_s, count, mode = holder.declare()
    except ValueError as exc:
        assert name in str(exc)
        return
    except ParameterException:  # rclpy's own type check (an int where a string is meant)
        return
    assert math.isfinite(period_s) and 0.0 <= period_s <= 10.0
    assert isinstance(count, int) and 1 <= count <= 99
    assert mode in ("a", "b")
