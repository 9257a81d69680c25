"""A campaign: a sequence of drops on the simulated bench, with streams and truth.

The one entry point for tests, the sim node, the bag writer and the
whole-bench integration::

    from legdrop_sim.campaign import simulate_campaign
    run = simulate_campaign("hydraulic_1214H", "free", trials=3, height_m=0.14, seed=1)
    run.encoder          # N x 4: index, stamp_s, position_m, flags (as the encoder node publishes)
    run.force            # M x 4: index, stamp_s, force_n, flags (as the force bridge publishes)
    run.drops[0]         # DropTruth: the true figures of the first drop
    run.hip_height(t)    # true hip height (m) at any times t (s), vectorised
    run.ground_force(t)  # true vertical ground reaction force (N)

Stamps run from 0 at the start of the campaign (``run.encoder_table(t0)``
shifts them to a clock). Sample i of a stream is taken at i / rate.

What happens, trial by trial:
- free: the leg is held at its release height for ``pause_s``, released,
  falls, bounces until it rests on the plate (or the hand catches it after
  ``max_fall_s``), rests ``rest_s`` and is lifted back by hand to the next
  release height (scattered by ``height_jitter_m``);
- slow: the leg is held with the foot ``slow_clearance_m`` above the plate,
  lowered by hand at ``slow_speed_mps`` (scattered by 10 % between trials)
  until the leg is pressed to ``slow_press_m`` of compression, and lifted
  back at the same speed (DESIGN.md 1).
The campaign ends with the leg held still for a second, on a batch boundary.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from legdrop_daq.contract import DROP_MODES, Condition, ConditionError
from legdrop_sim.config import Setup, SimConfig, SimConfigError
from legdrop_sim.drop import DropError
from legdrop_sim.effects import BenchError
from legdrop_sim.fall import simulate_fall
from legdrop_sim.hand import HandMotion, hand_motion
from legdrop_sim.leg import LegError
from legdrop_sim.publication import Batcher, Frame
from legdrop_sim.sensors import EncoderSampler
from legdrop_sim.timeline import Span, Timeline, hold, read_streams
from legdrop_sim.truth import DropTruth

#: The campaign ends with the leg held still this long.
END_HOLD_S = 1.0


class CampaignError(ValueError):
    """A campaign that cannot be simulated as asked (the message says why)."""


@dataclass
class Campaign:
    """The result of :func:`simulate_campaign` (see the module doc)."""

    condition: Condition
    setup: Setup
    config: SimConfig
    seed: int
    drops: list[DropTruth]
    timeline: Timeline
    encoder: np.ndarray
    force: np.ndarray
    duration_s: float

    def hip_height(self, t: np.ndarray | float) -> np.ndarray:
        """True hip height (m) at campaign times ``t`` (s)."""
        return self.timeline.hip_height(t)

    def ground_force(self, t: np.ndarray | float) -> np.ndarray:
        """True vertical ground reaction force (N) at campaign times ``t`` (s)."""
        return self.timeline.ground_force(t)

    def encoder_table(self, t0: float = 0.0) -> np.ndarray:
        """The encoder stream with stamps on a clock whose campaign start is ``t0``."""
        return _shifted(self.encoder, t0, self.config.encoder_rate_hz)

    def force_table(self, t0: float = 0.0) -> np.ndarray:
        return _shifted(self.force, t0, self.config.force_rate_hz)

    def trial_at(self, t: float) -> int:
        """Number (1-based) of the trial going on at campaign time ``t``."""
        for drop in self.drops:
            if t < drop.t_end_s:
                return drop.trial
        return len(self.drops)


def _shifted(table: np.ndarray, t0: float, rate: float) -> np.ndarray:
    out = table.copy()
    out[:, 1] = t0 + out[:, 0] / rate
    return out


class CampaignBuilder:
    """Simulates a campaign trial by trial (the sim node does it while publishing).

    ``next_trial()`` adds one drop to the timeline and returns its truth;
    ``sample(until_s)`` returns the encoder and force rows taken before
    ``until_s`` that were not returned before. :func:`simulate_campaign`
    does both to the end.
    """

    def __init__(
        self,
        setup: str | Setup,
        mode: str,
        trials: int,
        height_m: float | None = 0.14,
        *,
        mass_kg: float | None = None,
        seed: int = 0,
        config: SimConfig | None = None,
        orifice: str | None = None,
    ) -> None:
        self.config = config or SimConfig()
        self.setup = setup if isinstance(setup, Setup) else self.config.setup(setup, orifice)
        if mode not in DROP_MODES:
            raise CampaignError(f"mode must be one of {', '.join(DROP_MODES)}, got {mode!r}")
        if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
            raise CampaignError(f"trials must be a whole number >= 1, got {trials!r}")
        if mode == "free" and not (
            isinstance(height_m, (int, float)) and math.isfinite(height_m) and height_m >= 0
        ):
            raise CampaignError(f"a free drop needs a height >= 0 m, got {height_m!r}")
        leg = self.config.leg
        if mass_kg is not None:
            try:
                leg = leg.scaled(mass_kg=mass_kg)
            except LegError as exc:
                raise CampaignError(str(exc)) from None
        if self.config.effects.foot_mass_kg >= leg.mass_kg:
            raise CampaignError(
                f"the drop mass {leg.mass_kg:g} kg must exceed the foot mass"
                f" {self.config.effects.foot_mass_kg:g} kg"
            )
        self.leg = leg
        self.mode = mode
        self.trials = trials
        self.height_m = float(height_m) if (mode == "free" and height_m is not None) else None
        self.seed = int(seed)
        try:
            self.condition = Condition(
                setup=self.setup.name,
                drop=mode,
                mass_kg=leg.mass_kg,
                height_m=self.height_m,
                orifice=self.setup.orifice,
            )
        except ConditionError as exc:
            raise CampaignError(str(exc)) from None
        motion, enc, frc = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
        self._motion_rng = motion
        self._force_rng = frc
        self._encoder = EncoderSampler(self.config.encoder, enc)
        self.timeline = Timeline()
        self.drops: list[DropTruth] = []
        l0 = leg.rest_length_m
        self._knee = l0  # leg length of the hanging leg
        self._on_plate = False
        self._hip = self._start_hip()
        self._t = 0.0
        self._next_encoder = 0
        self._next_force = 0
        self.finished = False
        self.duration_s: float | None = None

    # -- the motion ---------------------------------------------------------

    def _start_hip(self) -> float:
        l0 = self.leg.rest_length_m
        if self.mode == "slow":
            return l0 + self.config.slow_clearance_m
        return self._release_hip()

    def _release_hip(self) -> float:
        assert self.height_m is not None
        jitter = self._motion_rng.normal(0.0, self.config.height_jitter_m)
        return self.leg.rest_length_m + max(0.0, self.height_m + jitter)

    def next_trial(self) -> DropTruth:
        """Simulate the next drop (and the end of the campaign after the last)."""
        if self.finished:
            raise CampaignError("the campaign is complete")
        trial = len(self.drops) + 1
        cfg = self.config
        hold_end = self._t + cfg.pause_s
        self.timeline.add(hold(self._t, hold_end, self._hip, 0.0))
        try:
            if self.mode == "free":
                truth = self._free_drop(trial, hold_end)
            else:
                truth = self._slow_drop(trial, hold_end)
        except (BenchError, DropError, LegError) as exc:
            raise CampaignError(f"trial {trial}: {exc}") from None
        if trial == self.trials:
            self._finish()
        return truth

    def _free_drop(self, trial: int, t_release: float) -> DropTruth:
        cfg, leg = self.config, self.leg
        damper = self.setup.damper
        fall = simulate_fall(
            leg,
            damper,
            cfg.effects,
            self._hip,
            knee_length_m=self._knee,
            t_release_s=t_release,
            max_fall_s=cfg.max_fall_s,
        )
        self.timeline.add(Span(t_release, fall.t_end_s, fall.hip_height, fall.force))
        first = fall.first_contact()
        if first is None:
            raise CampaignError(f"trial {trial}: the leg never reached the plate")
        clearance = self._hip - self._knee
        y_rest = float(fall.final_state[0])
        t = fall.t_end_s
        if fall.settled:
            self.timeline.add(hold(t, t + cfg.rest_s, y_rest, fall.rest_force_n))
            t += cfg.rest_s
        # lifted back by hand (caught by hand first if it did not come to rest)
        next_hip = self._release_hip() if trial < self.trials else leg.rest_length_m + self.height_m
        hand = hand_motion(
            leg,
            damper,
            cfg.effects,
            t0=t,
            hip_m=y_rest,
            targets=[next_hip],
            speed_mps=cfg.lift_speed_mps,
            knee_length_m=fall.knee_length_m,
            on_plate=fall.final_contact,
            ramp_s=cfg.hand_ramp_s,
        )
        self._add_hand(hand)
        truth = DropTruth(
            trial=trial,
            setup=self.setup.name,
            mode="free",
            mass_kg=leg.mass_kg,
            height_m=clearance,
            e_total_j=leg.mass_kg * leg.gravity_mps2 * clearance,
            t_start_s=t_release,
            first_contact=first,
            contacts=len(fall.contacts()),
            t_rest_s=fall.t_end_s if fall.settled else None,
            t_end_s=self._t,
        )
        self.drops.append(truth)
        self._hip = next_hip
        return truth

    def _slow_drop(self, trial: int, t_start: float) -> DropTruth:
        cfg, leg = self.config, self.leg
        l0 = leg.rest_length_m
        speed = cfg.slow_speed_mps * float(self._motion_rng.uniform(0.9, 1.1))
        bottom = l0 - cfg.slow_press_m
        hand = hand_motion(
            leg,
            self.setup.damper,
            cfg.effects,
            t0=t_start,
            hip_m=self._hip,
            targets=[bottom, self._hip],
            speed_mps=speed,
            knee_length_m=self._knee,
            on_plate=self._on_plate,
            ramp_s=cfg.hand_ramp_s,
        )
        first = hand.press_contact()
        if first is None:
            raise CampaignError(f"trial {trial}: the slow drop never reached the plate")
        self._add_hand(hand)
        truth = DropTruth(
            trial=trial,
            setup=self.setup.name,
            mode="slow",
            mass_kg=leg.mass_kg,
            height_m=None,
            e_total_j=None,
            t_start_s=t_start,
            first_contact=first,
            contacts=1,
            t_rest_s=None,
            t_end_s=self._t,
        )
        self.drops.append(truth)
        return truth

    def _add_hand(self, hand: HandMotion) -> None:
        if hand.t1 > hand.t0:
            self.timeline.add(Span(hand.t0, hand.t1, hand.hip_height, hand.force_at))
        self._t = hand.t1
        self._knee = hand.knee_length_m
        self._on_plate = hand.on_plate
        self._hip = float(hand.hip[-1])

    def _finish(self) -> None:
        period = self.config.batch_period_s
        end = math.ceil((self._t + END_HOLD_S) / period - 1e-9) * period
        force = 0.0
        if self._on_plate:
            force = float(self.timeline.ground_force(self._t)[0])
        self.timeline.add(hold(self._t, end, self._hip, force))
        self._t = end
        self.duration_s = end
        self.finished = True

    # -- the sensors --------------------------------------------------------

    @property
    def simulated_until_s(self) -> float:
        return self._t

    @property
    def encoder_samples(self) -> int:
        """Encoder samples returned by :meth:`sample` so far."""
        return self._next_encoder

    @property
    def force_samples(self) -> int:
        return self._next_force

    def sample(self, until_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(encoder rows, force rows) taken before ``until_s`` (default: as far as
        simulated) and not returned before; stamps from 0."""
        until = self._t if until_s is None else min(until_s, self._t)
        encoder, force = read_streams(
            self.timeline, self.config, self._encoder, self._force_rng, until_s=until,
            first=(self._next_encoder, self._next_force),
        )  # fmt: skip
        self._next_encoder += len(encoder)
        self._next_force += len(force)
        return encoder, force

    def run(self) -> Iterator[tuple[DropTruth, np.ndarray, np.ndarray]]:
        """Each trial in turn: its truth and the stream rows it completed."""
        while not self.finished:
            truth = self.next_trial()
            encoder, force = self.sample()
            yield truth, encoder, force


def status_function(
    setup: str, mode: str, trials: int, drops: list[DropTruth], config: SimConfig
) -> Callable[[float], tuple[int, str, dict[str, object]]]:
    """The simulator's /diagnostics status at campaign time t (for a Batcher)."""

    def status(t: float) -> tuple[int, str, dict[str, object]]:
        trial = next((d.trial for d in drops if t < d.t_end_s), len(drops))
        return (
            0,
            f"{mode} drops of {setup}: trial {trial} of {trials}",
            {
                "setup": setup,
                "mode": mode,
                "trial": trial,
                "trials": trials,
                "sim_time_s": f"{t:.2f}",
                "encoder_samples": round(t * config.encoder_rate_hz),
                "force_samples": round(t * config.force_rate_hz),
            },
        )

    return status


def campaign_frames(
    campaign: Campaign, t0: float = 0.0, dashboard_rate_hz: float = 100.0
) -> list[Frame]:
    """Every frame the sim node would publish for ``campaign`` started at clock ``t0``."""
    cfg = campaign.config
    status = status_function(
        campaign.setup.name, campaign.condition.drop, len(campaign.drops), campaign.drops, cfg
    )
    batcher = Batcher(
        cfg.encoder_rate_hz,
        cfg.force_rate_hz,
        cfg.batch_period_s,
        t0=t0,
        dashboard_rate_hz=dashboard_rate_hz,
        status=status,
    )
    batcher.push(campaign.encoder, campaign.force)
    return batcher.frames()


def simulate_campaign(
    setup: str | Setup = "spring_only",
    mode: str = "free",
    trials: int = 10,
    height_m: float | None = 0.14,
    *,
    mass_kg: float | None = None,
    seed: int = 0,
    config: SimConfig | None = None,
    orifice: str | None = None,
) -> Campaign:
    """Simulate ``trials`` drops of ``setup`` ("free" or "slow"); see the module doc.

    ``orifice`` selects the setup's orifice setting (default: the one of the
    paper's table); ``mass_kg`` (default: the config's leg) is the drop
    mass; ``height_m`` the foot clearance of free drops; ``seed`` makes
    noise and scatter repeatable. Raises :class:`CampaignError` (or SimConfigError) with the
    reason when the campaign cannot be simulated.
    """
    builder = CampaignBuilder(
        setup, mode, trials, height_m, mass_kg=mass_kg, seed=seed, config=config, orifice=orifice
    )
    encoders, forces = [], []
    for _, encoder, force in builder.run():
        encoders.append(encoder)
        forces.append(force)
    assert builder.duration_s is not None
    return Campaign(
        condition=builder.condition,
        setup=builder.setup,
        config=builder.config,
        seed=builder.seed,
        drops=builder.drops,
        timeline=builder.timeline,
        encoder=np.concatenate(encoders),
        force=np.concatenate(forces),
        duration_s=builder.duration_s,
    )


__all__ = [
    "Campaign",
    "CampaignBuilder",
    "CampaignError",
    "DropTruth",
    "SimConfigError",
    "Timeline",
    "campaign_frames",
    "simulate_campaign",
    "status_function",
]
