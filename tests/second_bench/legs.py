"""The leg's force laws: the paper's knee (DESIGN.md 3), the foot's sole, the knee stop.

Written from DESIGN.md 3 (not from legdrop_sim.leg): a massless two-segment
leg (thigh L1, shank L2) of length l between hip and foot, the knee angle
beta from the law of cosines, l^2 = L1^2 + L2^2 - 2 L1 L2 cos(beta), so that
dbeta/dl = l / (L1 L2 sin beta) (the *lever*, rad/m). A knee torque tau
holds the hip up with the leg force F = tau * dbeta/dl (virtual work):

    tau = k rk^2 (beta0 - beta)                 the spring, resisting flexion
        + dv rd^2 (-beta')                      viscous damper, flexion only
        + dc rd                                 Coulomb damper, flexion only

so F = k rk^2 (beta0 - beta) lever + dv rd^2 lever^2 (-l') + dc rd lever.
Forces are compressive-positive: they push the hip up and the foot down.

The 15 g foot (:class:`Foot`) adds two parts the paper's model has not:

- its sole: a rubber hemisphere on the steel plate, a Hertzian contact
  F = K d^1.5 (1 + 1.5 a d') at penetration d (Hunt-Crossley damping; never
  pulling). Hertz gives K = (4/3) E* sqrt(R): a sole of radius R = 15 mm and
  Young's modulus 3 MPa (a shore-55A rubber; E* = E / (1 - 0.5^2)) has
  K = 6.5e5 N/m^1.5, so it sinks 0.85 mm under 16 N (four body weights).
  The foot alone, dropped on it at the reference touch-down speed 1.66 m/s,
  rebounds with a restitution of 0.77 for a = 0.18 s/m (soft rubbers: 0.6
  to 0.8), after a pulse of 2.7 ms.
  Why Hertz and not a linear pad: a rounded sole's contact area grows with
  the load, so its stiffness does too; its force rises from zero without a
  step, as a Kelvin-Voigt pad's would not;
- the knee stop: the leg cannot extend beyond l0 (beta0). A rubber bumper
  of 5e4 N/m with a damping ratio of 0.7 for the foot against the hip holds
  the hanging foot (3 um under its weight); it only pulls the foot up.

Plain numpy; no ROS, nothing of legdrop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

G = 9.81
#: Drop mass of every setup (DESIGN.md 3), foot included.
DROP_MASS_KG = 0.408


@dataclass(frozen=True)
class Knee:
    """The paper's leg and knee damper (DESIGN.md 3 names and figures)."""

    spring_k_npm: float = 5900.0
    thigh_m: float = 0.15
    shank_m: float = 0.15
    knee_rest_deg: float = 110.0
    spring_radius_m: float = 0.025
    damper_radius_m: float = 0.02
    viscous_nspm: float = 0.0
    coulomb_n: float = 0.0

    @cached_property
    def rest_length_m(self) -> float:
        """l0: the leg length at beta0 (0.24575 m with the paper's figures)."""
        a, b = self.thigh_m, self.shank_m
        return math.sqrt(a * a + b * b - 2 * a * b * math.cos(math.radians(self.knee_rest_deg)))

    def angle(self, length: np.ndarray) -> np.ndarray:
        """Knee angle beta (rad) at leg length ``length`` (m)."""
        a, b = self.thigh_m, self.shank_m
        cos_beta = (a * a + b * b - np.square(length)) / (2 * a * b)
        return np.arccos(np.clip(cos_beta, -1.0, 1.0))

    def lever(self, length: np.ndarray) -> np.ndarray:
        """dbeta/dl (rad/m) at leg length ``length``."""
        return length / (self.thigh_m * self.shank_m * np.sin(self.angle(length)))

    def force(self, length: np.ndarray, rate: np.ndarray, damped: np.ndarray | bool) -> np.ndarray:
        """Leg force (N, compressive positive) at length (m) and rate (m/s).

        ``damped``: where the damper acts (the knee flexing); the viscous
        part only ever resists shortening (rate < 0).
        """
        length = np.asarray(length, dtype=float)
        rate = np.asarray(rate, dtype=float)
        lever = self.lever(length)
        beta0 = math.radians(self.knee_rest_deg)
        spring = self.spring_k_npm * self.spring_radius_m**2 * (beta0 - self.angle(length)) * lever
        rd = self.damper_radius_m
        damper = (
            self.viscous_nspm * rd * rd * lever * lever * np.maximum(-rate, 0.0)
            + self.coulomb_n * rd * lever
        )
        return spring + np.where(damped, damper, 0.0)

    def force_at(self, length: float, rate: float, damped: bool) -> float:
        """:meth:`force` for one state, in plain floats (the integrators' right-hand side)."""
        a, b = self.thigh_m, self.shank_m
        beta = math.acos(max(-1.0, min(1.0, (a * a + b * b - length * length) / (2 * a * b))))
        lever = length / (a * b * math.sin(beta))
        beta0 = math.radians(self.knee_rest_deg)
        force = self.spring_k_npm * self.spring_radius_m**2 * (beta0 - beta) * lever
        if damped:
            rd = self.damper_radius_m
            force += self.viscous_nspm * rd * rd * lever * lever * max(-rate, 0.0)
            force += self.coulomb_n * rd * lever
        return force

    def damper_work_to(self, length: float) -> float:
        """Work the Coulomb damper takes from l0 down to ``length`` (J): dc rd (beta0 - beta)."""
        return (
            self.coulomb_n
            * self.damper_radius_m
            * (math.radians(self.knee_rest_deg) - float(self.angle(np.array(length))))
        )


@dataclass(frozen=True)
class Foot:
    """An unsprung foot below the knee, on a Hertzian rubber sole (module doc)."""

    mass_kg: float = 0.015
    sole_stiffness: float = 6.5e5  # K, N/m^1.5
    sole_damping_spm: float = 0.18  # a, s/m
    stop_stiffness_npm: float = 5.0e4
    stop_damping_ratio: float = 0.7

    def sole_force(self, depth: np.ndarray, depth_rate: np.ndarray) -> np.ndarray:
        """Plate force (N) of the sole pressed ``depth`` (m) into the plate at ``depth_rate``."""
        d = np.maximum(np.asarray(depth, dtype=float), 0.0)
        f = self.sole_stiffness * d**1.5 * (1.0 + 1.5 * self.sole_damping_spm * depth_rate)
        return np.maximum(f, 0.0)

    def sole_force_at(self, depth: float, depth_rate: float) -> float:
        """:meth:`sole_force` for one state, in plain floats."""
        if depth <= 0.0:
            return 0.0
        f = self.sole_stiffness * depth**1.5 * (1.0 + 1.5 * self.sole_damping_spm * depth_rate)
        return max(f, 0.0)

    def stop_damping_nspm(self, hip_mass_kg: float) -> float:
        reduced = hip_mass_kg * self.mass_kg / (hip_mass_kg + self.mass_kg)
        return 2.0 * self.stop_damping_ratio * math.sqrt(self.stop_stiffness_npm * reduced)


def leg_force(
    knee: Knee, foot: Foot, hip_mass_kg: float, length: np.ndarray, rate: np.ndarray
) -> np.ndarray:
    """Force (N) between hip and foot of a leg with a foot: the knee below l0
    (its damper acting while the leg shortens), the stop above it (pulling)."""
    length = np.asarray(length, dtype=float)
    rate = np.asarray(rate, dtype=float)
    l0 = knee.rest_length_m
    bent = np.minimum(length, l0)
    inside = knee.force(bent, rate, rate < 0.0)
    stretch = length - l0
    stop = -(foot.stop_stiffness_npm * stretch + foot.stop_damping_nspm(hip_mass_kg) * rate)
    return np.where(length < l0, inside, np.minimum(stop, 0.0))


def leg_force_at(knee: Knee, foot: Foot, hip_mass_kg: float, length: float, rate: float) -> float:
    """:func:`leg_force` for one state, in plain floats."""
    l0 = knee.rest_length_m
    if length < l0:
        return knee.force_at(length, rate, rate < 0.0)
    stop = foot.stop_stiffness_npm * (length - l0) + foot.stop_damping_nspm(hip_mass_kg) * rate
    return -max(stop, 0.0)
