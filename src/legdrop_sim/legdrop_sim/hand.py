"""The hand: holding, lowering and lifting the leg by the slider at hand speed.

These motions are quasi-static: the hip follows the hand, and the foot
rests on the plate or hangs from the knee, which friction may hold a
little flexed. That is how a slow drop is simulated (a press: down onto
the plate, then back up), and how the leg is lifted back after a free
drop. :func:`hand_motion` gives the true hip height and ground force on a
grid (:class:`HandMotion`); the knee sticks and slips in its friction band
as the pad's force crosses the band's edges.

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from legdrop_sim.drop import Damper
from legdrop_sim.dynamics import LegDynamics
from legdrop_sim.effects import BenchEffects, BenchError
from legdrop_sim.leg import Leg
from legdrop_sim.truth import ContactTruth

#: Grid spacing of the true force in hand motions (s).
HAND_GRID_S = 1e-4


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

    def press_contact(self) -> ContactTruth | None:
        """The truth of the contact of a press (the first move lowers the leg
        onto the plate, the second lifts it back): touch-down to lift-off, or
        to the end of the motion if the foot stays on the plate. None if the
        foot never reached the plate."""
        t_td = next((t for t, kind in self.events if kind == "contact"), None)
        if t_td is None:
            return None
        lo = [t for t, kind in self.events if kind == "release" and t > t_td]
        t_lo = lo[0] if lo else None
        t_end = t_lo if t_lo is not None else self.t1
        i0 = int(np.searchsorted(self.t, t_td, side="right")) - 1  # right limit at touch-down
        i1 = int(np.searchsorted(self.t, t_end, side="left"))  # left limit at lift-off
        seg = slice(i0, i1 + 1)
        tt, yy, ff = self.t[seg], self.hip[seg], self.force[seg]
        loop = float(-np.sum(0.5 * (ff[1:] + ff[:-1]) * np.diff(yy)))
        cf = float(self.dissipated["cfriction"][i1] - self.dissipated["cfriction"][i0])
        visc = float(self.dissipated["viscous"][i1] - self.dissipated["viscous"][i0])
        k = int(np.argmax(ff))
        y_td = float(self.hip_height(t_td)[0])
        down, up = self.moves[0], self.moves[1]
        return ContactTruth(
            t_touch_down_s=t_td,
            t_mid_stance_s=down.t1,
            t_end_s=t_end,
            lifted_off=t_lo is not None,
            touch_down_speed_mps=float(-down.velocity(np.array([t_td]))[0]),
            lift_off_speed_mps=(
                float(up.velocity(np.array([t_lo]))[0]) if t_lo is not None else None
            ),
            hip_at_touch_down_m=y_td,
            max_compression_m=y_td - down.y1,
            peak_force_n=float(ff[k]),
            t_peak_force_s=float(tt[k]),
            e_cfriction_j=cf,
            e_viscous_j=visc,
            e_impact_j=0.0,
            e_loop_j=loop if t_lo is not None else None,
        )


class _HeldLeg:
    """The forces of a leg the hand holds by the slider (quasi-static): the
    knee's spring, friction and damper, and the foot's weight on its pad.

    The pad's damping is left out: at hand speed the pad compresses at about
    2 mm/s, where its Hunt-Crossley term (a d', a few tenths of a percent of
    the pad's force) would work about 0.1 mJ in a slow press.
    """

    def __init__(self, leg: Leg, damper: Damper, effects: BenchEffects) -> None:
        self.leg = leg
        self.dyn = LegDynamics(leg, damper, effects.replace(foot_mass_kg=0.0))
        self.mf_g = effects.foot_mass_kg * leg.gravity_mps2
        self.compliance = 1.0 / effects.pad_stiffness_npm if effects.foot_mass_kg > 0.0 else 0.0
        self.kp = 1.0 / self.compliance if self.compliance else math.inf
        self.l0 = self.dyn.l0

    def leg_force(self, y: np.ndarray, v: np.ndarray, flex: bool) -> tuple[np.ndarray, ...]:
        """(leg force, Coulomb power, viscous power) at leg length y moving at v.

        A damper with a return spring keeps its cable taut while the knee
        extends as long as the spring's force exceeds the seal's and the
        flow's (the tension stays > 0); without one the cable is slack."""
        leg, dyn = self.leg, self.dyn
        beta = leg.knee_angle(y)
        lever = leg.lever(y)
        tau_s = leg.spring_torsion_nm * (leg.beta0 - beta)
        phi = -lever * v
        tau_v = phi * (dyn.kv1 + dyn.kv2 * np.abs(phi))
        if dyn.returns:
            x = leg.beta0 - beta
            tau_r = np.where(x > 0.0, dyn.r0 * np.minimum(x / dyn.x_up, 1.0) + dyn.r1 * x, 0.0)
        if flex:
            tau = tau_s + dyn.cf + dyn.dc + tau_v
            if dyn.returns:
                tau = tau + tau_r
            return lever * tau, (dyn.cf + dyn.dc) * phi, tau_v * phi
        if not dyn.returns:
            return lever * (tau_s - dyn.cf), -dyn.cf * phi, np.zeros_like(phi)
        tension = np.maximum(tau_r - dyn.dc + tau_v, 0.0)
        taut = tension > 0.0
        return (
            lever * (tau_s - dyn.cf + tension),
            -(dyn.cf + dyn.dc * taut) * phi,
            np.where(taut, tau_v * phi, 0.0),
        )

    def slip_force(self, length: float, flex: bool) -> float:
        """Ground force at which a standing knee of ``length`` starts to slip."""
        return float(self.leg_force(np.array([length]), np.array([0.0]), flex)[0][0]) + self.mf_g

    def on_pad(
        self, y: np.ndarray, v: np.ndarray, flex: bool
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """Leg length and leg force of a hip at y moving at v with the foot on
        its pad: y = l - (F_leg(l, l') + m_f g) / k_pad (Newton)."""
        if self.compliance == 0.0:
            return y, self.leg_force(y, v, flex)
        compliance, mf_g, l0 = self.compliance, self.mf_g, self.l0
        length = y.copy()
        v_len = v.copy()
        h = 1e-7
        for _ in range(50):
            f = self.leg_force(length, v_len, flex)[0]
            slope = (self.leg_force(length + h, v_len, flex)[0] - f) / h  # dF/dl <= 0
            gain = 1.0 - compliance * slope  # dy/dl
            step = (length - compliance * np.maximum(f + mf_g, 0.0) - y) / gain
            length = np.minimum(length - step, l0 * (1 - 1e-12))
            v_len = v / gain
            if np.max(np.abs(step)) < 1e-13:
                break
        return length, self.leg_force(length, v_len, flex)

    def lift_off_length(self) -> float:
        """Leg length at which an extending leg's ground force reaches zero."""

        def net(length: float) -> float:
            return self.slip_force(length, False)

        top = self.l0 * (1 - 1e-12)
        if net(top) > 0.0:
            return self.l0
        return float(brentq(net, 0.3 * self.l0, top, xtol=1e-13))


class _Track:
    """The grid of a hand motion, segment by segment: times, hip, force, and the
    cumulative friction and damper work."""

    def __init__(self, held: _HeldLeg) -> None:
        self.held = held
        self.t: list[np.ndarray] = []
        self.hip: list[np.ndarray] = []
        self.force: list[np.ndarray] = []
        self.w_c: list[np.ndarray] = []
        self.w_v: list[np.ndarray] = []
        self._w_total = [0.0, 0.0]

    def segment(
        self, a: float, b: float, move: Move, kind: str, *, l_stuck: float, flexing: bool
    ) -> float:
        """Add the grid of [a, b] (kind air, stick or slip); the leg length at b."""
        held = self.held
        n = max(2, math.ceil((b - a) / HAND_GRID_S) + 1)
        tt = np.linspace(a, b, n)
        yy = move.position(tt)
        if kind == "slip":
            ll, (f_leg, p_c, p_v) = held.on_pad(yy, move.velocity(tt), flexing)
            ff = np.maximum(f_leg + held.mf_g, 0.0)
            length = float(ll[-1])
        else:  # the knee does not move: no friction or damper work
            p_c = p_v = np.zeros(n)
            ff = np.maximum(held.kp * (l_stuck - yy), 0.0) if kind == "stick" else np.zeros(n)
            length = l_stuck
        for acc, p, i in ((self.w_c, p_c, 0), (self.w_v, p_v, 1)):
            cum = self._w_total[i] + _cumulative(tt, p)
            acc.append(cum)
            self._w_total[i] = float(cum[-1])
        self.t.append(tt)
        self.hip.append(yy)
        self.force.append(ff)
        return length


@dataclass
class _Knee:
    """Where the held leg is: its length, on the plate or not, standing in its
    friction band or not, and the direction of its last slip."""

    length: float
    contact: bool
    stuck: bool
    flexing: bool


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
    compression. Knee friction holds the leg's length when the foot leaves
    the plate.
    """
    held = _HeldLeg(leg, damper, effects)
    dyn = held.dyn
    moves = []
    t = t0
    y = hip_m
    for target in targets:
        move = Move(t, y, target, speed_mps, ramp_s)
        moves.append(move)
        t, y = move.t1, target
    knee = knee_length_m
    if not on_plate and dyn.spring_torque(knee) > dyn.cf:
        # a leg caught in flight with the knee still moving: the spring opens
        # the hanging knee until friction holds it
        knee = float(brentq(lambda x: dyn.spring_torque(x) - dyn.cf, knee, held.l0, xtol=1e-13))
    state = _Knee(knee, on_plate, on_plate and held.compliance > 0.0, flexing)
    track = _Track(held)
    events: list[tuple[float, str]] = []
    for move in moves:
        if move.duration_s > 0.0:
            _walk(held, track, move, state, events)
    if not track.t:
        tt = np.array([t0, t0])
        return HandMotion(tt, np.full(2, hip_m), np.zeros(2), [], state.length, state.contact,
                          state.flexing, [],
                          {"cfriction": np.zeros(2), "viscous": np.zeros(2)})  # fmt: skip
    return HandMotion(
        t=np.concatenate(track.t),
        hip=np.concatenate(track.hip),
        force=np.concatenate(track.force),
        moves=moves,
        knee_length_m=min(state.length, held.l0),
        on_plate=state.contact,
        flexing=state.flexing,
        events=events,
        dissipated={"cfriction": np.concatenate(track.w_c), "viscous": np.concatenate(track.w_v)},
    )


def _walk(
    held: _HeldLeg, track: _Track, move: Move, knee: _Knee, events: list[tuple[float, str]]
) -> None:
    """Follow one move: the foot lands, the knee sticks on the pad until the
    pad's force reaches the friction band's edge for the move's direction
    (on a rigid plate that takes no hip travel), slips, and the foot leaves
    when the force of an extending leg reaches zero."""
    down = move.y1 < move.y0
    knee.flexing = down
    t_cur, y_cur = move.t0, move.y0
    pad = held.compliance > 0.0
    if knee.contact and pad:
        knee.stuck = True

    def segment(b: float, kind: str) -> float:
        return track.segment(t_cur, b, move, kind, l_stuck=knee.length, flexing=knee.flexing)

    while True:
        if not knee.contact:
            if down and move.y1 < knee.length <= y_cur:
                t_c = _time_at(move, knee.length)
                segment(t_c, "air")
                events.append((t_c, "contact"))
                knee.contact, knee.stuck = True, pad
                t_cur, y_cur = t_c, knee.length
                continue
            segment(move.t1, "air")
            return
        if knee.stuck:
            f_slip = held.slip_force(knee.length, knee.flexing)
            if not down and f_slip <= 0.0:
                # the force reaches zero before the knee slips: the foot leaves stuck
                if _ahead(move, y_cur, knee.length) or knee.length == move.y1:
                    t_c = _time_at(move, knee.length)
                    segment(t_c, "stick")
                    events.append((t_c, "release"))
                    knee.contact = knee.stuck = False
                    t_cur, y_cur = t_c, knee.length
                    continue
                segment(move.t1, "stick")
                return
            y_slip = knee.length - f_slip / held.kp
            if _ahead(move, y_cur, y_slip):
                t_c = _time_at(move, y_slip)
                segment(t_c, "stick")
                t_cur, y_cur = t_c, y_slip
                knee.stuck = False
                continue
            if (y_slip <= move.y1) if down else (y_slip >= move.y1):
                segment(move.t1, "stick")  # still stuck at the end
                return
            knee.stuck = False  # the pad force is past the band already: it slips now
            continue
        if not down:
            l_lo = held.lift_off_length()
            if _ahead(move, y_cur, l_lo) or l_lo == move.y1:
                t_c = _time_at(move, l_lo)
                segment(t_c, "slip")
                events.append((t_c, "release"))
                knee.contact = False
                knee.length = l_lo
                t_cur, y_cur = t_c, l_lo
                continue
        knee.length = segment(move.t1, "slip")
        return


def _ahead(move: Move, y_from: float, y: float) -> bool:
    """Whether the move passes height y after y_from (and before its end)."""
    if move.y1 < move.y0:
        return move.y1 < y < y_from
    return y_from < y < move.y1


def _time_at(move: Move, y: float) -> float:
    return float(brentq(lambda t: float(move.position(np.array([t]))[0]) - y, move.t0, move.t1,
                        xtol=1e-13))  # fmt: skip


def _cumulative(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Cumulative trapezoid integral of p(t), starting at 0."""
    out = np.zeros(len(t))
    out[1:] = np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))
    return out
