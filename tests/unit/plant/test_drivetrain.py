"""Drivetrain (plant/drivetrain.py): damping models of Table 6 / ch. 7.2.1, inertia, clutch, energy."""
import math

import pytest

from plant.drivetrain import Drivetrain, DrivetrainIn
from plant.params import load

P = load("klitsa")
N = 3.882
RPM = 60 / (2 * math.pi)


def test_motor_inertia_from_drive_section():
    d = Drivetrain(P)
    assert d.J_m == P.drive.J_motor
    assert d.J_eq == pytest.approx(P.drive.J_motor + 11.6 / N ** 2)


@pytest.mark.parametrize("motor_rpm", [650.0, 800.0, 1000.0, 1300.0, 1500.0])
def test_revised_damping_saturates_at_28_kw(motor_rpm):
    d = Drivetrain(P, "revised")
    assert d.damping_power(motor_rpm / RPM) == pytest.approx(28e3, rel=1e-9)
    lin = Drivetrain(P, "linear")
    assert lin.damping_power(motor_rpm / RPM) < 28e3


@pytest.mark.parametrize("motor_rpm", [1600.0, 1801.2, 2200.0])
def test_revised_damping_follows_linear_above_the_floor(motor_rpm):
    wp = motor_rpm / N / RPM                               # low-speed-shaft speed
    p_lin = 16.6 * wp * wp                                 # Table 6: 16.6 N m/(rad/s) on the LSS
    assert p_lin > 28e3
    assert Drivetrain(P, "revised").damping_power(motor_rpm / RPM) == pytest.approx(p_lin, rel=1e-9)
    assert Drivetrain(P, "linear").damping_power(motor_rpm / RPM) == pytest.approx(p_lin, rel=1e-9)


def test_linear_damping_is_15_percent_at_rated():
    """Table 6 / ch. 3.4: 16.6 N m/(rad/s) gives ~15 % of the 261 kW engine rating at 464 prop rpm."""
    p = Drivetrain(P, "linear").damping_power(464.0 * N / RPM)
    assert p / 261e3 == pytest.approx(0.15, abs=0.005)


def test_revised_damping_below_idle_is_bounded_and_zero_at_rest():
    d = Drivetrain(P, "revised")
    assert d.damping_torque(0.0)[0] == 0.0
    t_idle = 28e3 / (167.4 * N / RPM)                      # 28 kW at engine idle
    for rpm in (1.0, 5.0, 50.0, 300.0, 600.0):
        t = d.damping_torque(rpm / RPM)[0]
        assert 0.0 <= t <= t_idle + 1e-9


def test_spin_up_matches_inertia():
    """No load, linear damping: omega(t) = (T/k)(1 - exp(-k t / J_eq)) with k = b / N^2."""
    d = Drivetrain(P, "linear")
    T, dt = 400.0, 0.01
    for _ in range(200):
        o = d.step(dt, DrivetrainIn(motor_torque=T))
    k = 16.6 / N ** 2
    j = P.drive.J_motor + 11.6 / N ** 2
    assert o.motor_speed_rad_s == pytest.approx(T / k * (1 - math.exp(-k * 2.0 / j)), rel=2e-3)
    assert o.prop_speed_rad_s == pytest.approx(o.motor_speed_rad_s / N)


def test_steady_state_torque_balance_with_quadratic_load():
    """T_em = Q/N + T_d at steady state, with a propeller-like Q = c w_p^2 (implicit update, 10 ms)."""
    d = Drivetrain(P, "revised")
    d.reset(100.0)
    c = 0.9
    T = 900.0
    for _ in range(6000):
        wp = d.omega_p
        o = d.step(0.01, DrivetrainIn(motor_torque=T, prop_torque=c * wp * wp, dprop_torque_domega=2 * c * wp))
    wm, wp = o.motor_speed_rad_s, o.prop_speed_rad_s
    assert T == pytest.approx(c * wp * wp / N + o.damping_torque, rel=1e-6)
    assert o.p_damping == pytest.approx(28e3, rel=1e-6) or o.p_damping > 28e3


def test_clutch_decouples_and_locks_conserving_momentum():
    d = Drivetrain(P)
    d.reset(1300.0 / RPM)
    for _ in range(300):                                    # 3 s open, motor held, prop coasts against Q
        o = d.step(0.01, DrivetrainIn(motor_torque=d.damping_torque(d.omega_m)[0], prop_torque=500.0,
                                      clutch=False))
    assert o.motor_speed_rpm == pytest.approx(1300.0, rel=1e-3)
    assert o.prop_speed_rpm < 1300.0 / N - 1.0              # propeller slowed down on its own
    jm, jp = P.drive.J_motor, 11.6 / N ** 2
    expect = (jm * d.omega_m + jp * d.omega_p * N) / (jm + jp)
    o = d.step(1e-9, DrivetrainIn(motor_torque=0.0, prop_torque=0.0, clutch=True))
    assert o.motor_speed_rad_s == pytest.approx(expect, rel=1e-6)
    assert o.p_clutch_loss > 0.0


def test_speed_never_negative():
    d = Drivetrain(P)
    d.reset(5.0)
    for _ in range(500):
        o = d.step(0.01, DrivetrainIn(motor_torque=-2000.0, prop_torque=1000.0))
    assert o.motor_speed_rad_s == 0.0 and o.prop_speed_rad_s == 0.0


def test_energy_balance():
    """Motor shaft energy = kinetic energy change + propeller + damping energy (within 0.5 %)."""
    d = Drivetrain(P, "revised")
    d.reset(700.0 / RPM)
    dt = 0.01
    e_m = e_l = 0.0
    ke0 = 0.5 * d.J_eq * d.omega_m ** 2
    for i in range(3000):
        T = 800.0 + 400.0 * math.sin(i * dt)
        wp = d.omega_p
        q = 0.9 * wp * wp
        o = d.step(dt, DrivetrainIn(motor_torque=T, prop_torque=q, dprop_torque_domega=1.8 * wp))
        e_m += o.p_motor * dt
        e_l += (o.p_prop + o.p_damping) * dt
    ke1 = 0.5 * d.J_eq * d.omega_m ** 2
    assert e_m == pytest.approx(e_l + ke1 - ke0, rel=5e-3)


@pytest.mark.parametrize("motor_rpm", [650.0, 1000.0, 1500.0, 2200.0])
def test_coulomb_damping_is_linear_plus_a_constant_torque(motor_rpm):
    """'coulomb' (thesis ch. 7.4.2.1): P = b w^2 + T_c w on the low-speed shaft; its default T_c gives the
    revised model's 28 kW at engine idle (650 rpm = 167.4 prop rpm)."""
    d = Drivetrain(P, "coulomb")
    wp = motor_rpm / N / RPM
    t_c = P.drivetrain.t_coulomb
    assert d.damping_power(motor_rpm / RPM) == pytest.approx(16.6 * wp * wp + t_c * wp, rel=1e-9)
    assert Drivetrain(P, "coulomb").damping_power(650.0 / RPM) == pytest.approx(28e3, rel=2e-3)
    assert d.damping_torque(0.0)[0] == 0.0 and d.damping_torque(0.5 / RPM)[0] < t_c / N
