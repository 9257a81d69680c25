"""One standard uncertainty on each contact's energies, and what it is made of.

Each source of error moves the loading work and the loop's integral; its
sensitivity is found on the contact itself, and its size from what this
recording measured. Sources (the keys of :attr:`EnergyUncertainty.parts`):

- ``force_noise``: the force readings' noise (measured in the flight before
  the contact) and the ADC's step (Delta / sqrt(12) per reading at least,
  which noise-free readings carry too), through the loop's linear weights
  (:mod:`legdrop_analysis.loop_weights`) and through lift-off, which the
  last force samples place (and touch-down where the first ones do);
- ``encoder_noise``: the positions' noise at rest (and the encoder's count),
  through the same weights;
- ``force_zero``: the zero subtracted from the force (its mean in that
  flight), times the compression it is integrated over;
- ``touch_down``: the onset fit's time uncertainty (or the force bracket's)
  times the loop's change with touch-down;
- ``force_lag``, ``encoder_clock``: the timing of the two streams against
  each other (the lag's uncertainty; the encoder clock's phase and rate);
- ``sampling``: the 1 kHz force between its samples. A kink of the force
  (a change of slope s) at an unknown place inside a sample interval h
  leaves the trapezoid an error of standard deviation s h^2 / (2 sqrt(180))
  (the area between a kinked line and its chord, u (h - u) s / 2, for u
  uniform on the interval); the kinks are read off the samples' slope
  changes and weighted with the compression rate. An unsprung foot's
  impact pulse lives there: its rise is integrated from the last flight
  sample (zero there), over the uniform sample grid, which is unbiased
  whatever the pulse's shape, and its scatter is this term.

The sources are independent; their covariances on (loading, whole loop)
add, and the return work (loading minus E_effective) gets its own from
them. What is not here: a calibration (gain) error of either sensor, a
force lag when the analysis is told not to measure it (force_alignment
"none": the stamps are taken as they come), anything the drop's warnings
already say is wrong (lost samples, no lift-off). Plain numpy, no ROS.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from legdrop_analysis.contact_analysis import (
    ContactSamples,
    TouchDown,
    lift_off_time,
    locate_touch_down,
)
from legdrop_analysis.drop_result import UncertaintyInputs
from legdrop_analysis.loop_energies import LoopEnergies
from legdrop_analysis.loop_sensitivity import LoopSensitivity
from legdrop_analysis.loop_weights import LoopWeights, loop_weights
from legdrop_analysis.order_stats import median
from legdrop_analysis.settings import AnalysisSettings
from legdrop_analysis.touch_down import OnsetError, locate_onset, onset_time_std
from legdrop_analysis.work_loop import WorkLoop

#: The parts of the uncertainty, in the order the figures list them.
SOURCES = (
    "force_noise",
    "encoder_noise",
    "force_zero",
    "touch_down",
    "lift_off",
    "force_lag",
    "encoder_clock",
    "sampling",
)
#: Standard deviation of the trapezoid's error over one interval h for a
#: change of slope s at a uniformly random place in it, per s h^2.
KINK_SPREAD = 1.0 / (2.0 * math.sqrt(180.0))
#: A kink at u h inside an interval shows in the slope changes of the
#: samples on either side as (1 - u) s and u s: their squares hold
#: 1 - 2 u + 2 u^2 of s^2, 2/3 on average; the samples' slope changes are
#: scaled back by the root of the inverse.
KINK_SPLIT = math.sqrt(1.5)
#: An end of the loop (touch-down, lift-off) closer than this part of the
#: force's sample interval to a force sample makes no interval of its own
#: for the sampling term (its slope to that sample is no kink of the force).
SLIVER = 0.5
#: Touch-down sources whose time is taken from the position's onset fit, and
#: those that come from the force samples (they move with the force stamps).
FROM_POSITION = ("position",)
FROM_FORCE = ("impact pulse", "position, force zero", "force")


@dataclass(frozen=True)
class SensorNoise:
    """The per-sample errors of both streams in a contact, measured in this
    recording: force (N RMS: noise and the ADC's step), position (m RMS:
    noise and the count), and the standard uncertainty of the force zero
    that was subtracted (N)."""

    force_n: float
    encoder_m: float
    force_zero_n: float


@dataclass(frozen=True)
class ForceZero:
    """The force's zero in the flight before a contact: value (N, subtracted
    from the contact's force), its standard uncertainty (N), the readings'
    scatter (N RMS, robust), their step (N, 0 when they are not quantised)
    and how many readings gave it."""

    zero_n: float
    std_n: float
    noise_n: float
    step_n: float
    samples: int


@dataclass(frozen=True)
class EnergyUncertainty:
    """Standard uncertainties (J) of one contact's energies; ``parts``: each
    source's part of E_effective's (of the loading work's when the leg did
    not lift off), in quadrature they make it up."""

    loading_j: float
    effective_j: float | None
    return_j: float | None
    parts: dict[str, float]

    def figures(self) -> dict[str, float | None]:
        """The drop figures: e_*_uncertainty_j and e_effective_u_<source>_j."""
        out: dict[str, float | None] = {
            "e_effective_uncertainty_j": self.effective_j,
            "e_loading_uncertainty_j": self.loading_j,
            "e_return_uncertainty_j": self.return_j,
        }
        for name in SOURCES:
            out[f"e_effective_u_{name}_j"] = self.parts.get(name)
        return out


#: The drop figures this module adds (drop_result.FIGURE_KEYS lists them).
FIGURES = (
    "e_effective_uncertainty_j",
    "e_loading_uncertainty_j",
    "e_return_uncertainty_j",
    *(f"e_effective_u_{name}_j" for name in SOURCES),
)


def reading_step(values: np.ndarray) -> float:
    """The step between the distinct values of quantised readings (the
    smallest gap between them; 0 when fewer than two distinct values)."""
    v = np.unique(np.asarray(values, dtype=np.float64))
    if len(v) < 2:
        return 0.0
    gaps = np.diff(v)
    scale = max(float(np.max(np.abs(v))), 1.0)
    gaps = gaps[gaps > 1e-9 * scale]
    return float(gaps.min()) if len(gaps) else 0.0


def measure_force_zero(flight_n: np.ndarray, contact_n: np.ndarray) -> ForceZero:
    """The force's zero from the readings of a flight (``flight_n``) and its
    uncertainty; ``contact_n`` helps find the ADC's step.

    The zero is the mean of the flight readings within six robust standard
    deviations (or two steps) of their median. Its uncertainty: the mean's
    standard error, and, for readings whose noise does not dither the ADC,
    the position of the zero inside one step (uniform: step / sqrt(12),
    fading as exp(-2 pi^2 sigma^2 / step^2), the first harmonic of the
    quantiser's error under Gaussian noise of RMS sigma).
    """
    f = np.asarray(flight_n, dtype=np.float64)
    step = reading_step(np.concatenate((f, np.asarray(contact_n, dtype=np.float64))))
    if len(f) < 8:
        return ForceZero(0.0, math.nan, math.nan, step, len(f))
    med = median(f)
    sigma = 1.4826 * median(np.abs(f - med))
    keep = np.abs(f - med) <= max(6.0 * sigma, 2.0 * step)
    zero = float(np.mean(f[keep]))
    scatter = float(np.std(f[keep])) if keep.sum() > 1 else 0.0
    dither = math.exp(-2.0 * math.pi**2 * sigma**2 / step**2) if step > 0 else 0.0
    std = math.sqrt(scatter**2 / keep.sum() + dither * step**2 / 12.0)
    return ForceZero(zero, std, sigma, step, int(keep.sum()))


def sensor_noise(
    zero: ForceZero, inputs: UncertaintyInputs, positions_m: np.ndarray
) -> SensorNoise:
    """The per-sample errors of a contact's two streams (see SensorNoise):
    the noise measured in the recording, never below the reading's step over
    sqrt(12), which a reading carries even without noise."""
    force = _finite(inputs.force_noise_n, zero.noise_n, 0.0)
    step_e = reading_step(positions_m)
    encoder = _finite(inputs.encoder_noise_rest_m, inputs.encoder_noise_motion_m, 0.0)
    zero_std = zero.std_n if math.isfinite(zero.std_n) else math.hypot(force, zero.step_n)
    return SensorNoise(
        force_n=max(force, zero.step_n / math.sqrt(12.0)),
        encoder_m=max(encoder, step_e / math.sqrt(12.0)),
        force_zero_n=zero_std,
    )


def _finite(*values: float) -> float:
    for v in values:
        if v is not None and math.isfinite(v):
            return float(v)
    return math.nan


@dataclass(frozen=True)
class ClockReference:
    """Where the encoder clock's phase was taken (s), and its rate (Hz)."""

    t_s: float
    rate_hz: float


def contact_uncertainty(
    w: ContactSamples,
    td: TouchDown,
    t_end: float,
    lifted: bool,
    loop: WorkLoop,
    *,
    s: AnalysisSettings,
    mass: float,
    setup: str,
    noise: SensorNoise,
    inputs: UncertaintyInputs,
    clock: ClockReference | None,
) -> EnergyUncertainty:
    """The uncertainty of one contact's energies (see the module doc).

    Past 80 lines because it is a list of sources, each a few lines: its sensitivity
    found on this contact, times its standard uncertainty."""

    loop_at = LoopEnergies(
        w.ye, w.ff, te=w.te, tf=w.tf, lifted_off=lifted, encoder_span=s.encoder_span,
        force_span=s.force_span, force_touch_down=td.force_start,
    )  # fmt: skip

    def energies(**change: object) -> np.ndarray:
        args = {
            "te": w.te, "tf": w.tf, "t_td": td.t, "y_td": td.y, "t_end": t_end,
        }  # fmt: skip
        args.update(change)
        return loop_at(args["te"], args["tf"], args["t_td"], args["y_td"], args["t_end"])

    # the energies' derivatives with respect to the loop's times, in closed
    # form; differenced (``moved``, step ``h``) only where it cannot tell
    closed = LoopSensitivity(
        w.te, w.ye, w.tf, w.ff, t_td=td.t, y_td=td.y, t_end=t_end, lifted_off=lifted,
        encoder_span=s.encoder_span, force_span=s.force_span, force_touch_down=td.force_start,
    )  # fmt: skip

    def sensitivity(name: str, moved: Callable[[float], np.ndarray], h: float) -> np.ndarray:
        if name not in found:
            return slope(moved, h, base)
        return np.where(np.isfinite(found[name]), found[name], 0.0)

    def touch_down_slope() -> np.ndarray:
        moved = lambda dt: energies(t_td=td.t + dt, y_td=td.y + td.v * dt)  # noqa: E731
        return sensitivity("touch_down", moved, h_t)

    weights = loop_weights(
        w.te, w.ye, w.tf, w.ff, t_touch_down=td.t, y_touch_down=td.y, t_end=t_end,
        lifted_off=lifted, encoder_span=s.encoder_span, force_span=s.force_span,
        force_touch_down=td.force_start,
    )  # fmt: skip
    base = np.array([loop.e_loading_j, loop.e_effective_j if lifted else loop.e_loading_j])
    h_t = exact_time_step(td.t)  # the step of the sensitivities to a time
    by_force = td.source in FROM_FORCE
    by_position = td.source in FROM_POSITION
    # how each time moves (per unit) for each sensitivity, all found at once
    motions: dict[str, dict[str, Any]] = {
        "lift_off": {"end": 1.0},
        "touch_down": {"touch_down": 1.0, "y_touch_down": td.v},
        "force_lag": {"force": -1.0, "end": -1.0},
        "clock_phase": {"encoder": 1.0, "touch_down": 1.0 if by_position else 0.0},
    }
    if by_force:
        motions["force_lag"].update(touch_down=-1.0, y_touch_down=-td.v)
    if clock is not None and closed.ok:
        motions["clock_rate"] = {
            "encoder": closed.te - clock.t_s,
            "touch_down": td.t - clock.t_s if by_position else 0.0,
        }
    found = closed.derivatives(motions) if closed.ok else {}
    cov: dict[str, np.ndarray] = {}

    # the readings' noise, with the events the force samples place
    wf = weights.force.copy()
    contact = w.contact
    bump = max(noise.force_n, 1e-3)
    if lifted:
        d_lo = sensitivity("lift_off", lambda h: energies(t_end=t_end + h), h_t)
        last = np.flatnonzero((w.tf >= contact.t_start) & (w.tf <= contact.t_last))[-3:]
        # locate_lift_off's time, from the same last samples
        lift_off = lambda ff: lift_off_time(contact, w.tf[last], ff[last])  # noqa: E731
        for j, dt in _event_gradient(lift_off, w.ff, last, bump):
            wf[weights.force_index == j] += d_lo * dt
    if td.source == "position, force zero":
        d_td = touch_down_slope()
        first = np.flatnonzero(w.tf >= contact.t_start)[:3]
        t_of = _touch_down_time(w, mass=mass, setup=setup, s=s, source=td.source)
        for j, dt in _event_gradient(t_of, w.ff, first, bump):
            wf[weights.force_index == j] += d_td * dt
    cov["force_noise"] = noise.force_n**2 * (wf.T @ wf)
    cov["encoder_noise"] = noise.encoder_m**2 * (weights.position.T @ weights.position)
    g = np.array([loop.max_compression_m, loop.compression_end_m])
    cov["force_zero"] = noise.force_zero_n**2 * np.outer(g, g)

    # timing
    t_std = math.nan
    if by_position:
        t_std = touch_down_std(w, td, s, noise.encoder_m)
    elif td.source == "force":
        t_std = inputs.touch_down_std_s
    cov["touch_down"] = _term(t_std, touch_down_slope)
    cov["lift_off"] = np.zeros((2, 2))  # its noise is in force_noise, its shape in sampling

    def lagged(h: float) -> np.ndarray:
        return energies(
            tf=w.tf - h, t_end=t_end - h, t_td=td.t - h if by_force else td.t,
            y_td=td.y - td.v * h if by_force else td.y,
        )  # fmt: skip

    cov["force_lag"] = _term(inputs.force_lag_std_s, lambda: sensitivity("force_lag", lagged, h_t))

    def shifted(h: float) -> np.ndarray:
        return energies(te=w.te + h, t_td=td.t + h if by_position else td.t)

    clock_cov = _term(inputs.encoder_time_std_s, lambda: sensitivity("clock_phase", shifted, h_t))
    if clock is not None and clock.rate_hz > 0 and inputs.encoder_rate_std_hz > 0:

        def stretched(eps: float) -> np.ndarray:
            te = w.te + (w.te - clock.t_s) * eps
            t_td = td.t + (td.t - clock.t_s) * eps if by_position else td.t
            return energies(te=te, t_td=t_td)

        clock_cov = clock_cov + _term(
            inputs.encoder_rate_std_hz / clock.rate_hz,
            lambda: sensitivity("clock_rate", stretched, 1e-5),
        )
    cov["encoder_clock"] = clock_cov
    cov["sampling"] = sampling_covariance(weights, pulse=td.source == "impact pulse")
    return _combine(cov, lifted)


def touch_down_std(w: ContactSamples, td: TouchDown, s: AnalysisSettings, noise_m: float) -> float:
    """Standard uncertainty (s) of a touch-down from the position's onset:
    the noise's (the fit's residual profile, :func:`~legdrop_analysis.
    touch_down.onset_time_std`) and the onset model's, half the spread of
    the onsets fitted over half and twice the contact span (a motion after
    touch-down that the fit's cubic does not follow, or positions at
    slightly wrong times, move them apart), in quadrature; never more than
    the force's bracket allows."""
    t, y = w.te[w.te >= w.t0], w.ye[w.te >= w.t0]
    fit = onset_time_std(
        t, y, td.t, flight_s=s.td_flight_s, contact_s=s.td_contact_s, noise_m=noise_m
    )
    times = [td.t]
    for contact_s in (0.5 * s.td_contact_s, 2.0 * s.td_contact_s):
        try:
            onset = locate_onset(
                t, y, w.lo_edge, w.contact.t_start, flight_s=s.td_flight_s, contact_s=contact_s
            )
        except OnsetError:
            continue
        times.append(onset.t)
    model = 0.5 * (max(times) - min(times))
    std = math.hypot(fit, model) if math.isfinite(fit) else model
    c = w.contact
    if math.isfinite(c.t_before):
        # the force brackets touch-down: the plate read unloaded at t_before
        # and loaded at t_start; no further from the onset than a uniform
        # spread over that bracket is
        mid, width = 0.5 * (c.t_before + c.t_start), c.t_start - c.t_before
        std = min(std, math.sqrt(width * width / 12.0 + (td.t - mid) ** 2))
    return std


def slope(fun: Callable[[float], np.ndarray], h: float, at: np.ndarray | None = None) -> np.ndarray:
    """d fun / dx at 0 (a 2-vector; ``at``: fun(0) when known), robust to
    the jumps a sample crossing leaves in the loop: each component's
    one-sided difference of smaller size when the two sides disagree (a
    central one when they agree)."""
    f0 = fun(0.0) if at is None else at
    fp, fm = fun(h), fun(-h)
    right, left = (fp - f0) / h, (f0 - fm) / h
    agree = np.abs(right - left) <= 0.5 * np.maximum(np.abs(right), np.abs(left))
    out = np.where(agree, 0.5 * (right + left), np.where(np.abs(right) < np.abs(left), right, left))
    return np.where(np.isfinite(out), out, 0.0)


def _term(std: float, sensitivity: Callable[[], np.ndarray]) -> np.ndarray:
    if std is None or not math.isfinite(std) or std <= 0:
        return np.zeros((2, 2))
    d = sensitivity()
    return std**2 * np.outer(d, d)


#: The step of the sensitivities to a time (s), about.
TIME_STEP_S = 2e-6


def exact_time_step(t_ref: float, step: float = TIME_STEP_S) -> float:
    """A step close to ``step`` that moves a stamp near ``t_ref`` exactly: a
    whole number of the float spacing there. At epoch stamps (1.7e9 s, a
    spacing of 0.24 us) ``t + 2e-6`` moves a stamp by 1.907e-6 s, and a
    difference divided by 2e-6 would come out 4.6 % low."""
    spacing = float(np.spacing(abs(t_ref))) if math.isfinite(t_ref) else 0.0
    if spacing <= 0.0:
        return step
    return max(1, round(step / spacing)) * spacing


def _touch_down_time(
    w: ContactSamples, *, mass: float, setup: str, s: AnalysisSettings, source: str
) -> Callable[[np.ndarray], float]:
    def t_of(ff: np.ndarray) -> float:
        again = locate_touch_down(replace(w, ff=ff), mass=mass, setup=setup, s=s, warnings=[])
        return again.t if again.source == source else math.nan

    return t_of


def _event_gradient(
    time_of: Callable[[np.ndarray], float], ff: np.ndarray, candidates: np.ndarray, step: float
) -> list[tuple[int, float]]:
    """(sample index, d time / d force) for the ``candidates`` (indices into
    ``ff``) an event time ``time_of(ff)`` is taken from: the secant over +-
    ``step`` (the readings' noise), so that a flat or clamped end, whose time
    a tangent would send far away, moves only as far as the noise moves it."""
    out = []
    for j in candidates:
        up, down = ff.copy(), ff.copy()
        up[j] += step
        down[j] -= step
        t_up, t_down = time_of(up), time_of(down)
        if math.isfinite(t_up) and math.isfinite(t_down):
            out.append((int(j), (t_up - t_down) / (2.0 * step)))
    return out


def sampling_covariance(weights: LoopWeights, *, pulse: bool) -> np.ndarray:
    """The ``sampling`` term's covariance on (loading, whole loop) (module
    doc): each force knot's change of slope s, an error of KINK_SPREAD
    KINK_SPLIT |s| h^2 |dc/dt| at it, the knots independent."""
    t, f, rate = weights.force_knot_t, weights.force_knot_n, weights.compression_rate
    if len(t) > 3:
        # Touch-down or the end a sliver away from a force sample: the two
        # values (an extrapolation and a smoothed sample) differ by far more
        # than the force moves in that time, and their "slope" is no kink of
        # the force; the sample stands for the end (what the sliver holds is
        # a force times its length, nothing of the sampling).
        typical = float(np.median(np.diff(t)))
        keep = np.ones(len(t), dtype=bool)
        keep[0] = t[1] - t[0] >= SLIVER * typical
        keep[-1] = t[-1] - t[-2] >= SLIVER * typical
        if not keep.all():
            t, f, rate = t[keep], f[keep], rate[keep]
    if pulse and len(t) > 2:
        # the flight sample before the pulse's first knot: the force was zero there too
        h = t[2] - t[1]
        t = np.concatenate(([t[0] - h], t))
        f = np.concatenate(([0.0], f))
        rate = np.concatenate(([rate[0]], rate))
    if len(t) < 3:
        return np.zeros((2, 2))
    dt = np.diff(t)
    ok = dt > 0
    s = np.zeros(len(t))
    slopes = np.where(ok, np.diff(f) / np.where(ok, dt, 1.0), 0.0)
    s[1:-1] = slopes[1:] - slopes[:-1]
    h = np.zeros(len(t))
    h[1:-1] = 0.5 * (dt[1:] + dt[:-1])
    sigma = KINK_SPREAD * KINK_SPLIT * np.abs(s) * h * h * np.abs(rate)
    loading = t <= weights.t[weights.mid_stance]
    m = np.column_stack((loading, np.ones(len(t)))) * sigma[:, None]
    return m.T @ m


def _combine(cov: dict[str, np.ndarray], lifted: bool) -> EnergyUncertainty:
    total = sum(cov.values(), np.zeros((2, 2)))
    loading = math.sqrt(max(total[0, 0], 0.0))
    if not lifted:
        parts = {k: math.sqrt(max(c[0, 0], 0.0)) for k, c in cov.items()}
        return EnergyUncertainty(loading, None, None, parts)
    effective = math.sqrt(max(total[1, 1], 0.0))
    ret = math.sqrt(max(total[0, 0] + total[1, 1] - 2.0 * total[0, 1], 0.0))
    parts = {k: math.sqrt(max(c[1, 1], 0.0)) for k, c in cov.items()}
    return EnergyUncertainty(loading, effective, ret, parts)
