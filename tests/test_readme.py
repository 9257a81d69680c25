"""README.md and docs/ stay true: the topics of the contract, the nodes that
work, the commands, and links that lead somewhere."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import pytest

from legdrop_daq import contract

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PAGES = sorted((ROOT / "docs").glob("*.md"))
LINK = re.compile(r"\]\(([^)\s]+)\)")


def test_readme_is_a_door_not_a_manual():
    assert len(README.splitlines()) <= 250


@pytest.mark.parametrize("text", [README, (ROOT / "docs" / "reference.md").read_text()])
def test_every_contract_topic_is_in_the_topic_table(text):
    for name in dir(contract):
        if name.endswith("_TOPIC"):
            assert f"| `{getattr(contract, name)}` |" in text, name


def _entry_points(package: str) -> set[str]:
    return {
        ep.name
        for ep in importlib.metadata.distribution(package).entry_points
        if ep.group == "console_scripts"
    }


def test_nodes_marked_as_working_are_installed_entry_points():
    rows = re.findall(r"^\| (legdrop_\w+) \| `([\w-]+)`.*\| works", README, re.MULTILINE)
    assert len(rows) >= 9
    for package, node in rows:
        assert node in _entry_points(package), f"README names {package} {node}: no entry point"


def test_every_installed_command_is_in_the_readme():
    for package in ("legdrop_daq", "legdrop_analysis", "legdrop_sim"):
        for name in _entry_points(package):
            assert f"`{name}`" in README, f"{package}'s {name} is not in README.md"


def test_the_two_commands_are_make_targets():
    makefile = (ROOT / "Makefile").read_text()
    for target in re.findall(r"^    make ([\w-]+)", README, re.MULTILINE):
        assert re.search(rf"^{target}:", makefile, re.MULTILINE), target


def _slug(heading: str) -> str:
    """The anchor GitHub makes of a heading."""
    text = heading.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    return {_slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", path.read_text(), re.MULTILINE)}


@pytest.mark.parametrize("page", [ROOT / "README.md", ROOT / "bench" / "README.md", *PAGES],
                         ids=lambda p: str(p.relative_to(ROOT)))  # fmt: skip
def test_links_lead_to_files_and_headings_that_exist(page):
    for target in LINK.findall(page.read_text()):
        if target.startswith(("http://", "https://", "mailto:")):
            continue
        file_part, _, anchor = target.partition("#")
        path = (page.parent / file_part).resolve() if file_part else page
        assert path.exists(), f"{page.name}: link to {target}: no such file"
        if anchor and path.suffix == ".md":
            assert anchor in _anchors(path), f"{page.name}: link to {target}: no such heading"


def test_the_product_speaks_of_the_bench_not_of_its_makers():
    words = re.compile(r"\bissue [0-9]+|issue #[0-9]+|other developers|development (machine|VM)")
    for page in [ROOT / "README.md", ROOT / "bench" / "README.md", *PAGES]:
        found = words.search(page.read_text())
        assert found is None, f"{page.name}: {found.group(0)!r}"
