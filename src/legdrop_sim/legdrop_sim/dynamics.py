"""The two-body leg on the bench: forces, right-hand sides and events of its modes.

The hip (mass m - m_foot) rides on the knee spring, joint friction and the
damper; the unsprung foot (m_foot) stands on its Hunt-Crossley pad and is
held against the knee stop at full extension. The knee is in one of four
modes, each a smooth right-hand side: ``OPEN`` (at or past full extension,
on the stop), ``FLEX`` (flexing: spring, friction and damper resist),
``EXT`` (extending: the damper's cable is slack, friction resists),
``TAUT`` (extending with the cable taut: a damper with a return spring
follows the knee while its spring can push the piston out faster than the
knee pulls the cable; its seal and its flow resist), and ``STICK``
(standing: friction holds it while the torque it must carry lies inside
the friction band). When the cable goes slack, the energy left in the
damper's return spring is lost to the leg (the damper returns on its own,
into its oil): it is booked as viscous loss, and taken back from it when the
cable is taut again (the damper is assumed to have caught up by then). A
massless foot (``foot_mass_kg = 0``) is pinned to a rigid plate in contact.
:mod:`legdrop_sim.fall` integrates a fall mode by mode; dissipated energy is
carried in states, one per part.

No ROS here.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from legdrop_sim.drop import Damper
from legdrop_sim.effects import (
    REFERENCE_TOUCH_DOWN_SPEED_MPS,
    BenchEffects,
    BenchError,
    pad_damping_spm,
)
from legdrop_sim.leg import Leg
from legdrop_sim.piecewise import Event

# knee modes (TAUT: extending with the damper's cable kept taut by its return spring)
OPEN, FLEX, EXT, STICK, TAUT = 0, 1, 2, 3, 4
MODE_NAMES = ("open", "flex", "ext", "stick", "taut")
#: Modes in which the damper's cable is taut (its return spring acts on the knee).
TAUT_MODES = (FLEX, STICK, TAUT)
# state columns
Y_HIP, V_HIP, Y_FOOT, V_FOOT, W_COULOMB, W_VISCOUS, W_PAD, W_STOP, W_LOOP = range(9)
N_STATES = 9

#: A foot on the pad whose oscillation energy is below this has come to rest (J).
REST_J = 1e-12
#: The cable takes up the return spring's preload over this much of its
#: travel from full extension (m): its stretch under a few newtons. Without
#: it the preload would switch on at l0 as a step, and a foot bouncing at the
#: knee's stop would chatter between the stop and the preload.
RETURN_TAKE_UP_M = 1e-4
#: A standing knee slips when the torque it must carry leaves the friction
#: band by this much (N m).
SLIP_MARGIN_NM = 1e-9
_C_MAX = 1.0 - 1e-9  # cos(beta) short of a straight or folded leg


class LegDynamics:
    """Right-hand sides, forces and event functions of the two-body leg."""

    def __init__(self, leg: Leg, damper: Damper, effects: BenchEffects) -> None:
        self.leg = leg
        self.effects = effects
        self.m = leg.mass_kg
        self.g = leg.gravity_mps2
        self.mf = effects.foot_mass_kg
        if self.mf >= self.m:
            raise BenchError(
                f"bench: the foot ({self.mf:g} kg) must be lighter than the drop mass"
                f" ({self.m:g} kg)"
            )
        self.mh = self.m - self.mf
        self.rigid = self.mf == 0.0
        self.l0 = leg.rest_length_m
        self.l1l2 = leg.thigh_m * leg.shank_m
        self.sq = leg.thigh_m**2 + leg.shank_m**2
        self.beta0 = leg.beta0
        self.ks = leg.spring_torsion_nm
        self.cf = effects.joint_friction_nm
        self.dc = damper.coulomb_n * leg.damper_radius_m
        # return spring on the knee while the cable is taut: r0 + r1 (beta0 - beta),
        # its preload taken up over the first RETURN_TAKE_UP_M of cable
        self.returns = damper.returns
        self.r0 = damper.return_n * leg.damper_radius_m
        self.r1 = damper.return_npm * leg.damper_radius_m**2
        self.x_up = RETURN_TAKE_UP_M / leg.damper_radius_m
        # the seal resists extension too while the return spring keeps the cable taut
        self.dc_ext = self.dc if self.returns else 0.0
        # viscous knee torque rd * F(u) at flexion rate phi, piston speed u = rd phi:
        # kv1 * phi + kv2 * phi |phi|
        law = effects.damper_law(damper)
        rd = leg.damper_radius_m
        self.kv1 = law.linear_nspm * rd**2
        self.kv2 = law.quadratic_nsspm2 * rd**3
        self.kp = effects.pad_stiffness_npm
        self.kst = effects.stop_stiffness_npm
        if self.rigid:
            self.ap = self.cst = 0.0
        else:
            self.ap = pad_damping_spm(effects.pad_restitution, REFERENCE_TOUCH_DOWN_SPEED_MPS)
            reduced = self.mh * self.mf / self.m
            self.cst = 2.0 * effects.stop_damping_ratio * math.sqrt(self.kst * reduced)

    def knee(self, length: float) -> tuple[float, float]:
        # clipped short of a straight or folded leg: only a rejected trial step goes there
        c = (self.sq - length * length) / (2.0 * self.l1l2)
        c = min(_C_MAX, max(-_C_MAX, c))
        return math.acos(c), length / (self.l1l2 * math.sqrt(1.0 - c * c))

    def spring_torque(self, length: float) -> float:
        if length >= self.l0:
            return 0.0
        beta, _ = self.knee(length)
        return self.ks * (self.beta0 - beta)

    def return_torque(self, length: float) -> float:
        """Torque of the damper's return spring on the knee (cable taut)."""
        if not self.returns or length >= self.l0:
            return 0.0
        beta, _ = self.knee(length)
        return self.return_torque_at(self.beta0 - beta)

    def return_torque_at(self, x: float) -> float:
        """The return spring's knee torque at flexion x = beta0 - beta (rad)."""
        return self.r0 * min(x / self.x_up, 1.0) + self.r1 * x

    def return_energy(self, length: float) -> float:
        """Energy in the damper's return spring (J) at leg ``length`` (cable taut)."""
        if not self.returns or length >= self.l0:
            return 0.0
        beta, _ = self.knee(length)
        x = self.beta0 - beta
        up = self.x_up
        held = 0.5 * x * x / up if x < up else x - 0.5 * up
        return self.r0 * held + 0.5 * self.r1 * x * x

    def tension_torque(self, length: float, ld: float) -> float:
        """rd times the cable's tension while the knee extends with the cable taut:
        return spring minus seal friction minus flow; slack where it reaches 0."""
        beta, lever = self.knee(length)
        phi = -lever * ld
        tau_v = phi * (self.kv1 + self.kv2 * abs(phi))
        return self.return_torque_at(self.beta0 - beta) - self.dc + tau_v

    def extension_mode(self, length: float) -> int:
        """TAUT if the return spring keeps the cable taut as the knee starts to
        extend from ``length``, else EXT."""
        if self.returns and self.return_torque(length) > self.dc:
            return TAUT
        return EXT

    def pad(self, y_f: float, v_f: float) -> tuple[float, float]:
        """(pad force, pad dissipation power) of a foot at y_f moving at v_f."""
        pen = -y_f
        if pen <= 0.0:
            return 0.0, 0.0
        rate = -v_f
        elastic = self.kp * pen
        force = elastic * (1.0 + self.ap * rate)
        if force <= 0.0:  # the pad recovers slower than the foot leaves: it lets go
            return 0.0, -elastic * rate
        return force, elastic * self.ap * rate * rate

    def leg_force(self, mode: int, length: float, ld: float) -> tuple[float, float, float, float]:
        """(leg force on the hip, Coulomb power, viscous power, stop power)."""
        if mode == OPEN:
            d = length - self.l0
            if d <= 0.0 or self.rigid:
                return 0.0, 0.0, 0.0, 0.0
            el = self.kst * d + self.cst * ld
            if el <= 0.0:
                return 0.0, 0.0, 0.0, -self.kst * d * ld
            return -el, 0.0, 0.0, self.cst * ld * ld
        beta, lever = self.knee(length)
        phi = -lever * ld  # flexion rate, -beta'
        tau_s = self.ks * (self.beta0 - beta)
        if mode == EXT:
            return lever * (tau_s - self.cf), -self.cf * phi, 0.0, 0.0
        tau_r = self.return_torque_at(self.beta0 - beta) if self.returns else 0.0
        tau_v = phi * (self.kv1 + self.kv2 * abs(phi))
        if mode == FLEX:
            tau = tau_s + tau_r + self.cf + self.dc + tau_v
            return lever * tau, (self.cf + self.dc) * phi, tau_v * phi, 0.0
        # TAUT: phi < 0, the flow and the seal resist the piston going out
        tau = tau_s - self.cf + tau_r - self.dc + tau_v
        return lever * tau, -(self.cf + self.dc) * phi, tau_v * phi, 0.0

    def rhs(self, mode: int, contact: bool) -> Callable[[float, np.ndarray], list[float]]:
        g, mh, mf, m = self.g, self.mh, self.mf, self.m
        if self.rigid:
            if not contact:  # the massless foot follows the hip
                return lambda t, s: [s[1], -g, s[3], -g, 0.0, 0.0, 0.0, 0.0, 0.0]

            def pinned(t: float, s: np.ndarray) -> list[float]:
                f, p_c, p_v, _ = self.leg_force(mode, s[0], s[1])
                return [s[1], f / mh - g, 0.0, 0.0, p_c, p_v, 0.0, 0.0, -f * s[1]]

            return pinned
        if mode == STICK:

            def stuck(t: float, s: np.ndarray) -> list[float]:
                fp, p_pad = self.pad(s[2], s[3])
                a = fp / m - g
                return [s[1], a, s[3], a, 0.0, 0.0, p_pad, 0.0, -fp * s[1]]

            return stuck

        def free(t: float, s: np.ndarray) -> list[float]:
            fp, p_pad = self.pad(s[2], s[3])
            f, p_c, p_v, p_s = self.leg_force(mode, s[0] - s[2], s[1] - s[3])
            return [s[1], f / mh - g, s[3], (fp - f) / mf - g, p_c, p_v, p_pad, p_s, -fp * s[1]]

        return free

    def required_friction(self, s: np.ndarray, contact: bool) -> float:
        """Knee torque friction must supply to keep a standing knee standing."""
        length = s[0] - s[2]
        _, lever = self.knee(length)
        if self.rigid:
            carried = self.mh * self.g if contact else 0.0  # the hip at rest on the leg
        else:
            fp, _ = self.pad(s[2], s[3])
            carried = fp * self.mh / self.m
        return carried / lever - self.spring_torque(length) - self.return_torque(length)

    def standstill_mode(self, s: np.ndarray, contact: bool, came_from: int) -> int:
        need = self.required_friction(s, contact)
        if need > self.cf + self.dc and came_from != FLEX:
            return FLEX
        if need < -self.cf - self.dc_ext and came_from not in (EXT, TAUT):
            return self.extension_mode(s[0] - s[2])
        return STICK

    def ground_force(self, mode: int, contact: bool, s: np.ndarray) -> float:
        if self.rigid:
            if not contact:
                return 0.0
            if mode == STICK:
                return self.m * self.g
            return self.leg_force(mode, s[0], s[1])[0]
        return self.pad(s[2], s[3])[0]

    def ground_force_array(self, mode: int, contact: bool, states: np.ndarray) -> np.ndarray:
        y_h, v_h, y_f, v_f = states[0], states[1], states[2], states[3]
        if not self.rigid:
            pen = np.maximum(-y_f, 0.0)
            force = np.maximum(self.kp * pen * (1.0 + self.ap * (-v_f)), 0.0)
            return np.where(pen > 0.0, force, 0.0)
        if not contact:
            return np.zeros_like(y_h)
        if mode == STICK:
            return np.full_like(y_h, self.m * self.g)
        return np.array([self.leg_force(mode, a, b)[0] for a, b in zip(y_h, v_h, strict=True)])

    def events(self, mode: int, contact: bool) -> list[Event]:
        """The events of a phase in ``mode``: the terminal ones end it at a switch
        of the right-hand side; apex and bottom (hip speed through zero) are
        only recorded.

        Only the crossings that can end this phase are watched (direction
        set), so a phase that starts exactly on a boundary does not end there.
        """
        l0 = self.l0
        evs: list[Event] = []

        def add(name: str, fn: Callable[[float, np.ndarray], float], direction: float,
                terminal: bool = True) -> None:  # fmt: skip
            evs.append(Event(name, fn, direction, terminal))

        add("apex", lambda t, s: s[V_HIP], -1.0, False)
        add("bottom", lambda t, s: s[V_HIP], 1.0, False)
        if self.rigid:
            if not contact:
                add("contact", lambda t, s: s[Y_FOOT], -1.0)
            elif mode == FLEX:
                add("standstill", lambda t, s: s[V_HIP], 1.0)
            elif mode in (EXT, TAUT):
                add("standstill", lambda t, s: s[V_HIP], -1.0)
                add("release", lambda t, s: self.leg_force(mode, s[0], s[1])[0], -1.0)
                add("release_l0", lambda t, s: s[Y_HIP] - l0, 1.0)
                if mode == TAUT:
                    add("slack", lambda t, s: self.tension_torque(s[0], s[1]), -1.0)
            return evs
        if contact:
            add("release", lambda t, s: s[Y_FOOT], 1.0)
        else:
            add("contact", lambda t, s: s[Y_FOOT], -1.0)
        if mode == OPEN:
            # a hair below l0, so that the rounding of a free fall is no flexion
            add("flex", lambda t, s: (s[Y_HIP] - s[Y_FOOT]) - l0 + 1e-10, -1.0)
        elif mode == FLEX:
            add("standstill", lambda t, s: s[V_HIP] - s[V_FOOT], 1.0)
        elif mode in (EXT, TAUT):
            add("standstill", lambda t, s: s[V_HIP] - s[V_FOOT], -1.0)
            add("stop", lambda t, s: (s[Y_HIP] - s[Y_FOOT]) - l0, 1.0)
            if mode == TAUT:
                add("slack", lambda t, s: self.tension_torque(s[0] - s[2], s[1] - s[3]), -1.0)
        else:  # STICK: the knee slips when the torque it must carry leaves the band
            # (a hair outside the band, so that a knee that stopped on its
            # edge does not slip back at once: it would stop again at once)
            band_hi = self.cf + self.dc + SLIP_MARGIN_NM
            band_lo = -self.cf - self.dc_ext - SLIP_MARGIN_NM
            add("slip_flex", lambda t, s: self.required_friction(s, True) - band_hi, 1.0)
            add("slip_ext", lambda t, s: self.required_friction(s, True) - band_lo, -1.0)
            if contact:
                rest_deflection = self.m * self.g / self.kp

                def oscillation(t: float, s: np.ndarray) -> float:
                    """Energy of the stuck leg bouncing on its pad, above rest."""
                    pen = -s[Y_FOOT] - rest_deflection
                    return 0.5 * self.m * s[V_HIP] ** 2 + 0.5 * self.kp * pen * pen - REST_J

                add("rest", oscillation, -1.0)
        return evs

    def energy(self, s: np.ndarray, taut: bool = True) -> float:
        """Mechanical energy (J): kinetic, gravity, knee spring, stop, pad, and
        the damper's return spring if the cable is ``taut``."""
        y_h, v_h, y_f, v_f = s[0], s[1], s[2], s[3]
        length = y_h - y_f
        e = 0.5 * self.mh * v_h * v_h + self.mh * self.g * y_h
        e += 0.5 * self.mf * v_f * v_f + self.mf * self.g * y_f
        if length < self.l0:
            e += 0.5 * self.spring_torque(length) ** 2 / self.ks
            if taut:
                e += self.return_energy(length)
        elif not self.rigid:
            e += 0.5 * self.kst * (length - self.l0) ** 2
        if y_f < 0.0 and not self.rigid:
            e += 0.5 * self.kp * y_f * y_f
        return e
