"""One drop of the paper's leg model (DESIGN.md section 3), phase by phase.

    y'' = F_leg / m - g
    F_leg = 0                                    flight (y > l0)
    F_leg = (y / (L1 L2)) * tau / sin(beta)      contact (y <= l0)
    tau   = k rk^2 (beta0 - beta) + tau_d
    tau_d = dv rd^2 (-beta') + dc rd             flexion (beta' < 0) only
    tau_d = 0                                    extension (the damper cable is slack)

The drop starts at rest with the foot ``height_m`` above the ground, y(0) =
l0 + h, and is integrated as phases that end on events, so that every
switch of the right-hand side happens exactly at a phase boundary:

- flight: free fall to touch-down (y = l0), in closed form by default;
- flexion: touch-down -> mid-stance (y' = 0, maximum compression), with the
  damper; the Coulomb term is the constant dc rd throughout, never a sign()
  evaluated next to zero;
- extension: mid-stance -> lift-off (y = l0, y' > 0), spring only.

At a standstill (mid-stance, or a turn point when the leg could not reach
l0) the leg extends if the spring carries more than the weight; otherwise a
Coulomb damper holds it if it can (static friction), and the drop ends
there: *no lift-off*. A leg that keeps moving in contact without reaching
l0 (a viscous damper that over-damps) is followed through its flexion and
extension cycles until its energy above the resting state is below
:data:`SETTLED_J`; that too is no lift-off.

Energies: E_T = m g h; E_D is the mechanical energy lost between release and
the end of the first contact (lift-off, or rest), from the energy balance;
``e_damper_j`` is the same quantity from the integral of the damper power
tau_d * (-beta'), carried as a third state. The two agree to far better than
1e-6 J with the default settings (tests/test_drop.py).

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from legdrop_sim.leg import Leg, LegError
from legdrop_sim.piecewise import Event, IntegrationError, Phase, PhaseRun, integrate_phase

#: A leg whose energy above its resting state falls below this has come to rest.
SETTLED_J = 1e-9
#: Longest contact that is followed (s); a drop still moving after this is an error.
MAX_CONTACT_S = 60.0
#: Most flexion/extension cycles followed in one contact without lift-off.
MAX_CYCLES = 500

FLIGHT, FLEXION, EXTENSION, REST = 0, 1, 2, 3
PHASE_NAMES = ("flight", "flexion", "extension", "rest")


class DropError(ValueError):
    """A drop that cannot be simulated as asked (the message says why)."""


@dataclass(frozen=True)
class Damper:
    """The knee damper: pure viscous (dv), pure Coulomb (dc), or both.

    - viscous_nspm: dv in N s/m, acting through the damper pulley rd:
      tau_d = dv rd^2 (-beta');
    - coulomb_n: dc in N: tau_d = dc rd while the knee flexes.

    The bench's dampers (:mod:`legdrop_sim.dynamics`) have more, which the
    paper's model here does not take: ``orifice_share``, the shape of the
    bench's viscous law (the share of the rate ``viscous_nspm`` that its
    quadratic, orifice part gives at the bench's reference piston speed: 0 a
    linear damper, 1 a pure orifice; None: the bench's default shape, see
    :meth:`legdrop_sim.effects.BenchEffects.damper_law`), and a spring that
    returns the piston (a hydraulic damper's return spring, a pneumatic one's
    air spring): ``return_n`` at full extension
    plus ``return_npm`` per metre of stroke. It keeps the cable taut while
    the knee extends slowly enough for the damper to follow.
    """

    viscous_nspm: float = 0.0
    coulomb_n: float = 0.0
    orifice_share: float | None = None
    return_n: float = 0.0
    return_npm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("viscous_nspm", "coulomb_n", "orifice_share", "return_n", "return_npm"):
            value = getattr(self, name)
            if value is None and name == "orifice_share":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise DropError(f"damper: {name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0.0:
                raise DropError(f"damper: {name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.orifice_share is not None and self.orifice_share > 1.0:
            raise DropError(f"damper: orifice_share must lie in [0, 1], got {self.orifice_share!r}")

    @property
    def none(self) -> bool:
        return self.viscous_nspm == 0.0 and self.coulomb_n == 0.0 and not self.returns

    @property
    def returns(self) -> bool:
        """Whether a spring returns the piston (and keeps the cable taut)."""
        return self.return_n > 0.0 or self.return_npm > 0.0

    def return_force(self, stroke_m: np.ndarray | float) -> np.ndarray | float:
        """The return spring's force (N) at piston stroke ``stroke_m`` (>= 0)."""
        return self.return_n + self.return_npm * stroke_m


@dataclass(frozen=True)
class SolverSettings:
    """How the phases are integrated (scipy.integrate.solve_ivp).

    ``analytic_flight`` computes the free fall in closed form; without it
    the flight is integrated too, with a touch-down event, as the original
    MATLAB code did.
    """

    method: str = "DOP853"
    rtol: float = 1e-10
    atol: float = 1e-12
    max_step: float = math.inf
    analytic_flight: bool = True

    def tightened(self, factor: float) -> SolverSettings:
        """The same settings with both tolerances divided by ``factor``."""
        return SolverSettings(
            self.method, self.rtol / factor, self.atol / factor, self.max_step, self.analytic_flight
        )


#: The settings the model uses unless told otherwise.
DEFAULT_SETTINGS = SolverSettings()
#: The original study's: MATLAB ode45 (RK45 here), rtol = atol = 1e-5, max step 1e-5 s.
ORIGINAL_SETTINGS = SolverSettings("RK45", 1e-5, 1e-5, 1e-5, analytic_flight=False)


@dataclass(frozen=True)
class Trajectory:
    """A drop sampled at a fixed rate: time, hip height, velocity, leg force, phase."""

    t: np.ndarray
    y: np.ndarray
    v: np.ndarray
    force: np.ndarray
    phase: np.ndarray  # FLIGHT, FLEXION, EXTENSION or REST


@dataclass(frozen=True)
class DropResult:
    """What one drop of the model gives. Times are from release, in seconds.

    ``e_dissipated_j`` (energy balance) and ``e_damper_j`` (integral of the
    damper power) are the energy lost between release and lift-off, or, when
    the leg did not lift off, until it came to rest (which may be more than
    E_T: the resting leg sits below l0). Without lift-off the lift-off
    fields are None.
    """

    height_m: float
    e_total_j: float
    e_dissipated_j: float
    e_damper_j: float
    lifted_off: bool
    t_touch_down_s: float
    t_mid_stance_s: float | None
    t_lift_off_s: float | None
    t_rest_s: float | None
    max_compression_m: float
    peak_force_n: float
    t_peak_force_s: float
    touch_down_speed_mps: float
    lift_off_speed_mps: float | None
    settled_length_m: float | None = None  # leg length where it came to rest (no lift-off)
    cycles: int = 1
    trajectory: Trajectory | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The JSON keys of ``legdrop-sim drop --json``, then the other figures."""
        return {
            "e_total_j": self.e_total_j,
            "e_dissipated_j": self.e_dissipated_j,
            "e_damper_j": self.e_damper_j,
            "lifted_off": self.lifted_off,
            "t_touch_down_s": self.t_touch_down_s,
            "t_mid_stance_s": self.t_mid_stance_s,
            "t_lift_off_s": self.t_lift_off_s,
            "max_compression_m": self.max_compression_m,
            "peak_force_n": self.peak_force_n,
            "t_peak_force_s": self.t_peak_force_s,
            "touch_down_speed_mps": self.touch_down_speed_mps,
            "lift_off_speed_mps": self.lift_off_speed_mps,
            "t_rest_s": self.t_rest_s,
            "settled_length_m": self.settled_length_m,
            "height_m": self.height_m,
        }


class _Model:
    """Right-hand sides and event functions of one leg with one damper (scalar math)."""

    def __init__(self, leg: Leg, damper: Damper) -> None:
        self.leg = leg
        self.damper = damper
        self.m = leg.mass_kg
        self.g = leg.gravity_mps2
        self.l0 = leg.rest_length_m
        self.l1l2 = leg.thigh_m * leg.shank_m
        self.sq = leg.thigh_m**2 + leg.shank_m**2
        self.beta0 = leg.beta0
        self.ks = leg.spring_torsion_nm
        self.dv = damper.viscous_nspm * leg.damper_radius_m**2  # N m s / rad
        self.dc = damper.coulomb_n * leg.damper_radius_m  # N m
        self._rest_energy: float | None = None

    # geometry of a state (scalars)
    def _knee(self, y: float) -> tuple[float, float]:
        """(beta, dbeta/dy) at leg length y."""
        c = (self.sq - y * y) / (2.0 * self.l1l2)
        c = min(1.0, max(-1.0, c))
        return math.acos(c), y / (self.l1l2 * math.sqrt(1.0 - c * c))

    def flexion(self, t: float, s: np.ndarray) -> list[float]:
        y, v = s[0], s[1]
        beta, lever = self._knee(y)
        rate = lever * v  # beta'
        tau_d = -self.dv * rate + self.dc
        force = lever * (self.ks * (self.beta0 - beta) + tau_d)
        return [v, force / self.m - self.g, -tau_d * rate]

    def extension(self, t: float, s: np.ndarray) -> list[float]:
        y, v = s[0], s[1]
        beta, lever = self._knee(y)
        force = lever * self.ks * (self.beta0 - beta)
        return [v, force / self.m - self.g, 0.0]

    def flight(self, t: float, s: np.ndarray) -> list[float]:
        return [s[1], -self.g, 0.0]

    def force(self, y: float, v: float, damped: bool) -> float:
        beta, lever = self._knee(y)
        tau = self.ks * (self.beta0 - beta)
        if damped:
            tau += -self.dv * lever * v + self.dc
        return lever * tau

    def force_rate(self, y: float, v: float, damped: bool) -> float:
        """dF/dt along the motion: zero at a force extremum."""
        beta, lever = self._knee(y)
        sin_beta = y / (self.l1l2 * lever)
        cos_beta = (self.sq - y * y) / (2.0 * self.l1l2)
        dlever = (1.0 - lever * y * cos_beta / sin_beta) / (self.l1l2 * sin_beta)
        tau = self.ks * (self.beta0 - beta)
        dtau_dy = -self.ks * lever
        dtau_dv = 0.0
        if damped:
            tau += -self.dv * lever * v + self.dc
            dtau_dy += -self.dv * dlever * v
            dtau_dv = -self.dv * lever
        force = lever * tau
        accel = force / self.m - self.g
        return v * (dlever * tau + lever * dtau_dy) + accel * lever * dtau_dv

    def energy(self, y: float, v: float) -> float:
        """Mechanical energy relative to rest at l0 (kinetic + gravity + spring)."""
        beta, _ = self._knee(y)
        flex = self.beta0 - beta
        return 0.5 * self.m * v * v + self.m * self.g * (y - self.l0) + 0.5 * self.ks * flex * flex

    @property
    def rest_energy(self) -> float:
        """Mechanical energy of the leg resting on the spring alone (its minimum)."""
        if self._rest_energy is None:
            try:
                y_eq = self.leg.equilibrium_length()
            except LegError as exc:
                raise DropError(f"drop: {exc}") from None
            self._rest_energy = self.energy(y_eq, 0.0)
        return self._rest_energy

    def holds(self, y: float) -> bool:
        """At a standstill at y, does the leg stay (no extension, damper holds)?"""
        beta, lever = self._knee(y)
        spring = lever * self.ks * (self.beta0 - beta)
        weight = self.m * self.g
        if spring > weight:
            return False
        return weight - spring <= lever * self.dc


def simulate_drop(
    height_m: float,
    damper: Damper | None = None,
    leg: Leg | None = None,
    settings: SolverSettings = DEFAULT_SETTINGS,
    sample_rate_hz: float | None = None,
) -> DropResult:
    """Drop the leg from rest with the foot ``height_m`` above the ground.

    Returns the :class:`DropResult` of the first contact; with
    ``sample_rate_hz`` also its :class:`Trajectory` from release to the end
    of the first contact, sampled at that rate.
    """
    leg = leg or Leg()
    damper = damper or Damper()
    if isinstance(height_m, bool) or not isinstance(height_m, (int, float)):
        raise DropError(f"drop: height must be a number, got {height_m!r}")
    h = float(height_m)
    if not math.isfinite(h) or h < 0.0:
        raise DropError(f"drop: height must be a finite number >= 0 m, got {height_m!r}")
    if sample_rate_hz is not None and not (sample_rate_hz > 0.0 and math.isfinite(sample_rate_hz)):
        raise DropError(f"drop: sample rate must be > 0, got {sample_rate_hz!r}")
    if damper.returns:
        raise DropError(
            "drop: the paper's model has no return spring (the bench model has:"
            " legdrop_sim.fall.simulate_fall)"
        )
    model = _Model(leg, damper)
    run = _DropRun(model, settings, dense=sample_rate_hz is not None)
    v_td = run.fly(h)
    run.stance()
    state, t = run.state, run.t
    e_total = model.m * model.g * h
    trajectory = None
    if sample_rate_hz is not None:
        trajectory = _sample(run.phases, model, model.l0 + h, sample_rate_hz, t, y_rest=state[0])
    lifted_off = run.lifted_off
    return DropResult(
        height_m=h,
        e_total_j=e_total,
        e_dissipated_j=e_total - model.energy(state[0], state[1]),
        e_damper_j=state[2],
        lifted_off=lifted_off,
        t_touch_down_s=run.t_touch_down,
        t_mid_stance_s=run.t_mid_stance,
        t_lift_off_s=t if lifted_off else None,
        t_rest_s=run.t_rest,
        max_compression_m=model.l0 - run.y_min,
        peak_force_n=run.peak_force,
        t_peak_force_s=run.t_peak,
        touch_down_speed_mps=-v_td,
        lift_off_speed_mps=state[1] if lifted_off else None,
        settled_length_m=None if lifted_off else state[0],
        cycles=run.cycles,
        trajectory=trajectory,
    )


class _DropRun:
    """One drop being integrated phase by phase: the flight, then flexion and
    extension until lift-off or rest, keeping the figures a DropResult
    reports (the peak force is looked for at every force extremum)."""

    def __init__(self, model: _Model, settings: SolverSettings, dense: bool) -> None:
        self.model = model
        self.settings = settings
        self.dense = dense
        self.options = {
            "method": settings.method,
            "rtol": settings.rtol,
            "atol": settings.atol,
            "max_step": settings.max_step,
            "dense_output": dense,
        }
        self.phases: list[Phase] = []
        self.state: list[float] = []
        self.t = 0.0
        self.t_touch_down = 0.0
        self.peak_force, self.t_peak = 0.0, 0.0
        self.t_mid_stance: float | None = None
        self.y_min = model.l0
        self.lifted_off = False
        self.t_rest: float | None = None
        self.cycles = 0

    def _integrate(self, rhs: Any, events: list[Event], t_stop: float) -> PhaseRun:
        try:
            return integrate_phase(rhs, self.t, t_stop, self.state, events, **self.options)
        except IntegrationError as exc:
            raise DropError(f"drop: the integrator failed: {exc}") from None

    def _add(self, kind: int, run: PhaseRun) -> None:
        t_end = run.t_end
        self.state = [float(x) for x in run.y_end]
        self.phases.append(Phase(self.t, t_end, run.dense if self.dense else None, kind))
        self.t = t_end

    def _note_force(self, time: float, s: Any, damped: bool) -> None:
        f = self.model.force(float(s[0]), float(s[1]), damped)
        if f > self.peak_force:
            self.peak_force, self.t_peak = f, time

    def fly(self, h: float) -> float:
        """The free fall from h to touch-down; returns the touch-down velocity (< 0)."""
        model, g, l0 = self.model, self.model.g, self.model.l0
        if self.settings.analytic_flight or h == 0.0:
            t_td = math.sqrt(2.0 * h / g)
            self.state = [l0, -g * t_td, 0.0]
            self.phases.append(Phase(0.0, t_td, None, FLIGHT))
            self.t = t_td
        else:
            self.state = [l0 + h, 0.0, 0.0]
            touch_down = Event("touch_down", lambda t, s: s[0] - l0, -1.0)
            run = self._integrate(model.flight, [touch_down], 10.0 + 2 * math.sqrt(2 * h / g))
            if run.fired != "touch_down":
                raise DropError("drop: the flight never reached the ground")
            self._add(FLIGHT, run)
            self.state[0] = l0
        self.t_touch_down = self.t
        self.t_peak = self.t
        return self.state[1]

    def stance(self) -> None:
        """Flexion and extension from touch-down until lift-off or rest."""
        flexing = True
        while True:
            elapsed = self.t - self.t_touch_down
            if elapsed > MAX_CONTACT_S or self.cycles > MAX_CYCLES:
                raise DropError(
                    f"drop: the leg was still moving {elapsed:.3g} s after touch-down"
                    f" ({self.cycles} flexion cycles)"
                )
            if self._flexion() if flexing else self._extension():
                break
            flexing = not flexing
        if self.t_rest is not None:
            self.phases.append(Phase(self.t, self.t, None, REST))

    def _flexion(self) -> bool:
        """Touch-down (or a turn) to mid-stance; True if the leg came to rest."""
        model, damper = self.model, self.model.damper
        self.cycles += 1
        if self.state[1] == 0.0 and model.holds(self.state[0]):
            self.t_rest = self.t
            return True
        y_fold = 0.02 * model.l0

        def energy_left(t: float, s: np.ndarray) -> float:
            return model.energy(s[0], s[1]) - model.rest_energy - SETTLED_J

        events = [
            Event("mid_stance", lambda t, s: s[1], 1.0),  # y' = 0 rising
            Event("fold", lambda t, s: s[0] - y_fold, -1.0),  # the leg folds up
            Event("settled", energy_left, -1.0),
            Event("force_extremum", lambda t, s: model.force_rate(s[0], s[1], True), -1.0, False),
        ]
        if damper.none:
            events.pop(2)  # an undamped leg never settles; no need for its rest energy
        self._note_force(self.t, self.state, True)
        run = self._integrate(model.flexion, events, self.t + MAX_CONTACT_S)
        for c in run.crossings:
            self._note_force(c.t, c.state, True)
        self._add(FLEXION, run)
        self._note_force(self.t, self.state, True)
        if run.fired == "fold":
            raise DropError("drop: the leg folded up completely (the spring is too weak)")
        if run.fired == "settled":
            self.t_rest = self.t
            self.y_min = min(self.y_min, self.state[0])
            return True
        if run.fired != "mid_stance":
            raise DropError(f"drop: no mid-stance within {MAX_CONTACT_S:g} s of contact")
        self.state[1] = 0.0  # exactly at the event
        self.y_min = min(self.y_min, self.state[0])
        if self.t_mid_stance is None:
            self.t_mid_stance = self.t
        if model.holds(self.state[0]) or (
            not damper.none and model.energy(self.state[0], 0.0) - model.rest_energy < SETTLED_J
        ):
            self.t_rest = self.t
            return True
        return False

    def _extension(self) -> bool:
        """Mid-stance (or a turn) to lift-off or a turn below l0; True at lift-off."""
        model, l0 = self.model, self.model.l0
        events = [
            Event("lift_off", lambda t, s: s[0] - l0, 1.0),
            Event("turn", lambda t, s: s[1], -1.0),  # turn below l0: no lift-off
            Event("force_extremum", lambda t, s: model.force_rate(s[0], s[1], False), -1.0, False),
        ]
        self._note_force(self.t, self.state, False)
        run = self._integrate(model.extension, events, self.t + MAX_CONTACT_S)
        for c in run.crossings:
            self._note_force(c.t, c.state, False)
        self._add(EXTENSION, run)
        if run.fired == "lift_off":
            self.state[0] = l0
            self.lifted_off = True
            return True
        if run.fired != "turn":
            raise DropError(f"drop: no lift-off or turn within {MAX_CONTACT_S:g} s")
        self.state[1] = 0.0
        return False


def _sample(
    phases: list[Phase],
    model: _Model,
    y_release: float,
    rate_hz: float,
    t_end: float,
    *,
    y_rest: float,
) -> Trajectory:
    """The drop at ``rate_hz`` from release to ``t_end``; a REST phase holds
    the leg at ``y_rest``."""
    n = math.floor(t_end * rate_hz + 1e-9) + 1
    t = np.arange(n) / rate_hz
    y = np.empty(n)
    v = np.empty(n)
    force = np.zeros(n)
    phase = np.empty(n, dtype=np.int64)
    g = model.g
    for k, seg in enumerate(phases):
        last = k == len(phases) - 1
        mask = (t >= seg.t0) & ((t <= seg.t1) if last else (t < seg.t1))
        if seg.kind == REST:
            mask = t >= seg.t0
        if not mask.any():
            continue
        ts = t[mask]
        phase[mask] = seg.kind
        if seg.kind == REST:
            y[mask], v[mask] = y_rest, 0.0
            force[mask] = model.m * model.g  # at rest the leg carries the weight
            continue
        if seg.sol is None:  # closed-form flight
            y[mask] = y_release - 0.5 * g * ts * ts
            v[mask] = -g * ts
            continue
        states = seg.sol(ts)
        y[mask], v[mask] = states[0], states[1]
        if seg.kind != FLIGHT:
            damped = seg.kind == FLEXION
            force[mask] = [
                model.force(a, b, damped) for a, b in zip(states[0], states[1], strict=True)
            ]
    return Trajectory(t=t, y=y, v=v, force=force, phase=phase)
