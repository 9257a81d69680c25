"""config/bench.yaml and config/sim.yaml: ROS 2 parameter files with the design's figures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml
from rclpy.parameter import parameter_dict_from_yaml_file
from std_msgs.msg import String

from legdrop_daq.condition_node import condition_from_parameters
from legdrop_daq.contract import CONDITION_QOS, CONDITION_TOPIC, ENCODER, FORCE, rclpy_qos

ROOT = Path(__file__).resolve().parents[1]
FILES = [ROOT / "config" / "bench.yaml", ROOT / "config" / "sim.yaml"]


def sections(path: Path) -> dict[str, dict]:
    """node name -> its parameters (sections are "/**/<node>": any namespace)."""
    data = yaml.safe_load(path.read_text())
    return {node.removeprefix("/**/"): body["ros__parameters"] for node, body in data.items()}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_every_section_is_a_ros_parameter_block(path):
    data = yaml.safe_load(path.read_text())
    for node, body in data.items():
        assert list(body) == ["ros__parameters"], f"{path.name}: {node}"
        # for the node in any namespace (rcl matches a bare name in the root only)
        assert node.startswith("/**/"), f"{path.name}: {node}"
        # rclpy's own parser accepts the file for this node
        assert parameter_dict_from_yaml_file(str(path), target_nodes=[node])


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_condition_section_is_a_valid_condition(path):
    condition = condition_from_parameters(sections(path)["condition_node"])
    assert condition.mass_kg == 0.408


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_stream_rates_and_batch_period_match_the_contract(path):
    for node, params in sections(path).items():
        for key, rate in (("rate_hz", ENCODER.rate_hz), ("encoder_rate_hz", ENCODER.rate_hz),
                          ("force_rate_hz", FORCE.rate_hz)):  # fmt: skip
            if key in params:
                assert params[key] == rate, f"{path.name}: {node}.{key}"
        if "batch_period_s" in params:
            assert params["batch_period_s"] == 0.01


def test_sim_leg_parameters_give_the_design_rest_length_and_energy():
    leg = sections(ROOT / "config" / "sim.yaml")["sim_node"]
    beta0 = math.radians(leg["knee_rest_deg"])
    l1, l2 = leg["thigh_m"], leg["shank_m"]
    l0 = math.sqrt(l1**2 + l2**2 - 2 * l1 * l2 * math.cos(beta0))
    assert l0 == pytest.approx(0.24575, abs=5e-6)  # DESIGN.md 3
    e_t0 = leg["mass_kg"] * leg["gravity_mps2"] * leg["height_m"]
    assert e_t0 == pytest.approx(0.560, abs=0.001)  # 560 mJ, DESIGN.md 2


def test_analysis_sections_hold_the_analysis_defaults_and_parameter_names():
    from legdrop_analysis.analysis_node import _PARAMETERS, settings_from_parameters
    from legdrop_analysis.filters import DEFAULT, STUDY

    for path in FILES:
        analysis = sections(path)["analysis_node"]
        assert set(analysis) <= set(_PARAMETERS), f"{path.name}: unknown analysis parameter"
        spans = (analysis["encoder_span_samples"], analysis["force_span_samples"])
        assert spans == (DEFAULT.encoder, DEFAULT.force)
        values = {name: default for name, (default, _, _) in _PARAMETERS.items()}
        values.update(analysis)
        settings = settings_from_parameters(values)
        assert settings.mass_kg == 0.408
        # the study preset is one parameter away
        values["filter_preset"] = "study"
        study = settings_from_parameters(values)
        assert (study.encoder_span, study.force_span) == (STUDY.encoder, STUDY.force) == (35, 200)


def test_condition_node_reads_the_bench_file(make_node, spin, launch):
    listener = make_node("legdrop_config_listener")
    received = []
    listener.create_subscription(
        String, CONDITION_TOPIC, lambda m: received.append(m.data), rclpy_qos(CONDITION_QOS)
    )
    node = launch("condition_node", "--ros-args", "--params-file", str(FILES[0]))
    assert spin([listener], lambda: received, 30.0), node.output()
    expected = sections(FILES[0])["condition_node"]
    got = json.loads(received[0])
    assert got["setup"] == expected["setup"]
    assert got["height_m"] == expected["height_m"]
