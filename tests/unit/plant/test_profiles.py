"""Load profiles (plant/profiles): structure vs thesis facts (ch. 6.2, 7; Tables 1, 31) and the Table 34
energy calibration (revised damping, prescribed speed, ideal speed-tracking drive written here)."""
import math

import pytest

from plant import reference
from plant.params import load
from plant.profiles import ProfileError, load_profile, read_csv
from plant.ship import Ship, ShipIn

P = load("klitsa")
RPM = 60 / (2 * math.pi)
KN = 0.5144
TABLE31 = reference.table31_berth_s()                      # plant/reference/thesis.toml
TABLE34_REVISED = {lp: c["model_revised"] for lp, c in reference.table34().items()}


@pytest.mark.parametrize("name", ["LP1", "LP2", "LP3"])
def test_berth_duration_matches_table31(name):
    d = load_profile(name).phase_durations()
    assert d["berth"] == pytest.approx(TABLE31[name], abs=1.0)
    assert set(d) == {"transit", "manoeuvring", "berth"}


def _transit_speed(prof):
    sp = [prof.sample(t).ship_speed_m_s for t in range(0, int(prof.duration))
          if prof.sample(t).phase == "transit"]
    return sorted(sp)[len(sp) // 2 + len(sp) // 4]          # upper quartile = steady transit


def test_directions_and_speeds():
    lp = {n: load_profile(n) for n in ("LP1", "LP2", "LP3")}
    # LP1/LP2 Mill Bay -> Brentwood Bay (+x, 180 deg), LP3 reversed (-x, 0 deg) - thesis ch. 6.3
    for name, sign, az in (("LP1", 1, 180.0), ("LP2", 1, 180.0), ("LP3", -1, 0.0)):
        pr = lp[name]
        s = [pr.sample(t) for t in range(0, int(pr.duration))]
        assert all(x.surge_u_m_s * sign >= -1e-9 for x in s)
        mid = [x for x in s if x.phase == "transit" and x.t_s > 120]
        assert all(x.azimuth_ref_deg == pytest.approx((az, az)) for x in mid)
        assert s[0].route_s_m == pytest.approx(0.0 if sign > 0 else P.hull.route_length)
        assert s[0].berth and s[-1].berth                                   # push-back from / ends at a dock
    v1 = _transit_speed(lp["LP1"])
    assert 7.2 * KN < v1 < 7.8 * KN                                         # "near 7.5 kn"
    assert _transit_speed(lp["LP2"]) > max(v1, _transit_speed(lp["LP3"])) # LP2 the fastest
    assert _transit_speed(lp["LP2"]) < 9.5 * KN                             # "just over 9 kn" max observed


def test_manoeuvring_braking_pulses_and_berth_idle():
    pr = load_profile("LP1")                     # Mill Bay -> Brentwood: thruster 1 (+x end) is fore
    man = [pr.sample(t) for t in range(0, int(pr.duration)) if pr.sample(t).phase == "manoeuvring"]
    assert any(abs((s.azimuth_ref_deg[0] - 180.0 + 180) % 360 - 180) == pytest.approx(180.0) for s in man)
    assert max(s.speed_ref_rpm[0] for s in man[60:]) > 900.0                # braking pulses above idle
    berth = [pr.sample(t) for t in range(0, int(pr.duration)) if pr.sample(t).phase == "berth"]
    assert all(s.speed_ref_rpm == pytest.approx((650.0, 650.0)) for s in berth)
    assert all(s.berth and s.clutch == (True, True) for s in berth)
    assert all(s.ship_speed_m_s == 0.0 for s in berth)
    # the berth charge is a full CC/CV charge (charge_request 2), as the thesis ran the LP scenarios
    # (ch. 7.2.2: 5C until the maximum voltage, then the current tapers)
    assert any(s.shore_connected and s.charge_request == 2 for s in berth)
    assert all(s.charge_request in (0, 2) for s in berth)
    arrive = [s for s in man][-1]
    assert arrive.ship_speed_m_s < 0.5                                      # gentle contact with the dock


@pytest.mark.parametrize("name", ["LP1", "LP2", "LP3", "day"])
def test_hotel_mean_and_peaks(name):
    pr = load_profile(name)
    h = [pr.sample(t + 0.5).hotel_kw for t in range(0, int(pr.duration))]
    assert sum(h) / len(h) == pytest.approx(11.6, abs=0.3)
    assert max(h) < 25.0 and max(h) > 11.6 + 5.0


def test_day_schedule():
    pr = load_profile("day")
    cr = pr.columns["crossing"]
    assert sorted(set(int(c) for c in cr)) == list(range(1, 19))
    d = pr.phase_durations()
    assert d["layover"] == pytest.approx(1.15 * 3600, abs=2.0)
    assert d["berth"] == pytest.approx(16 * 600 + 600, abs=20.0)
    # starts and ends at Brentwood Bay; 16 rapid-charge stops
    assert pr.sample(0.0).route_s_m == pytest.approx(P.hull.route_length)
    assert pr.sample(pr.t[-1]).route_s_m == pytest.approx(P.hull.route_length)
    rapid = set()
    for i in range(len(pr.t)):
        if pr.columns["charge_request"][i] == 1:
            rapid.add(int(cr[i]))
    assert len(rapid) == 16
    assert 10.5 * 3600 < pr.duration < 12.5 * 3600                         # Table 1: ~11.5 h operating day


def test_sample_interpolates_and_step_holds(tmp_path):
    f = tmp_path / "x.csv"
    hdr = ("t_s,phase,speed_ref_rpm_1,speed_ref_rpm_2,azimuth_ref_deg_1,azimuth_ref_deg_2,ship_speed_m_s,"
           "surge_u_m_s,route_s_m,hotel_kw,clutch_1,clutch_2,berth_restraint,shore_connected,charge_request,crossing")
    f.write_text("# comment\n" + hdr + "\n0,berth,650,650,350,0,0,0,0,10,1,1,1,0,0,1\n"
                 "10,transit,1650,650,370,0,2,2,10,20,1,0,0,1,1,1\n20,transit,1650,650,370,0,2,2,30,20,1,0,0,1,1,1\n")
    pr = read_csv(f)
    s = pr.sample(5.0)
    assert s.speed_ref_rpm == (1150.0, 650.0) and s.hotel_kw == 15.0
    assert s.azimuth_ref_deg[0] == pytest.approx(0.0)                      # 360 unwrapped -> wrapped
    assert s.phase == "berth" and s.berth and s.clutch == (True, True) and s.charge_request == 0
    s = pr.sample(10.0)
    assert s.phase == "transit" and not s.berth and s.clutch == (True, False) and s.charge_request == 1
    assert pr.sample(2.0).speed_ref_rpm[0] == pytest.approx(850.0)          # backward in time works
    assert pr.sample(99.0).route_s_m == 30.0 and pr.sample(-5.0).route_s_m == 0.0


@pytest.mark.parametrize("body,msg", [
    ("0,berth,650,650,0,0,0,0,0,10,1,1,1,0,0,1\n0,berth,650,650,0,0,0,0,0,10,1,1,1,0,0,1\n", r"x.csv: line 4: t_s 0.0 not after"),
    ("0,berth,650,abc,0,0,0,0,0,10,1,1,1,0,0,1\n1,berth,650,650,0,0,0,0,0,10,1,1,1,0,0,1\n", r"x.csv: line 3: column speed_ref_rpm_2"),
    ("0,docking,650,650,0,0,0,0,0,10,1,1,1,0,0,1\n1,berth,650,650,0,0,0,0,0,10,1,1,1,0,0,1\n", r"x.csv: line 3: unknown phase 'docking'"),
    ("0,berth,650,650,0,0,0,0,0,10,1,1,1,0,0\n", r"x.csv: line 3: 15 fields"),
])
def test_malformed_files_name_file_and_line(tmp_path, body, msg):
    f = tmp_path / "x.csv"
    hdr = ("t_s,phase,speed_ref_rpm_1,speed_ref_rpm_2,azimuth_ref_deg_1,azimuth_ref_deg_2,ship_speed_m_s,"
           "surge_u_m_s,route_s_m,hotel_kw,clutch_1,clutch_2,berth_restraint,shore_connected,charge_request,crossing")
    f.write_text("# c\n" + hdr + "\n" + body)
    with pytest.raises(ProfileError, match=msg):
        read_csv(f)


def test_missing_column_and_unknown_profile(tmp_path):
    f = tmp_path / "y.csv"
    f.write_text("t_s,phase\n0,berth\n")
    with pytest.raises(ProfileError, match=r"y.csv: line 1: header lacks column\(s\) speed_ref_rpm_1"):
        read_csv(f)
    with pytest.raises(ProfileError, match="no profile 'LP9'.*LP1"):
        load_profile("LP9")


def _phase_energy_kwh(name, dt=0.05):
    """Motor shaft energy per phase, both drives: prescribed speed, revised damping, PI speed drive."""
    pr = load_profile(name)
    ship = Ship(P, dynamics="prescribed", damping="revised")
    s0 = pr.sample(0.0)
    ship.reset(motor_speed_rpm=s0.speed_ref_rpm, azimuth_deg=s0.azimuth_ref_deg)
    kp, ki = 60.0, 600.0
    integ = [411.0, 411.0]
    e = {}
    inp = ShipIn()
    t = 0.0
    for _ in range(int(pr.duration / dt)):
        s = pr.sample(t)
        tq = []
        for k in (0, 1):
            err = s.speed_ref_rpm[k] / RPM - ship.drives[k].omega_m
            integ[k] += ki * err * dt
            tq.append(kp * err + integ[k])
        inp.motor_torque = (tq[0], tq[1])
        inp.azimuth_ref_deg = s.azimuth_ref_deg
        inp.clutch = s.clutch
        inp.prescribed_speed = s.surge_u_m_s
        inp.berth = s.berth
        o = ship.step(dt, inp)
        e[s.phase] = e.get(s.phase, 0.0) + (o.p_motor[0] + o.p_motor[1]) * dt
        t += dt
    return {k: v / 3.6e6 for k, v in e.items()}


@pytest.mark.parametrize("name", ["LP1", "LP2", "LP3"])
def test_phase_energy_near_table34_revised(name):
    """Calibration check (not validation): transit and berth within 10 % of Table 34 (model, revised)."""
    e = _phase_energy_kwh(name)
    tr, man, berth = TABLE34_REVISED[name]
    assert e["transit"] == pytest.approx(tr, rel=0.10)
    assert e["berth"] == pytest.approx(berth, rel=0.10)
    assert e["manoeuvring"] == pytest.approx(man, rel=0.35)
