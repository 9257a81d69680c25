"""The bench effects beyond the paper's ideal leg, as parameters.

Each effect is a parameter of :class:`BenchEffects` and can be switched off
(``BenchEffects.ideal()`` switches them all off, which gives back the
paper's model of :mod:`legdrop_sim.drop`):

- An orifice damper (``damper_reference_speed_mps``,
  ``damper_laminar_speed_mps``): the damper's viscous force grows with the
  square of the piston speed above a small linear (laminar) part, as the
  flow through a hydraulic or pneumatic damper's orifice makes it, instead
  of the paper's linear law (see :class:`OrificeLaw`). 0 = the linear law.
- Coulomb friction in the leg joints (``joint_friction_nm``): a torque on
  the knee against its motion in both directions, with true stick-slip.
- An unsprung foot (``foot_mass_kg``) below the knee, on a rubber foot pad
  (``pad_*``) and held against the knee stop at full extension by a stiff
  stop (``stop_*``). The pad is a Hunt-Crossley contact with a linear
  spring, F = k d (1 + a d') at compression d (never pulling): its damping
  grows with the compression, so the force rises from zero at touch-down as
  a rubber pad's does; ``a`` follows from the pad's coefficient of
  restitution (:func:`pad_damping_spm`). ``foot_mass_kg = 0`` is a massless
  foot on a rigid plate: no impact losses, the ground force is the leg force.

The motions these parameters act on are in :mod:`legdrop_sim.dynamics`,
:mod:`legdrop_sim.fall` and :mod:`legdrop_sim.hand`.

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import brentq

from legdrop_sim.drop import Damper

#: Piston speed at which a named setup's damping rate holds (m/s): the damper's
#: piston speed at touch-down of the reference drop, from h0 = 14 cm:
#: sqrt(2 g h0) = 1.657 m/s at the hip, times rd * d(beta)/dy at l0 =
#: 0.02 m * 11.62 rad/m (docs/simulator.md).
REFERENCE_PISTON_SPEED_MPS = 0.385


#: Touch-down speed of the reference drop from h0 = 14 cm (m/s), sqrt(2 g h0):
#: the speed at which the pad's restitution is stated.
REFERENCE_TOUCH_DOWN_SPEED_MPS = math.sqrt(2.0 * 9.81 * 0.14)


class BenchError(ValueError):
    """Bench parameters or a motion that the bench model cannot take."""


def _hc_phi(w: float) -> float:
    return w - math.log1p(w)


def pad_restitution_of(damping_spm: float, speed_mps: float) -> float:
    """Coefficient of restitution of a free mass striking the Hunt-Crossley pad
    F = k d (1 + a d') at ``speed_mps`` (independent of the mass and of k).

    m u du/dd = -k d (1 + a u) integrates to phi(a u) = const - a^2 k d^2 / (2 m)
    with phi(w) = w - ln(1 + w), so the speed out (-e v) solves
    phi(-a e v) = phi(a v); the force never pulls, so the mass leaves no
    faster than 1 / a."""
    x = damping_spm * speed_mps
    if x == 0.0:
        return 1.0
    target = _hc_phi(x)
    y = brentq(lambda y: _hc_phi(-y) - target, 0.0, 1.0 - 1e-15, xtol=1e-15)
    return y / x


def pad_damping_spm(restitution: float, speed_mps: float) -> float:
    """The Hunt-Crossley damping ``a`` (s/m) of a pad with coefficient of
    restitution ``restitution`` at ``speed_mps`` (inverse of
    :func:`pad_restitution_of`)."""
    if restitution >= 1.0:
        return 0.0
    hi = 1.0 / speed_mps
    while pad_restitution_of(hi, speed_mps) > restitution:
        hi *= 2.0
    return float(
        brentq(lambda a: pad_restitution_of(a, speed_mps) - restitution, 0.0, hi, xtol=1e-14)
    )


@dataclass(frozen=True)
class OrificeLaw:
    """Viscous force of the damper against its piston speed u (m/s):

        F = linear_nspm * u + quadratic_nsspm2 * u |u|

    The flow through a damper's orifice loses pressure with the square of
    the flow (Bernoulli: dp = rho Q^2 / (2 Cd^2 A^2)); the laminar passages
    in series with it add a part linear in the flow. The pressure drops add,
    so the force is the sum. ``quadratic_nsspm2 = 0`` is the paper's linear
    damper.

    :meth:`from_rate` builds the law from a damping rate as DESIGN.md 2
    measures it, the slope of a least-squares line of force against speed:
    over piston speeds spread evenly from 0 to ``reference_speed_mps`` that
    slope is ``linear + quadratic * reference_speed`` (the best line through
    u^2 on [0, U] has slope U); ``laminar_speed_mps`` is the speed at which
    the two parts are equal (linear = quadratic * laminar_speed).
    """

    linear_nspm: float = 0.0
    quadratic_nsspm2: float = 0.0

    @classmethod
    def from_rate(
        cls, rate_nspm: float, reference_speed_mps: float, laminar_speed_mps: float
    ) -> OrificeLaw:
        if reference_speed_mps <= 0.0:
            return cls(linear_nspm=rate_nspm)
        quadratic = rate_nspm / (reference_speed_mps + laminar_speed_mps)
        return cls(linear_nspm=quadratic * laminar_speed_mps, quadratic_nsspm2=quadratic)

    def force(self, speed_mps: np.ndarray | float) -> np.ndarray | float:
        return speed_mps * (self.linear_nspm + self.quadratic_nsspm2 * np.abs(speed_mps))


@dataclass(frozen=True)
class BenchEffects:
    """The bench effects beyond the ideal leg (each 0 = off, see the module doc)."""

    joint_friction_nm: float = 0.0468
    foot_mass_kg: float = 0.0118
    pad_stiffness_npm: float = 1.0e4
    pad_restitution: float = 0.5
    stop_stiffness_npm: float = 2.0e4
    stop_damping_ratio: float = 0.3
    damper_reference_speed_mps: float = REFERENCE_PISTON_SPEED_MPS
    damper_laminar_speed_mps: float = 0.005

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise BenchError(f"bench: {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0.0:
                raise BenchError(f"bench: {f.name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        if not 0.0 < self.pad_restitution <= 1.0:
            raise BenchError(
                f"bench: pad_restitution must be in (0, 1], got {self.pad_restitution!r}"
            )
        if self.foot_mass_kg > 0.0 and (
            self.pad_stiffness_npm <= 0 or self.stop_stiffness_npm <= 0
        ):
            raise BenchError("bench: a foot with mass needs pad and stop stiffness > 0")

    @classmethod
    def ideal(cls) -> BenchEffects:
        """No joint friction, massless foot on a rigid plate, linear damper: the
        paper's model."""
        return cls(joint_friction_nm=0.0, foot_mass_kg=0.0, damper_reference_speed_mps=0.0)

    def damper_law(self, damper: Damper) -> OrificeLaw:
        """The viscous law of ``damper`` on this bench: its rate
        ``viscous_nspm`` at ``damper_reference_speed_mps`` (0: a linear law),
        shaped by its ``orifice_share`` or, without one, by
        ``damper_laminar_speed_mps`` (:meth:`OrificeLaw.from_rate`)."""
        share = damper.orifice_share
        if share is None or self.damper_reference_speed_mps <= 0.0:
            return OrificeLaw.from_rate(
                damper.viscous_nspm, self.damper_reference_speed_mps, self.damper_laminar_speed_mps
            )
        rate = damper.viscous_nspm
        return OrificeLaw(
            linear_nspm=(1.0 - share) * rate,
            quadratic_nsspm2=share * rate / self.damper_reference_speed_mps,
        )

    def replace(self, **changes: float) -> BenchEffects:
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return BenchEffects(**values)
