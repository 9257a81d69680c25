"""Drops whose every figure is known in closed form, for testing the analysis.

Not the leg model of DESIGN.md 3 (that is legdrop_sim's): a point mass on a
*linear* vertical leg spring k with, during loading only, a Coulomb friction
force F0 and a viscous damper d, so that each phase is a linear ODE with a
closed-form solution:

    loading   (c' > 0): m c'' = m g - (k c + d c' + F0)   GRF = k c + d c' + F0
    unloading (c' < 0): m c'' = m g - (k c - F0)          GRF = k c - F0

c is the compression (hip height at touch-down minus hip height). The foot
leaves when the GRF reaches zero (c = F0 / k > 0 with friction). Touch-down
carries a force step d v_TD + F0 that falls wherever the sample clocks put
it. The dissipated energy of a contact comes from the energy balance of the
mass (not from any integral of the code under test):

    E = m v_TD^2 / 2 - m v_LO^2 / 2 + m g c_LO

A sequence (:func:`drop_sequence`) holds the leg at rest above the plate,
drops it, lets it bounce ballistically, catches it at the apex of a chosen
bounce (a hand), and repeats. Sensor models: encoder reads at 8 kHz that
return the latest sample of an internal clock (10.4 kHz by default; any rate,
a drifting one, or none), with Gaussian noise and the chip's quantisation;
force samples at 1 kHz with noise and an ADC step; stamps are
t0 + index / rate with a phase offset per stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

G = 9.81
M = 0.408
L0 = 0.24575


@dataclass
class Leg:
    k: float = 2000.0
    d: float = 0.0
    f0: float = 0.0
    m: float = M


@dataclass
class ContactTruth:
    t_td: float
    t_ms: float
    t_lo: float | None
    v_td: float  # speed down at TD (> 0)
    v_lo: float | None  # speed up at LO (> 0)
    c_max: float
    c_lo: float | None
    energy: float | None  # dissipated in the contact (energy balance)
    e_loading: float  # integral F dc from TD to MS (closed form via balance)
    peak_force: float
    impulse: float
    lifted_off: bool
    bounce: int
    drop: int


class _Contact:
    """Closed-form contact starting at t_td with downward speed v_td."""

    def __init__(self, leg: Leg, t_td: float, v_td: float) -> None:
        self.leg, self.t_td, self.v_td = leg, t_td, v_td
        m, k, d, f0 = leg.m, leg.k, leg.d, leg.f0
        ce = (m * G - f0) / k
        disc = complex(d * d - 4 * m * k)
        r1 = (-d + np.sqrt(disc)) / (2 * m)
        r2 = (-d - np.sqrt(disc)) / (2 * m)
        x0 = -ce
        a = (v_td - r2 * x0) / (r1 - r2)
        b = x0 - a
        self._load = (ce, r1, r2, a, b)
        # Mid-stance: first zero of c'.
        grid = np.linspace(0.0, 0.5, 50001)
        v = self._load_v(grid)
        k_sign = int(np.flatnonzero(v <= 0.0)[0])
        self.t_ms_rel = brentq(self._load_v, grid[k_sign - 1], grid[k_sign], xtol=1e-15)
        self.c_max = float(self._load_c(self.t_ms_rel))
        # Unloading: harmonic about cu; stuck if the spring cannot lift.
        self.w = math.sqrt(k / m)
        self.cu = (m * G + f0) / k
        self.stuck = k * self.c_max <= m * G + f0
        if self.stuck:
            self.t_lo_rel = None
            self.c_lo = None
            self.v_lo = None
        else:
            self.c_lo = f0 / k
            cosv = (self.c_lo - self.cu) / (self.c_max - self.cu)
            self.t_lo_rel = self.t_ms_rel + math.acos(cosv) / self.w
            self.v_lo = float(-self._unload_v(self.t_lo_rel))  # upward speed

    def _load_c(self, tr):
        ce, r1, r2, a, b = self._load
        return np.real(ce + a * np.exp(r1 * tr) + b * np.exp(r2 * tr))

    def _load_v(self, tr):
        _, r1, r2, a, b = self._load
        return np.real(r1 * a * np.exp(r1 * tr) + r2 * b * np.exp(r2 * tr))

    def _unload_c(self, tr):
        return self.cu + (self.c_max - self.cu) * np.cos(self.w * (tr - self.t_ms_rel))

    def _unload_v(self, tr):
        return -(self.c_max - self.cu) * self.w * np.sin(self.w * (tr - self.t_ms_rel))

    def c_and_f(self, tr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Compression and GRF at times tr after TD (inside the contact)."""
        leg = self.leg
        tr = np.asarray(tr, dtype=float)
        load = tr <= self.t_ms_rel
        c = np.where(load, self._load_c(tr), 0.0)
        f = np.where(load, leg.k * c + leg.d * self._load_v(tr) + leg.f0, 0.0)
        if self.stuck:
            c = np.where(load, c, self.c_max)
            f = np.where(load, f, leg.m * G)
        else:
            cu = self._unload_c(tr)
            c = np.where(load, c, cu)
            f = np.where(load, f, leg.k * cu - leg.f0)
        return c, f

    def energy(self) -> float | None:
        if self.stuck:
            return None
        m = self.leg.m
        return 0.5 * m * self.v_td**2 - 0.5 * m * self.v_lo**2 + m * G * self.c_lo

    def e_loading(self) -> float:
        # Energy balance of the loading phase: KE lost + PE lost = work on the leg.
        return 0.5 * self.leg.m * self.v_td**2 + self.leg.m * G * self.c_max


@dataclass
class Sequence:
    """A piecewise description of hip height y(t) and GRF F(t)."""

    pieces: list = field(default_factory=list)  # (t0, t1, fn(t) -> (y, f))
    truths: list[ContactTruth] = field(default_factory=list)
    t_end: float = 0.0

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        y = np.full(len(t), np.nan)
        f = np.zeros(len(t))
        for t0, t1, fn in self.pieces:
            sel = (t >= t0) & (t < t1)
            if sel.any():
                y[sel], f[sel] = fn(t[sel])
        return y, f


def drop_sequence(
    leg: Leg,
    *,
    drops: int = 1,
    height: float = 0.14,
    bounces: int = 1,
    hold_s: float = 0.3,
    t0: float = 0.0,
    hand_lift_s: float = 0.2,
) -> Sequence:
    """``drops`` drops from ``height`` (foot clearance), each with ``bounces``
    further contacts before a hand catches the leg at the next apex and holds
    it for ``hold_s``. If a contact sticks (no lift-off), the leg rests for
    1 s, then a hand lifts it back up over ``hand_lift_s``."""
    seq = Sequence()
    t = t0
    y_rest = L0 + height
    for n in range(drops):
        seq.pieces.append((t, t + hold_s, lambda tt, y=y_rest: (np.full(len(tt), y), 0 * tt)))
        t += hold_s
        t_rel = t
        v_down = 0.0
        y_top = y_rest
        t_td = t_rel + math.sqrt(2 * height / G)
        for b in range(bounces + 1):
            v_td = math.sqrt(v_down**2 + 2 * G * (y_top - L0)) if b == 0 else v_down

            def flight(tt, ts=t_rel, y0=y_top, v0=-v_down if b == 0 else 0.0):
                return y0 + v0 * (tt - ts) - 0.5 * G * (tt - ts) ** 2, 0 * tt

            if b == 0:
                seq.pieces.append((t_rel, t_td, flight))
            contact = _Contact(leg, t_td, v_td)

            def in_contact(tt, c=contact):
                cc, ff = c.c_and_f(tt - c.t_td)
                return L0 - cc, ff

            if contact.stuck:
                t_rest_end = t_td + 1.0
                seq.pieces.append((t_td, t_rest_end, in_contact))
                seq.truths.append(
                    ContactTruth(
                        t_td,
                        t_td + contact.t_ms_rel,
                        None,
                        v_td,
                        None,
                        contact.c_max,
                        None,
                        None,
                        contact.e_loading(),
                        _peak(contact),
                        math.nan,
                        False,
                        b,
                        n + 1,
                    )
                )
                y_low = L0 - contact.c_max

                def lift(tt, ts=t_rest_end, yl=y_low, wt=leg.m * G):
                    s = np.clip((tt - ts) / hand_lift_s, 0, 1)
                    smooth = s * s * (3 - 2 * s)
                    return yl + (y_rest - yl) * smooth, wt * (1 - np.clip(s * 4, 0, 1))

                seq.pieces.append((t_rest_end, t_rest_end + hand_lift_s, lift))
                t = t_rest_end + hand_lift_s
                break
            t_lo = t_td + contact.t_lo_rel
            seq.pieces.append((t_td, t_lo, in_contact))
            seq.truths.append(
                ContactTruth(
                    t_td,
                    t_td + contact.t_ms_rel,
                    t_lo,
                    v_td,
                    contact.v_lo,
                    contact.c_max,
                    contact.c_lo,
                    contact.energy(),
                    contact.e_loading(),
                    _peak(contact),
                    _impulse(contact),
                    True,
                    b,
                    n + 1,
                )
            )
            # Ballistic flight from LO, up to apex and (unless caught) down again.
            y_lo = L0 - contact.c_lo
            v_up = contact.v_lo
            t_apex = t_lo + v_up / G
            y_apex = y_lo + v_up**2 / (2 * G)

            def up(tt, ts=t_lo, y0=y_lo, v0=v_up):
                return y0 + v0 * (tt - ts) - 0.5 * G * (tt - ts) ** 2, 0 * tt

            if b == bounces:
                seq.pieces.append((t_lo, t_apex, up))

                # The hand catches it at the apex, lifts it back to the start
                # height (smoothly) and holds it there.
                def back(tt, ts=t_apex, ya=y_apex):
                    s = np.clip((tt - ts) / hand_lift_s, 0, 1)
                    return ya + (y_rest - ya) * s * s * (3 - 2 * s), 0 * tt

                seq.pieces.append((t_apex, t_apex + hand_lift_s, back))
                t = t_apex + hand_lift_s
            else:
                # Time to fall from the apex to y = L0.
                t_next = t_apex + math.sqrt(2 * (y_apex - L0) / G)
                seq.pieces.append((t_lo, t_next, up))
                v_down = math.sqrt(2 * G * (y_apex - L0))
                t_td = t_next
    seq.pieces.append((t, t + hold_s, lambda tt, y=y_rest: (np.full(len(tt), y), 0 * tt)))
    seq.t_end = t + hold_s
    return seq


def _peak(contact: _Contact) -> float:
    end = contact.t_lo_rel if contact.t_lo_rel is not None else contact.t_ms_rel + 0.01
    tr = np.linspace(0, end, 200001)
    return float(contact.c_and_f(tr)[1].max())


def _impulse(contact: _Contact) -> float:
    tr = np.linspace(0, contact.t_lo_rel, 400001)
    f = contact.c_and_f(tr)[1]
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(tr)))


@dataclass
class Sensors:
    encoder_rate: float = 8000.0
    force_rate: float = 1000.0
    encoder_noise_m: float = 0.6e-6
    encoder_lsb_m: float = 2.0e-3 / 4096
    force_noise_n: float = 0.05
    force_lsb_n: float = 0.05
    encoder_phase_s: float = 0.0
    force_phase_s: float = 0.0
    stamp0: float = 1.7e9
    #: The AS5311's internal sampling: a read returns the latest internal
    #: sample (0 = reads are instantaneous); its clock's phase, and a steady
    #: drift of its rate (an oscillator warming up: relative change per
    #: second, so 1e-6 is 1 ppm a second).
    encoder_internal_rate_hz: float = 10.4e3
    encoder_internal_phase_s: float = 0.37e-4
    encoder_internal_drift_per_s: float = 0.0


def sample(seq: Sequence, sensors: Sensors, rng: np.random.Generator | None = None):
    """(encoder N x 4, force M x 4) contract tables of the sequence."""
    rng = rng or np.random.default_rng(0)
    tables = []
    for rate, phase, noise, lsb, which in (
        (
            sensors.encoder_rate,
            sensors.encoder_phase_s,
            sensors.encoder_noise_m,
            sensors.encoder_lsb_m,
            0,
        ),
        (sensors.force_rate, sensors.force_phase_s, sensors.force_noise_n, sensors.force_lsb_n, 1),
    ):
        first = seq.pieces[0][0]
        n = int((seq.t_end - first - phase) * rate)
        index = np.arange(n)
        t_true = first + phase + index / rate
        t_value = t_true
        if which == 0 and sensors.encoder_internal_rate_hz:
            t_value = np.maximum(internal_sample_times(t_true - first, sensors) + first, first)
        y, f = seq.evaluate(t_value)
        value = y if which == 0 else f
        if noise:
            value = value + rng.normal(0.0, noise, n)
        if lsb:
            value = np.round(value / lsb) * lsb
        table = np.empty((n, 4))
        table[:, 0] = index
        table[:, 1] = sensors.stamp0 + t_true
        table[:, 2] = value
        table[:, 3] = 0.0
        tables.append(table)
    return tables[0], tables[1]


def internal_sample_times(t: np.ndarray, sensors: Sensors) -> np.ndarray:
    """The encoder's internal sample each read at ``t`` (s from the start)
    returns: the latest one not after it. The clock's rate is
    r0 (1 + d t), so its count of samples is r0 (t + d t^2 / 2) from the
    phase on; a sample's time solves that for a whole count."""
    r0 = sensors.encoder_internal_rate_hz
    d = sensors.encoder_internal_drift_per_s
    phase = sensors.encoder_internal_phase_s
    u = np.asarray(t, dtype=np.float64) - phase
    k = np.floor(r0 * (u + 0.5 * d * u * u))
    # the root of r0 d / 2 s^2 + r0 s - k = 0 near k / r0, written to stay
    # exact as d goes to 0
    return phase + 2.0 * k / (r0 + np.sqrt(r0 * r0 + 2.0 * r0 * d * k))


def batches(table: np.ndarray, rate: float, period_s: float = 0.01) -> list[np.ndarray]:
    n = max(1, round(rate * period_s))
    return [table[i : i + n] for i in range(0, len(table), n)]


def feed(analyser, encoder: np.ndarray, force: np.ndarray, *, period_s: float = 0.01):
    """Feed both tables to an analyser in stamp order of their batches; the results."""
    enc = batches(encoder, 8000.0, period_s)
    frc = batches(force, 1000.0, period_s)
    order = sorted(
        [(b[-1, 1], 0, i) for i, b in enumerate(enc)]
        + [(b[-1, 1], 1, i) for i, b in enumerate(frc)]
    )
    results = []
    for _, which, i in order:
        if which == 0:
            results += analyser.add_encoder(enc[i])
        else:
            results += analyser.add_force(frc[i])
    results += analyser.finish()
    return results


def slow_press_sequence(
    leg: Leg,
    *,
    presses: int = 1,
    depth: float = 0.025,
    speed: float = 0.03,
    hold_s: float = 0.3,
    above: float = 0.005,
    t0: float = 0.0,
) -> Sequence:
    """Slow drops: a hand lowers the leg at ``speed`` until touch-down, keeps
    pressing at that speed to compression ``depth``, lets it up at the same
    speed until the force is zero (c = F0 / k), then lifts it away. The hand
    takes up whatever the leg does not, so c(t) is imposed and the GRF is
    the leg's: k c + d c' + F0 loading, k c - F0 unloading. Truth energies
    are closed form integrals of those lines."""
    seq = Sequence()
    t = t0
    y_top = L0 + above
    u = speed
    for n in range(presses):
        seq.pieces.append((t, t + hold_s, lambda tt, y=y_top: (np.full(len(tt), y), 0 * tt)))
        t += hold_s
        t_td = t + above / u
        t_ms = t_td + depth / u
        c_lo = leg.f0 / leg.k
        t_lo = t_ms + (depth - c_lo) / u
        t_away = t_lo + (above + c_lo) / u

        def motion(tt, td=t_td, ms=t_ms, t_lo_=t_lo):
            c = np.where(tt < ms, u * (tt - td), depth - u * (tt - ms))
            f = np.where(
                tt < td,
                0.0,
                np.where(tt < ms, leg.k * c + leg.d * u + leg.f0, leg.k * c - leg.f0),
            )
            f = np.where(tt >= t_lo_, 0.0, f)
            return L0 - c, np.maximum(f, 0.0) * (tt >= td)

        seq.pieces.append((t, t_away, motion))
        k, d, f0 = leg.k, leg.d, leg.f0
        e_load = 0.5 * k * depth**2 + (d * u + f0) * depth
        e_return = 0.5 * k * (depth**2 - c_lo**2) - f0 * (depth - c_lo)
        seq.truths.append(
            ContactTruth(
                t_td,
                t_ms,
                t_lo,
                u,
                u,
                depth,
                c_lo,
                e_load - e_return,
                e_load,
                k * depth + d * u + f0,
                math.nan,
                True,
                0,
                n + 1,
            )
        )
        t = t_away
    seq.pieces.append((t, t + hold_s, lambda tt, y=y_top: (np.full(len(tt), y), 0 * tt)))
    seq.t_end = t + hold_s
    return seq


def slow_cut_truth(leg: Leg, c_star: float, speed: float) -> float:
    """Loop area of a slow press cut at c_star (loading 0 -> c*, unloading c* -> c_lo)."""
    k, d, f0 = leg.k, leg.d, leg.f0
    c_lo = f0 / k
    load = 0.5 * k * c_star**2 + (d * speed + f0) * c_star
    unload = 0.5 * k * (c_star**2 - c_lo**2) - f0 * (c_star - c_lo)
    return load - unload


def contact_arrays(seed: int = 1):
    """A contact on a uniform 8 kHz / 1 kHz grid: a hip parabola, a damped
    half-sine force with a step at touch-down, noise on both."""
    rng = np.random.default_rng(seed)
    te = np.arange(-0.01, 0.09, 1 / 8000) + 3e-5
    u = np.clip(te, 0.0, None)
    ye = 0.3 - 1.5 * u + 20.0 * u * u + rng.normal(0.0, 1e-6, len(te))
    tf = np.arange(-0.01, 0.09, 1e-3) + 4.1e-4
    inside = (tf > 0) & (tf < 0.07)
    ff = np.where(inside, 40 * np.sin(np.pi * np.clip(tf, 0, 0.07) / 0.07) + 5, 0.0)
    return te, ye, tf, ff + rng.normal(0.0, 0.1, len(tf))
