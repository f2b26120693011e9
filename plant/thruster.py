"""Azimuthing ducted thruster: four-quadrant-style KT/KQ lookup in (beta, alpha) (thesis ch. 3).

Quadrant angle and relative flow angle (thesis eqs. 3-1, 3-2):

    beta  = atan2(Va, 0.7 pi n D)                 (0 .. 90 deg: n >= 0 uni-directional, Va >= 0 magnitude)
    alpha = azimuth - flow angle                  (0 = fully incident first quadrant, 180 = turned into the flow)

Lookup surfaces KT(beta, alpha), KQ(beta, alpha) are assembled once at construction from

  (a) alpha = 0: Wageningen Ka4-70 / 19A polynomial at the pitch ratio fitted to the ch. 4.1.5 data table
      (tools/fit_thruster.py), limited to KT, KQ >= 0 as the thesis did ("limited in the first quadrant to
      positive values", ch. 3.3.1.1);
  (b) alpha = 30..150 deg: the oblique-flow CFD of Table 5 (linear in J between its rows; the 120 deg /
      J 1.140 point that did not converge is filled by linear interpolation in J);
  (c) alpha = 180 deg: pseudo-second quadrant, two parabolas meeting at the critical advance ratio
      J_car = 0.3 (ch. 3.3.1.2, Fig. 32): vague-directional branch fitted to Table 5 extrapolated to 180 deg,
      anti-directional branch from the bollard value (no inflow -> no angle dependence) to the CAR value;
  alpha = 210..330 deg mirror 150..30 deg (no data on the rotation-sense asymmetry).

At J = 0 (no inflow) every alpha takes the bollard value of (a).

Low advance ratio at alpha = 0 (`[thruster] low_j_source`): the polynomial of (a) and the CFD of Table 5
disagree by ~1.9x in KT at J = 0.163 (0.452 against 0.24 at 30 deg; KQ 0.0458 against 0.042). The Ka4-70 /
19A polynomial gives the TOTAL thrust of the ducted unit; its nozzle-thrust polynomial (KTn, same source)
takes 0.19 of it at J = 0.163 and ~0 at J = 0.65, and the propeller-only remainder (0.26, 0.23 at J = 0.163,
0.407) is within 10 % of Table 5 (0.24, 0.21): Table 5 most likely reports the blade thrust without the duct,
which the text does not say. Choices:
  "polynomial" (default): (a) down to J = 0 - the ducted unit's total thrust, bollard KT 0.546, KQ 0.0467;
  "table5": the Table 5 J = 0.163 row at 30 deg (no angle dependence 30..90 deg there) held down to J = 0,
            joined linearly to (a) at low_j_blend_J (the lowest J of the ch. 4.1.5 data) - bollard KT 0.24,
            KQ 0.042 (about 10 % less berth power at idle). The table is periodic in alpha, so an
azimuth crossing 0/360 deg gives no jump (the thesis extended its table to +-720 deg instead).

Coefficients are stored in Carlton's four-quadrant form so that n = 0 is regular:
    CT* = 8 KT / (pi (J^2 + (0.7 pi)^2)),   T = CT* 1/2 rho Vr^2 (pi/4) D^2,   Vr^2 = Va^2 + (0.7 pi n D)^2
    CQ* = 8 KQ / (pi (J^2 + (0.7 pi)^2)),   Q = CQ* 1/2 rho Vr^2 (pi/4) D^3
(identical to T = KT rho n^2 D^4, Q = KQ rho n^2 D^5 for n > 0). Beyond the last tabulated J (1.628, the
10 kn / idle limit of ch. 3.3.1.1) CT*, CQ* are held constant up to beta = 90 deg (stopped propeller).
Step cost: one bisect on beta, bilinear interpolation on python lists.

Conventions (thesis ch. 6.3): body x points to the Brentwood Bay end of the double-ended ship (shoreward
when moored at Brentwood Bay), y to starboard of +x, z down. Azimuth 0 deg gives thrust toward -x (transit
to Mill Bay), 180 deg toward +x (transit to Brentwood Bay). Thrust unit vector e_T = (-cos a, -sin a).
`thrust` > 0 acts along e_T. `torque` > 0 loads the shaft (opposes rotation). Azimuth follows its reference
along the shortest way round at `slew_rate` (deg/s).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

_SEVEN_TENTHS_PI = 0.7 * math.pi
LOW_J_SOURCES = ("polynomial", "table5")
_C2 = _SEVEN_TENTHS_PI ** 2
ALPHA_STEP = 30.0                         # deg, lookup grid in alpha (Table 5 spacing)
N_ALPHA = 12                              # 0, 30, ..., 330 (periodic)


@dataclass(slots=True)
class ThrusterIn:
    prop_speed_rad_s: float = 0.0         # propeller shaft speed (>= 0, uni-directional)
    azimuth_ref_deg: float = 0.0          # commanded azimuth
    vx: float = 0.0                       # velocity of the thruster location through the water, body x [m/s]
    vy: float = 0.0                       # ... body y [m/s]
    wake: float = 0.0                     # wake fraction w of this thruster now (Va_x = vx (1 - w))


@dataclass(slots=True)
class ThrusterOut:
    thrust: float = 0.0                   # along the thrust axis e_T [N]
    fx: float = 0.0                       # body-x force [N]
    fy: float = 0.0                       # body-y force [N]
    torque: float = 0.0                   # hydrodynamic torque on the propeller shaft [N m], > 0 = load
    dtorque_domega: float = 0.0           # d(torque)/d(prop speed) at fixed inflow [N m s/rad] (>= 0)
    azimuth_deg: float = 0.0              # actual azimuth [0, 360)
    alpha_deg: float = 0.0                # relative flow angle [0, 360)
    beta_deg: float = 0.0                 # quadrant angle
    J: float = 0.0                        # advance ratio Va / (n D) (inf at n = 0)
    kt: float = 0.0
    kq: float = 0.0
    va: float = 0.0                       # inflow speed magnitude at the propeller [m/s]


def _poly(coefs, pd: float, j: float) -> float:
    return sum(c * pd ** int(x) * j ** int(y) for c, x, y in coefs)


def _interp(xs, ys, x):
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect.bisect_right(xs, x) - 1
    f = (x - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + f * (ys[i + 1] - ys[i])


class ThrusterMap:
    """The KT/KQ surfaces (shared by both thrusters). Built once from [thruster] parameters."""

    def __init__(self, pt):
        """The surfaces on the J x alpha grid from [thruster]: the 0 deg column from the Ka4-70 polynomials
        (blended into Table 5's low-J row if asked), 30..150 deg from Table 5, 180 deg from the vague
        four-quadrant fit, mirrored to 360 deg; and their Carlton form on the beta grid for the step."""
        self.pitch_ratio = pd = float(pt.pitch_ratio)
        j5 = [float(x) for x in pt.table5_J]
        a5 = [float(x) for x in pt.table5_alpha_deg]
        if [round(a) for a in a5] != [30, 60, 90, 120, 150]:
            raise ValueError("[thruster] table5_alpha_deg must be 30, 60, 90, 120, 150")
        kt5, kq5 = self._fill(j5, pt.table5_KT), self._fill(j5, pt.table5_KQ)
        src = str(pt.get("low_j_source", "polynomial"))
        if src not in LOW_J_SOURCES:      # a user's file is checked before (rt/base/params.py)
            raise ValueError(f"[thruster] low_j_source '{src}' unknown; choose one of {', '.join(LOW_J_SOURCES)}")
        self.low_j_source = src
        self._pd, self._j5, self._jb = pd, j5, float(pt.get("low_j_blend_J", 0.58))
        self._low = {"kt": kt5[0][0], "kq": kq5[0][0]}          # Table 5, J = 0.163, 30 deg
        jc = float(pt.J_car)
        dj = float(pt.lookup_dJ)
        jmax = j5[-1]
        nodes = {round(k * dj, 6) for k in range(int(jmax / dj) + 1)}
        nodes.update(j5)
        nodes.add(jc)
        if src == "table5":
            nodes.add(self._jb)
        js = sorted(x for x in nodes if 0.0 <= x <= jmax)
        self.J_nodes = js
        self.kt0 = self._col0(0.0, pt.kt_poly, "kt")
        self.kq0 = self._col0(0.0, pt.kq_poly, "kq")
        self.KT = self._columns(js, pt.kt_poly, "kt", kt5, pt.kt180_vague, self.kt0, jc)
        self.KQ = self._columns(js, pt.kq_poly, "kq", kq5, pt.kq180_vague, self.kq0, jc)
        self._carlton(js)

    def _col0(self, j: float, poly, key: str | None = None) -> float:
        """The 0 deg column at J: the polynomial, or below low_j_blend_J the blend into Table 5's low row."""
        kp = max(_poly(poly, self._pd, j), 0.0)
        j5, jb = self._j5, self._jb
        if self.low_j_source == "polynomial" or key is None or j >= jb:
            return kp
        k_lo = self._low[key]
        if j <= j5[0]:
            return k_lo
        k_b = max(_poly(poly, self._pd, jb), 0.0)
        return k_lo + (k_b - k_lo) * (j - j5[0]) / (jb - j5[0])

    def _columns(self, js, poly, key, k5, vague180, k0, jc) -> list[list[float]]:
        """[alpha index][J node] of one surface: 0 deg, 30..150 deg (Table 5; no inflow: the bollard value
        linear up to the first CFD row), 180 deg, then the mirror K(360 - alpha) = K(alpha)."""
        j5 = self._j5

        def col5(j, c):
            if j <= j5[0]:
                return k0 + (k5[0][c] - k0) * j / j5[0]
            return _interp(j5, [row[c] for row in k5], j)

        def col180(j):
            kc, a, b = (float(x) for x in vague180)
            if j >= jc:
                x = j - jc
                return kc + a * x + b * x * x
            return k0 - (k0 - kc) * (j / jc) ** 2
        cols = [[self._col0(j, poly, key) for j in js]]
        cols += [[col5(j, ia - 1) for j in js] for ia in range(1, 6)]
        cols.append([col180(j) for j in js])
        cols += [list(cols[N_ALPHA - ia]) for ia in range(7, N_ALPHA)]
        return cols

    def _carlton(self, js) -> None:
        """The Carlton form on the beta grid (deg); an extra node at 90 deg holds the last value."""
        kt_cols, kq_cols = self.KT, self.KQ
        self.beta_nodes = [math.degrees(math.atan2(j, _SEVEN_TENTHS_PI)) for j in js] + [90.0]
        self._ct = []                           # [beta index][alpha index] (row-major for the step lookup)
        self._cq = []
        for ib, j in enumerate(js + [js[-1]]):
            s = 8.0 / (math.pi * (j * j + _C2))
            jb = min(ib, len(js) - 1)
            self._ct.append([kt_cols[ia][jb] * s for ia in range(N_ALPHA)] + [kt_cols[0][jb] * s])
            self._cq.append([kq_cols[ia][jb] * s for ia in range(N_ALPHA)] + [kq_cols[0][jb] * s])

    @staticmethod
    def _fill(j5, table):
        rows = [[float(v) for v in r] for r in table]
        for c in range(5):
            good = [(j, r[c]) for j, r in zip(j5, rows) if not math.isnan(r[c])]
            for i, r in enumerate(rows):
                if math.isnan(r[c]):
                    r[c] = _interp([g[0] for g in good], [g[1] for g in good], j5[i])
        return rows

    def coeffs_star(self, beta_deg: float, alpha_deg: float) -> tuple[float, float]:
        """(CT*, CQ*) by bilinear interpolation; alpha is periodic (any real value), beta in [0, 90]."""
        bn = self.beta_nodes
        if beta_deg <= 0.0:
            ib, fb = 0, 0.0
        elif beta_deg >= 90.0:
            ib, fb = len(bn) - 2, 1.0
        else:
            ib = bisect.bisect_right(bn, beta_deg) - 1
            fb = (beta_deg - bn[ib]) / (bn[ib + 1] - bn[ib])
        a = alpha_deg % 360.0
        x = a / ALPHA_STEP
        ia = int(x)
        if ia >= N_ALPHA:
            ia = N_ALPHA - 1
        fa = x - ia
        r0 = self._ct[ib]
        r1 = self._ct[ib + 1]
        q0 = self._cq[ib]
        q1 = self._cq[ib + 1]
        ct0 = r0[ia] + fa * (r0[ia + 1] - r0[ia])
        ct1 = r1[ia] + fa * (r1[ia + 1] - r1[ia])
        cq0 = q0[ia] + fa * (q0[ia + 1] - q0[ia])
        cq1 = q1[ia] + fa * (q1[ia + 1] - q1[ia])
        return ct0 + fb * (ct1 - ct0), cq0 + fb * (cq1 - cq0)

    def kt_kq(self, J: float, alpha_deg: float) -> tuple[float, float]:
        """KT, KQ at advance ratio J >= 0 and relative flow angle alpha (for tests and plots)."""
        beta = math.degrees(math.atan2(J, _SEVEN_TENTHS_PI))
        ct, cq = self.coeffs_star(beta, alpha_deg)
        s = math.pi * (J * J + _C2) / 8.0
        return ct * s, cq * s


class Thruster:
    """One azimuthing thruster: azimuth servo (rate limited) + quasi-steady thrust/torque lookup."""

    def __init__(self, params, index: int, tmap: ThrusterMap | None = None, azimuth_deg: float = 0.0):
        pt = params.thruster
        self.map = tmap if tmap is not None else ThrusterMap(pt)
        self.D = float(pt.D)
        self.rho = float(params.environment.rho_water)
        self.slew = float(pt.slew_rate)
        self.x = float(pt.x_location[index])
        self.y = float(pt.y_location[index])
        self.index = index
        self._kT = 0.5 * self.rho * math.pi / 4.0 * self.D ** 2       # T = CT* kT Vr^2
        self._kQ = self._kT * self.D                                 # Q = CQ* kQ Vr^2
        self.azimuth = azimuth_deg % 360.0
        self.out = ThrusterOut(azimuth_deg=self.azimuth)

    def reset(self, azimuth_deg: float = 0.0) -> None:
        self.azimuth = azimuth_deg % 360.0

    def step(self, dt: float, inp: ThrusterIn) -> ThrusterOut:
        # azimuth servo: shortest way round, rate limited
        err = (inp.azimuth_ref_deg - self.azimuth + 180.0) % 360.0 - 180.0
        lim = self.slew * dt
        if err > lim:
            err = lim
        elif err < -lim:
            err = -lim
        a = (self.azimuth + err) % 360.0
        self.azimuth = a
        ar = math.radians(a)
        ex = -math.cos(ar)                      # thrust axis (thesis ch. 6.3 convention)
        ey = -math.sin(ar)
        vx = inp.vx * (1.0 - inp.wake)          # wake acts on the surge component (ch. 4.1.5)
        vy = inp.vy
        va = math.sqrt(vx * vx + vy * vy)
        if va > 1e-9:                           # eq. 3-2: angle between thrust axis and the propeller's motion
            alpha = math.degrees(math.atan2(ex * vy - ey * vx, ex * vx + ey * vy)) % 360.0
        else:
            alpha = 0.0
        omega = inp.prop_speed_rad_s
        if omega < 0.0:
            omega = 0.0
        n = omega / (2.0 * math.pi)
        vt = _SEVEN_TENTHS_PI * n * self.D
        beta = math.degrees(math.atan2(va, vt))  # eq. 3-1
        ct, cq = self.map.coeffs_star(beta, alpha)
        vr2 = va * va + vt * vt
        thrust = ct * self._kT * vr2
        torque = cq * self._kQ * vr2
        # d/d(omega) of cq kQ (Va^2 + (0.35 D omega)^2) at fixed coefficient
        dq = cq * self._kQ * 2.0 * (0.35 * self.D) ** 2 * omega
        o = self.out
        o.thrust = thrust
        o.fx = thrust * ex
        o.fy = thrust * ey
        o.torque = torque
        o.dtorque_domega = dq if dq > 0.0 else 0.0
        o.azimuth_deg = a
        o.alpha_deg = alpha
        o.beta_deg = beta
        o.J = va / (n * self.D) if n > 1e-12 else math.inf
        s = math.pi * (va * va / (n * n * self.D * self.D) + _C2) / 8.0 if n > 1e-12 else 0.0
        o.kt = ct * s
        o.kq = cq * s
        o.va = va
        return o
