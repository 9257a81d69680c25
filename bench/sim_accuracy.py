#!/usr/bin/env python3
"""Accuracy of the analysis on the simulated bench, against the simulator's truth.

Prints the figures docs/analysis-accuracy.md states in "On the simulator":

- accuracy: per setup, free and slow drops, default spans and the study
  preset: the error of E_effective against the loop area of the true signals
  (DropTruth.e_loop_j), mean and worst drop, and how far touch-down was
  found from the truth; on the default bench and with a massless foot
  (where the loop area is also the dissipated energy);
- composition: E_cfriction, E_impact and E_viscous of legdrop_analysis
  against the simulator's friction, impact (as the loop holds it,
  e_impact_loop_j) and viscous truth;
- pulse: the error of E_effective against the duration of the foot's impact
  pulse (the foot pad's stiffness), i.e. what a 1 kHz force channel can
  resolve;
- slow: the viscous work of the slow drops (hand speed) with the orifice
  damper and with the paper's linear one;
- overdamped: the overdamped setup's truth (it stops without lift-off);
- ablation: spring_only drops with the sensor effects switched off in turn;
- alignment: free drops whose force stamps are put 0.3 ms late, analysed
  with force_alignment fit (docs/analysis-accuracy.md, "The lag of the force stamps");
- uncertainty: how honest e_effective_uncertainty_j is: per setup, free and
  slow drops, the foot on its pad and massless, the simulator's sensor
  noise and four times its force noise: the RMS of error / uncertainty,
  the largest |error| / uncertainty and the mean uncertainty's largest
  part.

    .venv/bin/python bench/sim_accuracy.py [--trials 5] [--seed 11] [--only accuracy,slow]

Every figure is measured here, from simulate_campaign and DropAnalyser;
nothing is tuned. Takes a few minutes (the pulse table simulates 24 campaigns).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from analytic_drops import feed  # noqa: E402

from legdrop_analysis.composition import compose  # noqa: E402
from legdrop_analysis.filters import DEFAULT, STUDY, FilterSpans  # noqa: E402
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser, DropResult  # noqa: E402
from legdrop_sim.campaign import Campaign, DropTruth, simulate_campaign  # noqa: E402
from legdrop_sim.config import config_from_parameters  # noqa: E402

SETUPS = ("spring_only", "diaphragm", "hydraulic_1214H", "hydraulic_1210M")
STAMP0 = 1.7e9
PAD_STIFFNESSES = (1.0e3, 2.0e3, 5.0e3, 1.0e4, 3.0e4, 1.0e5)


@dataclass
class Measured:
    run: Campaign
    results: dict[str, list[DropResult]]  # per preset name: first contacts

    def errors(self, preset: str, truth: str = "e_loop_j") -> np.ndarray:
        """Relative errors of E_effective (%)."""
        e = np.array([r.figures["e_effective_j"] for r in self.results[preset]])
        t = np.array([getattr(d, truth) for d in self.run.drops])
        return 100.0 * (e - t) / t

    def touch_down_us(self, preset: str) -> np.ndarray:
        return 1e6 * np.array(
            [
                r.figures["t_touch_down_s"] - STAMP0 - d.t_touch_down_s
                for r, d in zip(self.results[preset], self.run.drops, strict=True)
            ]
        )


def first_contact_of(results: list[DropResult], drop: DropTruth) -> DropResult:
    """The analysed contact that starts near the drop's touch-down (within 5 ms
    for a free drop, 100 ms for a slow one: a hand-speed touch-down carries
    little force and is found less sharply)."""
    window = 0.005 if drop.mode == "free" else 0.1
    for r in results:
        if (
            r.bounce == 0
            and abs(r.figures["t_touch_down_s"] - STAMP0 - drop.t_touch_down_s) < window
        ):
            return r
    raise SystemExit(f"{drop.setup} {drop.mode} trial {drop.trial}: no contact analysed")


def measure(
    setup: str,
    mode: str,
    trials: int,
    seed: int,
    *,
    params: dict | None = None,
    presets: dict[str, FilterSpans] | None = None,
) -> Measured:
    config = config_from_parameters(params or {})
    run = simulate_campaign(
        setup, mode, trials=trials, height_m=0.14 if mode == "free" else None, seed=seed,
        config=config,
    )  # fmt: skip
    results = {}
    for name, spans in (presets or {"default": DEFAULT}).items():
        settings = AnalysisSettings(setup=setup).with_spans(spans)
        got = feed(DropAnalyser(settings), run.encoder_table(STAMP0), run.force_table(STAMP0))
        results[name] = [first_contact_of(got, d) for d in run.drops]
        extra = sum(r.bounce == 0 for r in got) - len(run.drops)
        if extra:
            print(f"   ({setup} {mode}, {name}: {extra} more drops than the simulator made)")
    return Measured(run, results)


def pct(err: np.ndarray) -> str:
    return f"{err.mean():+.2f} % ({np.abs(err).max():.2f} %)"


def accuracy(trials: int, seed: int) -> dict[tuple[str, str, str], Measured]:
    presets = {"default": DEFAULT, "study": STUDY}
    out: dict[tuple[str, str, str], Measured] = {}
    for bench, params in (("default bench", {}), ("massless foot", {"foot_mass_kg": 0.0})):
        print(f"\n## accuracy, {bench}: E_effective against e_loop_j, mean (worst drop);")
        print("## touch-down found minus true, mean (worst) in us")
        print(
            f"{'setup':16s} {'default, free':>20s} {'TD us':>12s} {'default, slow':>20s}"
            f" {'study, free':>20s} {'study, slow':>20s}"
        )
        for setup in SETUPS:
            free = measure(setup, "free", trials, seed, params=params, presets=presets)
            slow = measure(setup, "slow", trials, seed + 1, params=params, presets=presets)
            out[(bench, setup, "free")] = free
            out[(bench, setup, "slow")] = slow
            td = free.touch_down_us("default")
            print(
                f"{setup:16s} {pct(free.errors('default')):>20s}"
                f" {f'{td.mean():+.0f} ({np.abs(td).max():.0f})':>12s}"
                f" {pct(slow.errors('default')):>20s} {pct(free.errors('study')):>20s}"
                f" {pct(slow.errors('study')):>20s}"
            )
        if bench == "massless foot":
            print("## massless foot, against e_dissipated_j (default spans):")
            for setup in SETUPS:
                free = out[(bench, setup, "free")]
                slow = out[(bench, setup, "slow")]
                print(
                    f"{setup:16s} free {pct(free.errors('default', 'e_dissipated_j'))}"
                    f"  slow {pct(slow.errors('default', 'e_dissipated_j'))}"
                )
        print("## true energies of the free drops (mJ, mean): loop, dissipated, friction,")
        print("## impact (dissipated), impact (loop), viscous; peak force (body weights)")
        for setup in SETUPS:
            drops = out[(bench, setup, "free")].run.drops
            slow_drops = out[(bench, setup, "slow")].run.drops

            def mj(key: str, ds: list[DropTruth] = drops) -> str:
                return f"{1e3 * np.mean([getattr(d, key) for d in ds]):6.1f}"

            bw = np.mean([d.peak_force_n / (d.mass_kg * 9.81) for d in drops])
            print(
                f"{setup:16s} {mj('e_loop_j')} {mj('e_dissipated_j')} {mj('e_cfriction_j')}"
                f" {mj('e_impact_j')} {mj('e_impact_loop_j')} {mj('e_viscous_j')}  {bw:4.1f} bw"
                f"  max compression {1e3 * np.mean([d.max_compression_m for d in drops]):.1f} mm"
                f"  slow loop {mj('e_loop_j', slow_drops)}"
            )
    return out


def composition(measured: dict[tuple[str, str, str], Measured]) -> None:
    for bench in ("default bench", "massless foot"):
        print(f"\n## composition, {bench} (mJ): analysis - truth")
        print(f"{'setup':16s} {'E_cfriction':>22s} {'E_impact':>22s} {'E_viscous':>22s}")
        results: list[DropResult] = []
        for setup in SETUPS:
            results += measured[(bench, setup, "free")].results["default"]
            results += measured[(bench, setup, "slow")].results["default"]
        rows = {row.setup: row for row in compose(results)}
        spring = measured[(bench, "spring_only", "free")].run.drops
        impact_truth = np.mean([d.e_impact_loop_j for d in spring])
        for setup in SETUPS:
            drops = measured[(bench, setup, "free")].run.drops
            row = rows[setup]
            own_impact = np.mean([d.e_impact_loop_j for d in drops])
            friction = np.mean([d.e_cfriction_j for d in drops])
            viscous = np.mean([d.e_viscous_j for d in drops])

            def cell(got: float, truth: float) -> str:
                return f"{1e3 * got:6.2f} - {1e3 * truth:6.2f} = {1e3 * (got - truth):+5.2f}"

            print(
                f"{setup:16s} {cell(row.e_cfriction.mean, friction):>22s}"
                f" {cell(row.e_impact.mean, impact_truth):>22s}"
                f" {cell(row.e_viscous.mean, viscous):>22s}"
                f"   (own impact in the loop {1e3 * own_impact:.2f})"
            )


def pulse_duration(stiffness: float, mass: float) -> float:
    """Half period of the foot on its pad's stiffness (s)."""
    return math.pi / math.sqrt(stiffness / mass)


def rise_time(run: Campaign) -> float:
    """Measured: touch-down to the impact pulse's peak, the first maximum of the
    true plate force (ms, mean of the drops)."""
    rises = []
    for d in run.drops:
        t = d.t_touch_down_s + np.arange(1, 20001) * 1e-6
        f = run.ground_force(t)
        falling = np.flatnonzero(np.diff(f) < 0)
        rises.append(1e3 * (t[int(falling[0])] - d.t_touch_down_s) if len(falling) else 20.0)
    return float(np.mean(rises))


def pulse(trials: int, seed: int) -> None:
    print("\n## E_effective against e_loop_j by the foot's impact pulse (default spans),")
    print("## mean (worst drop); pulse = half period of the 15 g foot on the pad's stiffness,")
    print("## rise = touch-down to the pulse's peak, the true force's first maximum (spring_only)")
    print("## overdamped: whether the overdamped setup stops without lift-off (14 cm) on this pad")
    print(
        f"{'pad N/m':>8s} {'pulse ms':>8s} {'rise ms':>8s} "
        + " ".join(f"{s:>18s}" for s in SETUPS)
        + "  overdamped"
    )
    for k in PAD_STIFFNESSES:
        cells = []
        measured = math.nan
        for setup in SETUPS:
            m = measure(setup, "free", trials, seed, params={"pad_stiffness_npm": k})
            if setup == "spring_only":
                measured = rise_time(m.run)
            cells.append(pct(m.errors("default")))
        over = simulate_campaign(
            "overdamped", "free", trials=1, seed=seed,
            config=config_from_parameters({"pad_stiffness_npm": k}),
        )  # fmt: skip
        print(
            f"{k:8.0f} {1e3 * pulse_duration(k, 0.015):8.2f} {measured:8.2f} "
            + " ".join(f"{c:>18s}" for c in cells)
            + ("  lifts off" if over.drops[0].lifted_off else "  stops")
        )


def ablation(trials: int, seed: int) -> None:
    print("\n## spring_only, massless foot: E_effective against e_loop_j with sensor effects")
    print("## switched off (the analysis told the encoder's internal rate where it is off)")
    cases = {
        "all sensor effects": {},
        "no force noise, no ADC steps": {"force_noise_n": 0.0, "force_quantise": False},
        "no encoder noise, no counts": {"encoder_noise_m": 0.0, "encoder_quantise": False},
        "no encoder internal clock": {"encoder_internal_rate_hz": 0.0},
        "ideal sensors": {
            "force_noise_n": 0.0, "force_quantise": False, "encoder_noise_m": 0.0,
            "encoder_quantise": False, "encoder_internal_rate_hz": 0.0,
        },
    }  # fmt: skip
    for name, params in cases.items():
        rate = params.get("encoder_internal_rate_hz", 10400.0)
        config = config_from_parameters({"foot_mass_kg": 0.0, **params})
        run = simulate_campaign("spring_only", "free", trials=trials, seed=seed, config=config)
        settings = AnalysisSettings(setup="spring_only", encoder_internal_rate_hz=rate)
        got = feed(DropAnalyser(settings), run.encoder_table(STAMP0), run.force_table(STAMP0))
        m = Measured(run, {"default": [first_contact_of(got, d) for d in run.drops]})
        print(f"{name:30s} {pct(m.errors('default'))}")


def overdamped(trials: int, seed: int) -> None:
    print("\n## overdamped setup, default bench (truth, mJ, mean): friction, impact, viscous,")
    print("## peak force (body weights), max compression, lift-off; slow loop, viscous in slow")
    free = simulate_campaign("overdamped", "free", trials=trials, seed=seed).drops
    slow_drops = simulate_campaign("overdamped", "slow", trials=trials, seed=seed).drops

    def mj(key: str, ds: list[DropTruth]) -> float:
        return 1e3 * float(np.mean([getattr(d, key) for d in ds]))

    bw = np.mean([d.peak_force_n / (d.mass_kg * 9.81) for d in free])
    print(
        f"overdamped       {mj('e_cfriction_j', free):6.1f} {mj('e_impact_j', free):6.1f}"
        f" {mj('e_viscous_j', free):6.1f}  {bw:4.1f} bw"
        f"  {1e3 * np.mean([d.max_compression_m for d in free]):.1f} mm"
        f"  lift-off {'yes' if any(d.lifted_off for d in free) else 'no'}"
        f"  slow loop {mj('e_loop_j', slow_drops):6.1f}"
        f"  viscous {mj('e_viscous_j', slow_drops):6.2f}"
    )


def slow(trials: int, seed: int) -> None:
    print("\n## viscous work of the slow drops (truth, mJ, mean of the trials):")
    print("## orifice damper (default) / the paper's linear damper, at 3 cm/s and 6 cm/s")
    for setup in SETUPS[1:]:
        cells = []
        for speed in (0.03, 0.06):
            for ref in (None, 0.0):
                params = {"slow_speed_mps": speed}
                if ref is not None:
                    params["damper_reference_speed_mps"] = ref
                config = config_from_parameters(params)
                run = simulate_campaign(setup, "slow", trials=trials, seed=seed, config=config)
                cells.append(1e3 * np.mean([d.e_viscous_j for d in run.drops]))
        print(
            f"{setup:16s} 3 cm/s: {cells[0]:6.3f} / {cells[1]:6.2f}   6 cm/s: {cells[2]:6.3f} /"
            f" {cells[3]:6.2f}"
        )


def alignment(trials: int, seed: int, lag_s: float = 300e-6) -> None:
    print(f"\n## force stamps {lag_s * 1e6:.0f} us late, force_alignment fit, default bench:")
    print("## E_effective against e_loop_j, mean (worst drop); applied lag minus the true one,")
    print("## mean (worst) in us; and without any lag, alignment off, for comparison")
    for setup in SETUPS:
        run = simulate_campaign(setup, "free", trials=trials, height_m=0.14, seed=seed)
        force = run.force_table(STAMP0)
        lagged = force.copy()
        lagged[:, 1] += lag_s
        rows = {}
        for name, table, mode in (("fit", lagged, "fit"), ("off", force, "none")):
            settings = AnalysisSettings(setup=setup, force_alignment=mode)
            got = feed(DropAnalyser(settings), run.encoder_table(STAMP0), table)
            rows[name] = Measured(run, {"default": [first_contact_of(got, d) for d in run.drops]})
        applied = np.array([r.figures["force_lag_s"] for r in rows["fit"].results["default"]])
        err_us = 1e6 * (applied - lag_s)
        refused = sum(
            r.figures.get("force_lag_fit_refused") is not None
            for r in rows["fit"].results["default"]
        )
        print(
            f"{setup:16s} fit {pct(rows['fit'].errors('default')):>20s}"
            f"  lag {err_us.mean():+5.0f} ({np.abs(err_us).max():4.0f}) us, {refused} refused"
            f"   no lag, off {pct(rows['off'].errors('default')):>20s}"
        )


UNCERTAINTY_PARTS = ("force_noise", "touch_down", "encoder_clock", "sampling", "force_zero")


def uncertainty(trials: int, seed: int) -> None:
    print("\n## error / stated uncertainty of E_effective (against e_loop_j), told nothing")
    print(
        "| bench | force noise | setup | drops | n | RMS err mJ | mean u mJ | RMS err/u"
        " | max |err|/u | largest part |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    pooled: dict[str, list[float]] = {}
    for bench, foot in (("foot on its pad", {}), ("massless foot", {"foot_mass_kg": 0.0})):
        for noise in (0.03, 0.12):
            config = config_from_parameters({**foot, "force_noise_n": noise})
            for setup in ("spring_only", "diaphragm", "hydraulic_1214H", "hydraulic_1210M"):
                for mode in ("free", "slow"):
                    run = simulate_campaign(
                        setup, mode, trials=trials if mode == "free" else 3,
                        height_m=0.14 if mode == "free" else None, seed=seed, config=config,
                    )  # fmt: skip
                    got = feed(
                        DropAnalyser(AnalysisSettings(setup=setup)),
                        run.encoder_table(STAMP0), run.force_table(STAMP0),
                    )  # fmt: skip
                    rows = [(first_contact_of(got, d), d) for d in run.drops if d.e_loop_j]
                    rows = [(r, d) for r, d in rows if r.figures.get("e_effective_j") is not None]
                    if not rows:
                        continue
                    err = np.array([r.figures["e_effective_j"] - d.e_loop_j for r, d in rows])
                    u = np.array([r.figures["e_effective_uncertainty_j"] for r, _ in rows])
                    z = err / u
                    pooled.setdefault(mode, []).extend(z.tolist())
                    parts = {
                        k: np.sqrt(
                            np.mean([r.figures[f"e_effective_u_{k}_j"] ** 2 for r, _ in rows])
                        )
                        for k in UNCERTAINTY_PARTS
                    }
                    top = max(parts, key=parts.get)
                    print(
                        f"| {bench} | {noise:g} N | {setup} | {mode} | {len(z)}"
                        f" | {1e3 * math.sqrt(np.mean(err**2)):.2f} | {1e3 * u.mean():.2f}"
                        f" | {math.sqrt(np.mean(z**2)):.2f} | {np.abs(z).max():.2f}"
                        f" | {top} {1e3 * parts[top]:.2f} |",
                        flush=True,
                    )
    for mode, values in pooled.items():
        z = np.array(values)
        print(
            f"pooled {mode} drops: {len(z)}, RMS err/u {math.sqrt(np.mean(z**2)):.2f},"
            f" max |err|/u {np.abs(z).max():.2f}, beyond 3.5: {int((np.abs(z) > 3.5).sum())}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument(
        "--only",
        default="accuracy,composition,pulse,slow,overdamped,ablation,alignment,uncertainty",
    )
    args = parser.parse_args()
    parts = set(args.only.split(","))
    print(f"sim_accuracy: {args.trials} trials per campaign, seed {args.seed};", end=" ")
    print("load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    start = time.perf_counter()
    if parts & {"accuracy", "composition"}:
        measured = accuracy(args.trials, args.seed)
        if "composition" in parts:
            composition(measured)
    if "pulse" in parts:
        pulse(args.trials, args.seed)
    if "slow" in parts:
        slow(3, args.seed)
    if "overdamped" in parts:
        overdamped(3, args.seed)
    if "ablation" in parts:
        ablation(args.trials, args.seed)
    if "alignment" in parts:
        alignment(args.trials, args.seed)
    if "uncertainty" in parts:
        uncertainty(args.trials, args.seed)
    print(f"\n({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
