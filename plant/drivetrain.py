"""Propulsion shaft: motor + right-angle gearbox + propeller, damping, clutch (thesis ch. 3.4, Table 6, ch. 7.2.1).

Engaged clutch (rigid gearbox, ratio N = 3.882, omega_p = omega_m / N), motor-side equation of motion:

    (J_m + J_p / N^2) d(omega_m)/dt = T_em - Q_p / N - T_d(omega_m)

Disengaged: the motor turns against T_d only; the propeller coasts, J_p d(omega_p)/dt = -Q_p.
Engaging with a speed mismatch locks the two shafts conserving angular momentum (ideal dog clutch); the
kinetic energy lost in the lock is reported once as `p_clutch_loss` (W over that step).

Damping T_d lumps gearbox/shaft losses and the hydraulic PTO; the thesis applied it on the high-speed side
(ch. 3.4) as a function of the low-speed-shaft speed w = omega_m / N:

  "linear":  P_d = b w^2                                     (Table 6: b = 16.6 N m/(rad/s), 15 % at rated)
  "revised": P_d = max(b w^2, P_min),   P_min = 28 kW         (ch. 7.2.1: linear damping fed to a saturation
             block with a 28 kW lower limit)   for w >= w_knee
             below w_knee (engine idle, 167.4 prop rpm; the thesis identified the 28 kW only above idle) the
             damping torque is held at P_min / w_knee (Coulomb-like), ramping linearly to zero below
             ramp_fraction * w_knee so the model is regular at standstill.
  "coulomb": P_d = b w^2 + T_c w                             (linear + Coulomb friction, the form ch. 7.4.2.1
             suggests after Pivano [79]: T = b w + T_c on the low-speed shaft); the Coulomb torque T_c
             ramps linearly to zero below ramp_fraction * w_knee, as the revised model's does.
  T_d (motor side) = P_d / omega_m.

Update: semi-implicit Euler (load torques linearised about the current speed, the positive slope taken
implicitly), stable at 10 ms. The input shaft is uni-directional (thesis ch. 3.2): speeds are kept >= 0.
Units SI; `*_rpm` fields in rpm. Torque inputs: T_em motor electromagnetic torque (motor shaft, N m),
Q_p propeller hydrodynamic torque (propeller shaft, N m, > 0 loads the shaft).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

RPM = 60.0 / (2.0 * math.pi)
DAMPING_MODELS = ("revised", "linear", "coulomb")      # Drivetrain(damping=...), module docstring


@dataclass(slots=True)
class DrivetrainIn:
    motor_torque: float = 0.0            # electromagnetic torque on the motor shaft [N m]
    prop_torque: float = 0.0             # hydrodynamic torque on the propeller shaft [N m] (> 0 = load)
    dprop_torque_domega: float = 0.0     # d(prop_torque)/d(omega_p) [N m s/rad], for the implicit update
    clutch: bool = True                  # True = engaged


@dataclass(slots=True)
class DrivetrainOut:
    motor_speed_rad_s: float = 0.0
    motor_speed_rpm: float = 0.0
    prop_speed_rad_s: float = 0.0
    prop_speed_rpm: float = 0.0
    damping_torque: float = 0.0          # motor side [N m]
    p_damping: float = 0.0               # damping/PTO loss power [W]
    p_prop: float = 0.0                  # propeller hydrodynamic power Q_p omega_p [W]
    p_motor: float = 0.0                 # motor shaft power T_em omega_m [W]
    p_clutch_loss: float = 0.0           # kinetic energy lost in a clutch lock, over this step [W]
    clutch: bool = True


class Drivetrain:
    def __init__(self, params, damping: str = "revised"):
        pd = params.drivetrain
        if damping not in DAMPING_MODELS:
            raise ValueError(f"damping must be one of {', '.join(DAMPING_MODELS)}")
        self.damping = damping
        jm = params.drive.get("J_motor") if "drive" in params.sections() else None
        self.J_motor_from_default = jm is None
        self.J_m = float(jm if jm is not None else pd.J_motor_default)
        self.J_p = float(pd.J_prop)
        self.N = float(pd.gear_ratio)
        self.b = float(pd.b_linear)
        self.p_min = float(pd.p_damping_min)
        self.w_knee = float(pd.n_knee_prop_rpm) / RPM * self.N      # motor-side knee speed [rad/s]
        self.w_ramp = float(pd.ramp_fraction) * self.w_knee
        self.t_coulomb_m = float(pd.get("t_coulomb", 0.0)) / self.N    # Coulomb torque on the motor shaft [N m]
        self.J_eq = self.J_m + self.J_p / self.N ** 2
        self.omega_m = 0.0
        self.omega_p = 0.0
        self.engaged = True
        self.out = DrivetrainOut()

    def reset(self, motor_speed_rad_s: float = 0.0, clutch: bool = True,
              prop_speed_rad_s: float | None = None) -> None:
        self.omega_m = max(0.0, motor_speed_rad_s)
        self.engaged = clutch
        self.omega_p = self.omega_m / self.N if (clutch or prop_speed_rad_s is None) else max(0.0, prop_speed_rad_s)
        self._fill(0.0, 0.0, 0.0)

    # -- damping -------------------------------------------------------------------------------
    def damping_torque(self, omega_m: float) -> tuple[float, float]:
        """(T_d on the motor shaft [N m], dT_d/d(omega_m) [N m s/rad]) at motor speed omega_m >= 0."""
        k_lin = self.b / (self.N * self.N)                 # b w^2 = b (omega_m/N)^2 -> T = b omega_m / N^2
        if self.damping == "linear":
            return k_lin * omega_m, k_lin
        if self.damping == "coulomb":
            tc = self.t_coulomb_m
            if omega_m >= self.w_ramp:
                return k_lin * omega_m + tc, k_lin
            return (k_lin + tc / self.w_ramp) * omega_m, k_lin + tc / self.w_ramp
        if omega_m >= self.w_knee:
            t_lin = k_lin * omega_m
            t_sat = self.p_min / omega_m
            if t_lin >= t_sat:
                return t_lin, k_lin
            return t_sat, -t_sat / omega_m
        t_c = self.p_min / self.w_knee
        if omega_m >= self.w_ramp:
            return t_c, 0.0
        return t_c * omega_m / self.w_ramp, t_c / self.w_ramp

    def damping_power(self, omega_m: float) -> float:
        return self.damping_torque(omega_m)[0] * omega_m

    # -- step ----------------------------------------------------------------------------------
    def step(self, dt: float, inp: DrivetrainIn) -> DrivetrainOut:
        N = self.N
        p_lock = 0.0
        if inp.clutch and not self.engaged:                 # lock: conserve angular momentum
            wp_ref = self.omega_p * N                        # propeller speed referred to the motor
            w_new = (self.J_m * self.omega_m + (self.J_eq - self.J_m) * wp_ref) / self.J_eq
            e0 = 0.5 * self.J_m * self.omega_m ** 2 + 0.5 * (self.J_eq - self.J_m) * wp_ref ** 2
            self.omega_m = w_new
            self.omega_p = w_new / N
            p_lock = (e0 - 0.5 * self.J_eq * w_new ** 2) / dt if dt > 0.0 else 0.0
        self.engaged = inp.clutch
        wm = self.omega_m
        td, dtd = self.damping_torque(wm)
        if self.engaged:
            load = inp.prop_torque / N + td
            k = inp.dprop_torque_domega / (N * N) + (dtd if dtd > 0.0 else 0.0)
            wm = wm + dt * (inp.motor_torque - load) / (self.J_eq + dt * k)
            if wm < 0.0:
                wm = 0.0
            self.omega_m = wm
            self.omega_p = wm / N
        else:
            k = dtd if dtd > 0.0 else 0.0
            wm = wm + dt * (inp.motor_torque - td) / (self.J_m + dt * k)
            self.omega_m = wm if wm > 0.0 else 0.0
            wp = self.omega_p
            kp = inp.dprop_torque_domega if inp.dprop_torque_domega > 0.0 else 0.0
            wp = wp - dt * inp.prop_torque / (self.J_p + dt * kp)
            self.omega_p = wp if wp > 0.0 else 0.0
        # output powers at the end-of-step speed (consistent with the implicit update)
        td_end, _ = self.damping_torque(self.omega_m)
        self._fill(inp.motor_torque, inp.prop_torque, td_end)
        self.out.p_clutch_loss = p_lock
        return self.out

    def _fill(self, t_em: float, q_p: float, td: float) -> None:
        o = self.out
        o.motor_speed_rad_s = self.omega_m
        o.motor_speed_rpm = self.omega_m * RPM
        o.prop_speed_rad_s = self.omega_p
        o.prop_speed_rpm = self.omega_p * RPM
        o.damping_torque = td
        o.p_damping = td * self.omega_m
        o.p_prop = q_p * self.omega_p
        o.p_motor = t_em * self.omega_m
        o.p_clutch_loss = 0.0
        o.clutch = self.engaged
