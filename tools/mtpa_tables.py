#!/usr/bin/env python3
"""Build the MTPA lookup table of the PMSM drive offline (thesis ch. 5.2.3.2, eqs. 5-13..5-18, Fig. 77).

For each point of a torque x speed grid, minimise the stator current magnitude over the magnetising
currents (i_od, i_oq) with scipy SLSQP (the thesis used fmincon's SQP):

  min  (i_od - w Lq i_oq / Ri)^2 + (i_oq + w (psi + Ld i_od) / Ri)^2                 (5-13: |i_s|^2 with iron loss)
  s.t. 1.5 p (psi i_oq + (Ld - Lq) i_oq i_od) - T_ref = 0                           (5-14)
       i_od <= 0                                                                     (5-15)
       i_oq >= 0 for T_ref >= 0 (i_oq <= 0 for T_ref < 0: regeneration)              (5-16)
       |i_s|^2 - I_max^2 <= 0,  I_max = [drive] I_peak                               (5-17)
       [Rs i_od - (1+Rs/Ri) w Lq i_oq]^2 + [Rs i_oq + (1+Rs/Ri) w (Ld i_od + psi)]^2
           - (v_margin Vdc/sqrt(3))^2 <= 0                                           (5-18, with Rs)

with w = p omega_m and Vdc = [drive] v_dc_nom. v_margin (< 1) keeps headroom for the current regulator.
Before the MTPA solves, the torque envelope T_max(w) / T_min(w) (max |T| under the current and voltage
limits) is found per speed by SLSQP as well, twice: with I_max = I_peak (the short-time overload envelope)
and with I_max = [drive] I_cont (the continuous envelope the controller falls back to once the overload
time budget is used). A grid torque outside the envelope is INFEASIBLE: it is
flagged (feasible = 0) and the envelope (maximum-torque) point is stored for it instead, so the lookup
saturates smoothly at the drive's capability (the thesis stored NaN). The controller clamps its torque
reference to the envelope before the lookup.

Output (JSON, deterministic: values rounded to 1 mA / 0.01 Nm, fixed formatting): header with format,
generator version, a SHA-256 of the parameters used, the grid, and arrays
  iod_A[speed][torque], ioq_A[speed][torque] (magnetising currents; the controller adds the iron-loss
  currents for the stator references), feasible[speed][torque], T_max_Nm[speed], T_min_Nm[speed] (peak
  envelope), T_max_cont_Nm[speed], T_min_cont_Nm[speed] (continuous envelope). The header's `params`
  also carries the drive ratings the controller enforces ([drive] I_cont, I_peak, t_peak, t_cool, T_cont,
  T_peak, P_max, n_max_rpm): plant and controller read one set of limits, and a changed rating makes the
  table stale (param_hash) until it is regenerated.

Usage:  python tools/mtpa_tables.py            # regenerate controllers/tables/<file>
        python tools/mtpa_tables.py --check    # regenerate in memory, compare with the committed file
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

GENERATOR_VERSION = "1.1"
FORMAT = "beips-mtpa-table"
TABLE_DIR = ROOT / "controllers" / "tables"

DRIVE_KEYS = ("Ld", "Lq", "pole_pairs", "psi_m", "Rs", "Ri", "v_dc_nom", "I_peak")
# drive ratings the controller enforces, copied into the header (one set of limits for plant and controller)
LIMIT_KEYS = ("I_cont", "t_peak", "t_cool", "T_cont", "T_peak", "P_max", "n_max_rpm")
CTRL_KEYS = ("mtpa_T_max", "mtpa_T_step", "mtpa_n_max_rpm", "mtpa_n_step_rpm", "mtpa_v_margin")


def used_params(p) -> dict:
    """The parameter values the table depends on (hashed into the header)."""
    d = {f"drive.{k}": getattr(p.drive, k) for k in DRIVE_KEYS + LIMIT_KEYS}
    d.update({f"ctrl_drive.{k}": getattr(p.ctrl_drive, k) for k in CTRL_KEYS})
    return d


def param_hash(p) -> str:
    blob = json.dumps({"generator_version": GENERATOR_VERSION, **used_params(p)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def closed_form_mtpa(T: float, Ld: float, Lq: float, p: int, psi: float) -> tuple[float, float]:
    """MTPA without iron loss / voltage limit (PARAMETERS.md s.4): id = psi/(2dL) - sqrt(psi^2/(4dL^2)+iq^2)."""
    dL = Lq - Ld
    c = psi / (2.0 * dL)
    iq = T / (1.5 * p * psi)
    for _ in range(60):                        # Newton on T(iq) along the MTPA curve
        r = math.sqrt(c * c + iq * iq)
        idd = c - r
        f = 1.5 * p * (psi * iq - dL * idd * iq) - T
        did = -iq / r
        df = 1.5 * p * (psi - dL * idd - dL * iq * did)
        step = f / df
        iq -= step
        if abs(step) < 1e-12:
            break
    return c - math.sqrt(c * c + iq * iq), iq


class Problem:
    """Eqs. 5-13..5-18 at one speed, in scaled variables u = i / I_max."""

    def __init__(self, p, n_rpm: float, i_max: float | None = None):
        d = p.drive
        self.Ld, self.Lq, self.Rs, self.Ri = d.Ld, d.Lq, d.Rs, d.Ri
        self.pp, self.psi = d.pole_pairs, d.psi_m
        self.Imax = float(d.I_peak if i_max is None else i_max)
        self.Vmax = p.ctrl_drive.mtpa_v_margin * d.v_dc_nom / math.sqrt(3.0)
        self.w = d.pole_pairs * n_rpm * math.pi / 30.0
        self.k = self.w / self.Ri
        self.c = 1.0 + self.Rs / self.Ri
        self.Ts = 1.5 * self.pp * self.psi * self.Imax          # torque scale

    def stator(self, iod, ioq):
        return iod - self.k * self.Lq * ioq, ioq + self.k * (self.Ld * iod + self.psi)

    def torque(self, iod, ioq):
        return 1.5 * self.pp * (self.psi * ioq + (self.Ld - self.Lq) * iod * ioq)

    def volt(self, iod, ioq):
        return (self.Rs * iod - self.c * self.w * self.Lq * ioq,
                self.Rs * ioq + self.c * self.w * (self.Ld * iod + self.psi))

    # scaled functions for SLSQP
    def f_cur(self, u):
        sd, sq = self.stator(u[0] * self.Imax, u[1] * self.Imax)
        return (sd * sd + sq * sq) / self.Imax ** 2

    def g_cur(self, u):
        import numpy as np
        sd, sq = self.stator(u[0] * self.Imax, u[1] * self.Imax)
        kd, kq = self.k * self.Ld, -self.k * self.Lq
        return np.array([2 * (sd + sq * kd), 2 * (sd * kq + sq)]) / self.Imax

    def f_T(self, u):
        return self.torque(u[0] * self.Imax, u[1] * self.Imax) / self.Ts

    def g_T(self, u):
        import numpy as np
        iod, ioq = u[0] * self.Imax, u[1] * self.Imax
        dLn = self.Ld - self.Lq
        return np.array([1.5 * self.pp * dLn * ioq, 1.5 * self.pp * (self.psi + dLn * iod)]) * self.Imax / self.Ts

    def f_V(self, u):
        vd, vq = self.volt(u[0] * self.Imax, u[1] * self.Imax)
        return 1.0 - (vd * vd + vq * vq) / self.Vmax ** 2

    def g_V(self, u):
        import numpy as np
        vd, vq = self.volt(u[0] * self.Imax, u[1] * self.Imax)
        cw = self.c * self.w
        return -2.0 * np.array([vd * self.Rs + vq * cw * self.Ld, vd * (-cw * self.Lq) + vq * self.Rs]) \
            * self.Imax / self.Vmax ** 2

    def constraints(self):
        return [{"type": "ineq", "fun": lambda u: 1.0 - self.f_cur(u), "jac": lambda u: -self.g_cur(u)},
                {"type": "ineq", "fun": self.f_V, "jac": self.g_V}]

    def feasible(self, iod, ioq, tol=1e-6) -> bool:
        sd, sq = self.stator(iod, ioq)
        vd, vq = self.volt(iod, ioq)
        return (sd * sd + sq * sq <= self.Imax ** 2 * (1 + tol)) and (vd * vd + vq * vq <= self.Vmax ** 2 * (1 + tol))


def _slsqp(fun, jac, x0, bounds, cons):
    from scipy.optimize import minimize
    return minimize(fun, x0, jac=jac, method="SLSQP", bounds=bounds, constraints=cons,
                    options={"ftol": 1e-12, "maxiter": 300})


def envelope(pr: Problem, sign: int):
    """Max |T| (sign +1: motoring, -1: generating) under the current and voltage limits -> (T, iod, ioq)."""
    import numpy as np
    best = None
    qb = (0.0, 1.0) if sign > 0 else (-1.0, 0.0)
    i0 = closed_form_mtpa(sign * 0.9 * pr.Ts, pr.Ld, pr.Lq, pr.pp, pr.psi)
    starts = [(i0[0] / pr.Imax, i0[1] / pr.Imax), (-0.5, 0.3 * sign), (-0.9, 0.1 * sign), (-0.2, 0.05 * sign)]
    for x0 in starts:
        r = _slsqp(lambda u: -sign * pr.f_T(u), lambda u: -sign * pr.g_T(u), np.array(x0),
                   [(-1.0, 0.0), qb], pr.constraints())
        iod, ioq = r.x[0] * pr.Imax, r.x[1] * pr.Imax
        if not pr.feasible(iod, ioq):
            continue
        T = pr.torque(iod, ioq)
        if best is None or sign * T > sign * best[0] + 1e-9:
            best = (T, iod, ioq)
    return best


def mtpa_point(pr: Problem, T: float, guess=None):
    """Minimum-current point for torque T (inside the envelope) -> (iod, ioq) or None."""
    import numpy as np
    qb = (0.0, 1.0) if T >= 0 else (-1.0, 0.0)
    if T == 0.0:
        qb = (0.0, 0.0)
    cons = [{"type": "eq", "fun": lambda u: pr.f_T(u) - T / pr.Ts, "jac": pr.g_T}] + pr.constraints()
    cf = closed_form_mtpa(T, pr.Ld, pr.Lq, pr.pp, pr.psi)
    starts = [(cf[0] / pr.Imax, cf[1] / pr.Imax)]
    if guess is not None:
        starts.append((guess[0] / pr.Imax, guess[1] / pr.Imax))
    for x0 in starts:                         # closed-form start; the previous grid point if that fails
        x0 = (min(0.0, max(-1.0, x0[0])), min(qb[1], max(qb[0], x0[1])))
        r = _slsqp(pr.f_cur, pr.g_cur, np.array(x0), [(-1.0, 0.0), qb], cons)
        iod, ioq = r.x[0] * pr.Imax, r.x[1] * pr.Imax
        # status 8/9 (line search / iteration limit at ftol 1e-12) occur at points fixed by the torque and
        # voltage constraints together; the point is accepted if it satisfies the constraints
        if (r.success or r.status in (8, 9)) and pr.feasible(iod, ioq) \
                and abs(pr.torque(iod, ioq) - T) <= 1e-6 * pr.Ts:
            return iod, ioq
    return None


def build_table(p, progress=False, rows=None) -> dict:
    """The full table; `rows` (speed indices) limits the solve to those rows (for spot checks in tests)."""
    c = p.ctrl_drive
    Tm, dT = float(c.mtpa_T_max), float(c.mtpa_T_step)
    nT = int(round(2 * Tm / dT)) + 1
    torques = [round(-Tm + k * dT, 6) for k in range(nT)]
    nmax, dn = float(c.mtpa_n_max_rpm), float(c.mtpa_n_step_rpm)
    speeds = [round(k * dn, 6) for k in range(int(round(nmax / dn)) + 1)]
    iod_t, ioq_t, feas_t, tmax_t, tmin_t, tmaxc_t, tminc_t = [], [], [], [], [], [], []
    n_fail = 0
    for jn, n in enumerate(speeds):
        if rows is not None and jn not in rows:
            continue
        pr = Problem(p, n)
        ep, em = envelope(pr, +1), envelope(pr, -1)
        tmax_t.append(round(ep[0], 2))
        tmin_t.append(round(em[0], 2))
        pc = Problem(p, n, i_max=p.drive.I_cont)
        tmaxc_t.append(round(envelope(pc, +1)[0], 2))
        tminc_t.append(round(envelope(pc, -1)[0], 2))
        row_d, row_q, row_f = [], [], []
        guess = None
        for T in torques:
            if T > ep[0]:
                sol, ok = (ep[1], ep[2]), 0
            elif T < em[0]:
                sol, ok = (em[1], em[2]), 0
            else:
                sol = mtpa_point(pr, T, guess)
                ok = 1
                if sol is None:                      # solver failure (thesis: NaN) -> flag, use envelope
                    n_fail += 1
                    sol, ok = ((ep[1], ep[2]) if T >= 0 else (em[1], em[2])), 0
            guess = sol
            row_d.append(round(sol[0], 3) + 0.0)
            row_q.append(round(sol[1], 3) + 0.0)
            row_f.append(ok)
        iod_t.append(row_d)
        ioq_t.append(row_q)
        feas_t.append(row_f)
        if progress:
            print(f"  {n:6.0f} rpm  T_max {ep[0]:8.1f}  T_min {em[0]:8.1f} Nm", file=sys.stderr)
    return {
        "format": FORMAT,
        "generator": "tools/mtpa_tables.py",
        "generator_version": GENERATOR_VERSION,
        "param_hash": param_hash(p),
        "params": used_params(p),
        "method": "scipy.optimize.minimize SLSQP, eqs. 5-13..5-18 (iron loss Ri, Rs in the voltage limit)",
        "infeasible": "feasible=0: torque outside the envelope at that speed (or solver failure); the "
                      "envelope (maximum-|torque|) point is stored instead",
        "solver_failures": n_fail,
        "units": {"torque": "N m", "speed": "rpm", "current": "A (amplitude, magnetising i_od/i_oq)"},
        "grid": {"torque_Nm": torques, "speed_rpm": speeds},
        "T_max_Nm": tmax_t,
        "T_min_Nm": tmin_t,
        "T_max_cont_Nm": tmaxc_t,
        "T_min_cont_Nm": tminc_t,
        "iod_A": iod_t,
        "ioq_A": ioq_t,
        "feasible": feas_t,
    }


def to_text(table: dict) -> str:
    """Deterministic JSON: header keys sorted, one grid row per line."""
    rows1d = ("T_max_Nm", "T_min_Nm", "T_max_cont_Nm", "T_min_cont_Nm")
    head = {k: v for k, v in table.items() if k not in ("iod_A", "ioq_A", "feasible", "grid") + rows1d}
    lines = ["{"]
    for k in sorted(head):
        lines.append(f"  {json.dumps(k)}: {json.dumps(head[k], sort_keys=True)},")
    lines.append(f'  "grid": {{"torque_Nm": {json.dumps(table["grid"]["torque_Nm"])},')
    lines.append(f'           "speed_rpm": {json.dumps(table["grid"]["speed_rpm"])}}},')
    for key in rows1d:
        lines.append(f'  "{key}": {json.dumps(table[key])},')
    for key in ("iod_A", "ioq_A", "feasible"):
        rows = table[key]
        lines.append(f'  "{key}": [')
        for i, r in enumerate(rows):
            lines.append("    " + json.dumps(r) + ("," if i < len(rows) - 1 else ""))
        lines.append("  ]" + ("," if key != "feasible" else ""))
    lines.append("}")
    return "\n".join(lines) + "\n"


def table_path(p) -> Path:
    return TABLE_DIR / p.ctrl_drive.mtpa_table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vessel", default="klitsa")
    ap.add_argument("--check", action="store_true", help="regenerate in memory and compare with the committed file")
    ap.add_argument("--out", type=Path, default=None, help="output path (default: controllers/tables/<mtpa_table>)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    from plant.params import load
    p = load(args.vessel)
    out = args.out or table_path(p)
    text = to_text(build_table(p, progress=args.verbose))
    if args.check:
        if not out.exists():
            print(f"MISMATCH: {out} does not exist", file=sys.stderr)
            return 1
        old = out.read_text()
        if old == text:
            print(f"OK: {out} reproduces byte for byte")
            return 0
        a, b = json.loads(old), json.loads(text)
        diffs = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        msg = f"MISMATCH: {out} differs from a regeneration in keys {diffs}"
        for k in ("iod_A", "ioq_A"):
            if k in diffs and k in a and len(a[k]) == len(b[k]):
                m = max(abs(x - y) for ra, rb in zip(a[k], b[k]) for x, y in zip(ra, rb))
                msg += f"; max |d {k}| = {m:.3g} A"
        print(msg, file=sys.stderr)
        return 1
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out} ({len(text)} bytes, hash {param_hash(p)[:12]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
