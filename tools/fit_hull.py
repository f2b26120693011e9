"""Offline fits for the hull model (plant/hull.py), thesis ch. 4.1.3 / 4.1.5, Table 10.

Run: .venv/bin/python tools/fit_hull.py   (prints the numbers used in [hull] of plant/params/klitsa.toml)

Surge resistance, eq. 4-2 with eqs. 2-125..2-127:
    R(u) = Xu u + 1/2 rho S CT*(u) |u| u,   CT*(u) = CT_max + (A_x/S Cx - CT_max) exp(-alpha u^2)
CT_max = CT(u_max) was "taken directly from the CFD results at ten knots" (ch. 4.1.3); that CFD value is not
in the text and the wetted area S is not given, so only the product CT_max*S matters (the Cx term is ~1e-5).
Compared here:
  A. Table 10 'incl. k' (Xu 547.7, alpha 0.0224) with CT_max from a power-law extrapolation of the seven
     CFD points to 10 kn,
  B. Table 10 'k from ITTC78' (Xu 420.4, alpha 0.0598), same CT_max,
  A', B'. the same two sets with CT_max fitted (least squares on relative error)  <- A' is used.
Thrust deduction: t = b u + c u^2 (through the origin) to the t column of the ch. 4.1.5 table.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from plant import reference  # noqa: E402
from plant.params import load  # noqa: E402

U_CFD = np.array(reference.table13()[0])                  # Table 13 (plant/reference/thesis.toml)
R_CFD = np.array(reference.table13()[1]) * 1e3
U_T = np.array([3.77, 4.70, 4.15, 4.31, 3.69, 4.80, 4.44])
T_DED = np.array([0.41, 0.18, 0.52, 0.34, 0.44, 0.24, 0.25])


def main() -> int:
    p = load("klitsa")
    h, rho = p.hull, float(p.environment.rho_water)
    S, Ax, Cx = float(h.S_wetted), float(h.A_frontal), float(h.Cx)
    vol = float(h.mass) / rho
    print(f"Mumford S = 1.7 L T + V/T = {1.7 * h.Lpp * h.draft + vol / h.draft:.1f} m2 (param {S})")
    a11 = 2.7 * rho * vol ** (5 / 3) / h.Lpp ** 2
    print(f"Soding A11 = {a11:.0f} kg = {100 * a11 / h.mass:.1f} % of the mass")
    umax = 10 * 0.5144
    k = np.polyfit(np.log(U_CFD), np.log(R_CFD), 1)
    r_max = float(np.exp(np.polyval(k, np.log(umax))))
    ct_ext = r_max / (0.5 * rho * S * umax ** 2)
    print(f"power-law fit R ~ u^{k[0]:.2f}; R(10 kn) = {r_max / 1e3:.2f} kN -> CT_max = {ct_ext:.5f}")

    def model(u, xu, a, ct):
        return xu * u + 0.5 * rho * S * (ct + (Ax / S * Cx - ct) * np.exp(-a * u ** 2)) * u * np.abs(u)

    for name, (xu, a) in {"incl. k": (547.7, 0.0224), "k ITTC78": (420.4, 0.0598)}.items():
        e = model(U_CFD, xu, a, ct_ext) / R_CFD - 1
        r = least_squares(lambda c: model(U_CFD, xu, a, c[0]) / R_CFD - 1, [ct_ext])
        ef = model(U_CFD, xu, a, r.x[0]) / R_CFD - 1
        print(f"Table 10 {name:9s}: CT_max extrapolated -> err % {np.round(100 * e, 1)} (max {100 * abs(e).max():.1f})")
        print(f"{'':19s}  CT_max fitted {r.x[0]:.6f} -> err % {np.round(100 * ef, 1)} (max {100 * abs(ef).max():.1f})")
    A = np.vstack([U_T, U_T ** 2]).T
    c, *_ = np.linalg.lstsq(A, T_DED, rcond=None)
    res = A @ c - T_DED
    pk = -c[0] / (2 * c[1])
    print(f"thrust deduction t = {c[0]:.5f} u + {c[1]:.6f} u^2 (rms {np.sqrt(np.mean(res ** 2)):.3f}); "
          f"peak {c[0] * pk + c[1] * pk ** 2:.3f} at {pk:.2f} m/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
