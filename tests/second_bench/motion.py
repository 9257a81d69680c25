"""Hip height and plate force of free and slow drops, and the truth of each contact.

A motion is a list of :class:`Piece` (each the hip height and the plate
force as functions of time over its interval) and a :class:`ContactTruth`
per contact. Free drops are integrated with scipy's solve_ivp (DOP853, rtol
1e-11): with a massless foot as phases that end on events (flight in closed
form, flexion with the damper to mid-stance, extension to lift-off at l0);
with the foot in one system (hip, foot) from release to the apex after the
contact. Slow drops: a hand moves the hip (the hand takes whatever force the
leg does not) down and up with minimum-jerk strokes; the foot, if any,
follows on its sole and stop.

Truth: every state vector carries W = integral of F_plate * (-v_hip) dt, so
W(t_LO) - W(t_TD) is the loop area of the TRUE force against the TRUE hip
compression, to the integrator's tolerance (no sampling, no filter). With a
massless foot this equals the energy the contact dissipated (the energy
balance of the hip: tests/test_second_bench.py checks it); with the foot the
loop is the larger (the sole also stops the foot while the hip moves on).
Touch-down: the foot meets the plate; lift-off: it leaves it for the flight;
mid-stance: the hip's lowest point.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from second_bench.legs import DROP_MASS_KG, Foot, G, Knee, leg_force_at

RTOL, ATOL = 1e-11, 1e-13
#: Grid on which a foot's contacts are searched for sign changes (s).
SCAN_S = 2e-6
#: The foot rests on its stop once its motion against the hip holds less than this (J).
SETTLED_J = 1e-9

Signal = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]  # t -> (hip_m, force_n)


@dataclass(frozen=True)
class Piece:
    t0: float
    t1: float
    signal: Signal


@dataclass
class ContactTruth:
    """One contact from the physics (times on the generator's clock, s)."""

    mode: str  # "free" or "slow"
    bounce: int
    t_touch_down_s: float
    t_mid_stance_s: float
    t_lift_off_s: float
    max_compression_m: float
    e_effective_j: float  # loop area, true force against true hip compression
    e_loading_j: float
    e_return_j: float
    e_dissipated_j: float  # mechanical energy the drop lost over the contact
    touch_down_speed_mps: float  # hip, downward
    lift_off_speed_mps: float  # hip, upward
    peak_force_n: float
    work: Callable[[float], float] = field(repr=False)  # W(t) - W(t_TD), J
    compression: Callable[[float], float] = field(repr=False)  # c(t), m
    setup: str = ""
    trial: int = 0

    def loop_cut_j(self, c_star: float) -> float | None:
        """The loop cut at compression ``c_star`` (DESIGN.md 2, E_cfriction):
        loading from touch-down to the first reach of c*, unloading from the
        last one to lift-off; None when the contact never reaches c*."""
        if c_star > self.max_compression_m:
            return None

        def gap(t: float) -> float:
            return self.compression(t) - c_star

        t_in = brentq(gap, self.t_touch_down_s, self.t_mid_stance_s, xtol=1e-13)
        t_out = brentq(gap, self.t_mid_stance_s, self.t_lift_off_s, xtol=1e-13)
        return self.work(t_in) + self.e_effective_j - self.work(t_out)


@dataclass
class Motion:
    pieces: list[Piece]
    truths: list[ContactTruth]
    t_end: float
    hip_end_m: float


def evaluate(pieces: list[Piece], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hip height (m) and plate force (N) of consecutive ``pieces`` at times
    ``t``, clamped to their span."""
    t = np.clip(np.asarray(t, dtype=float), pieces[0].t0, pieces[-1].t1)
    starts = np.array([p.t0 for p in pieces])
    which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(pieces) - 1)
    hip, force = np.empty(len(t)), np.empty(len(t))
    for k in np.unique(which):
        sel = which == k
        hip[sel], force[sel] = pieces[k].signal(t[sel])
    return hip, force


def flight(t0: float, t1: float, y0: float, v0: float) -> Piece:
    def signal(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dt = t - t0
        return y0 + v0 * dt - 0.5 * G * dt * dt, np.zeros_like(dt)

    return Piece(t0, t1, signal)


def hold(t0: float, t1: float, y: float) -> Piece:
    return Piece(t0, t1, lambda t: (np.full(len(t), y), np.zeros(len(t))))


@dataclass(frozen=True)
class Stroke:
    """A hand stroke from y0 to y1 in ``duration`` from t0: minimum jerk
    (10 s^3 - 15 s^4 + 6 s^5), zero speed and acceleration at both ends."""

    t0: float
    duration: float
    y0: float
    y1: float

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (m) and speed (m/s) at times ``t``."""
        s = np.clip((np.asarray(t, dtype=float) - self.t0) / self.duration, 0.0, 1.0)
        pos = self.y0 + (self.y1 - self.y0) * s**3 * (10 - 15 * s + 6 * s * s)
        return pos, (self.y1 - self.y0) / self.duration * 30 * s * s * (1 - s) ** 2

    def at(self, t: float) -> tuple[float, float]:
        """:meth:`__call__` for one time, in plain floats."""
        s = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        pos = self.y0 + (self.y1 - self.y0) * s**3 * (10 - 15 * s + 6 * s * s)
        return pos, (self.y1 - self.y0) / self.duration * 30 * s * s * (1 - s) ** 2


def hand_move(t0: float, duration: float, y0: float, y1: float) -> Piece:
    stroke = Stroke(t0, duration, y0, y1)
    return Piece(t0, t0 + duration, lambda t: (stroke(t)[0], np.zeros(len(t))))


class _Solution:
    """A solve_ivp solution on the generator's clock. Each is integrated on
    its own clock from zero, where a step of a microsecond is still well
    above the spacing of floating-point numbers."""

    def __init__(self, sol, t0: float) -> None:
        self._sol, self.t0 = sol, t0
        self.t, self.y = sol.t + t0, sol.y

    def sol(self, t):
        return self._sol.sol(np.asarray(t, dtype=float) - self.t0)


def _solve(rhs, t0, y0, t_max, *, event=None, method: str = "DOP853", **options) -> _Solution:
    """solve_ivp from t0 to t_max (or to ``event``, which must happen), dense."""
    if event is not None:
        event.terminal = True

    def shifted(fn):
        def call(tau, s):
            return fn(tau + t0, s)

        call.direction = getattr(fn, "direction", 0.0)
        call.terminal = getattr(fn, "terminal", False)
        return call

    sol = solve_ivp(
        shifted(rhs), (0.0, t_max - t0), y0, method=method,
        rtol=options.pop("rtol", RTOL), atol=options.pop("atol", ATOL),
        events=shifted(event) if event is not None else None, dense_output=True, **options,
    )  # fmt: skip
    if sol.status != (1 if event is not None else 0):
        raise RuntimeError(f"drop integration did not reach its event: {sol.message}")
    return _Solution(sol, t0)


# ------------------------------------------------------------ massless foot


def massless_free_drop(
    knee: Knee,
    height_m: float,
    t_release: float,
    *,
    bounces: int = 1,
    mass_kg: float = DROP_MASS_KG,
) -> Motion:
    """Release from rest with the foot ``height_m`` above the plate; the
    first contact and ``bounces`` more; ends at the apex after the last."""
    l0, m = knee.rest_length_m, mass_kg
    pieces: list[Piece] = []
    truths: list[ContactTruth] = []
    t, y, v = t_release, l0 + height_m, 0.0
    for bounce in range(bounces + 1):
        fall = (v + math.sqrt(v * v + 2 * G * (y - l0))) / G
        pieces.append(flight(t, t + fall, y, v))
        t_td, v_td = t + fall, G * fall - v
        contact, truth = _massless_contact(knee, m, t_td, v_td, bounce)
        pieces += contact
        truths.append(truth)
        t, y, v = truth.t_lift_off_s, l0, truth.lift_off_speed_mps
    rise = v / G
    pieces.append(flight(t, t + rise, y, v))
    return Motion(pieces, truths, t + rise, y + v * v / (2 * G))


def _massless_contact(knee: Knee, m: float, t_td: float, v_td: float, bounce: int):
    l0 = knee.rest_length_m

    def rhs(damped: bool):
        def f(t, s):
            force = knee.force_at(s[0], s[1], damped)
            return [s[1], force / m - G, -force * s[1]]

        return f

    def mid_stance(t, s):
        return s[1]

    def lift_off(t, s):
        return s[0] - l0

    mid_stance.direction, lift_off.direction = 1.0, 1.0
    flex = _solve(rhs(True), t_td, [l0, -v_td, 0.0], t_td + 1.0, event=mid_stance)
    t_ms, s_ms = float(flex.t[-1]), flex.y[:, -1]
    if float(knee.force(s_ms[0], 0.0, False)) <= m * G:
        raise ValueError("the leg does not lift off (spring below the weight at mid-stance)")
    ext = _solve(rhs(False), t_ms, s_ms, t_ms + 1.0, event=lift_off)
    t_lo, s_lo = float(ext.t[-1]), ext.y[:, -1]

    def signal_of(sol, damped):
        def signal(t):
            s = sol.sol(t)
            return s[0], knee.force(s[0], s[1], damped)

        return signal

    def work(t):
        return float((flex if t <= t_ms else ext).sol(t)[2])

    def compression(t):
        return float(l0 - (flex if t <= t_ms else ext).sol(t)[0])

    grid = np.linspace(t_td, t_ms, 4001)
    peak = max(float(np.max(signal_of(flex, True)(grid)[1])), float(knee.force(s_ms[0], 0, False)))
    v_lo = float(s_lo[1])
    truth = ContactTruth(
        mode="free", bounce=bounce, t_touch_down_s=t_td, t_mid_stance_s=t_ms, t_lift_off_s=t_lo,
        max_compression_m=l0 - float(s_ms[0]), e_effective_j=float(s_lo[2]),
        e_loading_j=float(s_ms[2]), e_return_j=float(s_ms[2] - s_lo[2]),
        e_dissipated_j=0.5 * m * (v_td * v_td - v_lo * v_lo),
        touch_down_speed_mps=v_td, lift_off_speed_mps=v_lo, peak_force_n=peak,
        work=work, compression=compression,
    )  # fmt: skip
    pieces = [Piece(t_td, t_ms, signal_of(flex, True)), Piece(t_ms, t_lo, signal_of(ext, False))]
    return pieces, truth


# --------------------------------------------------------- foot on its sole


def foot_free_drop(
    knee: Knee, foot: Foot, height_m: float, t_release: float, *, bounces: int = 1,
    mass_kg: float = DROP_MASS_KG,
) -> Motion:  # fmt: skip
    """As :func:`massless_free_drop` with the foot on its sole; ``mass_kg``
    is the whole drop, foot included.

    In flight hip and foot move as one body, the leg at l0 on its stop (the
    hanging foot's 3 um on the stop are left out). From touch-down hip and
    foot are integrated apart, until the foot has left the sole and its
    motion against the hip on the stop has died out (below
    :data:`SETTLED_J`); they fly on together with their common momentum.
    """
    if knee.coulomb_n:
        raise ValueError("a Coulomb damper with a foot of mass is not modelled (it chatters)")
    mh, mf = mass_kg - foot.mass_kg, foot.mass_kg
    l0, reduced = knee.rest_length_m, mh * mf / mass_kg
    rhs = foot_equations(knee, foot, mh)

    def settled_after(t_struck: float):
        def settled(t, s):  # negative once the foot is off the sole and rests on its stop
            stretch = max(s[0] - s[2] - l0, 0.0)
            ring = 0.5 * reduced * (s[1] - s[3]) ** 2 + 0.5 * foot.stop_stiffness_npm * stretch**2
            return max(ring - SETTLED_J, -s[2], t_struck - t)

        settled.direction = -1.0
        return settled

    pieces: list[Piece] = []
    truths: list[ContactTruth] = []
    t, y_foot, v = t_release, height_m, 0.0
    for bounce in range(bounces + 1):
        fall = (v + math.sqrt(v * v + 2 * G * y_foot)) / G
        pieces.append(flight(t, t + fall, y_foot + l0, v))
        t_td, v_td = t + fall, v - G * fall
        settled = settled_after(t_td + 0.005)
        sol = _solve(rhs, t_td, [l0, v_td, 0.0, v_td, 0.0], t_td + 2.0, event=settled)
        t_end, s_end = float(sol.t[-1]), sol.y[:, -1]
        pieces.append(Piece(t_td, t_end, _foot_signal(sol, foot)))
        truths.append(_foot_truth(sol, foot, mh, bounce))
        v = (mh * s_end[1] + mf * s_end[3]) / mass_kg
        t, y_foot = t_end, (mh * (s_end[0] - l0) + mf * s_end[2]) / mass_kg
    rise = v / G
    pieces.append(flight(t, t + rise, y_foot + l0, v))
    return Motion(pieces, truths, t + rise, y_foot + l0 + v * v / (2 * G))


def foot_equations(knee: Knee, foot: Foot, hip_mass_kg: float):
    """Right-hand side of hip and foot: state (y_hip, v_hip, y_foot, v_foot, W),
    y_foot the sole's lowest point above the plate, W the loop integral."""
    mh, mf = hip_mass_kg, foot.mass_kg

    def rhs(t, s):
        yh, vh, yf, vf, _ = s
        f_leg = leg_force_at(knee, foot, mh, yh - yf, vh - vf)
        f_pad = foot.sole_force_at(-yf, -vf)
        return [vh, f_leg / mh - G, vf, (f_pad - f_leg) / mf - G, -f_pad * vh]

    return rhs


def _foot_signal(sol, foot: Foot) -> Signal:
    def signal(t):
        s = sol.sol(t)
        return s[0], foot.sole_force(-s[2], -s[3])

    return signal


def _foot_truth(sol, foot: Foot, mh: float, bounce: int) -> ContactTruth:
    """The contact inside ``sol`` (touch-down at its start, the foot off the sole at its end)."""
    t_td, t_end = float(sol.t[0]), float(sol.t[-1])
    grid = np.arange(t_td, t_end, SCAN_S)
    s = sol.sol(grid)
    on = s[2] < 0.0
    on[0] = True
    last = int(np.flatnonzero(on)[-1])
    t_lo = brentq(lambda tt: float(sol.sol(tt)[2]), grid[last], grid[last + 1], xtol=1e-14)
    k_ms = int(np.argmin(s[0, : last + 1]))
    t_ms = brentq(
        lambda tt: float(sol.sol(tt)[1]), grid[max(k_ms - 1, 0)], grid[k_ms + 1], xtol=1e-14
    )
    s_td, s_ms, s_lo = sol.sol(t_td), sol.sol(t_ms), sol.sol(t_lo)
    mf = foot.mass_kg

    def energy(st):  # kinetic + potential of hip and foot (the stop's and sole's energy aside)
        return 0.5 * (mh * st[1] ** 2 + mf * st[3] ** 2) + G * (mh * st[0] + mf * st[2])

    def work(t):
        return float(sol.sol(t)[4] - s_td[4])

    def compression(t):
        return float(s_td[0] - sol.sol(t)[0])

    return ContactTruth(
        mode="free", bounce=bounce, t_touch_down_s=t_td, t_mid_stance_s=t_ms, t_lift_off_s=t_lo,
        max_compression_m=float(s_td[0] - s_ms[0]), e_effective_j=work(t_lo),
        e_loading_j=work(t_ms), e_return_j=work(t_ms) - work(t_lo),
        e_dissipated_j=float(energy(s_td) - energy(s_lo)),
        touch_down_speed_mps=float(-s_td[1]), lift_off_speed_mps=float(s_lo[1]),
        peak_force_n=float(np.max(foot.sole_force(-s[2], -s[3]))),
        work=work, compression=compression,
    )  # fmt: skip


# ---------------------------------------------------------------- slow drops


def slow_drop(
    knee: Knee, foot: Foot | None, t0: float, *, above_m: float, depth_m: float,
    down_s: float, up_s: float, mass_kg: float = DROP_MASS_KG,
) -> Motion:  # fmt: skip
    """A hand lowers the hip from ``above_m`` over touch-down to a
    compression ``depth_m`` in one stroke of ``down_s`` and lifts it back in
    one of ``up_s``. Starts and ends with the leg hanging at rest."""
    l0 = knee.rest_length_m
    hang = foot.mass_kg * G / foot.stop_stiffness_npm if foot else 0.0
    y_top, y_low = l0 + hang + above_m, l0 - depth_m
    down = Stroke(t0, down_s, y_top, y_low)
    lift = Stroke(t0 + down_s, up_s, y_low, y_top)
    t_ms, t_end = t0 + down_s, t0 + down_s + up_s
    hand = _Hand(down, lift)

    if foot is None:
        truth, signal = _slow_massless(knee, hand, t0, t_ms, t_end)
    else:
        truth, signal = _slow_foot(knee, foot, mass_kg - foot.mass_kg, hand, (t0, t_ms, t_end))
    pieces = [Piece(t0, t_end, signal)]
    return Motion(pieces, [truth], t_end, y_top)


class _Hand:
    """The hip of a slow drop: the down stroke, then the lift."""

    def __init__(self, down: Stroke, lift: Stroke) -> None:
        self.down, self.lift, self.t_turn = down, lift, lift.t0

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        (yd, vd), (yu, vu) = self.down(t), self.lift(t)
        return np.where(t <= self.t_turn, yd, yu), np.where(t <= self.t_turn, vd, vu)

    def at(self, t: float) -> tuple[float, float]:
        return (self.down if t <= self.t_turn else self.lift).at(t)


def _slow_massless(knee: Knee, hand: _Hand, t0: float, t_ms: float, t_end: float):
    l0 = knee.rest_length_m

    def signal(t):
        y, v = hand(t)
        return y, np.where(y < l0, knee.force(np.minimum(y, l0), v, t <= t_ms), 0.0)

    def above(t):
        return hand.at(t)[0] - l0

    t_td = brentq(above, t0, t_ms, xtol=1e-14)
    t_lo = brentq(above, t_ms, t_end, xtol=1e-14)

    def power(t, _):
        y, v = hand.at(t)
        return [-knee.force_at(min(y, l0), v, t <= t_ms) * v]

    sol = _solve(power, t_td, [0.0], t_lo, first_step=1e-5, max_step=(t_lo - t_td) / 200)

    def work(t):
        return float(sol.sol(t)[0])

    def compression(t):
        return l0 - hand.at(t)[0]

    return _slow_truth((t_td, t_ms, t_lo), hand, work, compression, signal), signal


def _slow_foot(knee: Knee, foot: Foot, mh: float, hand: _Hand, times: tuple[float, float, float]):
    t0, t_ms, t_end = times

    def rhs(t, s):
        yh, vh = hand.at(t)
        f_leg = leg_force_at(knee, foot, mh, yh - s[0], vh - s[1])
        f_pad = foot.sole_force_at(-s[0], -s[1])
        return [s[1], (f_pad - f_leg) / foot.mass_kg - G, -f_pad * vh]

    hang = foot.mass_kg * G / foot.stop_stiffness_npm
    y_foot = float(hand(t0)[0]) - knee.rest_length_m - hang
    sol = _solve(rhs, t0, [y_foot, 0.0, 0.0], t_end, method="LSODA", rtol=1e-9, max_step=1e-3)

    def signal(t):
        s = sol.sol(t)
        return hand(t)[0], foot.sole_force(-s[0], -s[1])

    grid = np.arange(t0, t_end, 1e-5)
    on = np.flatnonzero(sol.sol(grid)[0] < 0.0)
    first, last = int(on[0]), int(on[-1])
    t_td = brentq(lambda tt: float(sol.sol(tt)[0]), grid[first - 1], grid[first], xtol=1e-14)
    t_lo = brentq(lambda tt: float(sol.sol(tt)[0]), grid[last], grid[last + 1], xtol=1e-14)
    y_td = float(hand(t_td)[0])
    w_td = float(sol.sol(t_td)[2])

    def work(t):
        return float(sol.sol(t)[2]) - w_td

    def compression(t):
        return y_td - hand.at(t)[0]

    return _slow_truth((t_td, t_ms, t_lo), hand, work, compression, signal), signal


def _slow_truth(times, hand: _Hand, work, compression, signal) -> ContactTruth:
    t_td, t_ms, t_lo = times
    grid = np.linspace(t_td, t_lo, 20001)
    e_eff, e_load = work(t_lo), work(t_ms)
    return ContactTruth(
        mode="slow", bounce=0, t_touch_down_s=t_td, t_mid_stance_s=t_ms, t_lift_off_s=t_lo,
        max_compression_m=compression(t_ms), e_effective_j=e_eff, e_loading_j=e_load,
        e_return_j=e_load - e_eff, e_dissipated_j=math.nan,
        touch_down_speed_mps=-hand.at(t_td)[1], lift_off_speed_mps=hand.at(t_lo)[1],
        peak_force_n=float(np.max(signal(grid)[1])), work=work, compression=compression,
    )  # fmt: skip
