"""Composition of the loop area per setup (DESIGN.md 2).

    E_effective = E_cfriction + E_impact + E_viscous

per setup (setup label and orifice), from the first contacts (bounce 0) of
its drops:

- E_effective: mean (std, n) of the free drops that lifted off;
- E_cfriction: mean (std, n) of the slow drops' loops, each cut at c*, the
  mean maximum compression of the free drops of the same setup: the loading
  branch from 0 up to the first crossing of c*, the unloading branch from the
  last crossing of c* back to lift-off. A slow drop that never reaches c* is
  left out with a warning (its loop is not extrapolated);
- E_impact: the spring-only setup's E_effective minus its E_cfriction, the
  same for every setup (unsprung-mass impact losses do not depend on the
  damper);
- E_viscous: E_effective - E_cfriction - E_impact (0 for the spring-only
  setup by construction).

Drops whose samples were incomplete (lost, flagged unusable or out of order
from the flight before touch-down to lift-off and the look-ahead) are left
out unless told to take them in; each row lists them with the reason.
Standard deviations are over trials (ddof = 1). Each mean's standard error
is its std / sqrt(n) with, in quadrature, the part its drops share: the
drops of one recording took their force lag from one pool, so the pooled
lag's standard error moves them alike and no number of trials averages it
away (per drop, its ``e_effective_u_force_lag_j`` scaled by the pool's
standard error over the lag's uncertainty; summed within a recording,
recordings independent). None for a single trial: not known. A difference
of independent means carries the root sum of squares of their standard
deviations and of their standard errors. The spring-only setup's
E_viscous is exactly 0 with std and standard error 0.

Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from legdrop_analysis.segmentation import DropResult

SPRING_ONLY = "spring_only"


@dataclass(frozen=True)
class Stat:
    """Mean, standard deviation over trials, their number, and the mean's
    standard error (None when it is not known: no trial, or one)."""

    mean: float | None
    std: float | None
    n: int
    sem: float | None = None
    #: the part of ``sem`` the drops share (their recording's force lag)
    sem_shared: float | None = None

    @staticmethod
    def of(values: Sequence[float], shared: Sequence[tuple[str, float]] = ()) -> Stat:
        """Of ``values``; ``shared``: per value, its recording and the part of
        its error it shares with the other values of that recording (J)."""
        if not values:
            return Stat(None, None, 0)
        arr = np.asarray(values, dtype=np.float64)
        if len(arr) == 1:
            return Stat(float(arr[0]), 0.0, 1, None)
        std = float(arr.std(ddof=1))
        by_recording: dict[str, float] = {}
        for recording, part in shared:
            by_recording[recording] = by_recording.get(recording, 0.0) + part
        common = math.sqrt(sum(p * p for p in by_recording.values())) / len(arr)
        sem = math.hypot(std / math.sqrt(len(arr)), common)
        return Stat(float(arr.mean()), std, len(arr), sem, common)


def shared_lag_part(r: DropResult, figure: str = "e_effective_u_force_lag_j") -> float:
    """The part of one drop's energy error its recording's other drops share:
    the pooled force lag's standard error carried to the energy (0 when the
    lag was not pooled)."""
    u = r.figures.get(figure)
    std = r.figures.get("force_lag_std_s")
    se = r.figures.get("force_lag_standard_error_s")
    if not u or not std or se is None or not (math.isfinite(std) and std > 0):
        return 0.0
    return float(u) * min(float(se) / float(std), 1.0)


def _diff(a: Stat, b: Stat) -> Stat:
    if a.mean is None or b.mean is None:
        return Stat(None, None, 0)
    sem = None if a.sem is None or b.sem is None else math.hypot(a.sem, b.sem)
    shared = math.hypot(a.sem_shared or 0.0, b.sem_shared or 0.0) if sem is not None else None
    std = math.hypot(a.std or 0.0, b.std or 0.0)
    return Stat(a.mean - b.mean, std, min(a.n, b.n), sem, shared)


def cut_loop(compression: np.ndarray, force: np.ndarray, c_star: float) -> float | None:
    """Loop area of a (slow) loop cut at compression ``c_star``; None when the
    loop never reaches it.

    Loading: from the start to the first crossing of c*; unloading: from the
    last crossing of c* to the end. Crossings are interpolated linearly.
    """
    c = np.asarray(compression, dtype=np.float64)
    f = np.asarray(force, dtype=np.float64)
    above = np.flatnonzero(c >= c_star)
    if not len(above) or len(c) < 2:
        return None
    i, j = int(above[0]), int(above[-1])

    def crossing(k0: int, k1: int) -> float:
        # force where c passes c* between knots k0 and k1
        if c[k1] == c[k0]:
            return float(f[k1])
        w = (c_star - c[k0]) / (c[k1] - c[k0])
        return float(f[k0] + w * (f[k1] - f[k0]))

    if i == 0:
        load_c, load_f = np.array([c_star]), np.array([f[0]])
    else:
        load_c = np.concatenate((c[:i], [c_star]))
        load_f = np.concatenate((f[:i], [crossing(i - 1, i)]))
    if j == len(c) - 1:
        un_c, un_f = np.array([c_star]), np.array([f[-1]])
    else:
        un_c = np.concatenate(([c_star], c[j + 1 :]))
        un_f = np.concatenate(([crossing(j, j + 1)], f[j + 1 :]))

    def area(cc: np.ndarray, ff: np.ndarray) -> float:
        return float(np.sum(0.5 * (ff[1:] + ff[:-1]) * np.diff(cc))) if len(cc) > 1 else 0.0

    return area(load_c, load_f) + area(un_c, un_f)


@dataclass
class SetupComposition:
    setup: str
    orifice: str
    e_effective: Stat
    e_cfriction: Stat
    e_impact: Stat
    e_viscous: Stat
    c_star_m: float | None
    warnings: list[str] = field(default_factory=list)
    #: drops of this setup left out because their samples were incomplete,
    #: and why (one line per drop)
    left_out: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"setup": self.setup, "orifice": self.orifice}
        for name in ("e_effective", "e_cfriction", "e_impact", "e_viscous"):
            stat: Stat = getattr(self, name)
            out[f"{name}_j"] = stat.mean
            out[f"{name}_std_j"] = stat.std
            out[f"{name}_n"] = stat.n
            out[f"{name}_sem_j"] = stat.sem
            out[f"{name}_sem_shared_j"] = stat.sem_shared
        out["c_star_m"] = self.c_star_m
        out["warnings"] = list(self.warnings)
        out["left_out_n"] = len(self.left_out)
        out["left_out_why"] = list(self.left_out)
        return out


def _key(result: DropResult) -> tuple[str, str]:
    return (str(result.figures.get("setup") or ""), str(result.figures.get("orifice") or ""))


def _first_contacts_by_setup(
    results: list[DropResult], include_flagged: bool
) -> tuple[dict[tuple[str, str], list[DropResult]], dict[tuple[str, str], list[str]]]:
    """First contacts with a loop grouped by (setup, orifice), in first-seen
    order, and per group the drops left out for incomplete samples (with why)."""
    groups: dict[tuple[str, str], list[DropResult]] = {}
    left_out: dict[tuple[str, str], list[str]] = {}
    for r in results:
        if r.bounce == 0 and r.loop is not None:
            groups.setdefault(_key(r), [])
            if r.counted(include_flagged):
                groups[_key(r)].append(r)
            else:
                why = r.figures.get("samples_incomplete_why") or "incomplete samples"
                left_out.setdefault(_key(r), []).append(
                    f"drop {r.index} ({r.figures.get('mode')}): {why}"
                )
    return groups, left_out


def _slow_loops_cut_at(
    slow: list[DropResult], c_star: float | None, warnings: list[str]
) -> list[float]:
    """Each slow loop's energy cut at the free drops' mean compression c*; a
    slow drop that did not reach c* is left out with a warning."""
    cuts: list[float] = []
    if c_star is None:
        if slow:
            warnings.append("slow drops but no free drop: no c* to cut the slow loops at")
        return cuts
    for r in slow:
        assert r.loop is not None
        value = cut_loop(r.loop.compression_m, r.loop.force_n, c_star)
        if value is None:
            warnings.append(
                f"slow drop {r.index} reached {r.figures['max_compression_m'] * 1e3:.2f}"
                f" mm, less than c* = {c_star * 1e3:.2f} mm: left out of E_cfriction"
            )
        else:
            cuts.append(value)
    return cuts


def compose(
    results: Iterable[DropResult],
    spring_only: str = SPRING_ONLY,
    include_flagged: bool = False,
    recordings: Sequence[str] | None = None,
) -> list[SetupComposition]:
    """The composition table, one row per (setup, orifice), in first-seen order.
    Drops whose samples were incomplete are left out (each row says which
    and why) unless ``include_flagged``. ``recordings``: each result's
    recording (its bag), for the part of the standard errors a recording's
    drops share (None: all from one recording)."""
    results = list(results)
    names = list(recordings) if recordings is not None else [""] * len(results)
    recording_of = {id(r): name for r, name in zip(results, names, strict=True)}
    groups, left_out = _first_contacts_by_setup(results, include_flagged)
    rows: list[SetupComposition] = []
    for (setup, orifice), drops in groups.items():
        free = [r for r in drops if r.figures["mode"] == "free" and r.figures["lifted_off"]]
        slow = [r for r in drops if r.figures["mode"] == "slow" and r.loop is not None]
        warnings: list[str] = []
        e_eff = Stat.of(
            [r.figures["e_effective_j"] for r in free],
            [(recording_of[id(r)], shared_lag_part(r)) for r in free],
        )
        c_star = float(np.mean([r.figures["max_compression_m"] for r in free])) if free else None
        cuts = _slow_loops_cut_at(slow, c_star, warnings)
        rows.append(
            SetupComposition(
                setup,
                orifice,
                e_eff,
                Stat.of(cuts),
                Stat(None, None, 0),
                Stat(None, None, 0),
                c_star,
                warnings,
                left_out.get((setup, orifice), []),
            )
        )
    reference = [row for row in rows if row.setup == spring_only]
    impact = (
        _diff(reference[0].e_effective, reference[0].e_cfriction)
        if reference
        else Stat(None, None, 0)
    )
    for row in rows:
        row.e_impact = impact
        if not reference:
            row.warnings.append(f"no {spring_only} setup: E_impact and E_viscous unknown")
        if (
            row.setup == spring_only
            and row.e_effective.mean is not None
            and impact.mean is not None
        ):
            row.e_viscous = Stat(0.0, 0.0, row.e_effective.n, 0.0)
        else:
            row.e_viscous = _diff(_diff(row.e_effective, row.e_cfriction), impact)
    return rows
