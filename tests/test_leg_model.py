"""The paper's leg model (legdrop_sim.leg, .drop, .calibration, .study).

Expected figures come from DESIGN.md 3, closed forms (free fall, the work of
a constant torque), finite differences of the geometry and energy balances,
never from the code under test.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from legdrop_sim.calibration import CalibrationError, calibrate
from legdrop_sim.drop import (
    DEFAULT_SETTINGS,
    EXTENSION,
    FLEXION,
    FLIGHT,
    Damper,
    DropError,
    simulate_drop,
)
from legdrop_sim.leg import Leg
from legdrop_sim.study import SET_FRACTIONS, format_table, study_table

LEG = Leg()
M, G = 0.408, 9.81
H0 = 0.14


def knee_angle_by_hand(y: float) -> float:
    # law of cosines with L1 = L2 = 0.15 m
    return math.acos((0.15**2 + 0.15**2 - y * y) / (2 * 0.15 * 0.15))


def spring_energy_by_hand(y: float) -> float:
    return 0.5 * 5900.0 * 0.025**2 * (math.radians(110.0) - knee_angle_by_hand(y)) ** 2


def spring_force_by_hand(y: float, dy: float = 1e-7) -> float:
    # the spring pushes the hip up with F = -dU/dy (energy falls as the leg extends)
    return -(spring_energy_by_hand(y + dy) - spring_energy_by_hand(y - dy)) / (2 * dy)


def test_rest_length_is_the_design_figure_unrounded():
    assert LEG.rest_length_m == pytest.approx(0.24575, abs=5e-6)
    assert LEG.rest_length_m == pytest.approx(2 * 0.15 * math.sin(math.radians(55.0)), rel=1e-15)


@pytest.mark.parametrize("y", [0.24, 0.21, 0.17])
def test_leg_force_is_the_virtual_work_of_the_spring_torque(y):
    # F dy = tau dbeta: the model's force equals minus the derivative of the spring energy
    assert float(LEG.spring_force(y)) == pytest.approx(spring_force_by_hand(y), rel=1e-6)
    assert float(LEG.spring_force(y)) > 0  # the flexed spring pushes the hip up


def test_static_equilibrium_length_carries_the_weight_by_the_spring_law():
    y_eq = LEG.equilibrium_length()
    assert spring_force_by_hand(y_eq) == pytest.approx(M * G, rel=1e-6)
    assert 0.005 < LEG.rest_length_m - y_eq < 0.012  # about mg / (k rk^2 lever^2) = 8 mm


def test_no_damper_loses_no_energy_and_lifts_off_at_touch_down_speed():
    r = simulate_drop(H0)
    assert abs(r.e_dissipated_j) < 1e-6
    assert abs(r.e_damper_j) < 1e-12
    assert r.lifted_off
    assert r.lift_off_speed_mps == pytest.approx(r.touch_down_speed_mps, abs=1e-8)
    # free fall in closed form
    assert r.t_touch_down_s == pytest.approx(math.sqrt(2 * H0 / G), abs=1e-12)
    assert r.touch_down_speed_mps == pytest.approx(math.sqrt(2 * G * H0), abs=1e-12)
    assert r.e_total_j == pytest.approx(M * G * H0, rel=1e-15)
    # a conservative stance is symmetric about mid-stance
    assert r.t_mid_stance_s - r.t_touch_down_s == pytest.approx(
        r.t_lift_off_s - r.t_mid_stance_s, abs=1e-8
    )
    # peak force at maximum compression, where the spring law gives it
    y_ms = LEG.rest_length_m - r.max_compression_m
    assert r.peak_force_n == pytest.approx(spring_force_by_hand(y_ms), rel=1e-6)
    # at mid-stance all energy is in the spring: m g (h + c) = U(y_ms)
    assert spring_energy_by_hand(y_ms) == pytest.approx(
        M * G * (H0 + r.max_compression_m), rel=1e-7
    )


@pytest.mark.parametrize(
    "damper",
    [Damper(viscous_nspm=100.0), Damper(coulomb_n=30.0), Damper(viscous_nspm=80.0, coulomb_n=15.0)],
    ids=["viscous", "coulomb", "combined"],
)
@pytest.mark.parametrize("height", [0.05, 0.14, 0.30])
def test_energy_balance_and_damper_integral_agree_to_a_microjoule(damper, height):
    r = simulate_drop(height, damper)
    assert r.lifted_off
    assert abs(r.e_dissipated_j - r.e_damper_j) < 1e-6
    # the energy balance by hand: E_D = m g h - m v_LO^2 / 2
    assert r.e_dissipated_j == pytest.approx(
        M * G * height - 0.5 * M * r.lift_off_speed_mps**2, abs=1e-12
    )


def test_coulomb_damper_work_is_its_torque_times_the_knee_travel():
    dc = 25.0
    r = simulate_drop(H0, Damper(coulomb_n=dc))
    y_ms = LEG.rest_length_m - r.max_compression_m
    travel = math.radians(110.0) - knee_angle_by_hand(y_ms)
    assert r.e_damper_j == pytest.approx(dc * 0.02 * travel, rel=1e-8)


def test_overdamped_viscous_leg_settles_at_the_spring_equilibrium():
    r = simulate_drop(H0, Damper(viscous_nspm=2000.0))
    assert not r.lifted_off
    assert r.t_lift_off_s is None and r.lift_off_speed_mps is None
    y_eq = LEG.equilibrium_length()
    assert r.settled_length_m == pytest.approx(y_eq, abs=1e-4)
    # it lost everything down to the resting state: E_T + m g (l0 - y_eq) - U(y_eq)
    expected = M * G * H0 + M * G * (LEG.rest_length_m - y_eq) - spring_energy_by_hand(y_eq)
    assert r.e_dissipated_j == pytest.approx(expected, abs=1e-6)
    assert abs(r.e_dissipated_j - r.e_damper_j) < 1e-6


def test_coulomb_damper_that_holds_the_leg_at_mid_stance_is_no_lift_off():
    dc = 400.0
    r = simulate_drop(H0, Damper(coulomb_n=dc))
    assert not r.lifted_off
    y = r.settled_length_m
    assert y == pytest.approx(LEG.rest_length_m - r.max_compression_m, abs=1e-12)
    assert r.t_rest_s == r.t_mid_stance_s  # stopped at mid-stance, not integrated through
    # the spring alone cannot lift the weight there; spring plus damper friction can hold it
    lever = float(LEG.lever(y))
    assert spring_force_by_hand(y) < M * G <= spring_force_by_hand(y) + lever * dc * 0.02
    assert abs(r.e_dissipated_j - r.e_damper_j) < 1e-6


@pytest.mark.parametrize("kind", ["viscous", "coulomb"])
def test_dissipated_energy_grows_monotonically_with_the_coefficient(kind):
    scale = {"viscous": 400.0, "coulomb": 100.0}[kind]
    energies = []
    for c in np.linspace(0.0, scale, 9):
        damper = Damper(viscous_nspm=c) if kind == "viscous" else Damper(coulomb_n=c)
        r = simulate_drop(H0, damper)
        assert r.lifted_off
        energies.append(r.e_dissipated_j)
    assert all(b > a for a, b in itertools.pairwise(energies))


@pytest.mark.parametrize(
    "damper",
    [Damper(viscous_nspm=120.0), Damper(coulomb_n=45.0), Damper(viscous_nspm=60.0, coulomb_n=20.0)],
    ids=["viscous", "coulomb", "combined"],
)
def test_default_settings_are_within_a_hundredth_of_a_millijoule_of_converged(damper):
    # tightening the tolerances converges: each step changes less, and the
    # default is within 1e-5 J of the tightest
    results = [
        simulate_drop(H0, damper, settings=DEFAULT_SETTINGS.tightened(f)) for f in (1, 30, 1000)
    ]
    e = [r.e_dissipated_j for r in results]
    t = [r.t_lift_off_s for r in results]
    assert abs(e[0] - e[2]) < 1e-5
    assert abs(e[1] - e[2]) <= abs(e[0] - e[2]) + 1e-12
    assert abs(t[0] - t[2]) < 1e-7
    compression = [r.max_compression_m for r in results]
    assert abs(compression[0] - compression[2]) < 1e-8


def test_sampled_trajectory_follows_the_phases_and_starts_at_release():
    r = simulate_drop(H0, Damper(viscous_nspm=100.0), sample_rate_hz=10000.0)
    tr = r.trajectory
    assert tr.t[0] == 0.0 and tr.y[0] == pytest.approx(LEG.rest_length_m + H0)
    assert np.all(np.diff(tr.t) > 0)
    assert np.all(np.diff(tr.phase) >= 0)  # flight, flexion, extension in order
    assert set(np.unique(tr.phase)) == {FLIGHT, FLEXION, EXTENSION}
    flight = tr.phase == FLIGHT
    assert np.all(tr.force[flight] == 0.0)
    np.testing.assert_allclose(tr.y[flight], LEG.rest_length_m + H0 - 0.5 * G * tr.t[flight] ** 2)
    assert np.all(tr.y[~flight] <= LEG.rest_length_m + 1e-12)
    assert np.max(tr.force) <= r.peak_force_n + 1e-9
    assert np.max(tr.force) > r.peak_force_n - 0.05  # 0.1 ms sampling near the peak
    assert np.max(np.abs(np.diff(tr.y))) < 2.0 * 1e-4  # no jump: |v| < 2 m/s


@pytest.mark.parametrize(
    ("height", "damper", "match"),
    [
        (-0.01, Damper(), "height"),
        (math.nan, Damper(), "height"),
    ],
)
def test_bad_drops_are_refused_with_the_reason(height, damper, match):
    with pytest.raises(DropError, match=match):
        simulate_drop(height, damper)


def test_negative_damper_coefficient_is_refused():
    with pytest.raises(DropError, match="viscous_nspm must be a finite number >= 0"):
        Damper(viscous_nspm=-1.0)


@pytest.mark.parametrize("kind", ["viscous", "coulomb"])
def test_calibration_finds_the_coefficient_of_the_target_energy(kind):
    target = 0.25
    cal = calibrate(target, kind)
    assert cal.unit == {"viscous": "Ns/m", "coulomb": "N"}[kind]
    # an independent drop with the coefficient found dissipates the target
    damper = (
        Damper(viscous_nspm=cal.coefficient)
        if kind == "viscous"
        else Damper(coulomb_n=cal.coefficient)
    )
    assert simulate_drop(H0, damper).e_dissipated_j == pytest.approx(target, abs=1e-9)


def test_calibration_refuses_unreachable_targets():
    with pytest.raises(CalibrationError, match=r"E_T = 560\.3 mJ"):
        calibrate(0.6, "viscous")
    with pytest.raises(CalibrationError, match="must be > 0"):
        calibrate(0.0, "coulomb")
    with pytest.raises(CalibrationError, match="viscous or coulomb"):
        calibrate(0.1, "hydraulic")


def test_calibration_reaches_targets_just_below_the_total_energy():
    # E_D grows continuously towards E_T as the lift-off speed goes to zero
    e_t = M * G * H0
    cal = calibrate(0.98 * e_t, "coulomb")
    assert cal.drop.lifted_off
    assert cal.e_dissipated_j == pytest.approx(0.98 * e_t, abs=1e-9)


@pytest.fixture(scope="module")
def table():
    return study_table()


def test_study_table_has_five_sets_at_equal_cost(table):
    assert [(r.set, r.damper) for r in table] == [
        (s, d) for s in range(1, 6) for d in ("viscous", "coulomb")
    ]
    l0 = LEG.rest_length_m
    for row in table:
        f = SET_FRACTIONS[row.set - 1]
        assert row.e_d0_j == pytest.approx(M * G * f * l0, abs=1e-9)  # E_D0 = m g f l0
        assert row.lifted_off_step_up and row.lifted_off_step_down
        # the ratios from the energies, by hand
        d_et = M * G * 0.025
        assert row.ratio_step_up == pytest.approx(100 * (row.e_step_up_j - row.e_d0_j) / -d_et)
        assert row.ratio_step_down == pytest.approx(100 * (row.e_step_down_j - row.e_d0_j) / d_et)
    text = format_table(table)
    assert "dE_D/dE_T" in text and text.count("viscous") == 5


def test_viscous_damping_rejects_perturbations_better_than_coulomb_at_equal_cost(table):
    by_set = {}
    for row in table:
        by_set.setdefault(row.set, {})[row.damper] = row
    for s, rows in by_set.items():
        v, c = rows["viscous"], rows["coulomb"]
        assert v.ratio_step_up > c.ratio_step_up, f"set {s} step up"
        assert v.ratio_step_down > c.ratio_step_down, f"set {s} step down"
        assert 0 < c.ratio_step_up < 100 and 0 < v.ratio_step_down < 100
