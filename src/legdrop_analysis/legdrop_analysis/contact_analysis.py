"""The analysis of one contact: touch-down, lift-off, bounce or drop, figures.

The functions here take the samples of one contact, already on one time
base (positions at the times they were sampled, force stamps moved by the
force lag), and locate its events (:mod:`legdrop_analysis.touch_down`):

- touch-down from the position's onset fit, bracketed by the force (an
  unsprung foot's impact pulse, or a force that cannot be negative);
- lift-off from the force's zero crossing, checked against the position;
- a bounce of the previous contact when the flight between them is short
  and ballistic; free or slow from the touch-down speed;
- the drop's figures from its work loop (:mod:`legdrop_analysis.work_loop`).

Plain numpy, no ROS.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from legdrop_analysis.contact_scan import Contact
from legdrop_analysis.drop_result import DropResult
from legdrop_analysis.settings import AnalysisSettings
from legdrop_analysis.stream_assembly import Losses
from legdrop_analysis.touch_down import (
    Onset,
    OnsetError,
    extrapolate_start,
    force_rise_start,
    force_zero_crossing,
    force_zero_start,
    line_fit,
    locate_onset,
)
from legdrop_analysis.work_loop import G, WorkLoop, WorkLoopError
from legdrop_daq.contract import FORCE, Condition


@dataclass(frozen=True)
class ContactSamples:
    """The good samples around one contact on the position's time base.

    ``te, ye``: positions at their sample times; ``tf, ff``: forces at their
    stamps minus the force lag; ``contact``: the scan's contact moved by the
    same lag; ``t0``: where the window starts (the flight before the
    contact); ``lo_edge``: the earliest touch-down searched; ``lag_std_s``:
    the standard uncertainty of the lag the force stamps were moved by (0
    when not assessed).
    """

    te: np.ndarray
    ye: np.ndarray
    tf: np.ndarray
    ff: np.ndarray
    contact: Contact
    t0: float
    lo_edge: float
    lag_std_s: float = 0.0


@dataclass(frozen=True)
class TouchDown:
    """Touch-down: time (s), hip height (m) and velocity (m/s, up > 0) there,
    RMS of the onset fit (m, NaN from the force alone), where it came from
    ("position", "force rise", ...), the force's right limit there (N) when
    it is known (None: from the samples), and the time's standard
    uncertainty (s) on the positions' time base."""

    t: float
    y: float
    v: float
    rms_m: float
    source: str
    force_start: float | None
    t_std_s: float = math.nan


def locate_touch_down(
    w: ContactSamples, *, mass: float, setup: str, s: AnalysisSettings, warnings: list[str]
) -> TouchDown:
    """Touch-down from the position; the force brackets it (see the module
    doc). One function past 80 lines: the three brackets (a foot's rise, an
    impact pulse, a force that cannot be negative) share the onset fit and
    fall through one to the next."""
    contact, te, ye, tf, ff = w.contact, w.te, w.ye, w.tf, w.ff
    weight = mass * G
    try:
        onset = locate_onset(
            te[te >= w.t0],
            ye[te >= w.t0],
            w.lo_edge,
            contact.t_start,
            flight_s=s.td_flight_s,
            contact_s=s.td_contact_s,
        )
    except OnsetError as exc:
        warnings.append(f"touch-down located from the force only ({exc})")
        t_td = (
            contact.t_start
            if not math.isfinite(contact.t_before)
            else 0.5 * (contact.t_before + contact.t_start)
        )
        try:
            y_td, v_td = interp_with_slope(te, ye, t_td)
        except WorkLoopError as no_position:
            warnings.append(str(no_position))
            y_td = v_td = math.nan
        bracket = contact.t_start - contact.t_before
        std = bracket / math.sqrt(12) if math.isfinite(bracket) else math.nan
        return TouchDown(t_td, y_td, v_td, math.nan, "force", None, std)
    if math.isfinite(contact.t_before) and onset.t < contact.t_before:
        # The plate read unloaded at t_before: an onset before it is a bend
        # of the flight the fit mistook (a clock's misfit, a wobble), not
        # touch-down; look for it where the force brackets it.
        with contextlib.suppress(OnsetError):
            onset = locate_onset(
                te[te >= w.t0],
                ye[te >= w.t0],
                contact.t_before,
                contact.t_start,
                flight_s=s.td_flight_s,
                contact_s=s.td_contact_s,
            )
    _check_onset_bound(w, onset, s, warnings)
    source = "position"
    f_start: float | None = None
    t_std = onset.t_std_s
    first = tf >= contact.t_start
    t_rise = force_rise_start(tf[first], ff[first], contact.t_before)
    # A force that steps at touch-down steps the hip's acceleration by
    # F / m (a massless foot: the plate force is the leg's). Force well
    # above that when the hip left its flight is an unsprung foot's
    # impact on its pad, which the hip feels only later and gently,
    # through the knee; the pad's force rises from zero.
    f_hip = mass * max(onset.accel_step, 0.0) + s.impact_margin_bw * weight
    if setup in s.damper_setups:
        # A damper dropped alone has no foot: its force steps at
        # touch-down, and the onset fit's acceleration step (over
        # td_contact_s, longer than the damper's settling) falls short
        # of it; taking it for an impact pulse would start the loop at
        # the last flight sample with a ramp of invented force.
        f_hip = math.inf
    rising = t_rise is not None and (
        float(np.interp(onset.t, [t_rise, tf[first][0]], [0.0, ff[first][0]])) > f_hip
    )
    if rising or (
        first.any()
        and math.isfinite(contact.t_before)
        and extrapolate_start(tf[first], ff[first], onset.t, 3) > f_hip
    ):
        # ... whether the first samples trace its rise back or came after
        # its peak, where it began between the last flight sample and the
        # first contact sample is not resolved. The pulse is taken to rise
        # from zero at the last flight sample: the trapezoid over the
        # uniform sample grid from there is unbiased whatever the pulse's
        # shape and wherever it began (its scatter is the uncertainty's
        # sampling part; docs/analysis-accuracy.md). Starting the ramp at
        # the traced rise instead underestimates a rounded pulse's area.
        t_new, f_start = min(onset.t, contact.t_before), 0.0
        source = "impact pulse"
        t_std = (contact.t_start - contact.t_before) / math.sqrt(12)
    else:
        # The force cannot be negative in contact: touch-down is not
        # before the zero of the line through the first force samples.
        t_new = max(onset.t, min(force_zero_start(tf[first], ff[first], 3), contact.t_start))
        if t_new > onset.t:
            source = "position, force zero"
    dt = t_new - onset.t
    return TouchDown(
        t=onset.t + dt,
        y=onset.y + onset.v * dt + 0.5 * onset.accel_flight * dt * dt,
        v=onset.v + onset.accel_flight * dt,
        rms_m=onset.rms_m,
        source=source,
        force_start=f_start,
        t_std_s=t_std,
    )


def _check_onset_bound(
    w: ContactSamples, onset: Onset, s: AnalysisSettings, warnings: list[str]
) -> None:
    """Warn when the positions put touch-down after the first contact force
    sample, the end of the onset search: the onset found there is clamped,
    and the force stamps, the loop and its energies are out of step with
    the positions (a force lag wrong beyond its uncertainty). Judged by a
    search one force period further, against the onset's and the lag's
    standard uncertainties."""
    t_end = w.contact.t_start
    if onset.t < t_end - _CLAMPED_S:
        return
    if abs(onset.v) < s.slow_speed_mps:
        # A slow drop: the hand lowers the hip at a steady speed, there is no
        # flight parabola to leave, and the force rises from zero; the
        # position's kink says nothing about the force stamps' lag there.
        return
    try:
        later = locate_onset(
            w.te[w.te >= w.t0],
            w.ye[w.te >= w.t0],
            w.lo_edge,
            t_end + 1.0 / FORCE.rate_hz,
            flight_s=s.td_flight_s,
            contact_s=s.td_contact_s,
        )
    except OnsetError:
        return
    u = math.hypot(later.t_std_s if math.isfinite(later.t_std_s) else 0.0, w.lag_std_s)
    if later.t - t_end > ONSET_BOUND_SIGMAS * max(u, _CLAMPED_S):
        warnings.append(
            f"the positions put touch-down {(later.t - t_end) * 1e6:.0f} us after the first"
            f" contact force sample (+- {u * 1e6:.0f} us): force and position are out of step"
            " (the force lag is wrong?); the energies are not trustworthy"
        )


#: an onset this close to the end of its search is taken as clamped there (s)
_CLAMPED_S = 2e-6
#: how far (in standard uncertainties) the positions' touch-down may lie
#: after the first contact force sample before the drop is warned about
ONSET_BOUND_SIGMAS = 3.5


def locate_lift_off(w: ContactSamples, s: AnalysisSettings, warnings: list[str]) -> float:
    """The end of the work loop: lift-off from the force's zero crossing, or
    the point where a contact without lift-off was closed (with a warning)."""
    contact, tf, ff = w.contact, w.tf, w.ff
    if contact.kind == "lift_off":
        inside = (tf >= contact.t_start) & (tf <= contact.t_last)
        return lift_off_time(contact, tf[inside], ff[inside])
    if contact.kind == "rest":
        warnings.append("no lift-off: the leg came to rest on the plate")
    elif contact.kind == "too_long":
        warnings.append(f"contact longer than max_contact_s = {s.max_contact_s:g} s")
    else:
        warnings.append("the data ended during the contact")
    return contact.t_release


def lift_off_time(contact: Contact, tf: np.ndarray, ff: np.ndarray) -> float:
    """Lift-off of a contact that lifted off from its last force samples
    ``tf``, ``ff`` (inside it, in time order; the last three are used): the
    zero crossing of their line, kept between the last contact sample and
    2 ms after the release."""
    t_end = force_zero_crossing(tf, ff, 3)
    return min(max(t_end, contact.t_last), contact.t_release + 0.002)


def lift_off_std(w: ContactSamples, t_end: float, force_noise_n: float) -> float:
    """Standard uncertainty (s) of a lift-off found at the zero of the line
    through the last three contact force samples, with force noise
    ``force_noise_n`` (N RMS): the line's error at its zero over its slope."""
    contact, tf, ff = w.contact, w.tf, w.ff
    inside = np.flatnonzero((tf >= contact.t_start) & (tf <= contact.t_last))[-3:]
    if contact.kind != "lift_off" or len(inside) < 2 or not math.isfinite(force_noise_n):
        return math.nan
    x = tf[inside] - t_end
    slope, _ = line_fit(x, ff[inside])
    sxx = float(((x - x.mean()) ** 2).sum())
    if slope >= 0 or sxx <= 0:
        return math.nan
    spread = force_noise_n * math.sqrt(1 / len(x) + x.mean() ** 2 / sxx)
    return float(spread / -slope)


def lift_off_from_position(
    w: ContactSamples, t_end: float, threshold: float, s: AnalysisSettings, warnings: list[str]
) -> tuple[float, float]:
    """Lift-off seen from the position: its offset from the force's (s) and
    the lift-off speed (m/s); NaN where the position does not tell."""
    contact, te, ye, tf, ff = w.contact, w.te, w.ye, w.tf, w.ff
    flight_end = contact.t_release + s.lo_check_s
    nxt = np.flatnonzero((tf > contact.t_release) & (ff > threshold))
    if len(nxt):
        flight_end = min(flight_end, float(tf[nxt[0]]))
    try:
        sel = te <= flight_end
        lo_onset = locate_onset(
            te[sel],
            ye[sel],
            t_end - 2 * s.lo_tolerance_s / 3,
            min(t_end + 2 * s.lo_tolerance_s / 3, flight_end - 0.002),
            flight_s=max(flight_end - t_end - 0.001, 0.002),
            contact_s=s.td_contact_s,
            reverse=True,
            min_flight_samples=8,
            coarse=True,
        )
    except OnsetError:
        try:
            return math.nan, interp_with_slope(te, ye, t_end)[1]
        except WorkLoopError:
            return math.nan, math.nan
    lo_offset = lo_onset.t - t_end
    if abs(lo_offset) > s.lo_tolerance_s:
        warnings.append(f"lift-off from the position is {lo_offset * 1e3:+.1f} ms from the force's")
    return lo_offset, lo_onset.v


def bounce_number(previous: DropResult | None, td: TouchDown, s: AnalysisSettings) -> int:
    """0 for a new drop, k for the k-th bounce of the previous contact's drop:
    the flight since its lift-off is short and ballistic (the touch-down
    speed and the flight time match free fall from its lift-off)."""
    if previous is None or not previous.figures.get("lifted_off"):
        return 0
    flight = td.t - previous.figures["t_lift_off_s"]
    v_up = previous.figures["lift_off_speed_mps"]
    drop_h = previous.figures["y_lift_off_m"] - td.y
    if not (0 < flight <= s.bounce_max_flight_s and math.isfinite(v_up)):
        return 0
    # Free fall from the lift-off: the speed and the flight time it gives.
    expected = math.sqrt(max(v_up * v_up + 2 * G * drop_h, 0.0))
    t_expected = (v_up + expected) / G
    tol = s.bounce_speed_tolerance
    speed_ok = abs(-td.v - expected) <= tol * expected + 0.05
    time_ok = abs(flight - t_expected) <= tol * t_expected + 0.005
    return previous.bounce + 1 if speed_ok and time_ok else 0


def drop_mode(
    td: TouchDown,
    condition: Condition | None,
    bounce: int,
    s: AnalysisSettings,
    warnings: list[str],
) -> str:
    """ "free" or "slow": the setting, else from the touch-down speed (a
    warning when the condition says otherwise)."""
    td_speed = -td.v
    speed_mode = "free" if td_speed >= s.slow_speed_mps else "slow"
    if condition is not None and bounce == 0 and condition.drop != speed_mode:
        warnings.append(
            f"touch-down speed {td_speed:.3f} m/s says {speed_mode} drop, the condition"
            f" says {condition.drop}"
        )
    return s.mode or speed_mode


def incompleteness(losses_e: Losses, losses_f: Losses, rates_hz: tuple[float, float]) -> str:
    """What the two streams lost in a window, with the time it covers ("" when
    both are whole): samples missing in gaps, flagged unusable, repeated or
    out of order. ``rates_hz``: the encoder's and the force's sample rates."""
    parts = []
    for name, lost, rate in (("encoder", losses_e, rates_hz[0]), ("force", losses_f, rates_hz[1])):
        bits = []
        if lost.gaps:
            ms = lost.missing / rate * 1e3
            bits.append(f"{lost.missing} lost in {lost.gaps} gap(s) ({ms:.1f} ms)")
        if lost.flagged:
            bits.append(f"{lost.flagged} flagged unusable ({lost.flagged / rate * 1e3:.1f} ms)")
        if lost.out_of_order:
            bits.append(f"{lost.out_of_order} repeated or out of order")
        if bits:
            parts.append(f"{name} " + ", ".join(bits))
    return "; ".join(parts)


def contact_figures(
    *,
    index: int,
    s: AnalysisSettings,
    condition: Condition | None,
    mass: float,
    loop: WorkLoop | None,
    td: TouchDown,
    v_lo: float,
    lo_offset: float,
    bounce: int,
    mode: str,
    losses_e: Losses,
    losses_f: Losses,
    lifted: bool,
) -> dict[str, Any]:
    """A contact's figures (drop_result.FIGURE_KEYS and y_lift_off_m)."""
    setup = s.setup or (condition.setup if condition is not None else "")
    orifice = s.orifice or ((condition.orifice or "") if condition is not None else "")
    fig: dict[str, Any] = {
        "index": index,
        "bounce": bounce,
        "setup": setup,
        "orifice": orifice,
        "mode": mode,
        "lifted_off": bool(lifted and loop is not None),
        "t_touch_down_s": float(td.t),
        "touch_down_speed_mps": _number(-td.v),
        "touch_down_fit_rms_m": _number(td.rms_m),
        "touch_down_from": td.source,
        "mass_kg": mass,
        "condition_drop": condition.drop if condition is not None else None,
        "height_m": condition.height_m if condition is not None else None,
        "encoder_gaps": losses_e.gaps,
        "encoder_missing": losses_e.missing,
        "encoder_flagged": losses_e.flagged,
        "force_gaps": losses_f.gaps,
        "force_missing": losses_f.missing,
        "force_flagged": losses_f.flagged,
        "encoder_span": s.encoder_span,
        "force_span": s.force_span,
    }
    if loop is None:
        return fig
    fig.update(
        {
            "e_effective_j": loop.e_effective_j,
            "e_loading_j": loop.e_loading_j,
            "e_return_j": loop.e_return_j,
            "max_compression_m": loop.max_compression_m,
            "peak_force_n": loop.peak_force_n,
            "peak_force_bw": loop.peak_force_n / (mass * G),
            "peak_force_time_s": loop.t_peak_force - td.t,
            "impulse_n_s": loop.impulse_n_s,
            "contact_time_s": (loop.t_end - td.t) if lifted else None,
            "lift_off_speed_mps": _number(v_lo) if lifted else None,
            "t_mid_stance_s": loop.t_mid_stance,
            "t_lift_off_s": loop.t_end if lifted else None,
            "compression_lift_off_m": loop.compression_end_m if lifted else None,
            "force_touch_down_n": loop.force_touch_down_n,
            "lift_off_position_offset_s": _number(lo_offset),
            "y_lift_off_m": td.y - loop.compression_end_m,
        }
    )
    return fig


def _number(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def interp_with_slope(t: np.ndarray, y: np.ndarray, at: float) -> tuple[float, float]:
    """Height and slope of the position samples at ``at`` (nearest two samples)."""
    if len(t) < 2:
        raise WorkLoopError("fewer than two position samples near the contact")
    k = int(np.clip(np.searchsorted(t, at), 1, len(t) - 1))
    slope = (y[k] - y[k - 1]) / (t[k] - t[k - 1])
    return float(y[k - 1] + slope * (at - t[k - 1])), float(slope)
