"""Limits of the plausibility rules derived from the parameter set (plant/params/klitsa.toml): the
`derive = "<name>"` entries of rt/nodes/ctrl/plausibility.toml name the functions of DERIVED."""
from __future__ import annotations

import math
from typing import Callable

from plant.battery import pack_ratings

RPM_PER_RAD_S = 30.0 / math.pi


# ------------------------------------------------------------------------------------------ derived limits
def _shaft(p):
    d, dt = p.drivetrain, p.drive
    j_m = float(dt.J_motor)
    n = float(d.gear_ratio)
    j_eq = j_m + float(d.J_prop) / n ** 2
    return d, dt, j_m, n, j_eq


def motor_accel_rpm_s(p) -> float:
    """Largest |d omega_m/dt| the shaft can reach [rpm/s]: peak motor torque plus the largest damping
    torque (the 28 kW floor held at the knee speed, plus linear damping at n_max) plus, clutch engaged,
    the propeller torque at maximum power and propeller speed; over the motor inertia alone (clutch open)
    or motor + reflected propeller (engaged), whichever is larger (plant/drivetrain.py)."""
    d, dr, j_m, n, j_eq = _shaft(p)
    w_max = float(dr.n_max_rpm) / RPM_PER_RAD_S
    w_knee = float(d.n_knee_prop_rpm) / RPM_PER_RAD_S * n
    t_damp = float(d.p_damping_min) / w_knee + float(d.b_linear) / n ** 2 * w_max
    t_prop = float(dr.P_max) / (float(d.n_prop_max_rpm) / RPM_PER_RAD_S) / n
    t_pk = float(dr.T_peak)
    return max((t_pk + t_damp) / j_m, (t_pk + t_damp + t_prop) / j_eq) * RPM_PER_RAD_S


def clutch_lock_jump_rpm(p) -> float:
    """Largest motor-speed step of an ideal clutch lock (angular momentum conserved, propeller at rest,
    motor at n_max): (J_eq - J_m) / J_eq * n_max [rpm] (plant/drivetrain.py)."""
    _, dr, j_m, _, j_eq = _shaft(p)
    return (j_eq - j_m) / j_eq * float(dr.n_max_rpm)


def _pack_r0(p, n_parallel):
    b = p.battery
    r = [float(x) for x in b.r0_table]
    k = float(b.n_series) / n_parallel
    return min(r) * k, max(r) * k


def batt_r0_mid(p) -> float:
    """Pack R0 [ohm], middle of Table 15's Resr range x n_series / n_parallel (20 strings, and 19 with one
    string lost)."""
    np_ = float(p.battery.n_parallel)
    lo, _ = _pack_r0(p, np_)
    _, hi = _pack_r0(p, np_ - 1.0)
    return 0.5 * (lo + hi)


def batt_r0_halfspread(p) -> float:
    """Half the spread of the pack R0 over SOC (Table 15) and 19..20 strings [ohm]: the error of using
    batt_r0_mid for R0 dI."""
    np_ = float(p.battery.n_parallel)
    lo, _ = _pack_r0(p, np_)
    _, hi = _pack_r0(p, np_ - 1.0)
    return 0.5 * (hi - lo)


def _i_max(p) -> float:
    r = pack_ratings(p.battery)
    return max(r.i_max_charge, r.i_max_discharge)


def batt_v_slew(p) -> float:
    """Largest |d(OCV - v1 - v2)/dt| [V/s] at the largest current (7C, Table 19 / ch. 5.2.4): RC branches
    |dv/dt| <= |i|/C + |v|/(R C) <= 2 i_max / C (C1, C2 of Table 15 scaled to the pack, 19 strings), OCV
    slope (steepest Table 15 segment x n_series) x dSOC/dt at i_max."""
    b = p.battery
    i = _i_max(p)
    ns, np_ = float(b.n_series), float(b.n_parallel) - 1.0
    c1 = min(float(x) for x in b.c1_table) * np_ / ns
    c2 = min(float(x) for x in b.c2_table) * np_ / ns
    soc, ocv = [float(x) for x in b.soc_table], [float(x) for x in b.ocv_table]
    slope = max((ocv[k + 1] - ocv[k]) / (soc[k + 1] - soc[k]) for k in range(len(soc) - 1)) * ns
    dsoc = i / pack_ratings(b, int(np_)).capacity_As
    return 2.0 * i / c1 + 2.0 * i / c2 + slope * dsoc


def soc_rate_per_s(p) -> float:
    """Largest |dSOC/dt| [1/s]: the largest C-rate (7C charge, ch. 5.2.4) / 3600 s - independent of the
    number of strings (the current limit scales with the capacity)."""
    b = p.battery
    return max(float(b.c_rate_max_charge), float(b.c_rate_max_discharge)) / 3600.0


DERIVED: dict[str, Callable] = {f.__name__: f for f in (
    motor_accel_rpm_s, clutch_lock_jump_rpm, batt_r0_mid, batt_r0_halfspread, batt_v_slew, soc_rate_per_s)}
