"""The damper alone, dropped onto the force plate (DESIGN.md 2, isolated damper).

The damper's body (mass ``mass_kg``, the encoder follows it) falls with its
piston rod pointing down; the rod's tip meets the plate. Between the body
and the plate, in series:

- the contact compliance (``contact_stiffness_npm``): rod, plate and seals
  as one linear spring, compression s >= 0, force F = k_s s (never pulling:
  the tip leaves the plate at s = 0). The plate measures F;
- the damper (stroke d, compression positive, massless piston): the viscous
  law of the bench (:class:`legdrop_sim.bench.OrificeLaw`, linear or
  orifice) plus the seal's Coulomb friction ``coulomb_n``, with true
  stick: the piston stands while the force it carries lies in the friction
  band. The damper has no return spring: after the impact the body's
  weight pushes the piston on at the creep speed law^-1(m g - f_c) until it
  bottoms at ``stroke_m`` on an end stop, a spring ``stop_stiffness_npm``
  and a damper ``stop_damping_nspm`` inside the damper, in parallel with it,
  which stop the body ringing on the contact spring.

With the massless piston the force through the chain is F = k_s s, and the
piston speed follows from it algebraically: law(u) + f_c sign(u) + stop(d,
u) = F. The states are the body's fall x (from release, down positive) and
speed v, the stroke d, and the energy dissipated by each part (viscous,
Coulomb, end stop) as integrals of their power. The right-hand side is
continuous in the states; its kinks (contact, the friction band's edges,
the stop) are events, so each phase is integrated on its own (solve_ivp,
DOP853, tight tolerances), and the books balance (:attr:`DamperDrop.energy_error_j`).

The truth kept per drop (:class:`DamperDropTruth`): the damping law's rate
(for the linear law its coefficient; for the orifice law, which has no
single rate, the slope of the least-squares line of the law's force against
the true piston speed, taken evenly in time over the true settling slope:
from the peak force until the force has fallen to 10 % of it, the window
:func:`legdrop_analysis.damper.fit_damper` aims at, though its 1 kHz
samples start later), the rate the body's speed sees through the
compliance (see :func:`apparent_rate_nspm`), the time from impact to peak
force, the peak force, and the energies.

:func:`simulate_damper_campaign` puts drops one after another through the
same sensor models, timeline and :class:`legdrop_sim.campaign.Campaign` as
leg drops, so that :func:`legdrop_sim.bag.write_bag` writes them to a bag
(condition setup ``damper_only``).

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from legdrop_daq.contract import Condition
from legdrop_sim.bench import OrificeLaw
from legdrop_sim.campaign import END_HOLD_S, Campaign, Timeline, _hold, _Span
from legdrop_sim.config import Setup, SimConfig
from legdrop_sim.drop import Damper
from legdrop_sim.sensors import EncoderSampler

#: Condition setup of isolated damper drops.
DAMPER_SETUP = "damper_only"
#: The settling slope ends where the force has fallen to this share of its peak
#: (the default of legdrop_analysis.damper.fit_damper).
SETTLING_END_FRACTION = 0.1

# state columns
X, V, D, W_VISCOUS, W_COULOMB, W_STOP = range(6)


class DamperDropError(ValueError):
    """A damper drop that cannot be simulated as asked (the message says why)."""


@dataclass(frozen=True)
class DamperBody:
    """The damper on its own (see the module doc). Defaults: a small hydraulic
    damper of 0.3 kg with the linear 91 N s/m of hydraulic_1214H and 1 N of
    seal friction; none of the other figures is a measurement:
    ``contact_stiffness_npm`` 1e7 N/m (a steel rod and a stiff plate; a load
    cell that gives 0.1 mm at 100 N would be 1e6), a 10 mm stroke, and an end
    stop of 2e5 N/m damped at a damping ratio of 0.5 on the body's mass."""

    mass_kg: float = 0.3
    law: OrificeLaw = field(default_factory=lambda: OrificeLaw(linear_nspm=91.0))
    coulomb_n: float = 1.0
    contact_stiffness_npm: float = 1.0e7
    stroke_m: float = 0.01
    stop_stiffness_npm: float = 2.0e5
    stop_damping_nspm: float = 2.0 * 0.5 * math.sqrt(2.0e5 * 0.3)
    gravity_mps2: float = 9.81

    def __post_init__(self) -> None:
        for name in (
            "mass_kg",
            "coulomb_n",
            "contact_stiffness_npm",
            "stroke_m",
            "stop_stiffness_npm",
            "stop_damping_nspm",
            "gravity_mps2",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise DamperDropError(f"damper body: {name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0.0:
                raise DamperDropError(
                    f"damper body: {name} must be a finite number >= 0, got {value!r}"
                )
        for name in ("mass_kg", "contact_stiffness_npm", "stroke_m"):
            if getattr(self, name) <= 0.0:
                raise DamperDropError(f"damper body: {name} must be > 0")
        if self.law.linear_nspm < 0 or self.law.quadratic_nsspm2 < 0:
            raise DamperDropError("damper body: the damping law's coefficients must be >= 0")
        if self.law.linear_nspm == 0 and self.law.quadratic_nsspm2 == 0:
            raise DamperDropError("damper body: a damper needs a damping law (both parts are 0)")

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_mps2

    def piston_speed(self, force_n: float, d: float) -> tuple[float, float]:
        """(piston speed u, end-stop damping in action) when the chain carries
        ``force_n`` at stroke ``d``: law(u) + c_b u [d > stroke] + f_c sign(u)
        = F - k_b (d - stroke)+, u = 0 inside the friction band."""
        over = d - self.stroke_m
        c_b = self.stop_damping_nspm if over > 0.0 else 0.0
        r = force_n - (self.stop_stiffness_npm * over if over > 0.0 else 0.0)
        if r > self.coulomb_n:
            net = r - self.coulomb_n
        elif r < -self.coulomb_n:
            net = r + self.coulomb_n
        else:
            return 0.0, c_b
        a = self.law.linear_nspm + c_b
        q = self.law.quadratic_nsspm2
        mag = abs(net)
        u = mag / a if q == 0.0 else 2.0 * mag / (a + math.sqrt(a * a + 4.0 * q * mag))
        return math.copysign(u, net), c_b


def apparent_rate_nspm(body: DamperBody) -> float:
    """The rate a fit of plate force against the *body's* speed finds on the
    settling slope of a linear damper (no Coulomb part needed: it only moves
    the line's intercept).

    The encoder follows the body, whose speed is the piston's plus the
    compliance's rate, v = u + F' / k_s. Away from touch-down the motion is
    the slow root r of m s^2 + (m k_s / c) s + k_s = 0 (mass, spring k_s in
    series with damper c), on which F = -m v' = -m r v: the slope is
    -m r = c (1 + c^2 / (m k_s) + ...), which tends to c as k_s grows."""
    c = body.law.linear_nspm
    if body.law.quadratic_nsspm2 != 0.0:
        raise DamperDropError("apparent_rate_nspm is for a linear damper")
    k, m = body.contact_stiffness_npm, body.mass_kg
    b = k / c
    disc = b * b - 4.0 * k / m
    if disc <= 0.0:
        raise DamperDropError(
            "the body rings on the contact spring (underdamped): no settling slope"
        )
    slow = (-b + math.sqrt(disc)) / 2.0
    return -m * slow


@dataclass(frozen=True)
class DamperDropTruth:
    """The true figures of one damper drop (first contact to rest).

    Times are campaign (or drop) seconds. ``rate_nspm``: the damping law's
    rate (module doc); ``apparent_rate_nspm``: what the body's speed sees
    through the compliance (linear law only, else None). Energies, joules:
    ``e_viscous_j``, ``e_cfriction_j`` (seal), ``e_stop_j`` (end stop) over
    the whole contact from touch-down to the end of the simulation;
    ``e_dissipated_j`` their sum; ``e_settling_j`` dissipated from
    touch-down until the force has fallen to 10 % of its peak.
    """

    trial: int
    setup: str
    mass_kg: float
    height_m: float
    e_total_j: float  # m g h at release
    t_start_s: float
    t_touch_down_s: float
    touch_down_speed_mps: float
    t_peak_force_s: float
    time_to_peak_s: float
    peak_force_n: float
    t_settled_s: float  # force down to 10 % of its peak
    rate_nspm: float
    apparent_rate_nspm: float | None
    coulomb_n: float
    t_bottom_s: float | None  # the piston reached the end of its stroke
    t_rest_s: float
    e_viscous_j: float
    e_cfriction_j: float
    e_stop_j: float
    e_dissipated_j: float
    e_settling_j: float
    energy_error_j: float
    t_end_s: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class _Phase:
    t0: float
    t1: float
    sol: Any


class DamperDrop:
    """One simulated drop (:func:`simulate_damper_drop`), times from release at
    ``t_release_s``; the body's height above its height at touch-down is
    ``height(t)``, the plate force ``force(t)``."""

    def __init__(
        self, body: DamperBody, height_m: float, t_release_s: float, phases: list[_Phase],
        events: list[tuple[float, str]],
    ) -> None:  # fmt: skip
        self.body = body
        self.height_m = height_m
        self.t_release_s = t_release_s
        self.phases = phases
        self.events = events
        self._starts = np.array([p.t0 for p in phases])

    @property
    def t_end_s(self) -> float:
        return self.phases[-1].t1

    def states(self, t: np.ndarray | float) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        out = np.empty((len(t), 6))
        idx = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, len(self.phases) - 1)
        for k in np.unique(idx):
            mask = idx == k
            p = self.phases[k]
            out[mask] = p.sol(np.clip(t[mask], p.t0, p.t1)).T
        return out

    def contact_compression(self, s: np.ndarray) -> np.ndarray:
        return np.maximum(s[:, X] - self.height_m - s[:, D], 0.0)

    def height(self, t: np.ndarray | float) -> np.ndarray:
        """The body's height (m), zero where it was at touch-down."""
        return self.height_m - self.states(t)[:, X]

    def force(self, t: np.ndarray | float) -> np.ndarray:
        """The plate force (N)."""
        return self.body.contact_stiffness_npm * self.contact_compression(self.states(t))

    def stored_j(self, s: np.ndarray) -> np.ndarray:
        b = self.body
        over = np.maximum(s[:, D] - b.stroke_m, 0.0)
        return (
            0.5 * b.contact_stiffness_npm * self.contact_compression(s) ** 2
            + 0.5 * b.stop_stiffness_npm * over**2
        )

    def mechanical_j(self, s: np.ndarray) -> np.ndarray:
        """Kinetic + potential (from release) + stored elastic energy."""
        b = self.body
        return 0.5 * b.mass_kg * s[:, V] ** 2 - b.weight_n * s[:, X] + self.stored_j(s)

    def dissipated_j(self, s: np.ndarray) -> np.ndarray:
        return s[:, W_VISCOUS] + s[:, W_COULOMB] + s[:, W_STOP]

    def work_on_plate_j(self, t: float) -> float:
        """Integral of F dx (the body's compression) from release to ``t``, by the
        body's energy balance: m g x - m v^2 / 2 (released at rest)."""
        s = self.states(t)
        return float(self.body.weight_n * s[0, X] - 0.5 * self.body.mass_kg * s[0, V] ** 2)

    @property
    def energy_error_j(self) -> float:
        """Largest violation of mechanical + dissipated = 0 over the drop."""
        worst = 0.0
        for p in self.phases:
            tt = np.linspace(p.t0, p.t1, 50)
            s = self.states(tt)
            worst = max(worst, float(np.max(np.abs(self.mechanical_j(s) + self.dissipated_j(s)))))
        return worst

    def event_time(self, kind: str) -> float | None:
        return next((t for t, k in self.events if k == kind), None)

    def truth(self, trial: int = 1, setup: str = DAMPER_SETUP) -> DamperDropTruth:
        b = self.body
        t_td = self.event_time("contact")
        t_pk = self.event_time("peak")
        if t_td is None or t_pk is None:
            raise DamperDropError("the damper never reached the plate")
        f_pk = float(self.force(t_pk)[0])
        t_set = self._settled_time(t_pk, f_pk)
        # the law's rate over the settling slope, evenly in time
        tt = np.linspace(t_pk, t_set, 2001)
        s = self.states(tt)
        f = b.contact_stiffness_npm * self.contact_compression(s)
        u = np.array([b.piston_speed(fi, di)[0] for fi, di in zip(f, s[:, D], strict=True)])
        law = np.asarray(b.law.force(u))
        a = np.column_stack((u, np.ones_like(u)))
        (rate, _), *_ = np.linalg.lstsq(a, law, rcond=None)
        if b.law.quadratic_nsspm2 == 0.0:
            rate = b.law.linear_nspm  # exactly (the fit above gives it to rounding)
            apparent: float | None = apparent_rate_nspm(b)
        else:
            apparent = None
        end = self.states(self.t_end_s)
        s_td = self.states(t_td)
        s_set = self.states(t_set)
        return DamperDropTruth(
            trial=trial,
            setup=setup,
            mass_kg=b.mass_kg,
            height_m=self.height_m,
            e_total_j=b.weight_n * self.height_m,
            t_start_s=self.t_release_s,
            t_touch_down_s=t_td,
            touch_down_speed_mps=float(s_td[0, V]),
            t_peak_force_s=t_pk,
            time_to_peak_s=t_pk - t_td,
            peak_force_n=f_pk,
            t_settled_s=float(t_set),
            rate_nspm=float(rate),
            apparent_rate_nspm=apparent,
            coulomb_n=b.coulomb_n,
            t_bottom_s=self.event_time("bottom"),
            t_rest_s=self.t_end_s,
            e_viscous_j=float(end[0, W_VISCOUS]),
            e_cfriction_j=float(end[0, W_COULOMB]),
            e_stop_j=float(end[0, W_STOP]),
            e_dissipated_j=float(self.dissipated_j(end)[0]),
            e_settling_j=float(self.dissipated_j(s_set)[0]),
            energy_error_j=self.energy_error_j,
            t_end_s=self.t_end_s,
        )

    def _settled_time(self, t_pk: float, f_pk: float) -> float:
        target = SETTLING_END_FRACTION * f_pk
        grid = np.linspace(t_pk, min(self.t_end_s, t_pk + 1.0), 200001)
        below = np.flatnonzero(self.force(grid) < target)
        if not len(below):
            raise DamperDropError("the force never fell to 10 % of its peak")
        k = int(below[0])
        lo, hi = grid[k - 1], grid[k]
        for _ in range(60):  # bisection on the dense output
            mid = 0.5 * (lo + hi)
            if self.force(mid)[0] < target:
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi)


def simulate_damper_drop(
    body: DamperBody,
    height_m: float,
    *,
    t_release_s: float = 0.0,
    settle_s: float = 0.2,
    max_contact_s: float = 5.0,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "DOP853",
) -> DamperDrop:
    """Release the damper with its rod's tip ``height_m`` above the plate and
    follow it until ``settle_s`` after its piston bottomed on the end stop or
    stuck in its seal's friction (it rings down on the stop meanwhile), or
    ``max_contact_s`` after touch-down."""
    if not (isinstance(height_m, (int, float)) and math.isfinite(height_m) and height_m > 0):
        raise DamperDropError(f"a damper drop needs a height > 0 m, got {height_m!r}")
    b = body
    k_s, m, g, fc = b.contact_stiffness_npm, b.mass_kg, b.gravity_mps2, b.coulomb_n

    c1, c2 = b.law.linear_nspm, b.law.quadratic_nsspm2
    stroke, k_b, c_stop = b.stroke_m, b.stop_stiffness_npm, b.stop_damping_nspm

    def force(s: np.ndarray) -> float:
        return k_s * max(s[X] - height_m - s[D], 0.0)

    def rhs(_t: float, s: np.ndarray) -> list[float]:
        # (DamperBody.piston_speed inlined: this runs some 1e5 times a drop)
        d = s[D]
        f = k_s * (s[X] - height_m - d)
        f = max(f, 0.0)
        over = d - stroke
        if over > 0.0:
            c_b, r = c_stop, f - k_b * over
        else:
            c_b, r = 0.0, f
        if r > fc:
            net = r - fc
        elif r < -fc:
            net = r + fc
        else:
            net = 0.0
        a = c1 + c_b
        mag = abs(net)
        u = mag / a if c2 == 0.0 else 2.0 * mag / (a + math.sqrt(a * a + 4.0 * c2 * mag))
        if net < 0.0:
            u = -u
        au = abs(u)
        return [s[V], g - f / m, u, u * u * (c1 + c2 * au), fc * au, c_b * u * u]

    # events: each a kink of the right-hand side, or a moment to keep
    def contact(_t: float, s: np.ndarray) -> float:
        return s[X] - height_m - s[D]

    def band_high(_t: float, s: np.ndarray) -> float:
        return _band_force(s) - fc

    def band_low(_t: float, s: np.ndarray) -> float:
        return _band_force(s) + fc

    def _band_force(s: np.ndarray) -> float:
        over = s[D] - b.stroke_m
        return force(s) - (b.stop_stiffness_npm * over if over > 0.0 else 0.0)

    def bottom(_t: float, s: np.ndarray) -> float:
        return s[D] - b.stroke_m

    def peak(_t: float, s: np.ndarray) -> float:  # F' = k_s (v - u) in contact
        if s[X] - height_m - s[D] <= 0.0:
            return 1.0
        return s[V] - b.piston_speed(force(s), s[D])[0]

    kinks = [contact, band_high, band_low, bottom]
    names = ["contact", "band_high", "band_low", "bottom", "peak"]
    peak.terminal = False  # type: ignore[attr-defined]
    peak.direction = -1.0  # type: ignore[attr-defined]

    # free fall in closed form to touch-down
    t_fall = math.sqrt(2.0 * height_m / g)
    t0 = t_release_s
    t_td = t0 + t_fall
    phases = [_Phase(t0, t_td, _FreeFall(t0, g))]
    events: list[tuple[float, str]] = [(t_td, "contact")]
    state = np.array([height_m, g * t_fall, 0.0, 0.0, 0.0, 0.0])
    t, t_stop = t_td, t_td + max_contact_s
    peak_found = False
    fired: tuple[int, float] | None = (0, 1.0)  # contact, crossed upwards
    for _ in range(10000):
        if t >= t_stop - 1e-12:
            break
        # Each kink is watched in the direction that leaves the region the
        # state is in; the one that just fired sits on its zero, so it is
        # watched in the other direction (it must cross back).
        watch = []
        for i, fn in enumerate(kinks):
            value = fn(t, state)
            if fired is not None and fired[0] == i:
                direction = -fired[1]
            else:
                direction = -1.0 if value > 0.0 else 1.0
            watch.append(_event(fn, direction))
        sol = solve_ivp(
            rhs, (t, t_stop), state, method=method, rtol=rtol, atol=atol,
            dense_output=True, events=watch if peak_found else [*watch, peak],
        )  # fmt: skip
        if sol.status < 0:
            raise DamperDropError(f"the integration failed: {sol.message}")
        if not peak_found and len(sol.t_events[-1]):
            events.append((float(sol.t_events[-1][0]), "peak"))  # the first: the peak force
            peak_found = True
        t_new = float(sol.t[-1])
        phases.append(_Phase(t, t_new, sol.sol))
        fired = None
        if sol.status == 1:
            i = next(i for i, te in enumerate(sol.t_events[: len(watch)]) if len(te))
            events.append((t_new, names[i]))
            fired = (i, watch[i].direction)
            stuck = names[i] == "band_high" and fired[1] < 0 and peak_found
            if names[i] == "bottom" or stuck:
                t_stop = min(t_stop, t_new + settle_s)
        t, state = t_new, sol.y[:, -1].copy()
    else:
        raise DamperDropError("more than 10000 phases in one damper drop (chatter at a kink?)")
    events.sort()
    return DamperDrop(body, float(height_m), t_release_s, phases, events)


def _event(fn: Any, direction: float) -> Any:
    def event(t: float, s: np.ndarray) -> float:
        return fn(t, s)

    event.terminal = True  # type: ignore[attr-defined]
    event.direction = direction  # type: ignore[attr-defined]
    return event


class _FreeFall:
    def __init__(self, t0: float, g: float) -> None:
        self.t0, self.g = t0, g

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        tau = np.atleast_1d(np.asarray(t, dtype=np.float64)) - self.t0
        out = np.zeros((6, len(tau)))
        out[X] = 0.5 * self.g * tau**2
        out[V] = self.g * tau
        return out if np.ndim(t) else out[:, 0]


# -- campaigns: drops one after another, through the sensor models ----------


def _move(t0: float, y0: float, y1: float, speed: float) -> tuple[float, Any]:
    """A hand move from y0 to y1 starting at t0, smooth (half a cosine), at
    most ``speed``; (end time, height function)."""
    dur = max(abs(y1 - y0) * math.pi / (2.0 * speed), 1e-3)

    def hip(t: np.ndarray) -> np.ndarray:
        tau = np.clip((np.asarray(t) - t0) / dur, 0.0, 1.0)
        return y0 + (y1 - y0) * 0.5 * (1.0 - np.cos(math.pi * tau))

    return t0 + dur, hip


def damper_setup(body: DamperBody, name: str = DAMPER_SETUP) -> Setup:
    """The campaign's setup: ``name`` with the damper's rate at the reference
    speed and its Coulomb part (what the condition and the bag carry)."""
    law = body.law
    return Setup(
        name,
        Damper(viscous_nspm=law.linear_nspm + law.quadratic_nsspm2, coulomb_n=body.coulomb_n),
        "the damper alone, dropped onto the plate",
    )


def simulate_damper_campaign(
    body: DamperBody | None = None,
    trials: int = 3,
    height_m: float = 0.05,
    *,
    seed: int = 0,
    config: SimConfig | None = None,
    setup: str = DAMPER_SETUP,
) -> Campaign:
    """``trials`` drops of the damper alone from ``height_m`` (scattered by the
    config's ``height_jitter_m``), as a :class:`Campaign` whose ``drops`` are
    :class:`DamperDropTruth`.

    Each trial: the damper is held still for ``pause_s``, released, falls,
    strikes the plate, creeps to the end of its stroke and rests on the
    plate for the config's ``rest_s``; the hand then takes its weight (the
    force ramps to zero over ``hand_ramp_s`` while the springs that carried
    it relax), lifts it at ``lift_speed_mps`` to the next release height and
    pulls the rod out again (in the air, which the sensors do not see). The
    campaign ends with the damper held still for a second, on a batch
    boundary. The encoder reads the body's height (0 where it touched down),
    the force channel the plate force, with the config's sensor models.
    """
    body = body or DamperBody()
    cfg = config or SimConfig()
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise DamperDropError(f"trials must be a whole number >= 1, got {trials!r}")
    motion, enc_rng, force_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
    )
    timeline = Timeline()
    truths: list[DamperDropTruth] = []

    def release_height() -> float:
        return max(1e-4, height_m + float(motion.normal(0.0, cfg.height_jitter_m)))

    h = release_height()
    t = 0.0
    for trial in range(1, trials + 1):
        t_release = t + cfg.pause_s
        timeline.add(_hold(t, t_release, h, 0.0))
        drop = simulate_damper_drop(body, h, t_release_s=t_release)
        timeline.add(_Span(t_release, drop.t_end_s, drop.height, drop.force))
        end = drop.states(drop.t_end_s)
        y_end = float(drop.height(drop.t_end_s)[0])
        f_end = float(drop.force(drop.t_end_s)[0])
        t = drop.t_end_s + cfg.rest_s
        timeline.add(_hold(drop.t_end_s, t, y_end, f_end))
        # the hand takes the weight: contact spring and end stop relax (quasi-static)
        over = max(float(end[0, D]) - body.stroke_m, 0.0)
        rise = f_end / body.contact_stiffness_npm + max(
            over - body.coulomb_n / body.stop_stiffness_npm, 0.0
        )
        t_off = t + cfg.hand_ramp_s

        def unload_hip(tt: np.ndarray, t0=t, y0=y_end, dy=rise) -> np.ndarray:
            return y0 + dy * (np.asarray(tt) - t0) / cfg.hand_ramp_s

        def unload_force(tt: np.ndarray, t0=t, f0=f_end) -> np.ndarray:
            return f0 * (1.0 - (np.asarray(tt) - t0) / cfg.hand_ramp_s)

        timeline.add(_Span(t, t_off, unload_hip, unload_force))
        h_next = release_height() if trial < trials else h
        # heights are of the body, zero at touch-down; the rod is pulled out
        # again before the next drop, so its tip is h_next above the plate
        t_up, lift = _move(t_off, y_end + rise, h_next, cfg.lift_speed_mps)
        timeline.add(_Span(t_off, t_up, lift, lambda tt: np.zeros(len(tt))))
        truths.append(_with_end(drop.truth(trial, setup), t_up))
        t, h = t_up, h_next
    period = cfg.batch_period_s
    end_s = math.ceil((t + END_HOLD_S) / period - 1e-9) * period
    timeline.add(_hold(t, end_s, h, 0.0))
    encoder, force = _sample_streams(timeline, cfg, end_s, enc_rng, force_rng)
    condition = Condition(setup=setup, drop="free", mass_kg=body.mass_kg, height_m=height_m)
    return Campaign(
        condition=condition,
        setup=damper_setup(body, setup),
        config=cfg,
        seed=int(seed),
        drops=truths,  # type: ignore[arg-type]  # the same campaign, a damper's truth
        timeline=timeline,
        encoder=encoder,
        force=force,
        duration_s=end_s,
    )


def resampled(campaign: Campaign, config: SimConfig, seed: int = 0) -> Campaign:
    """The same drops (timeline and truth) read by the sensors of ``config``."""
    _, enc_rng, force_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
    )
    encoder, force = _sample_streams(
        campaign.timeline, config, campaign.duration_s, enc_rng, force_rng
    )
    return Campaign(
        condition=campaign.condition,
        setup=campaign.setup,
        config=config,
        seed=int(seed),
        drops=campaign.drops,
        timeline=campaign.timeline,
        encoder=encoder,
        force=force,
        duration_s=campaign.duration_s,
    )


def _with_end(truth: DamperDropTruth, t_end_s: float) -> DamperDropTruth:
    values = truth.to_dict()
    values["t_end_s"] = t_end_s
    return DamperDropTruth(**values)


def _sample_streams(
    timeline: Timeline,
    cfg: SimConfig,
    until_s: float,
    enc_rng: np.random.Generator,
    force_rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Both streams as the nodes publish them (N x 4, stamps from 0), sample i
    of a stream at i / rate, read by the config's sensor models."""
    sampler = EncoderSampler(cfg.encoder, enc_rng)
    out = []
    for stream, rate in (("encoder", cfg.encoder_rate_hz), ("force", cfg.force_rate_hz)):
        index = np.arange(0, math.ceil(until_s * rate - 1e-9), dtype=np.int64)
        t = index / rate
        if stream == "encoder":
            value, flags = sampler.read(timeline.hip_height, t)
        else:
            value, flags = cfg.force.read(timeline.ground_force(t), force_rng)
        table = np.empty((len(index), 4))
        table[:, 0], table[:, 1], table[:, 2], table[:, 3] = index, t, value, flags
        out.append(table)
    return out[0], out[1]
