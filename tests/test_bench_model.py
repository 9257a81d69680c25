"""The bench around the leg (legdrop_sim.bench): friction, the unsprung foot,
bounces, the hand. Checked against the paper's model, energy balances and
closed forms of the knee's friction work."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from legdrop_sim.bench import (
    V_FOOT,
    V_HIP,
    W_COULOMB,
    W_LOOP,
    W_PAD,
    W_STOP,
    W_VISCOUS,
    Y_FOOT,
    Y_HIP,
    BenchEffects,
    OrificeLaw,
    hand_motion,
    simulate_fall,
)
from legdrop_sim.drop import Damper, simulate_drop
from legdrop_sim.leg import Leg

LEG = Leg()
L0 = LEG.rest_length_m
H0 = 0.14
G = 9.81


@pytest.mark.parametrize(
    "damper", [Damper(), Damper(viscous_nspm=120.0), Damper(coulomb_n=30.0)], ids=str
)
def test_with_every_effect_off_the_bench_is_the_papers_model(damper):
    fall = simulate_fall(LEG, damper, BenchEffects.ideal(), L0 + H0, max_fall_s=0.5)
    first = fall.first_contact()
    paper = simulate_drop(H0, damper)
    assert first.t_touch_down_s == pytest.approx(paper.t_touch_down_s, abs=1e-9)
    assert first.t_mid_stance_s == pytest.approx(paper.t_mid_stance_s, abs=1e-7)
    assert first.t_end_s == pytest.approx(paper.t_lift_off_s, abs=1e-7)
    assert first.lift_off_speed_mps == pytest.approx(paper.lift_off_speed_mps, abs=1e-7)
    assert first.max_compression_m == pytest.approx(paper.max_compression_m, abs=1e-8)
    assert first.peak_force_n == pytest.approx(paper.peak_force_n, rel=1e-5)
    assert first.e_dissipated_j == pytest.approx(paper.e_dissipated_j, abs=1e-7)
    assert first.e_loop_j == pytest.approx(paper.e_dissipated_j, abs=1e-7)
    assert first.e_impact_j == 0.0


def _energy_books_balance(fall) -> float:
    start = fall.state_at(fall.t_release_s)
    lost = fall.dynamics.energy(start) - fall.dynamics.energy(fall.final_state)
    booked = sum(fall.final_state[k] for k in (W_COULOMB, W_VISCOUS, W_PAD, W_STOP))
    return lost - booked


@pytest.mark.parametrize(
    "damper", [Damper(), Damper(viscous_nspm=91.0, coulomb_n=1.0), Damper(coulomb_n=10.0)], ids=str
)
def test_every_joule_lost_is_booked_to_a_part(damper):
    fall = simulate_fall(LEG, damper, BenchEffects(), L0 + H0, max_fall_s=1.5)
    assert abs(_energy_books_balance(fall)) < 1e-6
    first = fall.first_contact()
    s_td, s_lo = fall.state_at(first.t_touch_down_s), fall.state_at(first.t_end_s)
    lost = fall.dynamics.energy(s_td) - fall.dynamics.energy(s_lo)
    assert first.e_dissipated_j == pytest.approx(lost, abs=1e-7)
    assert first.e_impact_j > 0.005  # the foot's impact costs energy
    assert first.e_cfriction_j > 0.0


def test_loop_of_a_massless_foot_is_the_loss_plus_the_spring_energy_friction_leaves():
    # rigid plate, massless foot: -int F dy = dissipated + U_spring at lift-off
    effects = BenchEffects(joint_friction_nm=0.03, foot_mass_kg=0.0)
    fall = simulate_fall(LEG, Damper(), effects, L0 + H0, max_fall_s=0.5)
    first = fall.first_contact()
    assert first.lifted_off and first.e_impact_j == 0.0
    y_lo = float(fall.state_at(first.t_end_s)[Y_HIP])
    assert y_lo < L0  # friction: the foot leaves before the leg is fully extended
    assert first.e_loop_j == pytest.approx(
        first.e_dissipated_j + float(LEG.spring_energy(y_lo)), abs=1e-8
    )


def test_the_plate_sees_the_foot_stopped_while_the_hip_moves_on():
    # The plate force is m_f (y_f'' + g) + m_h (y_h'' + g) (Newton, hip and
    # foot), so the loop -int F dy_h = -dKE_hip - m g dy_h - m_f int y_f'' y_h' dt.
    # The last term, the foot's momentum stopped while the hip moves on, is
    # about m_f v_TD^2 (twice the foot's kinetic energy, of which the foot's
    # pad and stop dissipate one) when the hip keeps its speed while the
    # foot stops: on a stiff pad the loop exceeds the loss by m_f v_TD^2 / 2.
    stiff = BenchEffects(pad_stiffness_npm=1.0e5)
    first = simulate_fall(LEG, Damper(), stiff, L0 + H0, max_fall_s=0.5).first_contact()
    foot_kinetic = 0.5 * stiff.foot_mass_kg * first.touch_down_speed_mps**2
    assert first.e_loop_j - first.e_dissipated_j == pytest.approx(foot_kinetic, rel=0.03)

    effects = BenchEffects()  # the default pad: the hip slows while the foot stops
    fall = simulate_fall(LEG, Damper(), effects, L0 + H0, max_fall_s=0.5)
    first = fall.first_contact()
    t = np.linspace(first.t_touch_down_s, first.t_end_s, 200001)
    s = fall.states(t)
    mf, mh = effects.foot_mass_kg, LEG.mass_kg - effects.foot_mass_kg
    accel = np.gradient(s[V_FOOT], t)
    pushed = -mf * np.sum(
        0.5 * np.diff(t) * (accel[1:] * s[V_HIP, 1:] + accel[:-1] * s[V_HIP, :-1])
    )
    v, y = s[V_HIP], s[Y_HIP]
    newton = -0.5 * mh * (v[-1] ** 2 - v[0] ** 2) - LEG.mass_kg * G * (y[-1] - y[0]) + pushed
    assert first.e_loop_j == pytest.approx(newton, abs=1e-6)
    assert 0.6 * foot_kinetic < first.e_loop_j - first.e_dissipated_j < foot_kinetic


def test_knee_friction_loss_is_its_torque_times_the_knee_travel():
    # no foot, no damper: friction works cf * |dbeta| over flexion and extension
    cf = 0.03
    fall = simulate_fall(
        LEG, Damper(), BenchEffects(joint_friction_nm=cf, foot_mass_kg=0.0), L0 + H0, max_fall_s=0.5
    )
    first = fall.first_contact()
    y_ms = L0 - first.max_compression_m
    y_lo = float(fall.state_at(first.t_end_s)[Y_HIP])
    beta = LEG.knee_angle
    travel = float((LEG.beta0 - beta(y_ms)) + (beta(y_lo) - beta(y_ms)))
    assert first.e_cfriction_j == pytest.approx(cf * travel, rel=1e-6)


def test_overdamped_leg_stops_without_lift_off_and_rests_on_its_weight():
    effects = BenchEffects()
    fall = simulate_fall(LEG, Damper(viscous_nspm=1500.0, coulomb_n=1.0), effects, L0 + H0)
    first = fall.first_contact()
    assert fall.settled
    assert not first.lifted_off and first.e_loop_j is None
    assert len(fall.contacts()) == 1
    assert fall.rest_force_n == pytest.approx(LEG.mass_kg * G, abs=1e-3)
    # at rest the knee's friction band holds the leg where it stands
    need = fall.dynamics.required_friction(fall.final_state, True)
    assert -effects.joint_friction_nm <= need <= effects.joint_friction_nm + 1.0 * 0.02


def test_spring_only_leg_bounces_lower_each_time():
    fall = simulate_fall(LEG, Damper(), BenchEffects(), L0 + H0, max_fall_s=3.0)
    contacts = fall.contacts()
    assert len(contacts) >= 4
    speeds = [-fall.state_at(td)[V_HIP] for td, _ in contacts[:4]]
    assert all(b < a for a, b in itertools.pairwise(speeds))
    # the hip is continuous and the foot never sinks deeper than the pad takes
    t = np.linspace(0.0, fall.t_end_s, 20000)
    y = fall.hip_height(t)
    assert np.max(np.abs(np.diff(y))) < 2.5 * (t[1] - t[0])
    assert np.min(fall.states(t)[Y_FOOT]) > -40.0 / BenchEffects().pad_stiffness_npm


def test_slow_drop_friction_work_is_the_closed_form_of_the_knee_travel():
    cf, dc = 0.03, 2.0
    effects = BenchEffects(joint_friction_nm=cf, foot_mass_kg=0.0)  # rigid plate
    bottom = L0 - 0.06
    hand = hand_motion(
        LEG, Damper(coulomb_n=dc), effects, t0=0.0, hip_m=L0 + 0.02, targets=[bottom, L0 + 0.02],
        speed_mps=0.03, knee_length_m=L0, on_plate=False,
    )  # fmt: skip
    kinds = [kind for _, kind in hand.events]
    assert kinds == ["contact", "release"]
    (t_td, _), (t_lo, _) = hand.events
    y_lo = float(hand.hip_height(t_lo)[0])
    beta = LEG.knee_angle
    flexion = float(LEG.beta0 - beta(bottom))
    extension = float(beta(y_lo) - beta(bottom))
    w = hand.dissipated["cfriction"]
    assert w[-1] == pytest.approx((cf + dc * 0.02) * flexion + cf * extension, rel=1e-6)
    assert hand.dissipated["viscous"][-1] == 0.0
    assert y_lo < L0  # friction holds the knee a little flexed as the foot leaves
    assert hand.knee_length_m == pytest.approx(y_lo)
    # the plate carries the foot's weight plus the leg force; nothing before touch-down
    assert np.all(hand.force_at(np.linspace(0.0, t_td - 1e-6, 50)) == 0.0)


def test_slow_drop_on_the_pad_sticks_and_slips_where_the_band_says():
    # foot on its pad: the hip is lower than the leg is long by F / k_pad, the
    # knee sticks at touch-down and at the bottom until the pad force reaches
    # the friction band's edge, and friction works only while the knee slips
    cf, dc = 0.03, 2.0
    effects = BenchEffects(joint_friction_nm=cf, pad_stiffness_npm=5000.0)
    kp, mf_g = effects.pad_stiffness_npm, effects.foot_mass_kg * G
    bottom = L0 - 0.06
    hand = hand_motion(
        LEG, Damper(coulomb_n=dc), effects, t0=0.0, hip_m=L0 + 0.02, targets=[bottom, L0 + 0.02],
        speed_mps=0.03, knee_length_m=L0, on_plate=False,
    )  # fmt: skip
    (t_td, _), (t_lo, _) = hand.events
    t_bottom = hand.moves[0].t1
    lever, beta = LEG.lever, LEG.knee_angle
    # at the bottom, while the knee still flexes, the leg is F / k_pad longer
    f_bottom = float(hand.force[np.searchsorted(hand.t, t_bottom) - 1])
    l_bottom = bottom + f_bottom / kp
    spring = LEG.spring_torsion_nm * (LEG.beta0 - beta(l_bottom))
    assert f_bottom == pytest.approx(lever(l_bottom) * (spring + cf + dc * 0.02) + mf_g, rel=1e-6)
    # the force at touch-down rises from 0 on the pad's stiffness (the knee stuck at l0)
    t = t_td + np.array([1e-4, 2e-4])
    rise = np.diff(hand.force_at(t)) / np.diff(hand.hip_height(t))
    assert rise[0] == pytest.approx(-kp, rel=1e-6)
    # friction works over the knee's travel at the slip lengths only
    y_lo = float(hand.hip_height(t_lo)[0])
    flexion = float(LEG.beta0 - beta(l_bottom))
    extension = float(beta(y_lo) - beta(l_bottom))
    w = hand.dissipated["cfriction"][-1]
    assert w == pytest.approx((cf + dc * 0.02) * flexion + cf * extension, rel=1e-5)
    # the books: the hand's loop is what friction dissipates, plus the spring
    # energy friction leaves in the leg at lift-off and the foot's weight
    # lifted less than it was lowered (the pad gives all back)
    i0, i1 = np.searchsorted(hand.t, t_td), np.searchsorted(hand.t, t_lo)
    f, y = hand.force[i0 : i1 + 1], hand.hip[i0 : i1 + 1]
    loop = -np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(y))
    left = float(LEG.spring_energy(y_lo)) + mf_g * (L0 - y_lo)
    assert loop == pytest.approx(w + left, abs=2e-6)


def _slow_viscous_work(speed: float, effects: BenchEffects) -> float:
    hand = hand_motion(
        LEG, Damper(viscous_nspm=192.0), effects, t0=0.0, hip_m=L0 + 0.02,
        targets=[L0 - 0.06, L0 + 0.02], speed_mps=speed, knee_length_m=L0, on_plate=False,
        ramp_s=0.05,
    )  # fmt: skip
    return float(hand.dissipated["viscous"][-1])


@pytest.mark.parametrize(
    ("law", "ratio"),
    [({"damper_reference_speed_mps": 0.0}, 2.0), ({"damper_laminar_speed_mps": 0.0}, 4.0)],
    ids=["linear", "quadratic"],
)
def test_slow_drop_viscous_loss_grows_with_hand_speed_as_the_law_says(law, ratio):
    # work = F(u) * stroke: ~ speed for the linear law, ~ speed^2 for the orifice's
    effects = BenchEffects(**law)
    slow, fast = _slow_viscous_work(0.01, effects), _slow_viscous_work(0.02, effects)
    assert slow > 0.0
    # (the ramps make it slightly less than exact)
    assert fast / slow == pytest.approx(ratio, rel=0.05)


def test_orifice_law_has_the_setups_rate_as_its_least_squares_slope():
    # the rate a least-squares line through F(u) over 0..U finds, as DESIGN.md 2
    # fits it, is the setup's figure; below U the force is less than the line's
    law = OrificeLaw.from_rate(91.0, 0.385, 0.005)
    u = np.linspace(0.0, 0.385, 10001)
    slope, _ = np.polyfit(u, law.force(u), 1)
    assert slope == pytest.approx(91.0, rel=1e-6)
    assert law.linear_nspm == pytest.approx(0.005 * law.quadratic_nsspm2)
    assert np.all(law.force(u[1:-1]) < 91.0 * u[1:-1])
    assert law.force(-0.1) == -law.force(0.1)
    assert OrificeLaw.from_rate(91.0, 0.0, 0.005) == OrificeLaw(linear_nspm=91.0)


def test_the_orifice_damper_does_almost_no_work_at_hand_speed():
    # 192 N s/m: the paper's linear law loses several mJ in a slow press, the
    # orifice law (default) a small fraction of the 2 mJ the composition allows
    linear = _slow_viscous_work(0.03, BenchEffects(damper_reference_speed_mps=0.0))
    orifice = _slow_viscous_work(0.03, BenchEffects())
    assert linear > 0.005
    assert orifice < 0.05 * linear and orifice < 0.5e-3


def test_hand_move_reaches_its_target_at_its_speed():
    hand = hand_motion(
        LEG, Damper(), BenchEffects(), t0=1.0, hip_m=0.4, targets=[0.5], speed_mps=0.1,
        knee_length_m=L0, on_plate=False, ramp_s=0.1,
    )  # fmt: skip
    move = hand.moves[0]
    assert move.duration_s == pytest.approx(0.1 / 0.1 + 0.1)
    t = np.linspace(move.t0, move.t1, 1001)
    y = move.position(t)
    assert y[0] == pytest.approx(0.4) and y[-1] == pytest.approx(0.5)
    assert np.max(move.velocity(t)) == pytest.approx(0.1)
    # velocity is the derivative of position
    np.testing.assert_allclose(np.gradient(y, t)[5:-5], move.velocity(t)[5:-5], atol=2e-4)
    assert np.all(hand.force == 0.0)  # the foot never touched
    assert math.isclose(hand.t1, move.t1)


def test_loop_state_is_minus_force_times_hip_velocity():
    fall = simulate_fall(LEG, Damper(viscous_nspm=91.0), BenchEffects(), L0 + H0, max_fall_s=0.5)
    first = fall.first_contact()
    t = np.linspace(first.t_touch_down_s, first.t_end_s, 200001)
    f = fall.force(t)
    y = fall.hip_height(t)
    loop = -np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(y))
    assert loop == pytest.approx(first.e_loop_j, abs=2e-5)
    s = fall.states(np.array([first.t_touch_down_s, first.t_end_s]))
    assert s[W_LOOP, 1] - s[W_LOOP, 0] == pytest.approx(first.e_loop_j, abs=1e-12)


@pytest.mark.parametrize("restitution", [0.3, 0.5, 0.9])
def test_pad_damping_gives_the_pads_coefficient_of_restitution(restitution):
    # a free mass striking the Hunt-Crossley pad F = k d (1 + a d'), integrated
    # here on its own: it leaves at e times the speed it came with
    from scipy.integrate import solve_ivp

    from legdrop_sim.bench import REFERENCE_TOUCH_DOWN_SPEED_MPS, pad_damping_spm

    v, m, k = REFERENCE_TOUCH_DOWN_SPEED_MPS, 0.015, 1.0e4
    a = pad_damping_spm(restitution, v)

    def rhs(t, s):  # s = (compression, compression rate)
        return [s[1], -max(k * s[0] * (1.0 + a * s[1]), 0.0) / m]

    def leaves(t, s):
        return s[0]

    leaves.terminal, leaves.direction = True, -1
    sol = solve_ivp(rhs, (0, 0.1), [0.0, v], events=leaves, rtol=1e-11, atol=1e-14,
                    first_step=1e-7, max_step=1e-5)  # fmt: skip
    assert -sol.y_events[0][0][1] / v == pytest.approx(restitution, rel=1e-5)


def test_the_plate_force_rises_from_zero_at_touch_down_on_the_pad():
    # a rubber pad's force starts at zero (Hunt-Crossley), not with a step c v
    fall = simulate_fall(LEG, Damper(viscous_nspm=91.0), BenchEffects(), L0 + H0, max_fall_s=0.5)
    t_td = fall.first_contact().t_touch_down_s
    f = fall.force(t_td + np.array([1e-7, 2e-6, 1e-4]))
    assert f[0] < 0.01 and f[1] < 0.1 and f[2] > 1.0
    with pytest.raises(ValueError, match="pad_restitution must be in"):
        BenchEffects(pad_restitution=0.0)
