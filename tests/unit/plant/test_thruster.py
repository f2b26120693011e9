"""Azimuthing thruster lookup (plant/thruster.py) against the thesis data (ch. 3, ch. 4.1.5 table, Table 5)."""
import math

import pytest

from plant.params import load
from plant.thruster import Thruster, ThrusterIn, ThrusterMap

P = load("klitsa")
MAP = ThrusterMap(P.thruster)
RHO, D = 1025.0, 1.135

# ch. 4.1.5 table (PARAMETERS.md s.3): prop rpm 1/2, ship speed, wake fore/aft, J1, J2, KT1, KT2, thrust1/2 kN
DATA = [(332.3, 332.3, 3.77, -0.08, -0.05, 0.65, 0.63, 0.17, 0.18, 8.83, 9.53),
        (412.2, 412.2, 4.70, -0.08, -0.05, 0.65, 0.63, 0.17, 0.18, 13.38, 14.55),
        (395.4, 395.4, 4.15, -0.09, -0.05, 0.60, 0.58, 0.20, 0.21, 14.73, 15.66),
        (386.4, 386.4, 4.31, -0.09, -0.05, 0.64, 0.62, 0.18, 0.19, 12.37, 13.40),
        (325.3, 327.4, 3.69, -0.08, -0.05, 0.65, 0.63, 0.17, 0.19, 8.49, 9.27),
        (433.0, 433.8, 4.80, -0.08, -0.05, 0.64, 0.61, 0.18, 0.19, 15.87, 17.02),
        (394.1, 396.7, 4.44, -0.09, -0.05, 0.65, 0.62, 0.17, 0.17, 12.56, 12.76)]

J5 = [0.163, 0.407, 0.651, 0.896, 1.140, 1.384, 1.628]
A5 = [30, 60, 90, 120, 150]
KT5 = [[0.24, 0.24, 0.24, 0.25, 0.28], [0.21, 0.23, 0.30, 0.32, 0.27], [0.13, 0.23, 0.31, 0.36, 0.62],
       [0.03, 0.22, 0.35, 0.58, 0.84], [0.11, 0.19, 0.39, None, 0.98], [-0.30, 0.10, 0.46, 1.03, 1.24],
       [-0.57, -0.01, 0.52, 1.12, 1.42]]
KQ5 = [[0.042, 0.042, 0.042, 0.043, 0.049], [0.038, 0.040, 0.049, 0.053, 0.050], [0.027, 0.040, 0.051, 0.057, 0.089],
       [0.012, 0.038, 0.055, 0.079, 0.116], [0.006, 0.034, 0.056, None, 0.134], [-0.033, 0.023, 0.065, 0.140, 0.173],
       [-0.070, 0.008, 0.075, 0.153, 0.197]]


@pytest.mark.parametrize("row", DATA)
def test_first_quadrant_kt_at_data_points(row):
    for j, kt in ((row[5], row[7]), (row[6], row[8])):
        assert abs(MAP.kt_kq(j, 0.0)[0] - kt) <= 0.02


@pytest.mark.parametrize("row", DATA)
def test_dimensional_thrust_at_data_points(row):
    """Full thruster step at the measured rpm and ship speed: KT backed out of the thrust within 0.02."""
    rpm1, rpm2, u, wf, wa = row[:5]
    for rpm, w, kt_tab in ((rpm1, wf, row[7]), (rpm2, wa, row[8])):
        th = Thruster(P, 0, MAP, azimuth_deg=180.0)
        n = rpm / 60.0
        out = th.step(0.01, ThrusterIn(prop_speed_rad_s=2 * math.pi * n, azimuth_ref_deg=180.0, vx=u, vy=0.0, wake=w))
        assert out.alpha_deg == pytest.approx(0.0, abs=1e-9)
        assert out.J == pytest.approx(u * (1 - w) / (n * D), rel=1e-9)
        kt = out.thrust / (RHO * n * n * D ** 4)
        assert abs(kt - kt_tab) <= 0.02
        assert out.fx > 0.0 and abs(out.fy) < 1e-9 * abs(out.fx)      # 180 deg pushes toward +x


def test_table5_reproduced_at_grid_points():
    for i, j in enumerate(J5):
        for c, a in enumerate(A5):
            if KT5[i][c] is None:
                continue
            for alpha in (a, 360 - a, a + 720, a - 360):              # mirrored and periodic
                kt, kq = MAP.kt_kq(j, alpha)
                assert kt == pytest.approx(KT5[i][c], abs=1e-9)
                assert kq == pytest.approx(KQ5[i][c], abs=1e-9)


def test_first_quadrant_limited_to_positive():
    for k in range(0, 200):
        kt, kq = MAP.kt_kq(k * 0.01, 0.0)
        assert kt >= 0.0 and kq >= 0.0
    assert MAP.kt_kq(1.2, 0.0) == (0.0, 0.0)                           # Ka4-70 is negative there


def test_pseudo_second_quadrant_has_critical_advance_ratio_near_0_3():
    js = [0.1 + 0.01 * k for k in range(71)]                           # 0.1 .. 0.8
    kts = [MAP.kt_kq(j, 180.0)[0] for j in js]
    jmin = js[kts.index(min(kts))]
    assert 0.25 <= jmin <= 0.35
    assert kts[-1] > 2 * min(kts)                                      # vague-directional: thrust rises again
    kqs = [MAP.kt_kq(j, 180.0)[1] for j in js]
    assert max(kqs[:20]) - min(kqs[:20]) < 0.01                        # KQ roughly flat below the CAR


def test_no_jump_across_azimuth_wrap():
    """Ship moving toward -x, azimuth swept through 0/360 deg: thrust and torque change smoothly."""
    th = Thruster(P, 1, MAP)
    prev = None
    jumps = []
    for k in range(-100, 101):
        th.reset(azimuth_deg=k * 0.05)                                 # -5 .. +5 deg
        o = th.step(0.01, ThrusterIn(prop_speed_rad_s=30.0, azimuth_ref_deg=k * 0.05, vx=-2.0, vy=0.0, wake=-0.05))
        assert min(o.alpha_deg, 360 - o.alpha_deg) <= 5.0 + 1e-9        # alpha crosses 0/360 too
        if prev is not None:
            jumps.append((abs(o.thrust - prev[0]), abs(o.torque - prev[1])))
        prev = (o.thrust, o.torque)
    assert max(j[0] for j in jumps) < 1e-3 * abs(prev[0]) * 5
    assert max(j[1] for j in jumps) < 1e-3 * abs(prev[1]) * 5
    # the lookup itself is continuous at alpha = 0 / 360
    for beta in (5.0, 20.0, 35.0):
        a = MAP.coeffs_star(beta, 359.9999)
        b = MAP.coeffs_star(beta, 0.0001)
        assert a == pytest.approx(b, abs=1e-5)


def test_azimuth_slew_rate_and_shortest_way():
    th = Thruster(P, 0, MAP, azimuth_deg=350.0)
    for _ in range(100):                                               # 1 s toward 20 deg (30 deg away, via 0)
        o = th.step(0.01, ThrusterIn(azimuth_ref_deg=20.0))
    assert o.azimuth_deg == pytest.approx((350.0 + P.thruster.slew_rate) % 360.0, abs=1e-6)
    for _ in range(200):
        o = th.step(0.01, ThrusterIn(azimuth_ref_deg=20.0))
    assert o.azimuth_deg == pytest.approx(20.0, abs=1e-6)


def test_thrust_direction_convention():
    """Thesis ch. 6.3: 0 deg drives the ship toward -x (Mill Bay), 180 deg toward +x."""
    for az, sx, sy in ((0.0, -1, 0), (180.0, 1, 0), (90.0, 0, -1), (270.0, 0, 1)):
        th = Thruster(P, 0, MAP, azimuth_deg=az)
        o = th.step(0.01, ThrusterIn(prop_speed_rad_s=20.0, azimuth_ref_deg=az))
        assert o.thrust > 0
        assert o.fx == pytest.approx(sx * o.thrust, abs=1e-6 * o.thrust)
        assert o.fy == pytest.approx(sy * o.thrust, abs=1e-6 * o.thrust)


def test_bollard_torque_consistent_with_cfd_and_berth_power():
    """J = 0 torque at idle (167.4 prop rpm): KQ within 15 % of the Table 5 J=0.163 row, and the berth
    power per drive (prop + 28 kW) consistent with Table 34 / Table 31 (19.4 kWh / 894 s for two drives)."""
    kq0 = MAP.kt_kq(0.0, 0.0)[1]
    assert 0.042 * 0.85 < kq0 < 0.049 * 1.15
    th = Thruster(P, 0, MAP)
    n = 167.4 / 60.0
    o = th.step(0.01, ThrusterIn(prop_speed_rad_s=2 * math.pi * n))
    p_prop = o.torque * 2 * math.pi * n
    from plant import reference
    lp1 = reference.table34()["LP1"]["model_revised"][2]
    p_berth_per_drive = lp1 * 1e3 * 3600 / reference.table31_berth_s()["LP1"] / 2
    assert p_prop + 28e3 == pytest.approx(p_berth_per_drive, rel=0.05)
