"""The paper's leg (DESIGN.md section 3): geometry, spring and damper on the knee.

A point mass m at the hip sits on a massless two-segment leg (thigh L1,
shank L2). The leg length y (hip height above the foot) sets the knee angle
beta through the law of cosines::

    y^2 = L1^2 + L2^2 - 2 L1 L2 cos(beta)

so that ``dy/dbeta = L1 L2 sin(beta) / y`` and a knee torque tau holds the
hip up with the vertical leg force ``F = tau * dbeta/dy = (y / (L1 L2)) *
tau / sin(beta)`` (virtual work: F dy = tau dbeta). The knee spring resists
flexion, ``tau_spring = k rk^2 (beta0 - beta)``: flexing the knee (beta
below beta0) pushes the hip up. The rest length l0 is the leg length at
beta0 (0.24575 m with the paper's figures).

Everything here is plain floats and numpy; no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import brentq


class LegError(ValueError):
    """Leg parameters or a leg state that the model cannot take."""


@dataclass(frozen=True)
class Leg:
    """The paper's leg parameters (DESIGN.md 3); names as in config/sim.yaml."""

    mass_kg: float = 0.408
    gravity_mps2: float = 9.81
    spring_k_npm: float = 5900.0  # k
    thigh_m: float = 0.15  # L1
    shank_m: float = 0.15  # L2
    knee_rest_deg: float = 110.0  # beta0
    spring_radius_m: float = 0.025  # rk
    damper_radius_m: float = 0.02  # rd

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise LegError(f"leg: {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0.0:
                raise LegError(f"leg: {f.name} must be a finite number > 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        if not 0.0 < self.knee_rest_deg < 180.0:
            raise LegError(
                f"leg: knee_rest_deg must lie between 0 and 180, got {self.knee_rest_deg}"
            )

    # -- geometry ----------------------------------------------------------

    @property
    def beta0(self) -> float:
        """Knee angle at rest (rad)."""
        return math.radians(self.knee_rest_deg)

    @property
    def rest_length_m(self) -> float:
        """l0: leg length at beta0 (not rounded)."""
        return self.length(self.beta0)

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def spring_torsion_nm(self) -> float:
        """k rk^2: the knee spring's torsional stiffness (N m / rad)."""
        return self.spring_k_npm * self.spring_radius_m**2

    def length(self, beta: float) -> float:
        """Leg length (m) at knee angle ``beta`` (rad)."""
        l1, l2 = self.thigh_m, self.shank_m
        return math.sqrt(l1 * l1 + l2 * l2 - 2.0 * l1 * l2 * math.cos(beta))

    def knee_angle(self, length: np.ndarray | float) -> np.ndarray:
        """Knee angle beta (rad) at leg ``length`` (m)."""
        l1, l2 = self.thigh_m, self.shank_m
        y = np.asarray(length, dtype=np.float64)
        cos_beta = (l1 * l1 + l2 * l2 - y * y) / (2.0 * l1 * l2)
        return np.arccos(np.clip(cos_beta, -1.0, 1.0))

    def lever(self, length: np.ndarray | float) -> np.ndarray:
        """dbeta/dy (rad/m): knee rate per leg length rate, and leg force per knee torque."""
        y = np.asarray(length, dtype=np.float64)
        return y / (self.thigh_m * self.shank_m * np.sin(self.knee_angle(y)))

    # -- spring --------------------------------------------------------------

    def spring_torque(self, length: np.ndarray | float) -> np.ndarray:
        """Spring torque (N m) at leg ``length``; > 0 when the knee is flexed."""
        return self.spring_torsion_nm * (self.beta0 - self.knee_angle(length))

    def spring_force(self, length: np.ndarray | float) -> np.ndarray:
        """Vertical leg force (N) of the spring alone at leg ``length``."""
        return self.lever(length) * self.spring_torque(length)

    def spring_energy(self, length: np.ndarray | float) -> np.ndarray:
        """Energy stored in the knee spring (J) at leg ``length``."""
        flex = self.beta0 - self.knee_angle(length)
        return 0.5 * self.spring_torsion_nm * flex * flex

    def equilibrium_length(self, load_n: float | None = None) -> float:
        """Leg length at which the spring alone carries ``load_n`` (default: the weight)."""
        load = self.weight_n if load_n is None else float(load_n)
        if load <= 0.0:
            return self.rest_length_m
        l0 = self.rest_length_m
        shortest = 1e-3 * l0
        if float(self.spring_force(shortest)) < load:
            raise LegError(f"leg: the spring cannot carry {load:.3g} N at any knee angle")
        return float(brentq(lambda y: float(self.spring_force(y)) - load, shortest, l0, xtol=1e-15))

    def scaled(self, **changes: float) -> Leg:
        """A copy with some parameters changed."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return Leg(**values)


def leg_from_parameters(values: dict[str, object]) -> Leg:
    """A :class:`Leg` from a mapping that may hold more keys (e.g. a sim_node section)."""
    names = {f.name for f in fields(Leg)}
    return Leg(**{k: v for k, v in values.items() if k in names})  # type: ignore[arg-type]
