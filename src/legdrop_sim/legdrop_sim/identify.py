"""Bench parameters identified from the paper's measurements (``legdrop-sim identify``).

The unknowns of the simulated bench are fitted, stage by stage, each to the
measurements that hold it (least squares on the model's truth,
:mod:`legdrop_sim.measurements`; residuals scaled by each target's
tolerance):

1. the leg: knee friction and the foot's mass, from the spring-only row of
   the composition table (E_effective 91, E_cfriction 60 mJ);
2. the 1214H: its linear law at orifice b and the force its seal and
   return spring hold at zero speed, from the isolated drops' peak forces
   (45 N at 0.6 m/s, 65 N at 0.9 m/s); its rate at orifice a from the
   isolated drops' upper rate (192 N s/m); its rate at orifice c and how
   that zero-speed force splits into seal friction and return spring, from
   its row of the table (150, 60 mJ);
3. the 1210M at orifice b: rate and seal friction, from its row (401, 38
   mJ), a pure orifice law (any linear part would add viscous work to its
   slow drops, which hold no room for it: 38 mJ is knee friction at its c*)
   and the 1214H's return spring;
4. the diaphragm at orifice c: rate and seal (its rolling diaphragm's
   hysteresis), from its row (100, 67 mJ).

Every other figure the paper gives is computed as a check, not fitted.
Which unknowns the data cannot tell apart, and the values taken for them,
is in docs/simulator.md.

No ROS here.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from legdrop_sim.config import DEFAULTS, SimConfig, config_from_parameters
from legdrop_sim.damper_model import DamperDropError
from legdrop_sim.effects import BenchError
from legdrop_sim.measurements import (
    MeasurementError,
    composition,
    isolated_drop,
    isolated_peak_force,
    leg_figures,
)
from legdrop_sim.setups import DAMPER_KEYS

#: The paper's composition table (DESIGN.md 2), mJ: E_effective, E_cfriction,
#: E_impact, E_viscous; keys are setup labels.
PAPER_TABLE: dict[str, tuple[float, float, float, float]] = {
    "spring_only": (91.0, 60.0, 31.0, 0.0),
    "diaphragm/c": (100.0, 67.0, 31.0, 2.0),
    "hydraulic_1214H/c": (150.0, 60.0, 31.0, 59.0),
    "hydraulic_1210M/b": (401.0, 38.0, 31.0, 332.0),
}
TABLE_SOURCE = "DESIGN.md 2 table"
ISOLATED_SOURCE = "isolated 1214H, 280 g"
_PREFIX_H = "setups.hydraulic_1214H."


def table_tolerance_mj(paper_mj: float) -> float:
    """The acceptance of a table entry: 8 % or 5 mJ, the larger."""
    return max(0.08 * abs(paper_mj), 5.0)


@dataclass(frozen=True)
class Target:
    """One figure the paper reports: its value in ``unit``, where it comes
    from, the scale of its residual, and whether it is fitted or a check."""

    key: str
    label: str
    paper: float
    unit: str
    source: str
    scale: float
    fitted: bool


def _table_targets() -> list[Target]:
    names = ("E_effective", "E_cfriction", "E_impact", "E_viscous")
    out = []
    for label, row in PAPER_TABLE.items():
        for k, (name, value) in enumerate(zip(names, row, strict=True)):
            fitted = k < 2  # E_impact and E_viscous follow from the rows' first two
            out.append(Target(f"{label}:{name}", f"{label} {name}", value, "mJ", TABLE_SOURCE,
                              table_tolerance_mj(value), fitted))  # fmt: skip
    return out


TARGETS: list[Target] = [
    *_table_targets(),
    Target("peak:hydraulic_1210M/b", "hydraulic_1210M/b peak force", 6.3, "BW",
           "the paper: peak GRF with the 1210M", 0.63, False),
    Target("peak:spring_only", "spring_only peak force", 3.15, "BW",
           "the paper: the 1210M's peak is about twice spring-only's", 0.32, False),
    Target("share:hydraulic_1214H/c", "hydraulic_1214H/c E_viscous / 560 mJ", 11.0, "%",
           "the paper: the 1214H dissipates about 11 % of 560 mJ at orifice c", 1.0, False),
    Target("iso:b:0.6:peak", "1214H/b alone at 0.6 m/s: peak force", 45.0, "N",
           ISOLATED_SOURCE, 4.5, True),
    Target("iso:b:0.9:peak", "1214H/b alone at 0.9 m/s: peak force", 65.0, "N",
           ISOLATED_SOURCE, 6.5, True),
    Target("iso:b:0.6:energy", "1214H/b alone at 0.6 m/s: dissipated", 56.0, "mJ",
           ISOLATED_SOURCE, 5.6, False),
    Target("iso:b:0.9:energy", "1214H/b alone at 0.9 m/s: dissipated", 116.0, "mJ",
           ISOLATED_SOURCE, 11.6, False),
    Target("iso:a:rate", "1214H/a alone from 5 cm: settling rate", 192.0, "N s/m",
           ISOLATED_SOURCE + ": the upper end of 91 to 192 N s/m", 19.2, True),
    Target("iso:b:rate", "1214H/b alone from 5 cm: settling rate", 141.5, "N s/m",
           ISOLATED_SOURCE + ": inside 91 to 192 N s/m (midpoint)", 50.5, False),
    Target("iso:c:rate", "1214H/c alone from 5 cm: settling rate", 91.0, "N s/m",
           ISOLATED_SOURCE + ": the lower end of 91 to 192 N s/m", 9.1, False),
    Target("iso:a:5cm:energy", "1214H/a alone from 5 cm: dissipated", 81.0, "mJ",
           ISOLATED_SOURCE + ": 89 to 81 mJ, the stiffest setting least", 8.1, False),
    Target("iso:c:5cm:energy", "1214H/c alone from 5 cm: dissipated", 89.0, "mJ",
           ISOLATED_SOURCE + ": 89 to 81 mJ, the softest setting most", 8.9, False),
    Target("iso:b:3cm:energy", "1214H/b alone from 3 cm: dissipated", 56.0, "mJ",
           ISOLATED_SOURCE + ": from 3 cm", 5.6, False),
    Target("iso:b:7cm:energy", "1214H/b alone from 7 cm: dissipated", 116.0, "mJ",
           ISOLATED_SOURCE + ": from 7 cm", 11.6, False),
    Target("iso:b:ttp", "1214H/b alone: impact to peak force", 24.0, "ms",
           ISOLATED_SOURCE, 2.4, False),
    Target("iso:b:settle", "1214H/b alone: settling", 200.0, "ms", ISOLATED_SOURCE, 20.0, False),
    Target("iso:b:settle620", "1214H/b alone, 620 g: settling", 200.0, "ms",
           ISOLATED_SOURCE + ": the same with 620 g", 20.0, False),
]  # fmt: skip
BY_KEY = {t.key: t for t in TARGETS}


# -- the model's values ------------------------------------------------------


def _table_values(cfg: SimConfig, labels: Iterable[str]) -> dict[str, float]:
    setups = [cfg.setup(*label.split("/")) for label in labels]
    rows = composition(cfg, setups)
    out: dict[str, float] = {}
    for label, row in rows.items():
        for name, value in (
            ("E_effective", row.e_effective_j), ("E_cfriction", row.e_cfriction_j),
            ("E_impact", row.e_impact_j), ("E_viscous", row.e_viscous_j),
        ):  # fmt: skip
            out[f"{label}:{name}"] = 1e3 * value
        out[f"peak:{label}"] = row.peak_force_bw
    return out


def _row_values(cfg: SimConfig, label: str) -> dict[str, float]:
    """E_effective and E_cfriction (mJ) and the peak force (BW) of one row."""
    f = leg_figures(cfg, cfg.setup(*label.split("/")))
    return {
        f"{label}:E_effective": 1e3 * f.e_effective_j,
        f"{label}:E_cfriction": 1e3 * f.e_slow_cut_j,
        f"peak:{label}": f.peak_force_bw,
    }


def _peak_values(cfg: SimConfig) -> dict[str, float]:
    return {f"iso:b:{v}:peak": isolated_peak_force(cfg, "b", v) for v in (0.6, 0.9)}


def model_values(cfg: SimConfig) -> dict[str, float]:
    """Every target's value on the bench ``cfg`` (the full, slow evaluation)."""
    out = _table_values(cfg, PAPER_TABLE)
    out["share:hydraulic_1214H/c"] = 100.0 * out["hydraulic_1214H/c:E_viscous"] / 560.0
    for v in (0.6, 0.9):
        f = isolated_drop(cfg, "b", impact_speed_mps=v)
        out[f"iso:b:{v}:peak"] = f.peak_force_n
        out[f"iso:b:{v}:energy"] = 1e3 * f.e_dissipated_j
        if v == 0.6:
            out["iso:b:ttp"] = 1e3 * f.time_to_peak_s
            out["iso:b:settle"] = 1e3 * f.settling_s
    for orifice in "abc":
        f = isolated_drop(cfg, orifice, height_m=0.05)
        out[f"iso:{orifice}:rate"] = f.rate_nspm
        out[f"iso:{orifice}:5cm:energy"] = 1e3 * f.e_dissipated_j
    for h in (0.03, 0.07):
        f = isolated_drop(cfg, "b", height_m=h)
        out[f"iso:b:{round(h * 100)}cm:energy"] = 1e3 * f.e_dissipated_j
    out["iso:b:settle620"] = (
        1e3 * isolated_drop(cfg, "b", impact_speed_mps=0.6, mass_kg=0.62).settling_s
    )
    return {k: v for k, v in out.items() if k in BY_KEY}


# -- the stages ----------------------------------------------------------------


@dataclass(frozen=True)
class Stage:
    """One least-squares fit: the unknowns (names, starting values, bounds),
    how they set the bench's parameters, the targets they are fitted to and
    how the model gives those."""

    name: str
    unknowns: tuple[str, ...]
    start: Callable[[dict[str, Any]], list[float]]
    bounds: tuple[list[float], list[float]]
    apply: Callable[[dict[str, Any], np.ndarray], dict[str, Any]]
    targets: tuple[str, ...]
    evaluate: Callable[[SimConfig], dict[str, float]]


def _set(params: dict[str, Any], **values: float) -> dict[str, Any]:
    out = dict(params)
    out.update({k.replace("__", "."): float(v) for k, v in values.items()})
    return out


def _apply_leg(p: dict[str, Any], x: np.ndarray) -> dict[str, Any]:
    return _set(p, joint_friction_nm=x[0], foot_mass_kg=x[1])


def _apply_1214h(p: dict[str, Any], x: np.ndarray) -> dict[str, Any]:
    c_b, offset, seal_share, c_c = x
    out = dict(p)
    for orifice in "abc":
        prefix = f"{_PREFIX_H}{orifice}."
        out[prefix + "orifice_share"] = 0.0  # linear: the peaks at 0.6 and 0.9 m/s say so
        out[prefix + "coulomb_n"] = float(seal_share * offset)
        out[prefix + "return_n"] = float((1.0 - seal_share) * offset)
        out[prefix + "return_npm"] = 0.0
    # a linear law's settling rate is its coefficient: orifice a is the upper rate
    out[_PREFIX_H + "a.viscous_nspm"] = BY_KEY["iso:a:rate"].paper
    out[_PREFIX_H + "b.viscous_nspm"] = float(c_b)
    out[_PREFIX_H + "c.viscous_nspm"] = float(c_c)
    return out


def _apply_1210m(p: dict[str, Any], x: np.ndarray) -> dict[str, Any]:
    out = dict(p)
    prefix = "setups.hydraulic_1210M.b."
    out[prefix + "viscous_nspm"], out[prefix + "coulomb_n"] = (float(v) for v in x)
    out[prefix + "orifice_share"] = 1.0
    # the 1210M is a damper of the same kind: the 1214H's return spring
    out[prefix + "return_n"] = p[_PREFIX_H + "c.return_n"]
    out[prefix + "return_npm"] = p[_PREFIX_H + "c.return_npm"]
    return out


def _apply_diaphragm(p: dict[str, Any], x: np.ndarray) -> dict[str, Any]:
    out = dict(p)
    prefix = "setups.diaphragm.c."
    out[prefix + "viscous_nspm"], out[prefix + "coulomb_n"] = (float(v) for v in x)
    out[prefix + "return_n"] = out[prefix + "return_npm"] = 0.0
    return out


def _start(*names: str) -> Callable[[dict[str, Any]], list[float]]:
    return lambda p: [float(p[n]) for n in names]


def _start_1214h(p: dict[str, Any]) -> list[float]:
    prefix_c = _PREFIX_H + "c."
    offset = float(p[prefix_c + "coulomb_n"] + p[prefix_c + "return_n"])
    share = float(p[prefix_c + "coulomb_n"]) / offset if offset > 0 else 0.5
    return [float(p[_PREFIX_H + "b.viscous_nspm"]), offset, share,
            float(p[prefix_c + "viscous_nspm"])]  # fmt: skip


STAGES: tuple[Stage, ...] = (
    Stage(
        "leg: knee friction and foot",
        ("joint_friction_nm", "foot_mass_kg"),
        _start("joint_friction_nm", "foot_mass_kg"),
        ([0.0, 1e-3], [0.5, 0.1]),
        _apply_leg,
        ("spring_only:E_effective", "spring_only:E_cfriction"),
        lambda cfg: _row_values(cfg, "spring_only"),
    ),
    Stage(
        "hydraulic_1214H: orifices a, b, c",
        (
            "b.viscous_nspm",
            "zero-speed force (seal + return), N",
            "seal's share of it",
            "c.viscous_nspm",
        ),
        _start_1214h,
        ([1.0, 0.0, 0.0, 0.1], [1000.0, 40.0, 1.0, 1000.0]),
        _apply_1214h,
        (
            "iso:b:0.6:peak",
            "iso:b:0.9:peak",
            "hydraulic_1214H/c:E_effective",
            "hydraulic_1214H/c:E_cfriction",
        ),
        lambda cfg: {**_peak_values(cfg), **_row_values(cfg, "hydraulic_1214H/c")},
    ),
    Stage(
        "hydraulic_1210M: orifice b",
        ("viscous_nspm", "coulomb_n"),
        _start("setups.hydraulic_1210M.b.viscous_nspm", "setups.hydraulic_1210M.b.coulomb_n"),
        ([1.0, 0.0], [3000.0, 40.0]),
        _apply_1210m,
        ("hydraulic_1210M/b:E_effective", "hydraulic_1210M/b:E_cfriction"),
        lambda cfg: _row_values(cfg, "hydraulic_1210M/b"),
    ),
    Stage(
        "diaphragm: orifice c",
        ("viscous_nspm", "coulomb_n"),
        _start("setups.diaphragm.c.viscous_nspm", "setups.diaphragm.c.coulomb_n"),
        ([0.0, 0.0], [500.0, 20.0]),
        _apply_diaphragm,
        ("diaphragm/c:E_effective", "diaphragm/c:E_cfriction"),
        lambda cfg: _row_values(cfg, "diaphragm/c"),
    ),
)


#: A fit stops when every target it fits is within this share of its tolerance.
CLOSE_ENOUGH = 0.02


class _Converged(Exception):  # noqa: N818 - ends the fit early, not an error
    def __init__(self, x: np.ndarray) -> None:
        super().__init__("every target within CLOSE_ENOUGH of its tolerance")
        self.x = x


def fit_stage(
    stage: Stage, params: dict[str, Any], progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """The parameters with ``stage``'s unknowns fitted (least squares of the
    targets' residuals, each scaled by its tolerance)."""

    def residuals(x: np.ndarray) -> np.ndarray:
        try:
            values = stage.evaluate(config_from_parameters(stage.apply(params, x)))
        except (BenchError, DamperDropError, MeasurementError) as exc:
            # a trial point where a measurement cannot be made (the leg stops
            # without lift-off, ...): far from every target, so the fit backs off
            if progress:
                progress(f"  [{', '.join(f'{v:.4g}' for v in x)}] -> {exc}")
            return np.full(len(stage.targets), 1e3)
        r = np.array([(values[k] - BY_KEY[k].paper) / BY_KEY[k].scale for k in stage.targets])
        if progress:
            shown = ", ".join(f"{v:.4g}" for v in x)
            progress(f"  [{shown}] -> {', '.join(f'{values[k]:.4g}' for k in stage.targets)}")
        if np.max(np.abs(r)) < CLOSE_ENOUGH:
            raise _Converged(np.array(x, dtype=np.float64))
        return r

    lo, hi = stage.bounds
    x0 = np.clip(stage.start(params), lo, hi)
    try:
        x = least_squares(
            residuals, x0, bounds=(lo, hi), diff_step=1e-3, x_scale=np.maximum(np.abs(x0), 1e-3),
            xtol=1e-4, ftol=1e-4, max_nfev=40,
        ).x  # fmt: skip
    except _Converged as done:
        x = done.x
    # a figure that ends on a bound (within 0.1 % of its range) is that bound
    span = np.asarray(hi) - np.asarray(lo)
    x = np.where(np.abs(x - lo) < 1e-3 * span, lo, np.where(np.abs(hi - x) < 1e-3 * span, hi, x))
    fitted = stage.apply(params, x)
    return {k: _rounded(v) if v != params.get(k) else v for k, v in fitted.items()}


def _rounded(value: float, digits: int = 3) -> float:
    """A fitted figure to ``digits`` significant digits (what the defaults
    carry: the data hold no more); one that sits on its bound of 0 to 0."""
    return float(f"{value:.{digits}g}") if abs(value) > 1e-6 else 0.0


def identify(
    params: dict[str, Any] | None = None, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """The bench's parameters with every stage fitted in turn, starting from
    ``params`` (default: the current defaults)."""
    out = dict(DEFAULTS if params is None else params)
    with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):
        # (trial steps the integrator rejects overflow on the way)
        warnings.simplefilter("ignore", RuntimeWarning)
        for stage in STAGES:
            if progress:
                progress(f"fitting {stage.name} to {', '.join(stage.targets)}")
            out = fit_stage(stage, out, progress)
    return out


@dataclass(frozen=True)
class Residual:
    target: Target
    model: float

    @property
    def residual(self) -> float:
        return self.model - self.target.paper

    @property
    def within(self) -> bool:
        return abs(self.residual) <= self.target.scale


def residuals(cfg: SimConfig) -> list[Residual]:
    values = model_values(cfg)
    return [Residual(t, values[t.key]) for t in TARGETS if t.key in values]


def format_residuals(rows: list[Residual]) -> str:
    """The targets beside the model's values: what was fitted, what is a check."""
    lines = [f"{'':2}{'target':46} {'paper':>9} {'model':>9} {'residual':>9}  {'':5} source"]
    for r in rows:
        t = r.target
        rel = f"{100.0 * r.residual / t.paper:+.0f} %" if t.paper else ""
        mark = "fit" if t.fitted else "check"
        ok = "" if r.within else "  (outside +-" + f"{t.scale:.3g} {t.unit})"
        lines.append(
            f"{'':2}{t.label:46} {t.paper:9.4g} {r.model:9.4g} {r.residual:+9.3g}  {mark:5}"
            f" {t.unit} {rel}{ok}; {t.source}"
        )
    return "\n".join(lines)


def identified_keys() -> list[str]:
    """The parameters ``identify`` sets."""
    prefixes = [f"{_PREFIX_H}{o}." for o in "abc"]
    prefixes += ["setups.hydraulic_1210M.b.", "setups.diaphragm.c."]
    return ["joint_friction_nm", "foot_mass_kg", *(p + k for p in prefixes for k in DAMPER_KEYS)]


def changed(params: dict[str, Any], reference: dict[str, Any] | None = None) -> dict[str, Any]:
    """The identified parameters of ``params`` that differ from ``reference``
    (default: the code's defaults)."""
    base = DEFAULTS if reference is None else reference
    return {k: params[k] for k in identified_keys() if not math.isclose(params[k], base[k])}


#: Where each identified figure comes from (the comment beside it in a
#: parameter file).
PROVENANCE: dict[str, str] = {
    "joint_friction_nm": "fitted to spring_only's E_effective 91, E_cfriction 60 mJ",
    "foot_mass_kg": "fitted to spring_only's E_effective 91, E_cfriction 60 mJ",
    "hydraulic_1214H.a.viscous_nspm": "the isolated drops' upper settling rate, 192 N s/m",
    "hydraulic_1214H.b.viscous_nspm": "fitted to the isolated peaks, 45 N at 0.6, 65 N at 0.9 m/s",
    "hydraulic_1214H.c.viscous_nspm": "fitted to hydraulic_1214H/c's 150, 60 mJ",
    "hydraulic_1214H.orifice_share": "linear: the isolated peaks rise no faster than the speed",
    "hydraulic_1214H.coulomb_n": "the isolated peaks' zero-speed force, split by 1214H/c's row",
    "hydraulic_1214H.return_n": "the isolated peaks' zero-speed force, split by 1214H/c's row",
    "hydraulic_1214H.return_npm": "not in the data: taken as a constant force",
    "hydraulic_1210M.b.viscous_nspm": "fitted to hydraulic_1210M/b's 401, 38 mJ",
    "hydraulic_1210M.b.orifice_share": "a pure orifice: its slow drops hold no viscous work",
    "hydraulic_1210M.b.coulomb_n": "fitted to hydraulic_1210M/b's 401, 38 mJ",
    "hydraulic_1210M.b.return_n": "the 1214H's (a damper of the same kind)",
    "hydraulic_1210M.b.return_npm": "the 1214H's (a damper of the same kind)",
    "diaphragm.c.viscous_nspm": "fitted to diaphragm/c's 100, 67 mJ",
    "diaphragm.c.orifice_share": "air through an orifice: the bench's orifice shape",
    "diaphragm.c.coulomb_n": "fitted to diaphragm/c's 100, 67 mJ (the diaphragm's hysteresis)",
    "diaphragm.c.return_n": "no air spring: the table cannot tell one from the seal",
    "diaphragm.c.return_npm": "no air spring: the table cannot tell one from the seal",
}


def provenance(key: str) -> str:
    """The source of the identified parameter ``key`` (a sim_node parameter name)."""
    short = key.removeprefix("setups.")
    if short in PROVENANCE:
        return PROVENANCE[short]
    parts = short.split(".")
    return PROVENANCE.get(f"{parts[0]}.{parts[-1]}", "")


def parameter_file(params: dict[str, Any]) -> str:
    """A ROS 2 parameter file (config/sim.yaml's format) with the identified
    parameters of ``params`` in its sim_node section, each with its source."""
    lines = [
        "# The simulated bench's parameters identified from the paper's measurements",
        "# (legdrop-sim identify). Use with",
        "#   ros2 run legdrop_sim sim_node --ros-args --params-file FILE",
        "#   legdrop-sim bag OUT --params-file FILE ...",
        "sim_node:",
        "  ros__parameters:",
    ]
    setups: dict[str, dict[str, dict[str, float]]] = {}
    for key in identified_keys():
        if key.startswith("setups."):
            _, name, orifice, field = key.split(".")
            setups.setdefault(name, {}).setdefault(orifice, {})[field] = params[key]
        else:
            lines.append(f"    {key}: {params[key]!r}  # {provenance(key)}")
    lines.append("    setups:")
    for name, by_orifice in setups.items():
        lines.append(f"      {name}:")
        for orifice, fields in by_orifice.items():
            lines.append(f"        {orifice}:")
            for field, value in fields.items():
                source = provenance(f"setups.{name}.{orifice}.{field}")
                lines.append(f"          {field}: {value!r}  # {source}")
    return "\n".join(lines) + "\n"
