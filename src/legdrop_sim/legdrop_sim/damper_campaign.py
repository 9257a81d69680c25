"""Campaigns of isolated damper drops, through the same sensor models as leg drops.

:func:`simulate_damper_campaign` puts drops of the damper alone
(:mod:`legdrop_sim.damper_model`) one after another on a
:class:`legdrop_sim.timeline.Timeline`, with the hand lifting the damper
back between them, and reads the streams as the nodes publish them, so that
:func:`legdrop_sim.bag.write_bag` writes them to a bag (condition setup
``damper_only``).

No ROS here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from legdrop_daq.contract import Condition
from legdrop_sim.campaign import END_HOLD_S, Campaign
from legdrop_sim.config import Setup, SimConfig
from legdrop_sim.damper_model import (
    DAMPER_SETUP,
    ISOLATED_DAMPER,
    ISOLATED_MASS_KG,
    D,
    DamperBody,
    DamperDrop,
    DamperDropError,
    DamperDropTruth,
    damper_body,
    simulate_damper_drop,
)
from legdrop_sim.drop import Damper
from legdrop_sim.sensors import EncoderSampler
from legdrop_sim.timeline import Span, Timeline, hold, read_streams


def _move(t0: float, y0: float, y1: float, speed: float) -> tuple[float, Any]:
    """A hand move from y0 to y1 starting at t0, smooth (half a cosine), at
    most ``speed``; (end time, height function)."""
    dur = max(abs(y1 - y0) * math.pi / (2.0 * speed), 1e-3)

    def hip(t: np.ndarray) -> np.ndarray:
        tau = np.clip((np.asarray(t) - t0) / dur, 0.0, 1.0)
        return y0 + (y1 - y0) * 0.5 * (1.0 - np.cos(math.pi * tau))

    return t0 + dur, hip


def damper_setup(body: DamperBody, name: str = DAMPER_SETUP, orifice: str | None = None) -> Setup:
    """The campaign's setup: ``name`` with the damper's rate at the reference
    speed and its Coulomb part and return spring (what the condition and
    the bag carry)."""
    law = body.law
    return Setup(
        name,
        Damper(
            viscous_nspm=law.linear_nspm + law.quadratic_nsspm2,
            coulomb_n=body.coulomb_n,
            return_n=body.return_n,
            return_npm=body.return_npm,
        ),
        "the damper alone, dropped onto the plate",
        orifice,
    )


def simulate_damper_campaign(
    body: DamperBody | None = None,
    trials: int = 3,
    height_m: float = 0.05,
    *,
    seed: int = 0,
    config: SimConfig | None = None,
    setup: str = DAMPER_SETUP,
    orifice: str | None = None,
    mass_kg: float | None = None,
) -> Campaign:
    """``trials`` drops of the damper alone from ``height_m`` (scattered by the
    config's ``height_jitter_m``), as a :class:`Campaign` whose ``drops`` are
    :class:`DamperDropTruth`.

    Without a ``body``: the damper the paper characterised alone
    (:data:`ISOLATED_DAMPER`, at ``orifice``, default its medium one) of the
    config's setups, of ``mass_kg`` (default 0.28 kg). The condition carries
    the orifice.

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
    cfg = config or SimConfig()
    if body is None:
        name, medium = ISOLATED_DAMPER
        orifice = orifice or medium
        source = cfg.setup(name, orifice)
        body = damper_body(source.damper, cfg.effects, mass_kg or ISOLATED_MASS_KG)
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
        timeline.add(hold(t, t_release, h, 0.0))
        drop = simulate_damper_drop(body, h, t_release_s=t_release)
        timeline.add(Span(t_release, drop.t_end_s, drop.height, drop.force))
        t_off, y_top = _rest_and_unload(timeline, drop, body, cfg)
        h_next = release_height() if trial < trials else h
        # heights are of the body, zero at touch-down; the rod is pulled out
        # again before the next drop, so its tip is h_next above the plate
        t_up, lift = _move(t_off, y_top, h_next, cfg.lift_speed_mps)
        timeline.add(Span(t_off, t_up, lift, lambda tt: np.zeros(len(tt))))
        truths.append(_with_end(drop.truth(trial, setup), t_up))
        t, h = t_up, h_next
    period = cfg.batch_period_s
    end_s = math.ceil((t + END_HOLD_S) / period - 1e-9) * period
    timeline.add(hold(t, end_s, h, 0.0))
    encoder, force = _sample_streams(timeline, cfg, end_s, enc_rng, force_rng)
    condition = Condition(
        setup=setup, drop="free", mass_kg=body.mass_kg, height_m=height_m, orifice=orifice
    )
    return Campaign(
        condition=condition,
        setup=damper_setup(body, setup, orifice),
        config=cfg,
        seed=int(seed),
        drops=truths,  # type: ignore[arg-type]  # the same campaign, a damper's truth
        timeline=timeline,
        encoder=encoder,
        force=force,
        duration_s=end_s,
    )


def _rest_and_unload(
    timeline: Timeline, drop: DamperDrop, body: DamperBody, cfg: SimConfig
) -> tuple[float, float]:
    """The damper rests on the plate for ``rest_s``, then the hand takes its
    weight over ``hand_ramp_s``: the contact spring and the end stop relax
    (quasi-static). Returns the end of the unloading and the body's height
    there."""
    end = drop.states(drop.t_end_s)
    y_end = float(drop.height(drop.t_end_s)[0])
    f_end = float(drop.force(drop.t_end_s)[0])
    t = drop.t_end_s + cfg.rest_s
    timeline.add(hold(drop.t_end_s, t, y_end, f_end))
    over = max(float(end[0, D]) - body.stroke_m, 0.0)
    rise = f_end / body.contact_stiffness_npm + max(
        over - body.coulomb_n / body.stop_stiffness_npm, 0.0
    )
    t_off = t + cfg.hand_ramp_s

    def unload_hip(tt: np.ndarray) -> np.ndarray:
        return y_end + rise * (np.asarray(tt) - t) / cfg.hand_ramp_s

    def unload_force(tt: np.ndarray) -> np.ndarray:
        return f_end * (1.0 - (np.asarray(tt) - t) / cfg.hand_ramp_s)

    timeline.add(Span(t, t_off, unload_hip, unload_force))
    return t_off, y_end + rise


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
    """Both streams from the start, as the nodes publish them, read by a fresh
    encoder model (seeded by ``enc_rng``) and the config's force channel."""
    encoder = EncoderSampler(cfg.encoder, enc_rng)
    return read_streams(timeline, cfg, encoder, force_rng, until_s=until_s)
