"""A free fall of the leg on the bench: release, contacts and bounces, until it rests.

:func:`simulate_fall` integrates the two-body leg (:mod:`legdrop_sim.dynamics`)
with solve_ivp as phases that end on events (pad contact and release, the
knee reaching or leaving its stop, the knee standing still, slip), so that
every switch of the right-hand side lies on a phase boundary. Dissipated
energy is carried in states, one per part: Coulomb friction (joint friction
and Coulomb damper), viscous damper, pad, stop; and the work-loop integral
-F dy_hip. :meth:`Fall.first_contact` gives the true figures of the first
contact (:class:`legdrop_sim.truth.ContactTruth`).

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legdrop_sim.drop import Damper
from legdrop_sim.dynamics import (
    EXT,
    FLEX,
    N_STATES,
    OPEN,
    STICK,
    V_FOOT,
    V_HIP,
    W_COULOMB,
    W_LOOP,
    W_PAD,
    W_STOP,
    W_VISCOUS,
    Y_FOOT,
    Y_HIP,
    LegDynamics,
)
from legdrop_sim.effects import BenchEffects, BenchError
from legdrop_sim.leg import Leg
from legdrop_sim.piecewise import IntegrationError, Phase, Phases, integrate_phase
from legdrop_sim.truth import ContactTruth

#: Longest free fall followed, release to rest (s).
MAX_FALL_S = 20.0
#: Most phases in one fall (a guard against chatter).
MAX_PHASES = 20000


@dataclass(frozen=True)
class FallEvent:
    t: float
    kind: str  # contact, release, apex, bottom, rest, ...
    state: tuple[float, ...]


@dataclass
class Fall:
    """A free fall from release to rest, with dense states for any time in it.

    Each phase's ``kind`` is its (knee mode, foot in contact)."""

    dynamics: LegDynamics
    phases: Phases
    events: list[FallEvent]
    t_release_s: float
    t_end_s: float
    settled: bool
    final_state: np.ndarray
    final_mode: int
    final_contact: bool

    def _clipped(self, t: np.ndarray | float) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        return np.clip(t, self.t_release_s, self.t_end_s)

    def states(self, t: np.ndarray | float) -> np.ndarray:
        """States (9 x n) at times ``t`` within the fall (clipped to its span)."""
        t = self._clipped(t)
        out = np.empty((N_STATES, len(t)))
        for phase, mask in self.phases.groups(t):
            out[:, mask] = phase.sol(t[mask])
        return out

    def hip_height(self, t: np.ndarray | float) -> np.ndarray:
        return self.states(t)[Y_HIP]

    def force(self, t: np.ndarray | float) -> np.ndarray:
        """True vertical ground reaction force at ``t``."""
        t = self._clipped(t)
        out = np.empty(len(t))
        for phase, mask in self.phases.groups(t):
            mode, contact = phase.kind
            out[mask] = self.dynamics.ground_force_array(mode, contact, phase.sol(t[mask]))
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
            [p.t0 for p in self.phases if t_td <= p.t0 <= t_end],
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
    dyn = LegDynamics(leg, damper, effects)
    state, mode, contact = _release(dyn, hip_height_m, knee_length_m)
    t = t_release_s
    t_stop = t_release_s + max_fall_s
    phases: list[Phase] = []
    events: list[FallEvent] = []
    settled = False
    step: float | None = None

    while t < t_stop:
        if len(phases) >= MAX_PHASES:
            raise BenchError(f"bench: more than {MAX_PHASES} phases in one fall (chatter)")
        # start each phase at the step size the last one ended with, not from scratch
        hint = {} if step is None else {"first_step": min(step, t_stop - t)}
        try:
            run = integrate_phase(
                dyn.rhs(mode, contact), t, t_stop, state, dyn.events(mode, contact),
                method=method, rtol=rtol, atol=atol, dense_output=True, **hint,
            )  # fmt: skip
        except IntegrationError as exc:
            raise BenchError(f"bench: the integrator failed: {exc}") from None
        if len(run.sol.t) > 3:
            step = float(np.max(np.diff(run.sol.t[-4:-1])))
        phases.append(Phase(t, run.t_end, run.dense, (mode, contact)))
        for c in run.crossings:
            events.append(FallEvent(c.t, c.name, tuple(float(x) for x in c.state)))
        state = run.y_end
        t = run.t_end
        if run.fired is None:
            break  # reached the time limit
        before = mode
        mode, contact, settled = _switch(
            dyn, run.fired, t, state, mode=mode, contact=contact, events=events
        )
        if dyn.returns and (before == EXT) != (mode == EXT):
            # the cable goes slack (the return spring's energy is lost to the
            # leg) or taut again (the damper caught up with the knee)
            lost = dyn.return_energy(state[Y_HIP] - state[Y_FOOT])
            state[W_VISCOUS] += lost if mode == EXT else -lost
        if settled:
            break
        if run.fired == "contact":
            # The foot meets its pad: the step size of the flight before is
            # far too long for the pad's stiffness (its trial step overflows
            # and is rejected); let the integrator choose the first step.
            step = None
    events.sort(key=lambda e: e.t)
    return Fall(
        dynamics=dyn,
        phases=Phases(phases, boundary="earlier"),
        events=events,
        t_release_s=t_release_s,
        t_end_s=t,
        settled=settled,
        final_state=state,
        final_mode=mode,
        final_contact=contact,
    )


def _release(
    dyn: LegDynamics, hip_height_m: float, knee_length_m: float | None
) -> tuple[np.ndarray, int, bool]:
    """The state, knee mode and contact of the leg released at rest."""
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
    return state, OPEN if knee >= l0 else STICK, foot <= 0.0 and dyn.rigid


def _switch(
    dyn: LegDynamics,
    fired: str,
    t: float,
    state: np.ndarray,
    *,
    mode: int,
    contact: bool,
    events: list[FallEvent],
) -> tuple[int, bool, bool]:
    """The knee mode and foot contact after event ``fired`` at ``t`` (``state`` is
    set onto the new phase in place, the event recorded); and whether the
    leg has come to rest."""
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
            mode = OPEN if fired == "release_l0" or state[Y_HIP] >= dyn.l0 else STICK
    elif fired == "flex":
        mode = FLEX
    elif fired == "stop":
        mode = OPEN
    elif fired == "slip_flex":
        mode = FLEX
    elif fired == "slip_ext":
        mode = dyn.extension_mode(state[Y_HIP] - state[Y_FOOT])
    elif fired == "slack":
        mode = EXT
    elif fired == "standstill":
        if dyn.rigid:
            state[V_HIP] = 0.0
            new = dyn.standstill_mode(state, True, mode)
            if new == STICK:
                events.append(FallEvent(t, "standstill", tuple(state)))
                events.append(FallEvent(t, "rest", tuple(state)))
                return STICK, contact, True
        else:
            v = (dyn.mh * state[V_HIP] + dyn.mf * state[V_FOOT]) / dyn.m
            new = dyn.standstill_mode(state, contact, mode)
            if new == STICK:
                state[V_HIP] = state[V_FOOT] = v
        mode = new
    elif fired == "rest":
        events.append(FallEvent(t, "rest", tuple(state)))
        return mode, contact, True
    events.append(FallEvent(t, record, tuple(state)))
    return mode, contact, False
