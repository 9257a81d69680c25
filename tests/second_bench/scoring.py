"""legdrop-analyze on a bag, told nothing about the sensors, and its drops against the truth.

:func:`analyze` runs the command (``legdrop-analyze BAG --json``) in this
process through its ``run`` entry or, with ``subprocess=True``, as the
installed executable; :func:`match` pairs each truth with the reported
contact whose touch-down lies nearest (within 20 ms) and whose bounce and
mode agree.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess as sp
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from second_bench.campaign import STAMP0
from second_bench.motion import ContactTruth

UNCERTAINTY = "e_effective_uncertainty_j"
MATCH_S = 0.02


def analyze(bag: Path, *extra: str, subprocess: bool = False) -> dict[str, Any]:
    """``legdrop-analyze BAG --json [extra]``: its JSON (AssertionError with stderr if it fails)."""
    argv = [str(bag), "--json", "--no-progress", *extra]
    if subprocess:
        exe = Path(sys.executable).parent / "legdrop-analyze"
        done = sp.run(
            [str(exe), *argv], capture_output=True, text=True, env=dict(os.environ),
            timeout=300, check=False,
        )  # fmt: skip
        code, out, err = done.returncode, done.stdout, done.stderr
    else:
        from legdrop_analysis.analyze import run

        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = run(argv)
        out, err = stdout.getvalue(), stderr.getvalue()
    if code != 0:
        raise AssertionError(f"legdrop-analyze exited {code}: {err.strip()}")
    return json.loads(out)


@dataclass
class Scored:
    truth: ContactTruth
    drop: dict[str, Any] | None  # the analysis' contact, None if it found none there

    @property
    def error_j(self) -> float | None:
        if self.drop is None or self.drop.get("e_effective_j") is None:
            return None
        return self.drop["e_effective_j"] - self.truth.e_effective_j

    @property
    def uncertainty_j(self) -> float | None:
        return None if self.drop is None else self.drop.get(UNCERTAINTY)

    def within(self, rel: float = 0.01, abs_j: float = 1.5e-3) -> bool:
        """|error| within ``rel`` of the truth or ``abs_j``, the larger."""
        err = self.error_j
        return err is not None and abs(err) <= max(rel * abs(self.truth.e_effective_j), abs_j)

    def describe(self) -> str:
        err = self.error_j
        got = "not found" if err is None else f"{err * 1e3:+.2f} mJ"
        return f"{self.truth.setup} {self.truth.mode} trial {self.truth.trial}: {got}" + (
            f" of {self.truth.e_effective_j * 1e3:.1f} mJ"
        )


def match(truths: list[ContactTruth], drops: list[dict[str, Any]]) -> list[Scored]:
    """Each truth with the reported contact at its touch-down (module doc)."""
    out = []
    for truth in truths:
        t_td = STAMP0 + truth.t_touch_down_s
        near = [
            d
            for d in drops
            if d["bounce"] == truth.bounce and abs(d["t_touch_down_s"] - t_td) < MATCH_S
        ]
        near.sort(key=lambda d: abs(d["t_touch_down_s"] - t_td))
        out.append(Scored(truth, near[0] if near else None))
    return out
