"""Ship-side plant: two azimuthing thrusters + two drivetrains + hull (thesis ch. 3, 4, 7.1, Fig. 105).

    ship = Ship(load("klitsa"), dynamics="1dof" | "3dof" | "prescribed", damping="revised" | "linear")
    out = ship.step(dt, ShipIn(motor_torque=(T1, T2), azimuth_ref_deg=(a1, a2), clutch=(True, True),
                               prescribed_speed=None, berth=False))

Index 0 = drive/thruster 1 at the +x (Brentwood Bay) end, index 1 = drive/thruster 2 at the -x end.
Within one step: the thrusters see the hull velocity and shaft speed at the start of the step (in
'prescribed' mode the hull takes the new prescribed speed first), the drivetrains integrate with the
resulting propeller torques, then the hull integrates with the thrust (explicit coupling, one step lag).
Motor torque is the PMSM electromagnetic torque (the drive model computes it from motor speed).
Conventions: see plant/thruster.py (azimuth 0 deg = thrust toward -x, i.e. transit to Mill Bay; 180 deg
toward +x, transit to Brentwood Bay) and plant/hull.py (u > 0 toward Brentwood Bay).
"""
from __future__ import annotations

from dataclasses import dataclass

from plant.drivetrain import Drivetrain, DrivetrainIn
from plant.hull import DEFAULT_DYNAMICS, Hull, HullIn
from plant.thruster import Thruster, ThrusterIn, ThrusterMap


@dataclass(slots=True)
class ShipIn:
    motor_torque: tuple = (0.0, 0.0)          # electromagnetic torque per motor [N m]
    azimuth_ref_deg: tuple = (0.0, 0.0)       # azimuth references [deg]
    clutch: tuple = (True, True)              # clutch engaged per drive
    prescribed_speed: float | None = None     # signed surge speed [m/s] for dynamics='prescribed'
    berth: bool = False                       # ship held against the dock


@dataclass(slots=True)
class ShipOut:
    motor_speed_rad_s: tuple = (0.0, 0.0)
    motor_speed_rpm: tuple = (0.0, 0.0)
    prop_speed_rad_s: tuple = (0.0, 0.0)
    prop_speed_rpm: tuple = (0.0, 0.0)
    prop_torque: tuple = (0.0, 0.0)           # hydrodynamic torque on each propeller shaft [N m]
    thrust: tuple = (0.0, 0.0)                # along each thrust axis [N]
    azimuth_deg: tuple = (0.0, 0.0)           # actual azimuths [deg]
    alpha_deg: tuple = (0.0, 0.0)             # relative flow angles [deg]
    J: tuple = (0.0, 0.0)                     # advance ratios
    p_damping: tuple = (0.0, 0.0)             # gearbox/PTO damping loss per drive [W]
    p_prop: tuple = (0.0, 0.0)                # propeller hydrodynamic power per drive [W]
    p_motor: tuple = (0.0, 0.0)               # motor shaft power T_em * omega_m per drive [W]
    p_clutch_loss: tuple = (0.0, 0.0)         # clutch lock loss (one step) [W]
    u: float = 0.0                            # surge [m/s]
    v: float = 0.0                            # sway [m/s]
    r: float = 0.0                            # yaw rate [rad/s]
    north: float = 0.0                        # [m]
    east: float = 0.0                         # [m]
    heading_deg: float = 0.0
    resistance: float = 0.0                   # [N]
    thrust_surge: float = 0.0                 # effective surge thrust after deduction [N]
    dock_force: float = 0.0                   # [N]


class Ship:
    def __init__(self, params, dynamics: str = DEFAULT_DYNAMICS, damping: str = "revised"):
        self.params = params
        tmap = ThrusterMap(params.thruster)
        self.thrusters = [Thruster(params, 0, tmap), Thruster(params, 1, tmap)]
        self.drives = [Drivetrain(params, damping), Drivetrain(params, damping)]
        self.hull = Hull(params, dynamics)
        self.dynamics = dynamics
        self._tin = [ThrusterIn(), ThrusterIn()]
        self._din = [DrivetrainIn(), DrivetrainIn()]
        self._hin = HullIn()
        self.out = ShipOut(heading_deg=self.hull.out.heading_deg)

    def reset(self, motor_speed_rpm=(0.0, 0.0), azimuth_deg=(0.0, 0.0), clutch=(True, True),
              u: float = 0.0, north: float = 0.0, east: float = 0.0, heading_deg: float | None = None) -> None:
        rpm = 60.0 / (2.0 * 3.141592653589793)
        for k in (0, 1):
            self.drives[k].reset(motor_speed_rpm[k] / rpm, bool(clutch[k]))
            self.thrusters[k].reset(azimuth_deg[k])
        self.hull.reset(u, north, east, heading_deg)

    def shaft_load_torque(self, berth: bool = False) -> tuple[float, float]:
        """Motor-side torque that holds each shaft at its present speed in the present inflow: damping
        T_d(omega_m) plus, with the clutch in, the propeller torque Q_p / N (the steady-state balance of
        plant/drivetrain.py). Evaluates the thruster lookup at the present azimuth (no slewing)."""
        hull = self.hull
        w = hull.wake(0.0 if berth else hull.u)
        out = []
        for k in (0, 1):
            dr, th = self.drives[k], self.thrusters[k]
            ti = ThrusterIn(prop_speed_rad_s=dr.omega_p, azimuth_ref_deg=th.azimuth, wake=w[k])
            if not berth:
                ti.vx, ti.vy = hull.thruster_velocity(k)
            q = th.step(0.0, ti).torque
            td = dr.damping_torque(dr.omega_m)[0]
            out.append(td + (q / dr.N if dr.engaged else 0.0))
        return out[0], out[1]

    def step(self, dt: float, inp: ShipIn) -> ShipOut:
        hull = self.hull
        if self.dynamics == "prescribed" and not inp.berth:
            hull.u = 0.0 if inp.prescribed_speed is None else float(inp.prescribed_speed)
        u_now = 0.0 if inp.berth else hull.u
        w = hull.wake(u_now)
        tout = []
        for k in (0, 1):
            ti = self._tin[k]
            if inp.berth:
                ti.vx, ti.vy = 0.0, 0.0
            else:
                ti.vx, ti.vy = hull.thruster_velocity(k)
            ti.wake = w[k]
            ti.prop_speed_rad_s = self.drives[k].omega_p
            ti.azimuth_ref_deg = inp.azimuth_ref_deg[k]
            tout.append(self.thrusters[k].step(dt, ti))
        dout = []
        for k in (0, 1):
            di = self._din[k]
            di.motor_torque = inp.motor_torque[k]
            di.prop_torque = tout[k].torque
            di.dprop_torque_domega = tout[k].dtorque_domega
            di.clutch = bool(inp.clutch[k])
            d = self.drives[k].step(dt, di)
            dout.append((d.motor_speed_rad_s, d.motor_speed_rpm, d.prop_speed_rpm, d.p_damping, d.p_prop,
                         d.p_motor, d.p_clutch_loss, d.prop_speed_rad_s))
        hi = self._hin
        hi.fx = (tout[0].fx, tout[1].fx)
        hi.fy = (tout[0].fy, tout[1].fy)
        hi.alpha_deg = (tout[0].alpha_deg, tout[1].alpha_deg)
        hi.prescribed_speed = inp.prescribed_speed
        hi.berth = inp.berth
        h = hull.step(dt, hi)
        o = self.out
        a, b = dout
        o.motor_speed_rad_s = (a[0], b[0])
        o.motor_speed_rpm = (a[1], b[1])
        o.prop_speed_rpm = (a[2], b[2])
        o.p_damping = (a[3], b[3])
        o.p_prop = (a[4], b[4])
        o.p_motor = (a[5], b[5])
        o.p_clutch_loss = (a[6], b[6])
        o.prop_speed_rad_s = (a[7], b[7])
        t0, t1 = tout
        o.prop_torque = (t0.torque, t1.torque)
        o.thrust = (t0.thrust, t1.thrust)
        o.azimuth_deg = (t0.azimuth_deg, t1.azimuth_deg)
        o.alpha_deg = (t0.alpha_deg, t1.alpha_deg)
        o.J = (t0.J, t1.J)
        o.u, o.v, o.r = h.u, h.v, h.r
        o.north, o.east, o.heading_deg = h.north, h.east, h.heading_deg
        o.resistance = h.resistance
        o.thrust_surge = h.thrust_surge
        o.dock_force = h.dock_force
        return o
