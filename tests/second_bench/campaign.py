"""A session on the bench: setups, free and slow trials, rests, condition messages.

:func:`build` lays the trials of a :class:`Plan` end to end on one clock
(seconds from the start of the recording): for each setup the condition
changes (free), its free drops follow (a hand holds the leg at the release
height, lets go, catches it at the apex after the last bounce and lifts it
to the next height), then the condition changes (slow) and the slow drops
follow (the hand lowers the leg onto the plate, presses it and lifts it);
a rest in the air separates setups. Release heights, holds and hand
strokes vary from trial to trial (``seed``), as a person's do.

:meth:`Campaign.record` samples the campaign with a pair of sensor models
into the contract's tables. The truths' times are on the generator's clock;
a row's stamp is ``stamp0`` plus its time.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace

import numpy as np

from second_bench.legs import DROP_MASS_KG, Foot, Knee
from second_bench.motion import (
    ContactTruth,
    Piece,
    evaluate,
    foot_free_drop,
    hand_move,
    hold,
    massless_free_drop,
    slow_drop,
)
from second_bench.sensors import EncoderModel, ForceModel, encoder_table, force_table

STAMP0 = 1.765e9  # where the recording's clock stands at the generator's t = 0 (s)


@dataclass(frozen=True)
class Setup:
    name: str
    knee: Knee
    foot: Foot | None = None
    orifice: str | None = None


#: The legs the checks run on (module legs): dampers whose force steps at
#: touch-down (viscous 50 N s/m, about 154 mJ from 14 cm; Coulomb 15 N,
#: about 175 mJ), the spring alone, and the 15 g foot on its sole.
SETUPS = {
    s.name: s
    for s in (
        Setup("viscous", Knee(viscous_nspm=50.0), orifice="50 Ns/m"),
        Setup("coulomb", Knee(coulomb_n=15.0), orifice="15 N"),
        Setup("spring_only", Knee()),
        Setup("foot_viscous", Knee(viscous_nspm=50.0), Foot(), orifice="50 Ns/m"),
        Setup("foot_spring_only", Knee(), Foot()),
    )
}


@dataclass(frozen=True)
class Plan:
    setups: tuple[Setup, ...]
    free_trials: int = 3
    slow_trials: int = 0
    height_m: float = 0.14  # the condition's release height
    height_spread_m: float = 0.003  # each trial's height within +- this of it
    bounces: int = 1
    #: A slow drop is pressed this much (times 1 to 1.5) beyond the deepest
    #: free drop of its setup, as a researcher presses past it to cut the loop.
    slow_beyond_m: float = 0.005
    slow_above_m: float = 0.02  # where a slow stroke starts, above touch-down
    seed: int = 0


@dataclass
class Campaign:
    pieces: list[Piece]
    truths: list[ContactTruth]
    conditions: list[tuple[float, str]]  # (time, legdrop/condition JSON)
    t_end: float

    def hip_and_force(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True hip height (m) and plate force (N) at times ``t`` (clamped to the campaign)."""
        return evaluate(self.pieces, t)

    def record(
        self,
        encoder: EncoderModel,
        force: ForceModel,
        *,
        seed: int = 0,
        encoder_gaps: tuple[tuple[float, float], ...] = (),
        force_gaps: tuple[tuple[float, float], ...] = (),
    ) -> Recording:
        rng = np.random.default_rng(seed)
        enc = encoder_table(
            encoder, lambda t: self.hip_and_force(t)[0], self.t_end,
            stamp0=STAMP0, rng=rng, gaps=encoder_gaps,
        )  # fmt: skip
        frc = force_table(
            force, lambda t: self.hip_and_force(t)[1], self.t_end,
            stamp0=STAMP0, rng=rng, gaps=force_gaps,
        )  # fmt: skip
        return Recording(enc, frc, [(STAMP0 + t, text) for t, text in self.conditions], self)

    def first_contacts(self, mode: str = "free") -> list[ContactTruth]:
        return [t for t in self.truths if t.bounce == 0 and t.mode == mode]


@dataclass
class Recording:
    encoder: np.ndarray
    force: np.ndarray
    conditions: list[tuple[float, str]]  # (stamp, JSON)
    campaign: Campaign = field(repr=False)


def condition_json(setup: Setup, drop: str, height_m: float) -> str:
    """legdrop/condition as condition_node publishes it (DESIGN.md 4; sorted keys)."""
    return json.dumps(
        {
            "setup": setup.name,
            "orifice": setup.orifice,
            "drop": drop,
            "height_m": height_m,
            "mass_kg": DROP_MASS_KG,
        },
        sort_keys=True,
    )


def build(plan: Plan) -> Campaign:
    """The campaign of ``plan`` (module doc)."""
    rng = np.random.default_rng(plan.seed)
    l0 = Knee().rest_length_m
    pieces: list[Piece] = []
    truths: list[ContactTruth] = []
    conditions: list[tuple[float, str]] = []
    t, y = 0.0, l0 + plan.height_m

    def go(duration: float, y_to: float) -> None:
        nonlocal t, y
        pieces.append(hand_move(t, duration, y, y_to))
        t, y = t + duration, y_to

    def wait(duration: float) -> None:
        nonlocal t
        pieces.append(hold(t, t + duration, y))
        t += duration

    wait(1.0)
    for setup in plan.setups:
        conditions.append((t + 0.1, condition_json(setup, "free", plan.height_m)))
        wait(0.5)
        for trial in range(1, plan.free_trials + 1):
            height = plan.height_m + rng.uniform(-1.0, 1.0) * plan.height_spread_m
            go(rng.uniform(0.4, 0.7), l0 + height)
            wait(rng.uniform(0.3, 0.6))
            if setup.foot is None:
                motion = massless_free_drop(setup.knee, height, t, bounces=plan.bounces)
            else:
                motion = foot_free_drop(setup.knee, setup.foot, height, t, bounces=plan.bounces)
            _take(motion, setup, trial, pieces, truths)
            t, y = motion.t_end, motion.hip_end_m
        deepest = max(
            (tr.max_compression_m for tr in truths if tr.setup == setup.name), default=0.065
        )
        if plan.slow_trials:
            conditions.append((t + 0.1, condition_json(setup, "slow", plan.height_m)))
        for trial in range(1, plan.slow_trials + 1):
            above = plan.slow_above_m * rng.uniform(0.8, 1.2)
            go(rng.uniform(0.5, 0.8), l0 + above)
            wait(rng.uniform(0.3, 0.6))
            motion = slow_drop(
                setup.knee, setup.foot, t, above_m=above,
                depth_m=deepest + plan.slow_beyond_m * rng.uniform(1.0, 1.5),
                down_s=rng.uniform(0.8, 1.2), up_s=rng.uniform(0.8, 1.2),
            )  # fmt: skip
            _take(motion, setup, trial, pieces, truths)
            t, y = motion.t_end, motion.hip_end_m
        go(0.5, l0 + plan.height_m)
        wait(1.0)
    return Campaign(pieces, truths, conditions, t)


def _take(motion, setup: Setup, trial: int, pieces: list, truths: list) -> None:
    pieces += motion.pieces
    truths += [replace(tr, setup=setup.name, trial=trial) for tr in motion.truths]


def composition_truth(campaign: Campaign, setup: str) -> dict[str, float | None]:
    """The setup's E_effective (mean of its free first contacts), c* (their
    mean maximum compression) and E_cfriction (mean of its slow loops cut at c*)."""
    free = [t for t in campaign.first_contacts("free") if t.setup == setup]
    slow = [t for t in campaign.first_contacts("slow") if t.setup == setup]
    if not free:
        return {"e_effective_j": None, "c_star_m": None, "e_cfriction_j": None}
    c_star = float(np.mean([t.max_compression_m for t in free]))
    cuts = [c for c in (t.loop_cut_j(c_star) for t in slow) if c is not None]
    return {
        "e_effective_j": float(np.mean([t.e_effective_j for t in free])),
        "c_star_m": c_star,
        "e_cfriction_j": float(np.mean(cuts)) if cuts else None,
    }
