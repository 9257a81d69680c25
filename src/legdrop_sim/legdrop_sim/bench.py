"""The bench around the paper's leg: what a real drop adds to the ideal model.

Each effect is a parameter of :class:`BenchEffects` and can be switched off
(``BenchEffects.ideal()`` switches them all off, which gives back the
paper's model of :mod:`legdrop_sim.drop`):

- An orifice damper (``damper_reference_speed_mps``,
  ``damper_laminar_speed_mps``): the damper's viscous force grows with the
  square of the piston speed above a small linear (laminar) part, as the
  flow through a hydraulic or pneumatic damper's orifice makes it, instead
  of the paper's linear law (see :class:`OrificeLaw`). 0 = the linear law.
- Coulomb friction in the leg joints (``joint_friction_nm``): a torque on
  the knee against its motion in both directions, with true stick-slip (a
  standing knee sticks while the torque it must carry lies inside the
  friction band, and slips when it leaves it). The Coulomb part of the
  damper (flexion only) joins the same band.
- An unsprung foot (``foot_mass_kg``) below the knee, on a rubber foot pad
  (``pad_*``) and held against the knee stop at full extension by a stiff
  stop (``stop_*``). At touch-down the foot is stopped by the pad and rings;
  its kinetic energy is lost in the pad and the stop: the impact losses.
  The pad is a Hunt-Crossley contact with a linear spring, F = k d (1 + a d')
  at compression d (never pulling): its damping grows with the compression,
  so the force rises from zero at touch-down as a rubber pad's does,
  instead of the step c v of a Kelvin-Voigt pad; ``a`` follows from the
  pad's coefficient of restitution (:func:`pad_damping_spm`).
  ``foot_mass_kg = 0`` is a massless foot on a rigid plate: no impact
  losses, the ground force is the leg force.
- Drops continue after the first contact: bounces until the leg rests.

A free fall (:func:`simulate_fall`) is integrated with solve_ivp as phases
that end on events (pad contact and release, the knee reaching or leaving
its stop, the knee standing still, slip), so that every switch of the
right-hand side lies on a phase boundary. Dissipated energy is carried in
states, one per part: Coulomb friction (joint friction and Coulomb damper),
viscous damper, pad, stop; and the work-loop integral -F dy_hip.

The hand (:func:`hand_motion`): holding, lowering and lifting the leg by the
slider at hand speed. These motions are quasi-static (the hip follows the
hand; the foot rests on a rigid plate or hangs from the knee, which friction
may hold a little flexed); that is how a slow drop is simulated.

No ROS here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from legdrop_sim.drop import Damper
from legdrop_sim.leg import Leg

# knee modes
OPEN, FLEX, EXT, STICK = 0, 1, 2, 3
_MODE_NAMES = ("open", "flex", "ext", "stick")
# state columns
Y_HIP, V_HIP, Y_FOOT, V_FOOT, W_COULOMB, W_VISCOUS, W_PAD, W_STOP, W_LOOP = range(9)
_N_STATES = 9

#: A foot on the pad whose oscillation energy is below this has come to rest (J).
REST_J = 1e-12
#: Longest free fall followed, release to rest (s).
MAX_FALL_S = 20.0
#: Most phases in one fall (a guard against chatter).
MAX_PHASES = 20000
#: Grid spacing of the true force in hand motions (s).
HAND_GRID_S = 1e-4
_C_MAX = 1.0 - 1e-9


#: Piston speed at which a named setup's damping rate holds (m/s): the damper's
#: piston speed at touch-down of the reference drop, from h0 = 14 cm:
#: sqrt(2 g h0) = 1.657 m/s at the hip, times rd * d(beta)/dy at l0 =
#: 0.02 m * 11.62 rad/m. README.md (legdrop_sim) says why.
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

    joint_friction_nm: float = 0.03
    foot_mass_kg: float = 0.015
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
        """The viscous law of ``damper`` on this bench."""
        return OrificeLaw.from_rate(
            damper.viscous_nspm, self.damper_reference_speed_mps, self.damper_laminar_speed_mps
        )

    def replace(self, **changes: float) -> BenchEffects:
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return BenchEffects(**values)


@dataclass(frozen=True)
class FallEvent:
    t: float
    kind: str  # contact, release, apex, bottom, rest, ...
    state: tuple[float, ...]


@dataclass(frozen=True)
class ContactTruth:
    """The true figures of one contact (from touch-down to lift-off or rest).

    Energies in joules over [touch-down, end]:
    - e_cfriction_j: dissipated by Coulomb friction (joint friction and the
      damper's Coulomb part);
    - e_viscous_j: dissipated by the viscous damper;
    - e_impact_j: dissipated in the pad and the knee stop by the unsprung foot;
    - e_dissipated_j: their sum (= the loss of mechanical energy);
    - e_loop_j: the work-loop area of the true signals, -integral F dy_hip
      (what E_effective measures); None without lift-off (no loop closes).
      It differs from e_dissipated_j by the foot's momentum seen by the
      plate (about m_foot (v_TD^2 - v_LO^2) / 2) and by the spring energy
      friction leaves in the leg at lift-off.
    """

    t_touch_down_s: float
    t_mid_stance_s: float
    t_end_s: float  # lift-off, or the time the leg came to rest
    lifted_off: bool
    touch_down_speed_mps: float
    lift_off_speed_mps: float | None
    hip_at_touch_down_m: float
    max_compression_m: float
    peak_force_n: float
    t_peak_force_s: float
    e_cfriction_j: float
    e_viscous_j: float
    e_impact_j: float
    e_loop_j: float | None

    @property
    def e_dissipated_j(self) -> float:
        return self.e_cfriction_j + self.e_viscous_j + self.e_impact_j


@dataclass
class _Piece:
    t0: float
    t1: float
    sol: Any  # OdeSolution
    mode: int
    contact: bool


class _Dynamics:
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
        if mode == FLEX:
            tau_v = phi * (self.kv1 + self.kv2 * abs(phi))
            tau = tau_s + self.cf + self.dc + tau_v
            return lever * tau, (self.cf + self.dc) * phi, tau_v * phi, 0.0
        # EXT
        return lever * (tau_s - self.cf), -self.cf * phi, 0.0, 0.0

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
        return carried / lever - self.spring_torque(length)

    def standstill_mode(self, s: np.ndarray, contact: bool, came_from: int) -> int:
        need = self.required_friction(s, contact)
        if need > self.cf + self.dc and came_from != FLEX:
            return FLEX
        if need < -self.cf and came_from != EXT:
            return EXT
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

    def events(self, mode: int, contact: bool) -> tuple[list[str], list[Any]]:
        """Names and solve_ivp event functions of a phase in ``mode``.

        Only the crossings that can end this phase are watched (direction
        set), so a phase that starts exactly on a boundary does not end there.
        """
        l0 = self.l0
        names: list[str] = []
        evs: list[Any] = []

        def add(name: str, fn: Callable[[float, np.ndarray], float], direction: float,
                terminal: bool = True) -> None:  # fmt: skip
            names.append(name)
            evs.append(_event(fn, direction, terminal))

        add("apex", lambda t, s: s[V_HIP], -1.0, False)
        add("bottom", lambda t, s: s[V_HIP], 1.0, False)
        if self.rigid:
            if not contact:
                add("contact", lambda t, s: s[Y_FOOT], -1.0)
            elif mode == FLEX:
                add("standstill", lambda t, s: s[V_HIP], 1.0)
            elif mode == EXT:
                add("standstill", lambda t, s: s[V_HIP], -1.0)
                add("release", lambda t, s: self.leg_force(EXT, s[0], s[1])[0], -1.0)
                add("release_l0", lambda t, s: s[Y_HIP] - l0, 1.0)
            return names, evs
        if contact:
            add("release", lambda t, s: s[Y_FOOT], 1.0)
        else:
            add("contact", lambda t, s: s[Y_FOOT], -1.0)
        if mode == OPEN:
            # a hair below l0, so that the rounding of a free fall is no flexion
            add("flex", lambda t, s: (s[Y_HIP] - s[Y_FOOT]) - l0 + 1e-10, -1.0)
        elif mode == FLEX:
            add("standstill", lambda t, s: s[V_HIP] - s[V_FOOT], 1.0)
        elif mode == EXT:
            add("standstill", lambda t, s: s[V_HIP] - s[V_FOOT], -1.0)
            add("stop", lambda t, s: (s[Y_HIP] - s[Y_FOOT]) - l0, 1.0)
        else:  # STICK: the knee slips when the torque it must carry leaves the band
            band_hi, band_lo = self.cf + self.dc, -self.cf
            add("slip_flex", lambda t, s: self.required_friction(s, True) - band_hi, 1.0)
            add("slip_ext", lambda t, s: self.required_friction(s, True) - band_lo, -1.0)
            if contact:
                rest_deflection = self.m * self.g / self.kp

                def oscillation(t: float, s: np.ndarray) -> float:
                    """Energy of the stuck leg bouncing on its pad, above rest."""
                    pen = -s[Y_FOOT] - rest_deflection
                    return 0.5 * self.m * s[V_HIP] ** 2 + 0.5 * self.kp * pen * pen - REST_J

                add("rest", oscillation, -1.0)
        return names, evs

    def energy(self, s: np.ndarray) -> float:
        """Mechanical energy (J): kinetic, gravity, knee spring, stop, pad."""
        y_h, v_h, y_f, v_f = s[0], s[1], s[2], s[3]
        length = y_h - y_f
        e = 0.5 * self.mh * v_h * v_h + self.mh * self.g * y_h
        e += 0.5 * self.mf * v_f * v_f + self.mf * self.g * y_f
        if length < self.l0:
            e += 0.5 * self.spring_torque(length) ** 2 / self.ks
        elif not self.rigid:
            e += 0.5 * self.kst * (length - self.l0) ** 2
        if y_f < 0.0 and not self.rigid:
            e += 0.5 * self.kp * y_f * y_f
        return e


def _event(fn: Callable[[float, np.ndarray], float], direction: float, terminal: bool) -> Any:
    fn.direction = direction  # type: ignore[attr-defined]
    fn.terminal = terminal  # type: ignore[attr-defined]
    return fn


@dataclass
class Fall:
    """A free fall from release to rest, with dense states for any time in it."""

    dynamics: _Dynamics
    pieces: list[_Piece]
    events: list[FallEvent]
    t_release_s: float
    t_end_s: float
    settled: bool
    final_state: np.ndarray
    final_mode: int
    final_contact: bool
    phases: int = 0
    _bounds: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._bounds = np.array([p.t1 for p in self.pieces])

    def _piece_index(self, t: np.ndarray) -> np.ndarray:
        return np.minimum(np.searchsorted(self._bounds, t, side="left"), len(self.pieces) - 1)

    def states(self, t: np.ndarray | float) -> np.ndarray:
        """States (9 x n) at times ``t`` within the fall (clipped to its span)."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=np.float64)), self.t_release_s, self.t_end_s)
        out = np.empty((_N_STATES, len(t)))
        idx = self._piece_index(t)
        for k in np.unique(idx):
            mask = idx == k
            out[:, mask] = self.pieces[k].sol(t[mask])
        return out

    def hip_height(self, t: np.ndarray | float) -> np.ndarray:
        return self.states(t)[Y_HIP]

    def force(self, t: np.ndarray | float) -> np.ndarray:
        """True vertical ground reaction force at ``t``."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=np.float64)), self.t_release_s, self.t_end_s)
        out = np.empty(len(t))
        idx = self._piece_index(t)
        for k in np.unique(idx):
            mask = idx == k
            piece = self.pieces[k]
            out[mask] = self.dynamics.ground_force_array(
                piece.mode, piece.contact, piece.sol(t[mask])
            )
        return out

    def state_at(self, t: float) -> np.ndarray:
        return self.states(np.array([t]))[:, 0]

    @property
    def rest_force_n(self) -> float:
        return self.dynamics.ground_force(self.final_mode, self.final_contact, self.final_state)

    @property
    def knee_length_m(self) -> float:
        """Leg length (hip minus foot) at the end of the fall."""
        return float(self.final_state[Y_HIP] - self.final_state[Y_FOOT])

    def contacts(self) -> list[tuple[float, float | None]]:
        """(touch-down, lift-off) of each contact; lift-off None for the last if it rests.

        A contact ends at a lift-off: the foot leaves the ground and the hip
        reaches an apex before the foot touches again. Shorter gaps (the foot
        bouncing on the pad under a compressed leg) belong to the contact.
        """
        timeline = [(e.t, e.kind) for e in self.events if e.kind in ("contact", "release", "apex")]
        result: list[tuple[float, float | None]] = []
        start: float | None = None
        last_release: float | None = None
        apex_since_release = False
        for t, kind in timeline:
            if kind == "contact":
                if start is None:
                    start = t
                elif last_release is not None and apex_since_release:
                    result.append((start, last_release))
                    start = t
                last_release, apex_since_release = None, False
            elif kind == "release" and start is not None:
                last_release, apex_since_release = t, False
            elif kind == "apex" and last_release is not None:
                apex_since_release = True
        if start is not None:
            if last_release is not None and (apex_since_release or not self.settled):
                result.append((start, last_release))
            else:
                result.append((start, None))
        return result

    def first_contact(self) -> ContactTruth | None:
        """The truth of the first contact, or None if the leg never touched down."""
        contacts = self.contacts()
        if not contacts:
            return None
        t_td, t_lo = contacts[0]
        lifted = t_lo is not None
        t_end = t_lo if lifted else self.t_end_s
        s_td = self.state_at(t_td)
        s_end = self.state_at(t_end)
        bottoms = [e for e in self.events if e.kind == "bottom" and t_td < e.t < t_end]
        if bottoms:
            deepest = min(bottoms, key=lambda e: e.state[Y_HIP])
            first = bottoms[0]
            t_ms, y_min = first.t, deepest.state[Y_HIP]
        else:  # came to rest still moving down (e.g. over-damped)
            t_ms, y_min = t_end, float(s_end[Y_HIP])
        grid = np.union1d(
            np.linspace(t_td, t_end, max(2, math.ceil((t_end - t_td) * 1e5) + 1)),
            [p.t0 for p in self.pieces if t_td <= p.t0 <= t_end],
        )
        force = self.force(grid)
        k = int(np.argmax(force))
        d = s_end - s_td
        return ContactTruth(
            t_touch_down_s=t_td,
            t_mid_stance_s=t_ms,
            t_end_s=t_end,
            lifted_off=lifted,
            touch_down_speed_mps=float(-s_td[V_HIP]),
            lift_off_speed_mps=float(s_end[V_HIP]) if lifted else None,
            hip_at_touch_down_m=float(s_td[Y_HIP]),
            max_compression_m=float(s_td[Y_HIP] - y_min),
            peak_force_n=float(force[k]),
            t_peak_force_s=float(grid[k]),
            e_cfriction_j=float(d[W_COULOMB]),
            e_viscous_j=float(d[W_VISCOUS]),
            e_impact_j=float(d[W_PAD] + d[W_STOP]),
            e_loop_j=float(d[W_LOOP]) if lifted else None,
        )


def simulate_fall(
    leg: Leg,
    damper: Damper,
    effects: BenchEffects,
    hip_height_m: float,
    *,
    knee_length_m: float | None = None,
    t_release_s: float = 0.0,
    rtol: float = 1e-8,
    atol: float = 1e-11,
    max_fall_s: float = MAX_FALL_S,
    method: str = "DOP853",
) -> Fall:
    """Release the leg from rest with the hip at ``hip_height_m`` and follow it
    through its contacts and bounces until it rests on the plate.

    ``knee_length_m`` is the leg length (hip to foot) at release: l0, or
    less if joint friction holds the knee a little flexed (default l0).
    """
    dyn = _Dynamics(leg, damper, effects)
    l0 = dyn.l0
    knee = l0 if knee_length_m is None else float(knee_length_m)
    if not 0.2 * l0 < knee <= l0 + 1e-12:
        raise BenchError(f"bench: knee length {knee:g} m at release is out of range")
    knee = min(knee, l0)
    foot = hip_height_m - knee
    if not math.isfinite(foot) or foot < 0.0:
        raise BenchError(f"bench: release height {hip_height_m:g} m puts the foot below the plate")
    if knee < l0 and dyn.spring_torque(knee) > dyn.cf + 1e-12:
        raise BenchError("bench: friction cannot hold the knee flexed at release")
    state = np.array([hip_height_m, 0.0, foot, 0.0, 0, 0, 0, 0, 0], dtype=np.float64)
    mode = OPEN if knee >= l0 else STICK
    contact = foot <= 0.0 and dyn.rigid
    t = t_release_s
    t_stop = t_release_s + max_fall_s
    pieces: list[_Piece] = []
    events: list[FallEvent] = []
    settled = False
    phases = 0
    step: float | None = None

    while t < t_stop:
        phases += 1
        if phases > MAX_PHASES:
            raise BenchError(f"bench: more than {MAX_PHASES} phases in one fall (chatter)")
        names, evs = dyn.events(mode, contact)
        # start each phase at the step size the last one ended with, not from scratch
        hint = {} if step is None else {"first_step": min(step, t_stop - t)}
        sol = solve_ivp(
            dyn.rhs(mode, contact), (t, t_stop), state, method=method, rtol=rtol,
            atol=atol, events=evs, dense_output=True, **hint,
        )  # fmt: skip
        if len(sol.t) > 3:
            step = float(np.max(np.diff(sol.t[-4:-1])))
        if sol.status < 0:
            raise BenchError(f"bench: the integrator failed: {sol.message}")
        t_end = float(sol.t[-1])
        pieces.append(_Piece(t, t_end, sol.sol, mode, contact))
        fired = None
        for name, times, states, ev in zip(names, sol.t_events, sol.y_events, evs, strict=True):
            for te, se in zip(times, states, strict=True):
                if not ev.terminal:
                    events.append(FallEvent(float(te), name, tuple(float(x) for x in se)))
            if ev.terminal and len(times) and float(times[-1]) == t_end:
                fired = name
        state = np.array(sol.y[:, -1], dtype=np.float64)
        t = t_end
        if sol.status == 0 or fired is None:
            break  # reached the time limit
        record = fired
        if fired == "contact":
            contact = True
            if dyn.rigid:
                state[Y_FOOT], state[V_FOOT] = 0.0, 0.0
                mode = FLEX
        elif fired in ("release", "release_l0"):
            record = "release"
            contact = False
            if dyn.rigid:
                state[V_FOOT] = state[V_HIP]
                state[Y_FOOT] = max(state[Y_FOOT], 0.0)
                mode = OPEN if fired == "release_l0" or state[Y_HIP] >= l0 else STICK
        elif fired == "flex":
            mode = FLEX
        elif fired == "stop":
            mode = OPEN
        elif fired in ("slip_flex", "slip_ext"):
            mode = FLEX if fired == "slip_flex" else EXT
        elif fired == "standstill":
            if dyn.rigid:
                state[V_HIP] = 0.0
                new = dyn.standstill_mode(state, True, mode)
                if new == STICK:
                    events.append(FallEvent(t, "standstill", tuple(state)))
                    events.append(FallEvent(t, "rest", tuple(state)))
                    mode, settled = STICK, True
                    break
            else:
                v = (dyn.mh * state[V_HIP] + dyn.mf * state[V_FOOT]) / dyn.m
                new = dyn.standstill_mode(state, contact, mode)
                if new == STICK:
                    state[V_HIP] = state[V_FOOT] = v
            mode = new
        elif fired == "rest":
            events.append(FallEvent(t, "rest", tuple(state)))
            settled = True
            break
        events.append(FallEvent(t, record, tuple(state)))
        if fired == "contact":
            # The foot meets its pad: the step size of the flight before is
            # far too long for the pad's stiffness (its trial step overflows
            # and is rejected); let the integrator choose the first step.
            step = None
    events.sort(key=lambda e: e.t)
    return Fall(
        dynamics=dyn,
        pieces=pieces,
        events=events,
        t_release_s=t_release_s,
        t_end_s=t,
        settled=settled,
        final_state=state,
        final_mode=mode,
        final_contact=contact,
        phases=phases,
    )


# --------------------------------------------------------------------------
# The hand: quasi-static motion of the slider


@dataclass(frozen=True)
class Move:
    """The hand moves the slider from ``y0`` to ``y1`` at ``speed_mps`` (smooth
    cosine ramps of ``ramp_s`` at both ends), starting at ``t0``."""

    t0: float
    y0: float
    y1: float
    speed_mps: float
    ramp_s: float = 0.1

    def __post_init__(self) -> None:
        if not self.speed_mps > 0.0 or not self.ramp_s > 0.0:
            raise BenchError("bench: a hand move needs a speed and a ramp time > 0")

    @property
    def _peak_speed(self) -> float:
        # a short move may not reach full speed: scale the peak down
        distance = abs(self.y1 - self.y0)
        return min(self.speed_mps, distance / self.ramp_s) if distance > 0 else 0.0

    @property
    def duration_s(self) -> float:
        v = self._peak_speed
        if v == 0.0:
            return 0.0
        return abs(self.y1 - self.y0) / v + self.ramp_s

    @property
    def t1(self) -> float:
        return self.t0 + self.duration_s

    def position(self, t: np.ndarray) -> np.ndarray:
        return self._eval(t)[0]

    def velocity(self, t: np.ndarray) -> np.ndarray:
        return self._eval(t)[1]

    def _eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=np.float64)
        v = self._peak_speed
        sign = 1.0 if self.y1 >= self.y0 else -1.0
        ramp, total = self.ramp_s, self.duration_s
        tau = np.clip(t - self.t0, 0.0, total)
        if v == 0.0:
            return np.full_like(tau, self.y0), np.zeros_like(tau)
        w = math.pi / ramp

        def ramp_distance(x: np.ndarray) -> np.ndarray:  # distance covered x into the ramp-up
            return 0.5 * v * (x - np.sin(w * x) / w)

        up = tau < ramp
        down = tau > total - ramp
        dist = np.where(
            up,
            ramp_distance(np.minimum(tau, ramp)),
            0.5 * v * ramp + v * (tau - ramp),
        )
        back = total - tau
        dist = np.where(down & ~up, abs(self.y1 - self.y0) - ramp_distance(back), dist)
        speed = np.where(
            up, 0.5 * v * (1 - np.cos(w * tau)), np.where(down, 0.5 * v * (1 - np.cos(w * back)), v)
        )
        return self.y0 + sign * dist, sign * speed


@dataclass
class HandMotion:
    """A quasi-static hand motion: the true hip height and ground force on a
    grid (steps of the force sit on duplicated grid times: left and right
    value), and where the knee and foot end up."""

    t: np.ndarray
    hip: np.ndarray
    force: np.ndarray
    moves: list[Move]
    knee_length_m: float  # at the end
    on_plate: bool  # at the end
    flexing: bool  # direction of the last knee slip (for the friction it holds)
    events: list[tuple[float, str]]
    dissipated: dict[str, np.ndarray]  # cumulative energies on the grid: cfriction, viscous

    @property
    def t0(self) -> float:
        return float(self.t[0])

    @property
    def t1(self) -> float:
        return float(self.t[-1])

    def hip_height(self, t: np.ndarray | float) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        out = np.full(len(t), self.hip[-1])
        for move in self.moves:
            mask = (t >= move.t0) & (t <= move.t1)
            out[mask] = move.position(t[mask])
        before = t < self.moves[0].t0 if self.moves else np.zeros(len(t), bool)
        out[before] = self.hip[0]
        return out

    def force_at(self, t: np.ndarray | float) -> np.ndarray:
        """True force at ``t`` (right limit at a step), linear between grid points."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        t0, t1 = self.t[k], self.t[k + 1]
        span = np.where(t1 > t0, t1 - t0, 1.0)
        w = np.clip((t - t0) / span, 0.0, 1.0)
        return self.force[k] + w * (self.force[k + 1] - self.force[k])


def hand_motion(
    leg: Leg,
    damper: Damper,
    effects: BenchEffects,
    *,
    t0: float,
    hip_m: float,
    targets: list[float],
    speed_mps: float,
    knee_length_m: float,
    on_plate: bool,
    flexing: bool = True,
    ramp_s: float = 0.1,
) -> HandMotion:
    """The hand moves the hip from ``hip_m`` through each of ``targets`` in turn.

    Quasi-static: the foot stands on the plate or hangs from the knee; in
    contact the ground force is the leg's spring, friction and damper force
    plus the foot's weight, and it compresses the foot's pad (a foot with
    mass stands on its pad, ``pad_stiffness_npm``; a massless foot on a
    rigid plate), so the leg is longer than the hip is high by the pad's
    compression. The pad's damping is left out: at hand speed the pad
    compresses at about 2 mm/s, where its Hunt-Crossley term (a d', a few
    tenths of a percent of the pad's force) would work about 0.1 mJ in a
    slow press. Knee friction holds the leg's length when the foot leaves
    the plate.
    """
    dyn = _Dynamics(leg, damper, effects.replace(foot_mass_kg=0.0))
    mf_g = effects.foot_mass_kg * leg.gravity_mps2
    compliance = 1.0 / effects.pad_stiffness_npm if effects.foot_mass_kg > 0.0 else 0.0
    l0 = dyn.l0
    moves = []
    t = t0
    y = hip_m
    for target in targets:
        move = Move(t, y, target, speed_mps, ramp_s)
        moves.append(move)
        t, y = move.t1, target

    ts: list[np.ndarray] = []
    hips: list[np.ndarray] = []
    forces: list[np.ndarray] = []
    w_c: list[np.ndarray] = []
    w_v: list[np.ndarray] = []
    events: list[tuple[float, str]] = []
    knee = knee_length_m
    if not on_plate and dyn.spring_torque(knee) > dyn.cf:
        # a leg caught in flight with the knee still moving: the spring opens
        # the hanging knee until friction holds it
        knee = float(brentq(lambda x: dyn.spring_torque(x) - dyn.cf, knee, l0, xtol=1e-13))
    contact = on_plate
    w_total = [0.0, 0.0]

    def leg_force(y_arr: np.ndarray, v_arr: np.ndarray, flex: bool) -> tuple[np.ndarray, ...]:
        beta = leg.knee_angle(y_arr)
        lever = leg.lever(y_arr)
        tau_s = leg.spring_torsion_nm * (leg.beta0 - beta)
        phi = -lever * v_arr
        if flex:
            tau_v = phi * (dyn.kv1 + dyn.kv2 * np.abs(phi))
            tau = tau_s + dyn.cf + dyn.dc + tau_v
            return lever * tau, (dyn.cf + dyn.dc) * phi, tau_v * phi
        return lever * (tau_s - dyn.cf), -dyn.cf * phi, np.zeros_like(phi)

    def on_pad(
        y_arr: np.ndarray, v_arr: np.ndarray, flex: bool
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """Leg length and leg force of a hip at y_arr moving at v_arr with the
        foot on its pad: y = l - (F_leg(l, l') + m_f g) / k_pad (Newton)."""
        if compliance == 0.0:
            return y_arr, leg_force(y_arr, v_arr, flex)
        length = y_arr.copy()
        v_len = v_arr.copy()
        h = 1e-7
        for _ in range(50):
            f = leg_force(length, v_len, flex)[0]
            slope = (leg_force(length + h, v_len, flex)[0] - f) / h  # dF/dl <= 0
            gain = 1.0 - compliance * slope  # dy/dl
            step = (length - compliance * np.maximum(f + mf_g, 0.0) - y_arr) / gain
            length = np.minimum(length - step, l0 * (1 - 1e-12))
            v_len = v_arr / gain
            if np.max(np.abs(step)) < 1e-13:
                break
        return length, leg_force(length, v_len, flex)

    def lift_off_length() -> float:
        """Leg length at which an extending leg's ground force reaches zero."""

        def net(length: float) -> float:
            return mf_g + float(leg_force(np.array([length]), np.array([0.0]), False)[0][0])

        top = l0 * (1 - 1e-12)
        if net(top) > 0.0:
            return l0
        return float(brentq(net, 0.3 * l0, top, xtol=1e-13))

    kp = 1.0 / compliance if compliance else math.inf

    def segment(a: float, b: float, move: Move, kind: str, l_stuck: float) -> float:
        """Add the grid of [a, b] (kind air, stick or slip); the leg length at b."""
        n = max(2, math.ceil((b - a) / HAND_GRID_S) + 1)
        tt = np.linspace(a, b, n)
        yy = move.position(tt)
        if kind == "slip":
            ll, (f_leg, p_c, p_v) = on_pad(yy, move.velocity(tt), flexing)
            ff = np.maximum(f_leg + mf_g, 0.0)
            length = float(ll[-1])
        else:  # the knee does not move: no friction or damper work
            p_c = p_v = np.zeros(n)
            ff = np.maximum(kp * (l_stuck - yy), 0.0) if kind == "stick" else np.zeros(n)
            length = l_stuck
        for acc, p, i in ((w_c, p_c, 0), (w_v, p_v, 1)):
            cum = w_total[i] + _cumulative(tt, p)
            acc.append(cum)
            w_total[i] = float(cum[-1])
        ts.append(tt)
        hips.append(yy)
        forces.append(ff)
        return length

    def ahead(move: Move, y_from: float, y: float) -> bool:
        """Whether the move passes height y after y_from (and before its end)."""
        if move.y1 < move.y0:
            return move.y1 < y < y_from
        return y_from < y < move.y1

    # A knee on the pad sticks at the start of each move and when the foot
    # lands, until the pad force reaches the friction band's edge for the
    # move's direction (on a rigid plate that takes no hip travel).
    stuck = contact and compliance > 0.0
    for move in moves:
        if move.duration_s == 0.0:
            continue
        down = move.y1 < move.y0
        flexing = down
        t_cur, y_cur = move.t0, move.y0
        if contact and compliance > 0.0:
            stuck = True
        while True:
            if not contact:
                if down and move.y1 < knee <= y_cur:
                    t_c = _time_at(move, knee)
                    segment(t_cur, t_c, move, "air", knee)
                    events.append((t_c, "contact"))
                    contact, stuck = True, compliance > 0.0
                    t_cur, y_cur = t_c, knee
                    continue
                segment(t_cur, move.t1, move, "air", knee)
                break
            if stuck:
                f_slip = float(leg_force(np.array([knee]), np.array([0.0]), flexing)[0][0]) + mf_g
                if not down and f_slip <= 0.0:
                    # the force reaches zero before the knee slips: the foot leaves stuck
                    if ahead(move, y_cur, knee) or knee == move.y1:
                        t_c = _time_at(move, knee)
                        segment(t_cur, t_c, move, "stick", knee)
                        events.append((t_c, "release"))
                        contact = stuck = False
                        t_cur, y_cur = t_c, knee
                        continue
                    segment(t_cur, move.t1, move, "stick", knee)
                    break
                y_slip = knee - f_slip / kp
                if ahead(move, y_cur, y_slip):
                    t_c = _time_at(move, y_slip)
                    segment(t_cur, t_c, move, "stick", knee)
                    t_cur, y_cur = t_c, y_slip
                    stuck = False
                    continue
                if (y_slip <= move.y1) if down else (y_slip >= move.y1):
                    segment(t_cur, move.t1, move, "stick", knee)  # still stuck at the end
                    break
                stuck = False  # the pad force is past the band already: it slips now
                continue
            if not down:
                l_lo = lift_off_length()
                if ahead(move, y_cur, l_lo) or l_lo == move.y1:
                    t_c = _time_at(move, l_lo)
                    segment(t_cur, t_c, move, "slip", knee)
                    events.append((t_c, "release"))
                    contact = False
                    knee = l_lo
                    t_cur, y_cur = t_c, l_lo
                    continue
            knee = segment(t_cur, move.t1, move, "slip", knee)
            break
    if not ts:
        tt = np.array([t0, t0])
        return HandMotion(tt, np.full(2, hip_m), np.zeros(2), [], knee, contact, flexing, [],
                          {"cfriction": np.zeros(2), "viscous": np.zeros(2)})  # fmt: skip
    return HandMotion(
        t=np.concatenate(ts),
        hip=np.concatenate(hips),
        force=np.concatenate(forces),
        moves=moves,
        knee_length_m=min(knee, l0),
        on_plate=contact,
        flexing=flexing,
        events=events,
        dissipated={"cfriction": np.concatenate(w_c), "viscous": np.concatenate(w_v)},
    )


def _time_at(move: Move, y: float) -> float:
    return float(brentq(lambda t: float(move.position(np.array([t]))[0]) - y, move.t0, move.t1,
                        xtol=1e-13))  # fmt: skip


def _cumulative(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Cumulative trapezoid integral of p(t), starting at 0."""
    out = np.zeros(len(t))
    out[1:] = np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))
    return out
