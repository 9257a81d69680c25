"""The simulated bench's parameters: named setups, defaults, and the sim_node section.

One table (:data:`PARAMETERS`) names every parameter of the simulated bench
with its default and meaning. ``sim_node`` declares its ROS parameters from
it, ``legdrop-sim bag`` reads the same names from the ``sim_node`` section
of a parameter file (config/sim.yaml), and :func:`config_from_parameters`
turns such a mapping into the model objects. config/sim.yaml lists the same
figures (tests/test_sim_config.py keeps them equal).

Named setups (:mod:`legdrop_sim.setups`) are the bench's damper set-ups at
their orifice settings; their dampers' figures are parameters too
(``setups.<name>[.<orifice>].<key>``). How the defaults were identified is
in docs/simulator.md.

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from legdrop_daq.force_channel import ForceCalibration
from legdrop_sim.drop import Damper
from legdrop_sim.effects import BenchEffects
from legdrop_sim.leg import Leg
from legdrop_sim.sensors import EncoderModel, ForceModel
from legdrop_sim.setups import (
    DAMPER_KEYS,
    DEFAULT_ORIFICE,
    NAMED_SETUPS,
    ORIFICES,
    SETUPS,
    Setup,
    by_name,
    orifices,
)


class SimConfigError(ValueError):
    """A simulator parameter that is missing, unknown or out of range."""


@dataclass(frozen=True)
class Parameter:
    name: str
    default: Any
    description: str


def _p(name: str, default: Any, description: str) -> Parameter:
    return Parameter(name, default, description)


_LEG = Leg()
_EFFECTS = BenchEffects()
_ENCODER = EncoderModel()
_FORCE = ForceModel()

#: Every parameter of the simulated bench (sim_node's ROS parameters).
PARAMETERS: tuple[Parameter, ...] = (
    # the campaign
    _p("setup", "spring_only", "named setup: " + ", ".join(NAMED_SETUPS)),
    _p(
        "orifice",
        "",
        "orifice setting of the setup ('' = the one of the paper's table: "
        + ", ".join(f"{k} {v}" for k, v in DEFAULT_ORIFICE.items())
        + ")",
    ),
    _p("mode", "free", "free (released from height_m) or slow (lowered by hand)"),
    _p("trials", 10, "number of drops"),
    _p("height_m", 0.14, "foot clearance at release, metres (free drops)"),
    _p("seed", 0, "random seed of noise and trial-to-trial scatter"),
    _p("pause_s", 1.0, "the leg is held still this long before each drop"),
    _p("rest_s", 0.5, "the leg rests this long on the plate before it is lifted"),
    _p("height_jitter_m", 0.001, "RMS scatter of the release height between trials"),
    _p("max_fall_s", 3.0, "the hand catches a leg still bouncing this long after release"),
    # the leg (DESIGN.md 3); mass_kg is the drop mass, foot included
    _p("mass_kg", _LEG.mass_kg, "drop mass, kilograms"),
    _p("gravity_mps2", _LEG.gravity_mps2, "g"),
    _p("spring_k_npm", _LEG.spring_k_npm, "k, knee spring"),
    _p("thigh_m", _LEG.thigh_m, "L1"),
    _p("shank_m", _LEG.shank_m, "L2"),
    _p("knee_rest_deg", _LEG.knee_rest_deg, "beta0"),
    _p("spring_radius_m", _LEG.spring_radius_m, "rk, spring pulley"),
    _p("damper_radius_m", _LEG.damper_radius_m, "rd, damper pulley"),
    # bench effects (0 = off)
    _p("joint_friction_nm", _EFFECTS.joint_friction_nm, "Coulomb friction torque in the knee"),
    _p("foot_mass_kg", _EFFECTS.foot_mass_kg, "unsprung foot mass; 0 = massless foot"),
    _p("pad_stiffness_npm", _EFFECTS.pad_stiffness_npm, "the foot's rubber pad"),
    _p(
        "pad_restitution",
        _EFFECTS.pad_restitution,
        "the pad's coefficient of restitution at 1.66 m/s (Hunt-Crossley damping)",
    ),
    _p("stop_stiffness_npm", _EFFECTS.stop_stiffness_npm, "knee stop at full extension"),
    _p("stop_damping_ratio", _EFFECTS.stop_damping_ratio, "of the foot on the knee stop"),
    _p(
        "damper_reference_speed_mps",
        _EFFECTS.damper_reference_speed_mps,
        "piston speed at which a setup's viscous_nspm holds (orifice damper); 0 = linear damper",
    ),
    _p(
        "damper_laminar_speed_mps",
        _EFFECTS.damper_laminar_speed_mps,
        "orifice damper: piston speed at which its linear (laminar) part equals the quadratic",
    ),
    # the hand
    _p("slow_speed_mps", 0.03, "hand speed of a slow drop"),
    _p("slow_press_m", 0.08, "compression a slow drop presses the leg to"),
    _p("slow_clearance_m", 0.02, "foot clearance before and after a slow drop"),
    _p("lift_speed_mps", 0.15, "hand speed lifting the leg back after a drop"),
    _p("hand_ramp_s", 0.1, "the hand speeds up and slows down over this time"),
    # sensors (0 / false = off)
    _p("encoder_noise_m", _ENCODER.noise_m, "AS5311 noise, RMS"),
    _p("encoder_quantise", True, "0.488 um counts, 2 mm pole pairs, unwrapped by the reader"),
    _p("encoder_internal_rate_hz", _ENCODER.internal_rate_hz, "AS5311 internal rate; 0 = off"),
    _p("encoder_speed_limit_mps", _ENCODER.speed_limit_mps, "AS5311 tracking limit"),
    _p("encoder_parity_error_rate", _ENCODER.parity_error_rate, "share of reads with bad parity"),
    _p("force_newtons_per_volt", _FORCE.amplifier.newtons_per_volt, "amplifier gain"),
    _p("force_zero_n", _FORCE.amplifier.zero_n, "amplifier offset, newtons (output at 0 N)"),
    _p("force_noise_n", _FORCE.noise_n, "force noise before the ADC, RMS"),
    _p("force_quantise", True, "Uno 10-bit ADC quantisation"),
    # streams
    _p("encoder_rate_hz", 8000.0, "encoder reads per second"),
    _p("force_rate_hz", 1000.0, "force samples per second"),
    _p("batch_period_s", 0.01, "time span of one batch"),
    *(
        _p(s.parameter_prefix + key, getattr(s.damper, key), f"{s.label}: {what}")
        for s in SETUPS
        for key, what in DAMPER_KEYS.items()
    ),
)
DEFAULTS: dict[str, Any] = {p.name: p.default for p in PARAMETERS}
#: Parameters of sim_node alone (publication, not the simulated bench).
NODE_DEFAULTS: dict[str, Any] = {
    "speed": 1.0,
    "start_time_s": 0.0,
    "wait_for_subscribers": 0,
    "dashboard_rate_hz": 100.0,
}
_KNOWN = set(DEFAULTS) | set(NODE_DEFAULTS)


@dataclass(frozen=True)
class SimConfig:
    """Everything the bench simulation needs besides the campaign's choices."""

    leg: Leg = field(default_factory=Leg)
    effects: BenchEffects = field(default_factory=BenchEffects)
    encoder: EncoderModel = field(default_factory=EncoderModel)
    force: ForceModel = field(default_factory=ForceModel)
    setups: dict[str, Setup] = field(default_factory=lambda: dict(NAMED_SETUPS))
    orifices: dict[str, dict[str, Setup]] = field(
        default_factory=lambda: {k: dict(v) for k, v in ORIFICES.items()}
    )
    pause_s: float = 1.0
    rest_s: float = 0.5
    height_jitter_m: float = 0.001
    max_fall_s: float = 3.0
    slow_speed_mps: float = 0.03
    slow_press_m: float = 0.08
    slow_clearance_m: float = 0.02
    lift_speed_mps: float = 0.15
    hand_ramp_s: float = 0.1
    encoder_rate_hz: float = 8000.0
    force_rate_hz: float = 1000.0
    batch_period_s: float = 0.01

    def setup(self, name: str, orifice: str | None = None) -> Setup:
        """The named setup at ``orifice`` (None or '': its default orifice)."""
        if name not in self.setups:
            raise SimConfigError(f"unknown setup {name!r}; known setups: {', '.join(self.setups)}")
        if not orifice:
            return self.setups[name]
        settings = self.orifices.get(name)
        if not settings:
            raise SimConfigError(f"setup {name} has no orifice settings, got orifice {orifice!r}")
        if orifice not in settings:
            raise SimConfigError(
                f"setup {name} has orifices {', '.join(settings)}, got {orifice!r}"
            )
        return settings[orifice]


def _number(values: dict[str, Any], name: str, *, minimum: float = 0.0, positive: bool = False,
            integer: bool = False) -> Any:  # fmt: skip
    value = values[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SimConfigError(f"parameter {name} must be a number, got {value!r}")
    if integer and value != int(value):
        raise SimConfigError(f"parameter {name} must be a whole number, got {value!r}")
    if not (math.isfinite(value) or value == math.inf):
        raise SimConfigError(f"parameter {name} must be a number, got {value!r}")
    if positive and not value > 0:
        raise SimConfigError(f"parameter {name} must be > 0, got {value!r}")
    if value < minimum:
        raise SimConfigError(f"parameter {name} must be >= {minimum:g}, got {value!r}")
    return int(value) if integer else float(value)


def _flag(values: dict[str, Any], name: str) -> bool:
    value = values[name]
    if not isinstance(value, bool):
        raise SimConfigError(f"parameter {name} must be true or false, got {value!r}")
    return value


def merged(values: dict[str, Any] | None = None) -> dict[str, Any]:
    """The defaults updated with ``values`` (flat names; unknown names refused)."""
    flat = flatten(values or {})
    unknown = sorted(set(flat) - _KNOWN)
    if unknown:
        raise SimConfigError(f"unknown simulator parameter(s): {', '.join(unknown)}")
    out = dict(DEFAULTS)
    out.update({k: v for k, v in flat.items() if k not in NODE_DEFAULTS})
    return out


def flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings (YAML) to dotted names, as ROS 2 parameter files mean them."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


_LEG_KEYS = (
    "mass_kg", "gravity_mps2", "spring_k_npm", "thigh_m", "shank_m", "knee_rest_deg",
    "spring_radius_m", "damper_radius_m",
)  # fmt: skip
_EFFECT_KEYS = (
    "joint_friction_nm", "foot_mass_kg", "pad_stiffness_npm", "pad_restitution",
    "stop_stiffness_npm", "stop_damping_ratio", "damper_reference_speed_mps",
    "damper_laminar_speed_mps",
)  # fmt: skip
_POSITIVE_KEYS = (
    "slow_speed_mps", "slow_press_m", "lift_speed_mps", "hand_ramp_s", "encoder_rate_hz",
    "force_rate_hz", "batch_period_s",
)  # fmt: skip


def config_from_parameters(values: dict[str, Any] | None = None) -> SimConfig:
    """The :class:`SimConfig` of parameter ``values`` (defaults for the rest)."""
    v = merged(values)
    try:
        leg = Leg(**{k: _number(v, k, positive=True) for k in _LEG_KEYS})
        effects = BenchEffects(**{k: _number(v, k) for k in _EFFECT_KEYS})
        encoder = EncoderModel(
            noise_m=_number(v, "encoder_noise_m"),
            quantise=_flag(v, "encoder_quantise"),
            internal_rate_hz=_number(v, "encoder_internal_rate_hz"),
            speed_limit_mps=_number(v, "encoder_speed_limit_mps", positive=True),
            parity_error_rate=_number(v, "encoder_parity_error_rate"),
        )
        amplifier = ForceCalibration(
            newtons_per_volt=_number(v, "force_newtons_per_volt", positive=True),
            zero_n=float(v["force_zero_n"]),
        )
        force = ForceModel(
            amplifier=amplifier,
            noise_n=_number(v, "force_noise_n"),
            quantise=_flag(v, "force_quantise"),
        )
        variants = [
            Setup(
                s.name,
                Damper(**{k: _number(v, s.parameter_prefix + k) for k in DAMPER_KEYS}),
                s.description,
                s.orifice,
            )
            for s in SETUPS
        ]
    except SimConfigError:
        raise
    except ValueError as exc:
        raise SimConfigError(str(exc)) from None
    config = SimConfig(
        leg=leg,
        effects=effects,
        encoder=encoder,
        force=force,
        setups=by_name(variants),
        orifices=orifices(variants),
        **{k: _number(v, k) for k in ("pause_s", "rest_s", "height_jitter_m")},
        max_fall_s=_number(v, "max_fall_s", positive=True),
        **{k: _number(v, k, positive=True) for k in _POSITIVE_KEYS},
        slow_clearance_m=_number(v, "slow_clearance_m"),
    )
    if effects.foot_mass_kg >= leg.mass_kg:
        raise SimConfigError("parameter foot_mass_kg must be less than mass_kg")
    return config


def load_parameter_file(path: str | Path, node: str = "sim_node") -> dict[str, Any]:
    """The flat parameters of ``node``'s section of a ROS 2 parameter file."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise SimConfigError(f"cannot read {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise SimConfigError(f"{path} is not YAML: {exc}") from None
    # the section of the node in any namespace ("/**/sim_node"), or its name
    keys = [k for k in (f"/**/{node}", f"/{node}", node) if isinstance(data, dict) and k in data]
    if not keys or not isinstance(data[keys[0]], dict):
        raise SimConfigError(f"{path} has no {node} section")
    params = data[keys[0]].get("ros__parameters")
    if not isinstance(params, dict):
        raise SimConfigError(f"{path}: the {node} section has no ros__parameters")
    return flatten(params)
