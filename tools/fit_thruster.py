"""Offline fits for the azimuthing-thruster lookup (plant/thruster.py), thesis ch. 3 and 4.1.5.

Run:  .venv/bin/python tools/fit_thruster.py      (prints the numbers that go into [thruster] of
plant/params/klitsa.toml; nothing is written automatically).

(a) First quadrant (alpha = 0): the manufacturer curves (thesis Figure 26) exist only as a figure. The
    "computed parameters" table of ch. 4.1.5 (PARAMETERS.md section 3) lists KT at the measured advance
    ratios; those KT values were read off the thesis' own first-quadrant curve. We fit the pitch ratio
    P/D of the public Wageningen Ka4-70 / 19A-duct open-water polynomial to those 14 (J, KT) pairs and
    use the same P/D for KQ (the table has no KQ).
(c) Pseudo-second quadrant (alpha = 180 deg, thruster turned into the flow): thesis Figure 32 is a figure
    only. We extrapolate the Table 5 columns to 180 deg with zero slope in alpha (the lookup must be
    symmetric about 180 deg): K180 = K150 + (K150 - K120)/3 (parabola in (alpha - 180)), then fit the
    thesis' two-regime parabolic shape with the critical advance ratio J_c = 0.30 (ch. 3.3.1.2):
      vague-directional J >= J_c:  K = K_c + a (J - J_c) + b (J - J_c)^2   (least squares, J >= 0.407)
      anti-directional  J <  J_c:  K = K_0 - (K_0 - K_c) (J / J_c)^2       (K_0: first-quadrant bollard
                                                                         value, no inflow -> no angle)
    KQ uses the same construction (it stays nearly flat below J_c, as the thesis observed).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

# PARAMETERS.md section 3, ch. 4.1.5 table: (J1, KT1), (J2, KT2) for the seven operating points
J_DATA = np.array([0.65, 0.63, 0.65, 0.63, 0.60, 0.58, 0.64, 0.62, 0.65, 0.63, 0.64, 0.61, 0.65, 0.62])
KT_DATA = np.array([0.17, 0.18, 0.17, 0.18, 0.20, 0.21, 0.18, 0.19, 0.17, 0.19, 0.18, 0.19, 0.17, 0.17])

KT_POLY = [(0.030550, 0, 0), (-0.148687, 0, 1), (-0.391137, 0, 3), (-0.432612, 1, 1), (0.667657, 2, 0),
           (0.285076, 2, 2), (-0.172529, 3, 0), (-0.017283, 6, 1)]
KQ_POLY = [(0.006735, 0, 0), (-0.016306, 0, 2), (-0.007244, 0, 4), (-0.024012, 1, 2), (0.005193, 2, 2),
           (0.046605, 3, 0), (-0.007366, 4, 0), (-0.00173, 6, 0), (-0.000337, 6, 1), (0.000861, 6, 2)]

# Table 5 (thesis ch. 3.3.1.3), alpha = 30..150 deg; nan = did not converge
J5 = np.array([0.163, 0.407, 0.651, 0.896, 1.140, 1.384, 1.628])
KT5 = np.array([[0.24, 0.24, 0.24, 0.25, 0.28], [0.21, 0.23, 0.30, 0.32, 0.27], [0.13, 0.23, 0.31, 0.36, 0.62],
                [0.03, 0.22, 0.35, 0.58, 0.84], [0.11, 0.19, 0.39, np.nan, 0.98], [-0.30, 0.10, 0.46, 1.03, 1.24],
                [-0.57, -0.01, 0.52, 1.12, 1.42]])
KQ5 = np.array([[0.042, 0.042, 0.042, 0.043, 0.049], [0.038, 0.040, 0.049, 0.053, 0.050],
                [0.027, 0.040, 0.051, 0.057, 0.089], [0.012, 0.038, 0.055, 0.079, 0.116],
                [0.006, 0.034, 0.056, np.nan, 0.134], [-0.033, 0.023, 0.065, 0.140, 0.173],
                [-0.070, 0.008, 0.075, 0.153, 0.197]])
J_CAR = 0.30


def ka470(coefs, pd, j):
    return sum(c * pd ** x * j ** y for c, x, y in coefs)


def fit_first_quadrant():
    r = least_squares(lambda p: ka470(KT_POLY, p[0], J_DATA) - KT_DATA, [1.0])
    pd = float(r.x[0])
    res = ka470(KT_POLY, pd, J_DATA) - KT_DATA
    return pd, float(np.sqrt(np.mean(res ** 2))), float(np.abs(res).max())


def fill_120(k):
    k = k.copy()
    col = k[:, 3]
    bad = np.isnan(col)
    col[bad] = np.interp(J5[bad], J5[~bad], col[~bad])   # linear in J (J 1.140 is midway)
    return k


def fit_pseudo_second(k5, k0):
    k5 = fill_120(k5)
    k180 = k5[:, 4] + (k5[:, 4] - k5[:, 3]) / 3.0
    sel = J5 > J_CAR
    x = J5[sel] - J_CAR
    A = np.vstack([np.ones_like(x), x, x ** 2]).T
    c, *_ = np.linalg.lstsq(A, k180[sel], rcond=None)
    res = A @ c - k180[sel]
    return k180, c, float(np.sqrt(np.mean(res ** 2))), float(np.abs(res).max())


if __name__ == "__main__":
    pd, rms, mx = fit_first_quadrant()
    print(f"Ka4-70 P/D fitted to the ch. 4.1.5 KT table: {pd:.4f}  (rms {rms:.4f}, max |err| {mx:.4f}, 14 points)")
    kt0, kq0 = ka470(KT_POLY, pd, 0.0), ka470(KQ_POLY, pd, 0.0)
    print(f"  bollard KT0 = {kt0:.4f}, KQ0 = {kq0:.5f}; KQ(0.163) = {ka470(KQ_POLY, pd, 0.163):.4f} "
          f"(Table 5 J 0.163: 0.042..0.049); KQ(0.651) = {ka470(KQ_POLY, pd, 0.651):.4f} (Table 5 30 deg: 0.027)")
    for name, k5, k0 in (("KT", KT5, kt0), ("KQ", KQ5, kq0)):
        k180, c, rms, mx = fit_pseudo_second(k5, k0)
        print(f"{name} 180-deg extrapolated at Table 5 J: {np.round(k180, 4).tolist()}")
        print(f"  vague-directional parabola (J >= {J_CAR}): K_c={c[0]:.5f} a={c[1]:.5f} b={c[2]:.5f} "
              f"(rms {rms:.4f}, max {mx:.4f})")
