"""PNG figures of an offline analysis (matplotlib, Agg backend: no display).

Per setup (and orifice):
- ``<setup>_work_loops.png``: the work loops of the free drops' first
  contacts (force against compression) with the trial envelope (mean +- std
  of the loading and unloading branches);
- ``<setup>_grf.png``: GRF against time since touch-down for each trial,
  the envelope, and the impulse (running integral of the GRF);
- ``<setup>_damper.png`` for isolated damper drops: force against piston
  speed with the fitted damping line.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from legdrop_analysis.composition import SetupComposition
from legdrop_analysis.envelopes import loop_envelope, time_envelope
from legdrop_analysis.offline import AnalysedDrop


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "unnamed"


def write_plots(
    folder: Path,
    drops: Sequence[AnalysedDrop],
    rows: Sequence[SetupComposition] = (),
    include_flagged: bool = False,
) -> list[Path]:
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
        label = setup + (f" orifice {orifice}" if orifice else "")
        stem = _safe(setup + (f"_{orifice}" if orifice else ""))
        free = [d for d in members if d.result.figures["mode"] == "free"]
        slow = [d for d in members if d.result.figures["mode"] == "slow"]
        # Work loops with the envelope.
        fig, ax = plt.subplots(figsize=(7, 5))
        for d, colour in ((x, "tab:blue") for x in free):
            lp = d.result.loop
            ax.plot(lp.compression_m * 1e3, lp.force_n, color=colour, lw=0.7, alpha=0.6)
        for d in slow:
            lp = d.result.loop
            ax.plot(lp.compression_m * 1e3, lp.force_n, color="tab:orange", lw=0.7, alpha=0.6)
        loops = [d.result.loop for d in free if d.result.loop.lifted_off]
        if len(loops) >= 2:
            for env in loop_envelope(loops):
                ax.fill_between(
                    env.grid * 1e3,
                    env.mean - env.std,
                    env.mean + env.std,
                    color="k",
                    alpha=0.2,
                    lw=0,
                )
                ax.plot(env.grid * 1e3, env.mean, color="k", lw=1.2)
        ax.set_xlabel("compression (mm)")
        ax.set_ylabel("vertical GRF (N)")
        ax.set_title(f"{label}: work loops ({len(free)} free blue, {len(slow)} slow orange)")
        ax.grid(alpha=0.3)
        written.append(_save(fig, folder / f"{stem}_work_loops.png", plt))
        # GRF and impulse against time (loops that carry their times: not the
        # M x 2 tables of legdrop/work_loop).
        if (free or slow) and all(getattr(d.result.loop, "t", None) is not None
                                  for d in free or slow):  # fmt: skip
            fig, ax = plt.subplots(figsize=(7, 5))
            ax2 = ax.twinx()
            shown = free or slow
            for d in shown:
                lp = d.result.loop
                t = (lp.t - lp.t_touch_down) * 1e3
                ax.plot(t, lp.force_n, color="tab:blue", lw=0.7, alpha=0.6)
                impulse = np.concatenate(
                    ([0.0], np.cumsum(0.5 * (lp.force_n[1:] + lp.force_n[:-1]) * np.diff(lp.t)))
                )
                ax2.plot(t, impulse, color="tab:green", lw=0.7, alpha=0.6)
            if len(shown) >= 2:
                env = time_envelope([d.result.loop for d in shown])
                ax.fill_between(
                    env.grid * 1e3,
                    env.mean - env.std,
                    env.mean + env.std,
                    color="k",
                    alpha=0.2,
                    lw=0,
                )
                ax.plot(env.grid * 1e3, env.mean, color="k", lw=1.2)
            ax.set_xlabel("time since touch-down (ms)")
            ax.set_ylabel("vertical GRF (N)", color="tab:blue")
            ax2.set_ylabel("impulse (N s)", color="tab:green")
            ax.set_title(f"{label}: GRF and impulse ({len(shown)} trials)")
            ax.grid(alpha=0.3)
            written.append(_save(fig, folder / f"{stem}_grf.png", plt))
        fits = [d for d in members if d.damper is not None]
        if fits:
            fig, ax = plt.subplots(figsize=(7, 5))
            for d in fits:
                fit = d.damper
                ax.plot(fit.speed_mps, fit.force_n, ".", ms=3, alpha=0.6)
                v = np.linspace(0, float(fit.speed_mps.max()), 20)
                ax.plot(v, fit.rate_nspm * v + fit.offset_n, "k-", lw=0.8)
            rates = [d.damper.rate_nspm for d in fits]
            ax.set_xlabel("piston speed (m/s)")
            ax.set_ylabel("force (N)")
            ax.set_title(f"{label}: damping rate {np.mean(rates):.0f} N s/m ({len(fits)} drops)")
            ax.grid(alpha=0.3)
            written.append(_save(fig, folder / f"{stem}_damper.png", plt))
    return written


def _save(fig, path: Path, plt) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
