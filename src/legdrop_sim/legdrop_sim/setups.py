"""The bench's named setups: each damper at each orifice setting the paper has.

A :class:`Setup` is one configuration of the leg: a setup name (the
condition's ``setup``), an orifice setting (the condition's ``orifice``, or
None for a setup without one) and its damper. The dampers' figures are
identified from the paper's measurements (``legdrop-sim identify``,
:mod:`legdrop_sim.identify`); config/sim.yaml says beside each figure which
measurement it comes from, docs/simulator.md how.

Parameter names (sim_node's ROS parameters, config/sim.yaml): a setup with
orifices has ``setups.<setup>.<orifice>.<key>``, one without
``setups.<setup>.<key>``, for each key of :data:`DAMPER_KEYS`.

No ROS here.
"""

from __future__ import annotations

from dataclasses import dataclass

from legdrop_sim.drop import Damper

#: A damper's figures, as parameters (see :class:`legdrop_sim.drop.Damper`).
DAMPER_KEYS: dict[str, str] = {
    "viscous_nspm": "damping rate, N s/m: the least-squares slope of the viscous law over"
    " piston speeds 0 .. damper_reference_speed_mps",
    "orifice_share": "share of that rate from the law's quadratic (orifice) part: 0 linear,"
    " 1 a pure orifice",
    "coulomb_n": "seal friction, N (flexion only without a return spring)",
    "return_n": "return (or air) spring's force at full extension, N; 0 = none",
    "return_npm": "return spring's stiffness, N per m of piston stroke",
}


@dataclass(frozen=True)
class Setup:
    """A leg set-up on the bench: its damper, and the condition's orifice label."""

    name: str
    damper: Damper
    description: str = ""
    orifice: str | None = None

    @property
    def label(self) -> str:
        """``name`` or ``name/orifice``, as the analysis prints it."""
        return self.name + (f"/{self.orifice}" if self.orifice else "")

    @property
    def parameter_prefix(self) -> str:
        return f"setups.{self.name}." + (f"{self.orifice}." if self.orifice else "")


def _damper(
    viscous_nspm: float,
    orifice_share: float,
    coulomb_n: float,
    return_n: float = 0.0,
    return_npm: float = 0.0,
) -> Damper:
    return Damper(
        viscous_nspm=viscous_nspm,
        orifice_share=orifice_share,
        coulomb_n=coulomb_n,
        return_n=return_n,
        return_npm=return_npm,
    )


_HYDRAULIC_1214H = "hydraulic damper 1214H and spring, orifice {}"
#: Every named setup at every orifice setting (the identified figures; their
#: sources are in config/sim.yaml and docs/simulator.md).
SETUPS: tuple[Setup, ...] = (
    Setup("spring_only", _damper(0.0, 0.0, 0.0), "knee spring, no damper"),
    Setup(
        "diaphragm",
        _damper(0.767, 0.987, 0.579),
        "pneumatic rolling-diaphragm damper and spring, orifice c",
        "c",
    ),
    Setup("hydraulic_1214H", _damper(192.0, 0.0, 0.122, 4.9), _HYDRAULIC_1214H.format("a"), "a"),
    Setup("hydraulic_1214H", _damper(67.3, 0.0, 0.122, 4.9), _HYDRAULIC_1214H.format("b"), "b"),
    Setup("hydraulic_1214H", _damper(10.5, 0.0, 0.122, 4.9), _HYDRAULIC_1214H.format("c"), "c"),
    Setup(
        "hydraulic_1210M",
        _damper(231.0, 1.0, 0.0, 4.9),
        "hydraulic damper 1210M and spring, orifice b",
        "b",
    ),
    Setup(
        "overdamped",
        _damper(3000.0, 0.987, 1.0),
        "hydraulic damper with its orifice nearly closed: stops without lift-off",
    ),
)

#: The orifice each setup takes when none is asked for: the one of the
#: paper's composition table (DESIGN.md 2).
DEFAULT_ORIFICE: dict[str, str] = {
    "diaphragm": "c",
    "hydraulic_1214H": "c",
    "hydraulic_1210M": "b",
}


def by_name(setups: tuple[Setup, ...] | list[Setup]) -> dict[str, Setup]:
    """Each setup name at its default orifice."""
    out: dict[str, Setup] = {}
    for s in setups:
        if s.orifice is None or s.orifice == DEFAULT_ORIFICE.get(s.name):
            out[s.name] = s
    return out


def orifices(setups: tuple[Setup, ...] | list[Setup]) -> dict[str, dict[str, Setup]]:
    """The setups that have orifice settings: name -> orifice -> setup."""
    out: dict[str, dict[str, Setup]] = {}
    for s in setups:
        if s.orifice is not None:
            out.setdefault(s.name, {})[s.orifice] = s
    return out


#: Each setup at its default orifice.
NAMED_SETUPS: dict[str, Setup] = by_name(SETUPS)
#: name -> orifice -> setup, for the setups with orifice settings.
ORIFICES: dict[str, dict[str, Setup]] = orifices(SETUPS)
