"""config/sim.yaml's sim_node section and the simulator's parameter table agree."""

from __future__ import annotations

from pathlib import Path

import pytest

from legdrop_sim.config import (
    DEFAULTS,
    NAMED_SETUPS,
    NODE_DEFAULTS,
    SimConfigError,
    config_from_parameters,
    load_parameter_file,
)

SIM_YAML = Path(__file__).resolve().parents[1] / "config" / "sim.yaml"


def test_the_file_lists_every_parameter_with_the_code_default():
    params = load_parameter_file(SIM_YAML)
    assert set(params) == set(DEFAULTS) | set(NODE_DEFAULTS)
    for name, value in params.items():
        default = DEFAULTS.get(name, NODE_DEFAULTS.get(name))
        assert value == pytest.approx(default) if isinstance(value, float) else value == default, (
            name
        )


def test_the_files_setups_are_the_named_setups():
    config = config_from_parameters(load_parameter_file(SIM_YAML))
    assert list(config.setups) == list(NAMED_SETUPS)
    for name, setup in NAMED_SETUPS.items():
        assert config.setups[name].damper == setup.damper
    assert NAMED_SETUPS["spring_only"].damper.none


def test_a_missing_section_is_named(tmp_path):
    path = tmp_path / "other.yaml"
    path.write_text("condition_node:\n  ros__parameters: {setup: x}\n")
    with pytest.raises(SimConfigError, match="has no sim_node section"):
        load_parameter_file(path)
