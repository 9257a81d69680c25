"""README.md stays true: the topics of the contract and the nodes that work."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

from legdrop_daq import contract

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_every_contract_topic_is_in_the_topic_table():
    for name in dir(contract):
        if name.endswith("_TOPIC"):
            assert f"| `{getattr(contract, name)}` |" in README, name


def test_nodes_marked_as_working_are_installed_entry_points():
    rows = re.findall(r"^\| (legdrop_\w+) \| `([\w-]+)`.*\| works \|$", README, re.MULTILINE)
    assert rows
    for package, node in rows:
        names = {
            ep.name
            for ep in importlib.metadata.distribution(package).entry_points
            if ep.group == "console_scripts"
        }
        assert node in names, f"README says {package} {node} works, but it is no entry point"
