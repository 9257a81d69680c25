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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from legdrop_sim.leg import Leg, LegError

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
    """

    viscous_nspm: float = 0.0
    coulomb_n: float = 0.0

    def __post_init__(self) -> None:
        for name in ("viscous_nspm", "coulomb_n"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise DropError(f"damper: {name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0.0:
                raise DropError(f"damper: {name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))

    @property
    def none(self) -> bool:
        return self.viscous_nspm == 0.0 and self.coulomb_n == 0.0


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


def _event(fn: Callable[[float, np.ndarray], float], direction: float, terminal: bool) -> Any:
    fn.direction = direction  # type: ignore[attr-defined]
    fn.terminal = terminal  # type: ignore[attr-defined]
    return fn


@dataclass
class _Segment:
    kind: int
    t0: float
    t1: float
    sol: Any  # OdeSolution, or None for closed-form flight / rest
    y_end: float = 0.0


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
    dense = sample_rate_hz is not None
    model = _Model(leg, damper)
    m, g, l0 = model.m, model.g, model.l0
    e_total = m * g * h
    segments: list[_Segment] = []
    options = {
        "method": settings.method,
        "rtol": settings.rtol,
        "atol": settings.atol,
        "max_step": settings.max_step,
        "dense_output": dense,
    }

    # ---- flight
    if settings.analytic_flight or h == 0.0:
        t_td = math.sqrt(2.0 * h / g)
        state = [l0, -g * t_td, 0.0]
        segments.append(_Segment(FLIGHT, 0.0, t_td, None))
    else:
        touch_down = _event(lambda t, s: s[0] - l0, -1.0, True)
        sol = solve_ivp(
            model.flight, (0.0, 10.0 + 2 * math.sqrt(2 * h / g)), [l0 + h, 0.0, 0.0],
            events=[touch_down], **options,
        )  # fmt: skip
        if not sol.t_events[0].size:
            raise DropError("drop: the flight never reached the ground")
        t_td = float(sol.t_events[0][0])
        state = [l0, float(sol.y_events[0][0][1]), 0.0]
        segments.append(_Segment(FLIGHT, 0.0, t_td, sol.sol if dense else None))
    v_td = state[1]

    # ---- contact: flexion and extension until lift-off or rest
    t = t_td
    peak_force, t_peak = 0.0, t_td
    t_ms: float | None = None
    y_min = l0
    lifted_off = False
    t_rest: float | None = None
    cycles = 0
    phase = FLEXION
    y_fold = 0.02 * l0

    def note_force(time: float, s: Any, damped: bool) -> None:
        nonlocal peak_force, t_peak
        f = model.force(float(s[0]), float(s[1]), damped)
        if f > peak_force:
            peak_force, t_peak = f, time

    while True:
        if t - t_td > MAX_CONTACT_S or cycles > MAX_CYCLES:
            raise DropError(
                f"drop: the leg was still moving {t - t_td:.3g} s after touch-down"
                f" ({cycles} flexion cycles)"
            )
        if phase == FLEXION:
            cycles += 1
            if state[1] == 0.0 and model.holds(state[0]):
                t_rest = t
                break
            events = [
                _event(lambda t, s: s[1], 1.0, True),  # mid-stance: y' = 0 rising
                _event(lambda t, s: s[0] - y_fold, -1.0, True),  # the leg folds up
                _event(
                    lambda t, s: model.energy(s[0], s[1]) - model.rest_energy - SETTLED_J,
                    -1.0,
                    True,
                ),
                _event(lambda t, s: model.force_rate(s[0], s[1], True), -1.0, False),
            ]
            if damper.none:
                events.pop(2)  # an undamped leg never settles; no need for its rest energy
            note_force(t, state, True)
            sol = solve_ivp(model.flexion, (t, t + MAX_CONTACT_S), state, events=events, **options)
            _check(sol)
            for k, s in enumerate(sol.y_events[-1]):
                note_force(float(sol.t_events[-1][k]), s, True)
            t_end = float(sol.t[-1])
            state = [float(x) for x in sol.y[:, -1]]
            segments.append(_Segment(FLEXION, t, t_end, sol.sol if dense else None))
            t = t_end
            note_force(t, state, True)
            if sol.t_events[1].size:
                raise DropError("drop: the leg folded up completely (the spring is too weak)")
            settled = not damper.none and sol.t_events[2].size > 0
            if settled:
                t_rest = t
                y_min = min(y_min, state[0])
                break
            if not sol.t_events[0].size:
                raise DropError(f"drop: no mid-stance within {MAX_CONTACT_S:g} s of contact")
            state[1] = 0.0  # exactly at the event
            y_min = min(y_min, state[0])
            if t_ms is None:
                t_ms = t
            if model.holds(state[0]):
                t_rest = t
                break
            if not damper.none and model.energy(state[0], 0.0) - model.rest_energy < SETTLED_J:
                t_rest = t
                break
            phase = EXTENSION
        else:
            events = [
                _event(lambda t, s: s[0] - l0, 1.0, True),  # lift-off
                _event(lambda t, s: s[1], -1.0, True),  # turn below l0: no lift-off
                _event(lambda t, s: model.force_rate(s[0], s[1], False), -1.0, False),
            ]
            note_force(t, state, False)
            sol = solve_ivp(
                model.extension, (t, t + MAX_CONTACT_S), state, events=events, **options
            )
            _check(sol)
            for k, s in enumerate(sol.y_events[-1]):
                note_force(float(sol.t_events[-1][k]), s, False)
            t_end = float(sol.t[-1])
            state = [float(x) for x in sol.y[:, -1]]
            segments.append(_Segment(EXTENSION, t, t_end, sol.sol if dense else None))
            t = t_end
            if sol.t_events[0].size:
                state[0] = l0
                lifted_off = True
                break
            if not sol.t_events[1].size:
                raise DropError(f"drop: no lift-off or turn within {MAX_CONTACT_S:g} s")
            state[1] = 0.0
            phase = FLEXION

    e_end = model.energy(state[0], state[1])
    if t_rest is not None:
        segments.append(_Segment(REST, t, t, None, y_end=state[0]))
    trajectory = None
    if sample_rate_hz is not None:
        trajectory = _sample(segments, model, l0 + h, sample_rate_hz, t)
    return DropResult(
        height_m=h,
        e_total_j=e_total,
        e_dissipated_j=e_total - e_end,
        e_damper_j=state[2],
        lifted_off=lifted_off,
        t_touch_down_s=t_td,
        t_mid_stance_s=t_ms,
        t_lift_off_s=t if lifted_off else None,
        t_rest_s=t_rest,
        max_compression_m=l0 - y_min,
        peak_force_n=peak_force,
        t_peak_force_s=t_peak,
        touch_down_speed_mps=-v_td,
        lift_off_speed_mps=state[1] if lifted_off else None,
        settled_length_m=None if lifted_off else state[0],
        cycles=cycles,
        trajectory=trajectory,
    )


def _check(sol: Any) -> None:
    if sol.status < 0:
        raise DropError(f"drop: the integrator failed: {sol.message}")


def _sample(
    segments: list[_Segment], model: _Model, y_release: float, rate_hz: float, t_end: float
) -> Trajectory:
    n = math.floor(t_end * rate_hz + 1e-9) + 1
    t = np.arange(n) / rate_hz
    y = np.empty(n)
    v = np.empty(n)
    force = np.zeros(n)
    phase = np.empty(n, dtype=np.int64)
    g = model.g
    for k, seg in enumerate(segments):
        last = k == len(segments) - 1
        mask = (t >= seg.t0) & ((t <= seg.t1) if last else (t < seg.t1))
        if seg.kind == REST:
            mask = t >= seg.t0
        if not mask.any():
            continue
        ts = t[mask]
        phase[mask] = seg.kind
        if seg.kind == REST:
            y[mask], v[mask] = seg.y_end, 0.0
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
