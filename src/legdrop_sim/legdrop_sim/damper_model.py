"""The damper alone, dropped onto the force plate: its physics (DESIGN.md 2, isolated damper).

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
  band; and its return spring in parallel (``return_n`` at full extension
  plus ``return_npm`` per metre of stroke, 0 = none), which pushes the
  piston out against a top stop at d = 0. After the impact the body's
  weight pushes the piston on at the creep speed law^-1(m g - f_c - F_r)
  until it bottoms at ``stroke_m`` on an end stop, a spring
  ``stop_stiffness_npm`` and a damper ``stop_damping_nspm`` inside the
  damper, in parallel with it, which stop the body ringing on the contact
  spring; or, with a return spring stronger than the weight, the piston
  returns and the body rises back onto the top stop.

With the massless piston the force through the chain is F = k_s s, and the
piston speed follows from it algebraically: law(u) + f_c sign(u) + F_r(d) +
stop(d, u) = F. The states are the body's fall x (from release, down positive) and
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

Campaigns of such drops, through the sensor models, are in
:mod:`legdrop_sim.damper_campaign`.

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from legdrop_sim.drop import Damper
from legdrop_sim.effects import BenchEffects, OrificeLaw
from legdrop_sim.piecewise import Event, IntegrationError, Phase, Phases, integrate_phase

#: Condition setup of isolated damper drops.
DAMPER_SETUP = "damper_only"
#: The damper the paper characterised alone, at its medium orifice, and the
#: drop mass of that characterisation (DESIGN.md 2).
ISOLATED_DAMPER = ("hydraulic_1214H", "b")
ISOLATED_MASS_KG = 0.28
#: The settling slope ends where the force has fallen to this share of its peak
#: (the default of legdrop_analysis.damper.fit_damper).
SETTLING_END_FRACTION = 0.1

# state columns
X, V, D, W_VISCOUS, W_COULOMB, W_STOP = range(6)
#: A returning piston is put onto its top stop this close to it (m).
TOP_STOP_M = 1e-9


class DamperDropError(ValueError):
    """A damper drop that cannot be simulated as asked (the message says why)."""


@dataclass(frozen=True)
class DamperBody:
    """The damper on its own (see the module doc). Defaults: a generic small
    hydraulic damper of 0.3 kg, linear 91 N s/m, 1 N of seal friction and no
    return spring (the named setups' dampers come from :func:`damper_body`);
    none of the other figures is a measurement: ``contact_stiffness_npm``
    1e7 N/m (a steel rod and a stiff plate; a load cell that gives 0.1 mm at
    100 N would be 1e6), a 10 mm stroke, and an end stop of 2e5 N/m damped at
    a damping ratio of 0.5 on the body's mass."""

    mass_kg: float = 0.3
    law: OrificeLaw = field(default_factory=lambda: OrificeLaw(linear_nspm=91.0))
    coulomb_n: float = 1.0
    return_n: float = 0.0
    return_npm: float = 0.0
    contact_stiffness_npm: float = 1.0e7
    stroke_m: float = 0.01
    stop_stiffness_npm: float = 2.0e5
    stop_damping_nspm: float = 2.0 * 0.5 * math.sqrt(2.0e5 * 0.3)
    gravity_mps2: float = 9.81

    def __post_init__(self) -> None:
        for name in (
            "mass_kg",
            "coulomb_n",
            "return_n",
            "return_npm",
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

    def return_force(self, d: float) -> float:
        """The return spring's force (N) at stroke ``d``."""
        return self.return_n + self.return_npm * d

    def piston_speed(self, force_n: float, d: float) -> tuple[float, float]:
        """(piston speed u, end-stop damping in action) when the chain carries
        ``force_n`` at stroke ``d``: law(u) + c_b u [d > stroke] + f_c sign(u)
        = F - F_r(d) - k_b (d - stroke)+, u = 0 inside the friction band and
        on the top stop (d <= 0, pushed out)."""
        over = d - self.stroke_m
        c_b = self.stop_damping_nspm if over > 0.0 else 0.0
        r = force_n - self.return_force(d) - (self.stop_stiffness_npm * over if over > 0.0 else 0.0)
        if r > self.coulomb_n:
            net = r - self.coulomb_n
        elif r < -self.coulomb_n and d > 0.0:
            net = r + self.coulomb_n
        else:
            return 0.0, c_b
        a = self.law.linear_nspm + c_b
        q = self.law.quadratic_nsspm2
        mag = abs(net)
        u = mag / a if q == 0.0 else 2.0 * mag / (a + math.sqrt(a * a + 4.0 * q * mag))
        return math.copysign(u, net), c_b


def damper_body(
    damper: Damper, effects: BenchEffects, mass_kg: float = ISOLATED_MASS_KG
) -> DamperBody:
    """The body of a named setup's damper dropped alone: its viscous law on the
    bench (``effects``), seal friction and return spring; the contact, the
    stroke and the end stop of :class:`DamperBody`'s defaults."""
    return DamperBody(
        mass_kg=mass_kg,
        law=effects.damper_law(damper),
        coulomb_n=damper.coulomb_n,
        return_n=damper.return_n,
        return_npm=damper.return_npm,
        stop_damping_nspm=2.0 * 0.5 * math.sqrt(2.0e5 * mass_kg),
    )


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
    touch-down until the force has fallen to 10 % of its peak;
    ``e_loading_j`` the work done on the plate from touch-down to the deepest
    point, m v_TD^2 / 2 + m g c (what the analysis's energy balance
    measures; above e_dissipated_j by what the return spring holds there).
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
    e_loading_j: float
    energy_error_j: float
    t_end_s: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class DamperDrop:
    """One simulated drop (:func:`simulate_damper_drop`), times from release at
    ``t_release_s``; the body's height above its height at touch-down is
    ``height(t)``, the plate force ``force(t)``."""

    def __init__(
        self, body: DamperBody, height_m: float, t_release_s: float, phases: list[Phase],
        events: list[tuple[float, str]],
    ) -> None:  # fmt: skip
        self.body = body
        self.height_m = height_m
        self.t_release_s = t_release_s
        self.phases = Phases(phases, boundary="later")
        self.events = events

    @property
    def t_end_s(self) -> float:
        return self.phases[-1].t1

    def states(self, t: np.ndarray | float) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        out = np.empty((len(t), 6))
        for p, mask in self.phases.groups(t):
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
        d = s[:, D]
        over = np.maximum(d - b.stroke_m, 0.0)
        return (
            0.5 * b.contact_stiffness_npm * self.contact_compression(s) ** 2
            + 0.5 * b.stop_stiffness_npm * over**2
            + d * (b.return_n + 0.5 * b.return_npm * d)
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
        deepest = float(np.max(self.states(np.linspace(t_td, self.t_end_s, 20001))[:, X]))
        v_td = float(s_td[0, V])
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
            e_loading_j=0.5 * b.mass_kg * v_td**2 + b.weight_n * (deepest - self.height_m),
            energy_error_j=self.energy_error_j,
            t_end_s=self.t_end_s,
        )

    def _settled_time(self, t_pk: float, f_pk: float) -> float:
        """End of the settling slope: the force falls to 10 % of its peak, or
        the body stops (a body heavier than that 10 % stands on the damper),
        as legdrop_analysis.damper.fit_damper ends its window."""
        target = SETTLING_END_FRACTION * f_pk

        def ended(t: np.ndarray) -> np.ndarray:
            return (self.force(t) < target) | (self.states(t)[:, V] <= 0.0)

        grid = np.linspace(t_pk, min(self.t_end_s, t_pk + 1.0), 200001)
        below = np.flatnonzero(ended(grid))
        if not len(below):
            raise DamperDropError("the force never fell to 10 % of its peak")
        k = int(below[0])
        lo, hi = grid[k - 1], grid[k]
        for _ in range(60):  # bisection on the dense output
            mid = 0.5 * (lo + hi)
            if ended(np.array([mid]))[0]:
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
    stuck in its seal's friction (it rings down on the stop meanwhile), until
    its return spring has pushed it back onto its top stop, or
    ``max_contact_s`` after touch-down."""
    if not (isinstance(height_m, (int, float)) and math.isfinite(height_m) and height_m > 0):
        raise DamperDropError(f"a damper drop needs a height > 0 m, got {height_m!r}")
    chain, g = _Chain(body, float(height_m)), body.gravity_mps2
    rhs, kinks = chain.rhs(), chain.kinks()
    peak = Event("peak", chain.peak, -1.0, terminal=False)

    # free fall in closed form to touch-down
    t_fall = math.sqrt(2.0 * height_m / g)
    t0 = t_release_s
    t_td = t0 + t_fall
    phases = [Phase(t0, t_td, _FreeFall(t0, g))]
    events: list[tuple[float, str]] = [(t_td, "contact")]
    state = np.array([height_m, g * t_fall, 0.0, 0.0, 0.0, 0.0])
    t, t_stop = t_td, t_td + max_contact_s
    peak_found = False
    fired: tuple[str, float] | None = ("contact", 1.0)  # crossed upwards
    for _ in range(10000):
        if t >= t_stop - 1e-12:
            break
        # Each kink is watched in the direction that leaves the region the
        # state is in; the one that just fired sits on its zero, so it is
        # watched in the other direction (it must cross back).
        watch = []
        for name, fn in kinks:
            if name == "top":  # only the piston coming back onto its stop is a kink
                direction = -1.0
            elif fired is not None and fired[0] == name:
                direction = -fired[1]
            else:
                direction = -1.0 if fn(t, state) > 0.0 else 1.0
            watch.append(Event(name, fn, direction))
        try:
            run = integrate_phase(
                rhs, t, t_stop, state, watch if peak_found else [*watch, peak], method=method,
                rtol=rtol, atol=atol, dense_output=True,
            )  # fmt: skip
        except IntegrationError as exc:
            raise DamperDropError(f"the integration failed: {exc}") from None
        if not peak_found and run.crossings:
            events.append((run.crossings[0].t, "peak"))  # the first: the peak force
            peak_found = True
        t_new = run.t_end
        phases.append(Phase(t, t_new, run.dense))
        fired = None
        if run.fired is not None:
            events.append((t_new, run.fired))
            fired = (run.fired, next(e.direction for e in watch if e.name == run.fired))
            stuck = run.fired == "band_high" and fired[1] < 0 and peak_found
            if run.fired == "bottom" or stuck:
                t_stop = min(t_stop, t_new + settle_s)
        t, state = t_new, run.y_end
        if run.fired == "top" and peak_found:
            # The return spring has pushed the piston back out: the damper has
            # settled on its top stop (the body's hop off the rod at the
            # piston's last speed, hundredths of a millimetre, is not followed).
            break
        if run.fired == "top":  # on the stop: the return spring's last TOP_STOP_M go to it
            state[W_STOP] += state[D] * body.return_force(0.0)
            state[D] = 0.0
    else:
        raise DamperDropError("more than 10000 phases in one damper drop (chatter at a kink?)")
    events.sort()
    return DamperDrop(body, float(height_m), t_release_s, phases, events)


class _Chain:
    """The contact spring, the damper and its end stop in series, between the
    falling body and the plate (states X, V, D and the energies): the
    right-hand side and the kinks that bound its phases."""

    def __init__(self, body: DamperBody, height_m: float) -> None:
        self.body = body
        self.height_m = height_m

    def force(self, s: np.ndarray) -> float:
        return self.body.contact_stiffness_npm * max(s[X] - self.height_m - s[D], 0.0)

    def rhs(self) -> Any:
        """The right-hand side, with the body's figures bound as locals (it runs
        some 1e5 times a drop; DamperBody.piston_speed inlined)."""
        b, height_m = self.body, self.height_m
        k_s, m, g, fc = b.contact_stiffness_npm, b.mass_kg, b.gravity_mps2, b.coulomb_n
        c1, c2 = b.law.linear_nspm, b.law.quadratic_nsspm2
        stroke, k_b, c_stop = b.stroke_m, b.stop_stiffness_npm, b.stop_damping_nspm
        r0, r1 = b.return_n, b.return_npm

        def rhs(_t: float, s: np.ndarray) -> list[float]:
            d = s[D]
            f = k_s * (s[X] - height_m - d)
            f = max(f, 0.0)
            over = d - stroke
            if over > 0.0:
                c_b, r = c_stop, f - k_b * over
            else:
                c_b, r = 0.0, f
            if r0 or r1:
                r -= r0 + r1 * d
            if r > fc:
                net = r - fc
            elif r < -fc and d > 0.0:  # (the top stop holds a piston pushed out)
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

        return rhs

    def kinks(self) -> list[tuple[str, Any]]:
        """(name, function) of each kink of the right-hand side: the tip
        touching the plate, the friction band's edges, the piston bottoming."""
        b, height_m, fc = self.body, self.height_m, self.body.coulomb_n

        def contact(_t: float, s: np.ndarray) -> float:
            return s[X] - height_m - s[D]

        def band_force(s: np.ndarray) -> float:
            over = s[D] - b.stroke_m
            stop = b.stop_stiffness_npm * over if over > 0.0 else 0.0
            return self.force(s) - stop - b.return_force(s[D])

        def band_high(_t: float, s: np.ndarray) -> float:
            return band_force(s) - fc

        def band_low(_t: float, s: np.ndarray) -> float:
            return band_force(s) + fc

        def bottom(_t: float, s: np.ndarray) -> float:
            return s[D] - b.stroke_m

        kinks = [("contact", contact), ("band_high", band_high), ("band_low", band_low),
                 ("bottom", bottom)]  # fmt: skip
        if b.return_n or b.return_npm:

            def top(_t: float, s: np.ndarray) -> float:
                return s[D] - TOP_STOP_M

            kinks.append(("top", top))
        return kinks

    def peak(self, _t: float, s: np.ndarray) -> float:
        """F' / k_s = v - u in contact: through zero at a force peak."""
        if s[X] - self.height_m - s[D] <= 0.0:
            return 1.0
        return s[V] - self.body.piston_speed(self.force(s), s[D])[0]


class _FreeFall:
    def __init__(self, t0: float, g: float) -> None:
        self.t0, self.g = t0, g

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        tau = np.atleast_1d(np.asarray(t, dtype=np.float64)) - self.t0
        out = np.zeros((6, len(tau)))
        out[X] = 0.5 * self.g * tau**2
        out[V] = self.g * tau
        return out if np.ndim(t) else out[:, 0]
