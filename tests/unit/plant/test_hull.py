"""Hull model (plant/hull.py) and ship composition (plant/ship.py) against thesis data and physics."""
import math

import pytest

from plant import reference
from plant.hull import Hull, HullIn
from plant.params import load
from plant.ship import Ship, ShipIn

P = load("klitsa")
U_CFD, R_CFD_KN = reference.table13()          # ch. 4.1.5 table "Hull Res." (plant/reference/thesis.toml)
RPM = 60 / (2 * math.pi)


@pytest.mark.parametrize("u,r_kn", list(zip(U_CFD, R_CFD_KN)))
def test_resistance_at_cfd_speeds_within_5_percent(u, r_kn):
    h = Hull(P)
    assert h.resistance(u) == pytest.approx(r_kn * 1e3, rel=0.05)
    assert h.resistance(-u) == pytest.approx(-h.resistance(u))         # odd in u (double-ended hull)


def test_soding_added_mass():
    h = Hull(P)
    vol = 435395.0 / 1025.0
    assert h.A11 == pytest.approx(2.7 * 1025.0 * vol ** (5 / 3) / 43.7 ** 2, rel=1e-9)
    assert 0.07 < h.A11 / h.m < 0.09                                   # "about 8 %" (PARAMETERS.md s.2)


def test_coast_down_from_4_m_s_is_monotonic():
    h = Hull(P, "1dof")
    h.reset(u=4.0)
    inp = HullIn()
    us = [4.0]
    for _ in range(12000):                                             # 600 s at 50 ms
        us.append(h.step(0.05, inp).u)
    assert all(b < a for a, b in zip(us, us[1:]))
    assert us[-1] > 0.0
    # initial deceleration = R(4) / (m + A11), computed independently from eq. 4-2
    hh = P.hull
    cts = hh.CT_max + (hh.A_frontal * hh.Cx / hh.S_wetted - hh.CT_max) * math.exp(-hh.alpha_res * 16)
    r4 = hh.Xu * 4 + 0.5 * 1025 * hh.S_wetted * cts * 16
    assert (us[0] - us[1]) / 0.05 == pytest.approx(r4 / (hh.mass * 1.08), rel=0.02)


def test_wake_swaps_with_travel_direction():
    h = Hull(P)
    w1, w2 = h.wake(4.15)                 # moving +x: thruster 1 (at +x) leads
    assert (w1, w2) == pytest.approx((-0.09, -0.05))
    w1, w2 = h.wake(-4.15)
    assert (w1, w2) == pytest.approx((-0.05, -0.09))


def test_thrust_deduction_shape_and_first_quadrant_only():
    h = Hull(P, "1dof")                   # the hull integrated: its speed is the reset one
    assert h.thrust_deduction(0.0) == 0.0
    assert h.thrust_deduction(0.5) < 0.25
    for k in range(10, 61):
        assert 0.25 <= h.thrust_deduction(k / 10) <= 0.5
    t = h.thrust_deduction(3.77)
    h.reset(u=3.77)
    o = h.step(1e-9, HullIn(fx=(10e3, 10e3), alpha_deg=(0.0, 0.0)))
    assert o.thrust_surge == pytest.approx(20e3 * (1 - t))
    o = h.step(1e-9, HullIn(fx=(10e3, -10e3), alpha_deg=(60.0, 180.0)))
    assert o.thrust_surge == pytest.approx(10e3 * (1 - t * 0.5) - 10e3)   # cos-scaled; none when braking


def _ideal(ship, dt, wref, integ, kp=60.0, ki=600.0):
    tq = []
    for k in (0, 1):
        e = wref[k] - ship.drives[k].omega_m
        integ[k] += ki * e * dt
        tq.append(kp * e + integ[k])
    return tuple(tq)


@pytest.mark.parametrize("rpm,u_data", [(332.3, 3.77), (433.4, 4.80)])
def test_self_propulsion_speed_matches_measured(rpm, u_data):
    """1-DOF steady speed at the measured prop rpm (ch. 4.1.5 table) within 5 % of the measured speed."""
    ship = Ship(P, "1dof")
    wm = rpm * 3.882 / RPM
    ship.reset(motor_speed_rpm=(rpm * 3.882,) * 2, azimuth_deg=(180.0, 180.0), u=3.0)
    integ = [500.0, 500.0]
    inp = ShipIn(azimuth_ref_deg=(180.0, 180.0))
    for _ in range(12000):
        inp.motor_torque = _ideal(ship, 0.05, (wm, wm), integ)
        o = ship.step(0.05, inp)
    assert o.u == pytest.approx(u_data, rel=0.05)
    assert o.motor_speed_rpm[0] == pytest.approx(rpm * 3.882, rel=1e-3)


def _run3dof(az, seconds=200.0, dt=0.05):
    ship = Ship(P, "3dof")
    ship.reset(motor_speed_rpm=(1300.0, 1300.0), azimuth_deg=az, u=3.5)
    wm = 1300.0 / RPM
    integ = [400.0, 400.0]
    inp = ShipIn(azimuth_ref_deg=az)
    h0 = ship.hull.out.heading_deg
    for _ in range(int(seconds / dt)):
        inp.motor_torque = _ideal(ship, dt, (wm, wm), integ)
        o = ship.step(dt, inp)
    return o, h0


def test_3dof_symmetric_thrust_goes_straight():
    o, h0 = _run3dof((180.0, 180.0))
    # only round-off (sin 180 deg ~ 1e-16) feeds sway/yaw; the Munk moment amplifies it a little
    assert abs(o.v) < 1e-6 and abs(o.r) < 1e-8
    assert o.heading_deg == pytest.approx(h0, abs=1e-3)
    dist = math.hypot(o.north, o.east)
    assert math.degrees(math.atan2(o.east, o.north)) % 360 == pytest.approx(h0, abs=1e-3)
    assert dist > 600.0


def test_3dof_equal_and_opposite_azimuths_turn():
    o, h0 = _run3dof((200.0, 160.0), seconds=120.0)
    # thruster 1 (x=+18 m) pushes +y, thruster 2 (x=-18 m) pushes -y: positive yaw moment
    assert o.r > 1e-3
    assert (o.heading_deg - h0) % 360 > 5.0
    o2, _ = _run3dof((160.0, 200.0), seconds=120.0)
    assert o2.r == pytest.approx(-o.r, rel=1e-6)                       # mirror image turns the other way


def test_berth_restraint_holds_the_ship():
    ship = Ship(P, "1dof")
    ship.reset(motor_speed_rpm=(650.0, 650.0), azimuth_deg=(0.0, 90.0))
    for _ in range(1000):
        o = ship.step(0.01, ShipIn(motor_torque=(600.0, 600.0), azimuth_ref_deg=(0.0, 90.0), berth=True))
    assert o.u == 0.0 and o.north == 0.0 and o.east == 0.0
    assert o.thrust[0] > 1e3
    assert o.dock_force == pytest.approx(-(o.thrust_surge - o.resistance))
    assert o.dock_force > 0.0                                          # dock pushes back toward +x


def test_prescribed_speed_drives_position_along_route():
    ship = Ship(P, "prescribed")
    for _ in range(1000):
        o = ship.step(0.1, ShipIn(prescribed_speed=2.0, azimuth_ref_deg=(180.0, 180.0)))
    hd = math.radians(P.hull.route_heading_deg)
    assert o.u == 2.0
    assert o.north == pytest.approx(200.0 * math.cos(hd), rel=1e-9)
    assert o.east == pytest.approx(200.0 * math.sin(hd), rel=1e-9)


def test_step_reuses_its_outputs():
    """The ship step allocates no new output objects (the plant step's CPU cost; timing itself is the
    benchmarks' business, tools/bench_plant.py, not a test's): the same ShipOut and thruster outputs come back."""
    ship = Ship(P, "1dof")
    ship.reset(motor_speed_rpm=(1300.0, 1300.0), azimuth_deg=(180.0, 180.0), u=3.5)
    inp = ShipIn(motor_torque=(500.0, 500.0), azimuth_ref_deg=(180.0, 180.0))
    o1 = ship.step(0.01, inp)
    t1 = (ship.thrusters[0].out, ship.thrusters[1].out, ship.drives[0].out)
    o2 = ship.step(0.01, inp)
    assert o2 is o1
    assert (ship.thrusters[0].out, ship.thrusters[1].out, ship.drives[0].out) == t1
    assert all(a is b for a, b in zip(t1, (ship.thrusters[0].out, ship.thrusters[1].out, ship.drives[0].out)))
