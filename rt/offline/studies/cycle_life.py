"""LTO cycle life from rainflow-counted SOC cycles.

Cycles: ASTM E1049-85 rainflow counting of the SOC trace (the `rainflow` package; half cycles count 0.5),
the cycle's SOC range is its depth of discharge. Life: Palmgren-Miner linear damage D = sum n_i / N(DoD_i)
with N(DoD) the curve of lto_cycle_life.toml (log-log interpolation between its sourced points, the end
segments' power laws extended). The estimate ignores calendar ageing, temperature and C-rate effects.
"""
from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

CURVE_FILE = Path(__file__).resolve().parent / "lto_cycle_life.toml"


def load_curve(path: str | Path = CURVE_FILE) -> tuple[tuple[float, float, str], ...]:
    """(dod, cycles, source) points of the curve, sorted by DoD; every point must name its source."""
    path = Path(path).resolve()
    try:
        st = path.stat()
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = None                     # load_toml names the missing file
    return _load_curve(str(path), stamp)


@lru_cache(maxsize=8)
def _load_curve(path: str, _stamp) -> tuple[tuple[float, float, str], ...]:
    path = Path(path)
    from rt.base.files import load_toml
    data = load_toml(path, path.name, ValueError)
    pts = []
    for i, p in enumerate(data.get("point", [])):
        if not isinstance(p.get("source"), str) or not p["source"].strip():
            raise ValueError(f"{path.name}: point {i + 1} has no source")
        d, n = float(p["dod"]), float(p["cycles"])
        if not (0 < d <= 1 and n > 0):
            raise ValueError(f"{path.name}: point {i + 1}: need 0 < dod <= 1 and cycles > 0")
        pts.append((d, n, p["source"]))
    if len(pts) < 2:
        raise ValueError(f"{path.name}: the curve needs at least two points")
    return tuple(sorted(pts))


def cycles_to_failure(dod: float, curve=None) -> float:
    """Cycles to end of life at depth of discharge `dod` (0..1]: log-log interpolation of the curve."""
    pts = curve or load_curve()
    if dod <= 0:
        return math.inf
    i = 0
    while i < len(pts) - 2 and dod > pts[i + 1][0]:
        i += 1
    (d0, n0, _), (d1, n1, _) = pts[i], pts[i + 1]
    k = math.log(n1 / n0) / math.log(d1 / d0)
    return n0 * (dod / d0) ** k


def rainflow_cycles(soc) -> list[tuple[float, float]]:
    """(range, count) of the rainflow cycles of a SOC trace (ASTM E1049; count 0.5 = half cycle)."""
    import rainflow
    soc = [float(x) for x in soc]
    if len(soc) < 3:
        return []
    return [(rng, cnt) for rng, _mean, cnt, _i0, _i1 in rainflow.extract_cycles(soc) if rng > 0]


def damage(cycles, curve=None) -> float:
    """Miner's damage sum of (range, count) cycles."""
    return sum(cnt / cycles_to_failure(rng, curve) for rng, cnt in cycles)


def life_summary(soc, runs_per_day: float, days_per_year: float, curve_file: str | Path | None = None) -> dict:
    """Rainflow + Miner life estimate of one run's SOC trace, the run repeated runs_per_day times a day,
    against the curve of `curve_file` (default CURVE_FILE)."""
    cyc = rainflow_cycles(soc)
    d = damage(cyc, load_curve(curve_file or CURVE_FILE))
    full = sum(c for r, c in cyc if r > 0)
    life_runs = math.inf if d <= 0 else 1.0 / d
    life_days = life_runs / runs_per_day
    return {"rainflow_cycles": round(full, 1),
            "dod_max": max((r for r, _ in cyc), default=0.0),
            "damage_per_run": d,
            "life_cycles": life_runs * full if d > 0 else math.inf,      # counted cycles to end of life
            "life_days": life_days,
            "life_years": life_days / days_per_year}
