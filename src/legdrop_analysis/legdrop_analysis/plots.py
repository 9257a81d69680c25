"""Figures for a paper from an offline analysis (matplotlib, Agg backend: no display).

Each figure is written as PNG at :data:`PNG_DPI` dpi and as PDF (vector),
with a legend, units on every axis, and the trial envelope labelled as what
it is (the mean, and a band of one standard deviation over the trials, n
given). Per setup and orifice (``<setup>[_<orifice>]_<kind>``):

- ``work_loops``: the work loops of the first contacts (force against
  compression), free and slow drops, with the free drops' envelope (loading
  and unloading branches) and their E_effective;
- ``grf``: GRF and impulse (the running integral of the GRF) against time
  since touch-down, each trial and the envelope;
- ``damper`` for isolated damper drops (``--damper-setup``): force against
  piston speed on the settling slope, with each drop's fitted damping line;

and over all setups ``composition``: E_effective split into E_cfriction,
E_impact and E_viscous (DESIGN.md 2), stacked bars in mJ, with E_effective's
mean +- std beside each stack.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from legdrop_analysis.composition import SetupComposition, Stat
from legdrop_analysis.envelopes import Envelope, envelope, loop_envelope
from legdrop_analysis.offline import AnalysedDrop

#: Resolution of the PNG figures (journals ask for 300 dpi for line art).
PNG_DPI = 300
FREE, SLOW, MEAN = "tab:blue", "tab:orange", "black"
_BAND = {"color": "0.5", "alpha": 0.3, "lw": 0}


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "unnamed"


def write_plots(
    folder: Path,
    drops: Sequence[AnalysedDrop],
    rows: Sequence[SetupComposition] = (),
    include_flagged: bool = False,
) -> list[Path]:
    """Write the figures of ``drops`` (and the composition ``rows``) into
    ``folder``; the paths written, PNG and PDF of each figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    groups: dict[tuple[str, str], list[AnalysedDrop]] = {}
    for d in drops:
        if d.result.bounce == 0 and d.result.loop is not None and d.result.counted(include_flagged):
            key = (str(d.result.figures["setup"] or ""), str(d.result.figures["orifice"] or ""))
            groups.setdefault(key, []).append(d)
    for (setup, orifice), members in groups.items():
        label = (setup or "no setup") + (f", orifice {orifice}" if orifice else "")
        stem = folder / _safe(setup + (f"_{orifice}" if orifice else ""))
        free = [d for d in members if d.result.figures["mode"] == "free"]
        slow = [d for d in members if d.result.figures["mode"] == "slow"]
        written += _save(plt, work_loop_figure(plt, label, free, slow), f"{stem}_work_loops")
        timed = free or slow
        if all(getattr(d.result.loop, "t", None) is not None for d in timed):
            # (the M x 2 tables of legdrop/work_loop carry no times)
            written += _save(plt, grf_figure(plt, label, timed), f"{stem}_grf")
        fits = [d for d in members if d.damper is not None]
        if fits:
            written += _save(plt, damper_figure(plt, label, fits), f"{stem}_damper")
    if any(r.e_effective.mean is not None for r in rows):
        written += _save(plt, composition_figure(plt, rows), str(folder / "composition"))
    return written


def _save(plt: Any, fig: Any, stem: str) -> list[Path]:
    fig.tight_layout()
    paths = [Path(f"{stem}.png"), Path(f"{stem}.pdf")]
    fig.savefig(paths[0], dpi=PNG_DPI)
    fig.savefig(paths[1])
    plt.close(fig)
    return paths


def _band(ax: Any, env: Envelope, scale_x: float, scale_y: float, label: str | None) -> None:
    """The envelope's mean (labelled ``label``) and its band of one SD (labelled
    too when the mean is)."""
    x = env.grid * scale_x
    band = None if label is None else f"mean ± 1 SD over the trials (n = {env.n})"
    lo, hi = (env.mean - env.std) * scale_y, (env.mean + env.std) * scale_y
    ax.fill_between(x, lo, hi, **_BAND, label=band)
    ax.plot(x, env.mean * scale_y, color=MEAN, lw=1.4, label=label)


def _energy_text(drops: Sequence[AnalysedDrop]) -> str | None:
    values = [d.result.figures.get("e_effective_j") for d in drops]
    stat = Stat.of([v for v in values if v is not None])
    if stat.mean is None:
        return None
    return f"$E_{{effective}}$ = {stat.mean * 1e3:.1f} ± {stat.std * 1e3:.1f} mJ (n = {stat.n})"


def work_loop_figure(
    plt: Any, label: str, free: Sequence[AnalysedDrop], slow: Sequence[AnalysedDrop]
) -> Any:
    """Force against compression: every first contact, the free drops' envelope."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for drops, colour, what in ((free, FREE, "free drop"), (slow, SLOW, "slow drop")):
        for k, d in enumerate(drops):
            lp = d.result.loop
            ax.plot(lp.compression_m * 1e3, lp.force_n, color=colour, lw=0.7, alpha=0.7,
                    label=f"{what}s (n = {len(drops)})" if k == 0 else None)  # fmt: skip
    loops = [d.result.loop for d in free if d.result.loop.lifted_off]
    if len(loops) >= 2:
        loading, unloading = loop_envelope(loops)
        _band(ax, loading, 1e3, 1.0, "mean of the free drops")
        _band(ax, unloading, 1e3, 1.0, None)
    text = _energy_text(free)
    if text:
        ax.plot([], [], " ", label=text)
    ax.set_xlabel("compression (mm)")
    ax.set_ylabel("vertical ground reaction force (N)")
    ax.set_title(f"{label}: work loops")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small", loc="lower right")  # below the unloading branch
    return fig


def grf_figure(plt: Any, label: str, drops: Sequence[AnalysedDrop]) -> Any:
    """GRF and impulse against time since touch-down, trials and envelope."""
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(6.4, 6.4))
    force, impulse = [], []
    for k, d in enumerate(drops):
        lp = d.result.loop
        t = lp.t - lp.t_touch_down
        j = np.concatenate(
            ([0.0], np.cumsum(0.5 * (lp.force_n[1:] + lp.force_n[:-1]) * np.diff(t)))
        )
        force.append((t, lp.force_n))
        impulse.append((t, j))
        trial = f"trials (n = {len(drops)})" if k == 0 else None
        top.plot(t * 1e3, lp.force_n, color=FREE, lw=0.7, alpha=0.7, label=trial)
        bottom.plot(t * 1e3, j, color=FREE, lw=0.7, alpha=0.7, label=trial)
    if len(drops) >= 2:
        _band(top, envelope(force), 1e3, 1.0, "mean")
        _band(bottom, envelope(impulse), 1e3, 1.0, "mean")
    top.set_ylabel("vertical ground reaction force (N)")
    bottom.set_ylabel("impulse (N s)")
    bottom.set_xlabel("time since touch-down (ms)")
    mode = drops[0].result.figures["mode"]
    top.set_title(f"{label}: GRF and impulse, {mode} drops")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small", loc="best")
    return fig


def damper_figure(plt: Any, label: str, fits: Sequence[AnalysedDrop]) -> Any:
    """The isolated damper's force against piston speed, each drop's fit."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    rates = []
    for d in fits:
        fit = d.damper
        (points,) = ax.plot(fit.speed_mps, fit.force_n, ".", ms=3, alpha=0.6,
                            label=f"drop {d.result.index}: samples")  # fmt: skip
        v = np.linspace(0.0, float(np.max(fit.speed_mps)), 20)
        ax.plot(v, fit.rate_nspm * v + fit.offset_n, "-", lw=0.9, color=points.get_color(),
                label=f"drop {d.result.index}: fit, c = {fit.rate_nspm:.1f} N s/m,"
                      f" $R^2$ = {fit.r_squared:.3f}")  # fmt: skip
        rates.append(fit.rate_nspm)
    stat = Stat.of(rates)
    ax.set_xlabel("piston speed (m/s)")
    ax.set_ylabel("damper force (N)")
    ax.set_title(f"{label}: damping rate {stat.mean:.1f} ± {stat.std:.1f} N s/m (n = {stat.n})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="x-small", loc="upper left")
    return fig


def composition_figure(plt: Any, rows: Sequence[SetupComposition]) -> Any:
    """Stacked bars of E_cfriction, E_impact and E_viscous per setup, with
    E_effective's mean +- std beside each stack."""
    rows = [r for r in rows if r.e_effective.mean is not None]
    fig, ax = plt.subplots(figsize=(max(6.4, 1.3 * len(rows) + 2.5), 4.8))
    x = np.arange(len(rows), dtype=float)
    up, down = np.zeros(len(rows)), np.zeros(len(rows))
    parts = (("e_cfriction", "$E_{cfriction}$ (Coulomb friction)", "tab:green"),
             ("e_impact", "$E_{impact}$ (unsprung mass)", "tab:purple"),
             ("e_viscous", "$E_{viscous}$ (damper)", "tab:red"))  # fmt: skip
    for name, text, colour in parts:
        stats = [getattr(r, name) for r in rows]
        mean = np.array([0.0 if s.mean is None else s.mean * 1e3 for s in stats])
        std = np.array([0.0 if s.std is None else s.std * 1e3 for s in stats])
        bottom = np.where(mean >= 0, up, down)
        ax.bar(x - 0.15, mean, 0.5, bottom=bottom, color=colour, label=text,
               yerr=std, error_kw={"elinewidth": 0.8, "capsize": 2})  # fmt: skip
        up += np.where(mean >= 0, mean, 0.0)
        down += np.where(mean < 0, mean, 0.0)
    eff = [r.e_effective for r in rows]
    ax.errorbar(x + 0.2, [s.mean * 1e3 for s in eff], yerr=[(s.std or 0.0) * 1e3 for s in eff],
                fmt="D", color=MEAN, ms=5, capsize=3,
                label="$E_{effective}$, mean ± 1 SD over the trials")  # fmt: skip
    ax.plot([], [], " ", label="error bars: ± 1 SD (differences: root sum of squares)")
    ax.axhline(0.0, color="0.3", lw=0.6)
    top = max(float(up.max()), 1e3 * max(s.mean + (s.std or 0.0) for s in eff))
    ax.set_ylim(top=1.45 * top)  # room for the legend above the bars
    ax.set_xticks(x, [r.setup + (f"\norifice {r.orifice}" if r.orifice else "") for r in rows])
    ax.set_ylabel("energy per drop (mJ)")
    ax.set_title("composition of the loop area (free drops; slow drops for $E_{cfriction}$)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize="small", loc="upper left", ncol=2)
    return fig
