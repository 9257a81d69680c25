"""A damper with a return spring (legdrop_sim.dynamics, hand, damper_model):
the cable stays taut while the damper can follow the knee, the spring's
energy is lost to the leg when the cable goes slack, and the books balance.
Checked against energy balances and the same motions without the spring."""

from __future__ import annotations

import numpy as np
import pytest

from legdrop_sim.damper_model import D, DamperBody, simulate_damper_drop
from legdrop_sim.drop import Damper, DropError, simulate_drop
from legdrop_sim.dynamics import EXT, W_COULOMB, W_PAD, W_STOP, W_VISCOUS
from legdrop_sim.effects import BenchEffects, OrificeLaw
from legdrop_sim.fall import simulate_fall
from legdrop_sim.hand import hand_motion
from legdrop_sim.leg import Leg

LEG = Leg()
L0 = LEG.rest_length_m
RETURNING = Damper(viscous_nspm=20.0, orifice_share=0.0, coulomb_n=0.3, return_n=4.0,
                   return_npm=200.0)  # fmt: skip


def _books(fall) -> float:
    """Mechanical energy lost minus the energy booked as dissipated (J)."""
    dyn = fall.dynamics
    start = dyn.energy(fall.state_at(fall.t_release_s))
    end = dyn.energy(fall.final_state, taut=fall.final_mode != EXT)
    booked = sum(fall.final_state[k] for k in (W_COULOMB, W_VISCOUS, W_PAD, W_STOP))
    return start - end - booked


@pytest.mark.parametrize("foot_kg", [0.0, 0.012], ids=["rigid plate", "foot on pad"])
def test_a_fall_with_a_return_spring_keeps_its_books(foot_kg):
    effects = BenchEffects(foot_mass_kg=foot_kg)
    fall = simulate_fall(LEG, RETURNING, effects, L0 + 0.14, max_fall_s=1.5)
    assert abs(_books(fall)) < 1e-6
    assert "slack" in [e.kind for e in fall.events]  # the cable went slack as the knee extended


def test_the_spring_energy_left_when_the_cable_goes_slack_is_booked_as_viscous_loss():
    # a stiff flow: the piston returns slower than the knee extends, the cable
    # goes slack soon after mid-stance with the spring still compressed
    stiff = Damper(viscous_nspm=200.0, orifice_share=0.0, return_n=4.0)
    fall = simulate_fall(LEG, stiff, BenchEffects(), L0 + 0.14, max_fall_s=0.5)
    slack = next(e for e in fall.events if e.kind == "slack")
    k = next(i for i, p in enumerate(fall.phases) if p.t0 == slack.t)
    before = fall.phases[k - 1].sol(slack.t)[W_VISCOUS]
    after = fall.phases[k].sol(slack.t)[W_VISCOUS]
    held = fall.dynamics.return_energy(slack.state[0] - slack.state[2])
    assert held > 0.01  # about 4 N over the stroke
    assert after - before == pytest.approx(held, rel=1e-9)


def test_a_slow_press_gets_the_return_springs_energy_back():
    # at hand speed the spring pushes the piston out as fast as the knee
    # extends: the loop is the friction's work plus what the springs still
    # hold where the foot leaves the plate, as without a return spring
    effects = BenchEffects(foot_mass_kg=0.0)
    top = L0 + 0.02
    for damper in (Damper(), Damper(orifice_share=0.0, coulomb_n=0.3, return_n=4.0,
                                    return_npm=200.0)):  # fmt: skip
        hand = hand_motion(
            LEG, damper, effects, t0=0.0, hip_m=top, targets=[L0 - 0.06, top], speed_mps=0.03,
            knee_length_m=L0, on_plate=False,
        )  # fmt: skip
        f, y = hand.force, hand.hip
        loop = float(-np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(y)))
        worked = hand.dissipated["cfriction"][-1] + hand.dissipated["viscous"][-1]
        length = hand.knee_length_m  # held by friction after the foot left the plate
        dyn = simulate_fall(LEG, damper, effects, L0 + 0.01, max_fall_s=0.01).dynamics
        left = float(LEG.spring_energy(length)) + dyn.return_energy(length)
        assert loop == pytest.approx(worked + left, abs=2e-6)


def test_the_papers_model_refuses_a_return_spring():
    with pytest.raises(DropError, match="no return spring"):
        simulate_drop(0.14, RETURNING)


def test_a_return_spring_stronger_than_the_weight_pushes_the_damper_back_out():
    # 280 g (2.75 N) on a 4.9 N return spring: after the impact the piston
    # returns onto its top stop; the books balance on the way
    body = DamperBody(mass_kg=0.28, law=OrificeLaw(linear_nspm=67.0), coulomb_n=0.12,
                      return_n=4.9)  # fmt: skip
    drop = simulate_damper_drop(body, 0.02)
    assert "top" in [k for _, k in drop.events]
    assert drop.states(drop.t_end_s)[0, D] == pytest.approx(0.0, abs=1e-8)
    assert drop.energy_error_j < 1e-7
    truth = drop.truth()
    # the loading work exceeds what was dissipated by then: the spring held some
    assert truth.e_loading_j > truth.e_settling_j
