"""Barge-type double-ended hull: surge (default, as the thesis validated) or surge-sway-yaw (thesis ch. 2.3, 4).

Surge resistance (thesis eq. 4-2 with eqs. 2-125..2-127, parameters Table 10 'incl. k' + fitted CT_max):

    R(u) = Xu u + 1/2 rho S CT*(u) |u| u,   CT*(u) = CT_max + (A_x/S Cx - CT_max) exp(-alpha u^2)

Added mass in surge: Soding, A11 = 2.7 rho V^(5/3) / Lpp^2 (PARAMETERS.md s.2; ~8 % of the mass).
Thrust deduction (ch. 4.1.5, Fig. 57): t(u) = b|u| + c u^2 (fitted through the origin), saturated to
[t_min, t_max] above t_min_speed and to [0, t_max] below; scaled by cos(alpha) and applied to the surge
force of a thruster only when it works in the first quadrant (|alpha| < 90 deg):
    X_i = fx_i (1 - t(u) cos alpha_i)
Wake fraction per thruster (Fig. 55 via [hull] wake_* tables, in |u|): the thruster at the leading end in
the direction of travel takes the 'fore' value; the roles swap with the sign of u (ch. 7.1, Fig. 109).

3-DOF option (body axes, origin CO midships; Fossen's manoeuvring model with xg = 0):
    (m + A11) du/dt = X + (m + A22) v r
    (m + A22) dv/dt = Y - (m + A11) u r - B22 v
    (Izz + A66) dr/dt = N - (A22 - A11) u v - B66 r
  X = sum X_i - R(u_r); Y, N = sum thruster forces/moments + cross-flow drag by strip integration
  (eqs. 2-128/2-129): Y = -1/2 rho CY_2D sum T(x) |v + x r| (v + x r) dx, N likewise with the lever x.
  Linear viscous damping B22 = (m + A22)/T_sway, B66 = (Izz + A66)/T_yaw (eqs. 4-4, 4-8, Table 11).
  A22, A66: strip theory with flat-plate sections (assumption, ShipMo3D data not in the text).
  Velocities relative to the water (optional uniform current from [environment]).

Modes: '1dof' (v = r = 0, heading fixed), '3dof', 'prescribed' (u imposed, e.g. the measured speed, thesis
ch. 7.2.1). `berth=True` holds the ship against the dock (all velocities zero, the dock/lines take the net
force; reported as `dock_force`). Position in a local north/east frame (m), origin at the Mill Bay berth,
body +x along route_heading_deg toward Brentwood Bay at heading 0 of the 1-DOF model.
Integration: semi-implicit Euler (velocities, then positions with the new velocities).
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(slots=True)
class HullIn:
    fx: tuple = (0.0, 0.0)               # thruster body-x forces [N]
    fy: tuple = (0.0, 0.0)               # thruster body-y forces [N]
    alpha_deg: tuple = (0.0, 0.0)        # thruster relative flow angles (for the thrust deduction)
    prescribed_speed: float | None = None  # surge speed [m/s] imposed in 'prescribed' mode (signed, body x)
    berth: bool = False                  # held against the dock


@dataclass(slots=True)
class HullOut:
    u: float = 0.0                       # surge [m/s] (body x, toward the Brentwood Bay end)
    v: float = 0.0                       # sway [m/s]
    r: float = 0.0                       # yaw rate [rad/s]
    north: float = 0.0                   # [m]
    east: float = 0.0                    # [m]
    heading_deg: float = 0.0             # bearing of body +x [deg]
    resistance: float = 0.0              # surge resistance R(u_r) [N] (> 0 opposes motion in +x)
    thrust_surge: float = 0.0            # effective surge thrust after deduction [N]
    thrust_deduction: float = 0.0        # t(u) before the cos(alpha) scaling
    dock_force: float = 0.0              # surge force taken by the dock when in berth [N]


DYNAMICS = ("prescribed", "1dof", "3dof")
# The default, for every plant of the bench: the profile's logged speed drives the hull, as in the thesis'
# "no vessel dynamics" runs that Table 34's model columns compare with (ch. 7.4); `1dof` integrates eq. 4-2.
DEFAULT_DYNAMICS = "prescribed"


class Hull:
    def __init__(self, params, dynamics: str = DEFAULT_DYNAMICS):
        if dynamics not in DYNAMICS:
            raise ValueError("dynamics must be 'prescribed', '1dof' or '3dof'")
        self.dynamics = dynamics
        h = params.hull
        env = params.environment
        self.rho = rho = float(env.rho_water)
        self.m = float(h.mass)
        self.L = L = float(h.Lpp)
        vol = self.m / rho
        self.A11 = float(h.soding_A11) * rho * vol ** (5.0 / 3.0) / L ** 2
        self.S = float(h.S_wetted)
        self.Xu = float(h.Xu)
        self.alpha_res = float(h.alpha_res)
        self.CT_max = float(h.CT_max)
        self.CxAS = float(h.A_frontal) * float(h.Cx) / self.S
        self.qS = 0.5 * rho * self.S
        # strips for eqs. 2-128/2-129, uniform draft T = A_lateral / Lpp
        n = int(h.n_strips)
        dx = L / n
        T = float(h.A_lateral) / L
        self.strip_x = [-L / 2 + (i + 0.5) * dx for i in range(n)]
        self.strip_k = 0.5 * rho * float(h.CY_2D) * T * dx     # per strip: Y_i = -k |vi| vi
        c = float(h.sway_added_mass)
        self.A22 = c * rho * T * T * L
        self.A66 = c * rho * T * T * sum(x * x * dx for x in self.strip_x)
        self.Izz = float(h.Izz)
        self.B22 = (self.m + self.A22) / float(h.T_sway)
        self.B66 = (self.Izz + self.A66) / float(h.T_yaw)
        self.Mu = self.m + self.A11
        self.Mv = self.m + self.A22
        self.Mr = self.Izz + self.A66
        self.wake_u = [float(x) for x in h.wake_speed]
        self.wake_f = [float(x) for x in h.wake_fore]
        self.wake_a = [float(x) for x in h.wake_aft]
        self.t_b, self.t_c = (float(x) for x in h.t_poly)
        self.t_max = float(h.t_max)
        self.t_min = float(h.t_min)
        self.t_min_speed = float(h.t_min_speed)
        pt = params.thruster
        self.tx = [float(x) for x in pt.x_location]
        self.ty = [float(y) for y in pt.y_location]
        self.route_heading = float(h.route_heading_deg)
        cs = float(env.current_speed)
        cd = math.radians(float(env.current_dir_deg))
        self.cur_n = cs * math.cos(cd)
        self.cur_e = cs * math.sin(cd)
        self.u = self.v = self.r = 0.0
        self.north = self.east = 0.0
        self.psi = math.radians(self.route_heading)
        self.out = HullOut(heading_deg=self.route_heading)

    def reset(self, u: float = 0.0, north: float = 0.0, east: float = 0.0,
              heading_deg: float | None = None) -> None:
        self.u, self.v, self.r = float(u), 0.0, 0.0
        self.north, self.east = float(north), float(east)
        self.psi = math.radians(self.route_heading if heading_deg is None else heading_deg)
        self.out = HullOut(u=self.u, north=self.north, east=self.east, heading_deg=math.degrees(self.psi) % 360.0)

    # -- hydrodynamic pieces -------------------------------------------------------------------
    def resistance(self, u: float) -> float:
        """Eq. 4-2: surge resistance [N] at relative surge speed u (odd in u)."""
        cts = self.CT_max + (self.CxAS - self.CT_max) * math.exp(-self.alpha_res * u * u)
        return self.Xu * u + self.qS * cts * abs(u) * u

    def thrust_deduction(self, u: float) -> float:
        s = abs(u)
        t = self.t_b * s + self.t_c * s * s
        lo = self.t_min if s >= self.t_min_speed else 0.0
        if t < lo:
            t = lo
        elif t > self.t_max:
            t = self.t_max
        return t

    def wake(self, u: float) -> tuple[float, float]:
        """Wake fractions (thruster 1, thruster 2): the leading end in the direction of travel is 'fore'."""
        s = abs(u)
        xs = self.wake_u
        if s >= xs[-1]:
            wf, wa = self.wake_f[-1], self.wake_a[-1]
        else:
            i = 0
            while xs[i + 1] < s:
                i += 1
            f = (s - xs[i]) / (xs[i + 1] - xs[i])
            wf = self.wake_f[i] + f * (self.wake_f[i + 1] - self.wake_f[i])
            wa = self.wake_a[i] + f * (self.wake_a[i + 1] - self.wake_a[i])
        w = [0.0, 0.0]
        for k in (0, 1):
            lead = (self.tx[k] >= 0.0) == (u >= 0.0)
            w[k] = wf if lead else wa
        return w[0], w[1]

    def current_body(self) -> tuple[float, float]:
        c, s = math.cos(self.psi), math.sin(self.psi)
        return self.cur_n * c + self.cur_e * s, -self.cur_n * s + self.cur_e * c

    def thruster_velocity(self, k: int) -> tuple[float, float]:
        """Velocity of thruster k through the water in body axes (ch. 3.4.1, Fig. 37)."""
        ucx, ucy = self.current_body()
        return (self.u - ucx) - self.r * self.ty[k], (self.v - ucy) + self.r * self.tx[k]

    # -- step ----------------------------------------------------------------------------------
    def step(self, dt: float, inp: HullIn) -> HullOut:
        o = self.out
        ucx, ucy = self.current_body()
        ur = self.u - ucx
        t = self.thrust_deduction(ur)
        X = 0.0
        for k in (0, 1):
            fx = inp.fx[k]
            ca = math.cos(math.radians(inp.alpha_deg[k]))
            X += fx * (1.0 - t * ca) if ca > 0.0 else fx
        R = self.resistance(ur)
        o.resistance = R
        o.thrust_surge = X
        o.thrust_deduction = t
        o.dock_force = 0.0
        if inp.berth:
            o.dock_force = -(X - R)
            self.u = self.v = self.r = 0.0
        elif self.dynamics == "prescribed":
            self.u = 0.0 if inp.prescribed_speed is None else float(inp.prescribed_speed)
            self.v = self.r = 0.0
        elif self.dynamics == "1dof":
            self.u += dt * (X - R) / self.Mu
            self.v = self.r = 0.0
        else:
            vr = self.v - ucy
            u, v, r = self.u, self.v, self.r
            Y = inp.fy[0] + inp.fy[1]
            Nm = 0.0
            for k in (0, 1):
                Nm += self.tx[k] * inp.fy[k] - self.ty[k] * inp.fx[k]
            kk = self.strip_k
            for x in self.strip_x:                            # eqs. 2-128/2-129
                vi = vr + x * r
                f = -kk * abs(vi) * vi
                Y += f
                Nm += x * f
            du = (X - R + self.Mv * v * r) / self.Mu
            dv = (Y - self.Mu * ur * r - self.B22 * vr) / self.Mv
            dr = (Nm - (self.A22 - self.A11) * ur * vr - self.B66 * r) / self.Mr
            self.u = u + dt * du
            self.v = v + dt * dv
            self.r = r + dt * dr
        # kinematics (earth-fixed, north/east)
        c, s = math.cos(self.psi), math.sin(self.psi)
        self.north += dt * (self.u * c - self.v * s)
        self.east += dt * (self.u * s + self.v * c)
        self.psi += dt * self.r
        o.u, o.v, o.r = self.u, self.v, self.r
        o.north, o.east = self.north, self.east
        o.heading_deg = math.degrees(self.psi) % 360.0
        return o
