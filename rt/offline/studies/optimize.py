"""`beips sweep --optimize`: the smallest battery (battery.n_parallel) meeting the constraints, for every
combination of the other axes, by bisection instead of the full grid.

The search range is the battery.n_parallel axis' smallest and largest value (without that axis: 1 to
twice the base set's value). It assumes feasibility is monotone in the pack size (a bigger pack never
breaks a constraint a smaller one meets - true of the SOC window and the C-rates, the usual binding
constraints). Every evaluation is an ordinary point: stored under the same key as the grid's, so a
search resumes and shares results with grid runs. All combinations advance one bisection step per round,
their points evaluated in parallel.
"""
from __future__ import annotations

import itertools

SIZE_AXIS = "battery.n_parallel"


def search_range(study) -> tuple[int, int]:
    vals = study.axes.get(SIZE_AXIS)
    if vals:
        return int(min(vals)), int(max(vals))
    from .metrics import params_of
    n0 = int(params_of(study.base, {}).battery.n_parallel)
    return 1, 2 * n0


def optimize(study, client, run_points, load_done, *, progress: bool = True) -> list[dict]:
    """Rows {other axes..., n_parallel_min (None if even the largest fails), key, metrics of the optimum}."""
    lo, hi = search_range(study)
    others = [a for a in study.axes if a != SIZE_AXIS]
    combos = [dict(zip(others, c)) for c in itertools.product(*(study.axes[a] for a in others))]
    state = [{"L": lo, "H": hi, "checked_hi": False, "none": False} for _ in combos]

    def evaluate(points: list[dict]) -> dict:
        done = load_done(study.out)
        todo, seen = [], set()
        for p in points:
            k = study.key(p)
            if k not in done and k not in seen:
                todo.append((-1, k, p))
                seen.add(k)
        if todo:
            run_points(study, todo, client, progress=progress)
        done = load_done(study.out)
        return {study.key(p): done.get(study.key(p), {}) for p in points}

    def feasible(rec: dict) -> bool:
        return rec.get("status") == "ok" and bool(rec.get("metrics", {}).get("feasible"))

    while True:
        ask = []
        for c, s in zip(combos, state):
            if s["none"] or (s["checked_hi"] and s["L"] >= s["H"]):
                continue
            m = s["H"] if not s["checked_hi"] else (s["L"] + s["H"]) // 2
            ask.append((c, s, m, {**c, SIZE_AXIS: m}))
        if not ask:
            break
        recs = evaluate([p for *_, p in ask])
        for c, s, m, p in ask:
            ok = feasible(recs[study.key(p)])
            if not s["checked_hi"]:
                s["checked_hi"] = True
                s["none"] = not ok
            elif ok:
                s["H"] = m
            else:
                s["L"] = m + 1
    rows = []
    done = load_done(study.out)
    for c, s in zip(combos, state):
        row = dict(c)
        if s["none"]:
            row.update({"n_parallel_min": None, "note": f"infeasible even at {hi} strings"})
        else:
            p = {**c, SIZE_AXIS: s["H"]}
            m = done.get(study.key(p), {}).get("metrics", {})
            row.update({"n_parallel_min": s["H"], "key": study.key(p),
                        **{k: m.get(k) for k in ("battery_modules", "battery_kwh", "min_soc", "soc_end", "dod_max",
                                                 "shore_day_total_kwh", "c_rate_chg_max", "life_years")},
                        "note": "at the bottom of the range" if s["H"] == lo else ""})
        rows.append(row)
    return rows
