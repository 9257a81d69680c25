#!/usr/bin/env python3
"""Record what ros/rosdistro says of every dependency key of our package.xml files.

    git clone --depth 1 https://github.com/ros/rosdistro /tmp/rosdistro
    python3 scripts/rosdep_snapshot.py /tmp/rosdistro [--out tests/data/rosdistro_jazzy.json]

For each key (``depend``, ``exec_depend``, ``test_depend``, ... of the three
packages): the Jazzy repository that releases it (jazzy/distribution.yaml),
or its rosdep rules for Debian and Ubuntu (rosdep/*.yaml), and the rosdistro
commit read. tests/test_packaging.py checks every key against this file, so
that ``rosdep install`` on the Pi resolves them all; rerun it after adding a
dependency (it says which keys rosdistro does not know).

The rosdistro folder may be a work tree or a bare git directory (its
HEAD is read).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("legdrop_daq", "legdrop_analysis", "legdrop_sim")
DEPEND_TAGS = ("depend", "build_depend", "exec_depend", "test_depend", "buildtool_depend")


def keys_of_packages() -> set[str]:
    keys: set[str] = set()
    for package in PACKAGES:
        root = ET.parse(ROOT / "src" / package / "package.xml").getroot()
        for tag in DEPEND_TAGS:
            keys |= {e.text.strip() for e in root.findall(tag) if e.text}
    return keys - set(PACKAGES)


class Rosdistro:
    """Files of a rosdistro checkout (work tree or bare repository, at HEAD)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.git = ["git", f"--git-dir={self._git_dir()}"]

    def _git_dir(self) -> Path:
        return self.path / ".git" if (self.path / ".git").exists() else self.path

    def commit(self) -> str:
        return subprocess.run(
            [*self.git, "rev-parse", "HEAD"], check=True, capture_output=True, text=True
        ).stdout.strip()

    def yaml(self, name: str) -> Any:
        text = subprocess.run(
            [*self.git, "show", f"HEAD:{name}"], check=True, capture_output=True, text=True
        ).stdout
        return yaml.safe_load(text)


def snapshot(distro: Rosdistro, keys: set[str]) -> dict[str, Any]:
    released: dict[str, str] = {}
    for repo, entry in distro.yaml("jazzy/distribution.yaml")["repositories"].items():
        release = entry.get("release")
        if release:
            for package in release.get("packages", [repo]):
                released[package] = repo
    rules: dict[str, Any] = {}
    for name in ("rosdep/base.yaml", "rosdep/python.yaml"):
        rules.update(distro.yaml(name))
    out: dict[str, Any] = {"rosdistro_commit": distro.commit(), "ros_packages": {}, "rosdep": {}}
    for key in sorted(keys):
        if key in released:
            out["ros_packages"][key] = released[key]
        elif key in rules:
            rule = rules[key]
            out["rosdep"][key] = {os: rule.get(os) for os in ("debian", "ubuntu") if os in rule}
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rosdistro", type=Path, help="a checkout of github.com/ros/rosdistro")
    default = ROOT / "tests" / "data" / "rosdistro_jazzy.json"
    parser.add_argument("--out", type=Path, default=default, help=f"(default {default})")
    args = parser.parse_args()
    keys = keys_of_packages()
    data = snapshot(Rosdistro(args.rosdistro), keys)
    unknown = sorted(keys - set(data["ros_packages"]) - set(data["rosdep"]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"{args.out}: {len(keys)} keys from rosdistro {data['rosdistro_commit'][:12]}")
    if unknown:
        print(f"rosdistro does not know: {', '.join(unknown)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
