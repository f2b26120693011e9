"""Results of a study: the table (Parquet + CSV, rows in grid order), figures and report.md.

Feasible set: the points whose constraint checks all pass (metrics.py CHECKS). Pareto front: the feasible
points not dominated in OBJECTIVES (battery size, cycle life, shore energy per day with any SOC deficit made
good, charger rating, installed converter rating) - a point is dominated when another is at least as good
in all of them and better in one. The report's sentences about checks and cycle life are generated from
the checks that ran (metrics.CHECKS) and the cycle-life curve file the study used.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

OBJECTIVES = (("battery_modules", "min"), ("life_years", "max"), ("shore_day_total_kwh", "min"),
              ("charger_kw", "min"), ("converter_kw", "min"))
OBJECTIVE_TEXT = {"battery_modules": "battery size (fewer modules)", "life_years": "cycle life (longer)",
                  "shore_day_total_kwh": "shore energy per day with any SOC deficit made good (less)",
                  "charger_kw": "charger rating (smaller)", "converter_kw": "installed converter rating (smaller)"}
VOLATILE = ("energy_balance_rel_error",)     # kept in the point files, not in the table


def searched_points(study, done: dict) -> list[dict]:
    """The stored points of this study's base (any values, e.g. an --optimize search), in axis order."""
    names = list(study.axes)
    order = {a: {repr(v): i for i, v in enumerate(study.axes[a])} for a in names}
    pts = [r["point"] for r in done.values()
           if isinstance(r.get("point"), dict) and set(r["point"]) == set(names) and study.key(r["point"]) in done]
    def rank(p):
        return [(0, p[a], 0) if isinstance(p[a], (int, float)) else (1, 0, order[a].get(repr(p[a]), len(order[a])))
                for a in names]
    return sorted(pts, key=rank)


def table(study, done: dict, points: list[dict] | None = None):
    """A pandas DataFrame of the points (default: the grid) in order (index, key, axes, status, error,
    metrics)."""
    import pandas as pd
    rows = []
    for idx, point in enumerate(study.points if points is None else points):
        key = study.key(point)
        rec = done.get(key, {"status": "missing"})
        row = {"index": idx, "key": key, **point, "status": rec.get("status"), "error": rec.get("error", "")}
        for k, v in (rec.get("metrics") or {}).items():
            if k not in VOLATILE:
                row[k] = v
        rows.append(row)
    df = pd.DataFrame(rows)
    if "feasible" in df:
        df["feasible"] = df["feasible"].fillna(False).astype(bool)
    return df


def pareto(df) -> list[int]:
    """Indices (the 'index' column) of the feasible, non-dominated points."""
    cols = [c for c, _ in OBJECTIVES]
    if "feasible" not in df or not set(cols) <= set(df.columns):
        return []
    f = df[df["feasible"]]
    vals = []
    for _, r in f.iterrows():
        vals.append((int(r["index"]), [(r[c] if s == "min" else -r[c]) for c, s in OBJECTIVES]))
    front = []
    for i, a in vals:
        dominated = any(all(x <= y for x, y in zip(b, a)) and any(x < y for x, y in zip(b, a))
                        for j, b in vals if j != i)
        if not dominated:
            front.append(i)
    return sorted(front)


def write_tables(df, out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    pq, csv = out / "results.parquet", out / "results.csv"
    df.to_parquet(pq, index=False)
    df.to_csv(csv, index=False, float_format="%.9g")
    return pq, csv


def figures(df, study, out: Path) -> list[Path]:
    """min SOC and cycle life vs battery size, one line per combination of the other axes."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = df[df["status"] == "ok"] if "status" in df else df
    if ok.empty or "min_soc" not in ok:
        return []
    axes = list(study.axes)
    size_axes = [a for a in axes if a in ("battery.n_parallel", "battery.n_series")]
    xcol = "battery_kwh" if size_axes else axes[0]
    others = [a for a in axes if a not in size_axes and a != xcol]
    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    paths = []
    for ycol, label, fn in (("min_soc", "minimum SOC [-]", "min_soc.png"),
                            ("life_years", "estimated cycle life [years]", "cycle_life.png"),
                            ("shore_day_total_kwh", "shore energy per day, SOC deficit made good [kWh]",
                             "shore_energy.png")):
        if ycol not in ok:
            continue
        fig, ax = plt.subplots(figsize=(7, 4.5))
        groups = ok.groupby(others, sort=False) if others else [((), ok)]
        for gk, g in groups:
            gk = gk if isinstance(gk, tuple) else (gk,)
            g = g.sort_values(xcol)
            lab = ", ".join(f"{a}={_fmt(v)}" for a, v in zip(others, gk)) or None
            ax.plot(g[xcol], g[ycol].replace([math.inf], float("nan")), marker="o", label=lab)
        if ycol == "min_soc" and study.constraints["soc_min"] > 0:
            ax.axhline(study.constraints["soc_min"], color="k", ls="--", lw=0.8, label="soc_min")
        ax.set_xlabel("battery energy [kWh]" if xcol == "battery_kwh" else xcol)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if others:
            ax.legend(fontsize=7)
        ax.set_title(f"{study.name}: {label}")
        fig.tight_layout()
        p = figdir / fn
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def report_md(df, study, out: Path, figs: list[Path], optimum: list[dict] | None = None,
              bad: list[tuple[str, str]] = ()) -> Path:
    """report.md: the scenario, the checks, the feasible set, the Pareto front, the infeasible and failed
    points, the --optimize rows, the figures; `bad`: the stored records that failed their check
    (cluster.py) and were computed again."""
    ok = df[df["status"] == "ok"] if "status" in df else df
    err = df[df["status"] == "error"] if "status" in df else df.iloc[0:0]
    lines = [f"# Design study: {study.name}", "",
             f"Study file `{study.path.name}`; {len(df)} design points over "
             + ", ".join(f"`{a}` ({len(v)})" for a, v in study.axes.items())
             + f"; {len(ok)} ran, {len(err)} failed.", "",
             "Base scenario: " + ", ".join(f"{k} = {json.dumps(v)}" for k, v in study.base.items()), ""]
    if bad:
        lines += [f"{len(bad)} stored point record(s) failed their check (a digest of each record's content "
                  "and key, checked on load) and were computed again: "
                  + "; ".join(f"`{name}` ({why})" for name, why in bad) + ".", ""]
    lines += _checks_text(df, study) + _life_text(study)
    lines += _sets_text(df, study, ok, err)
    if optimum is not None:
        lines += _optimum_text(optimum, out)
    if figs:
        lines += ["## Figures", ""] + [f"![{p.stem}](figures/{p.name})" for p in figs] + [""]
    lines += ["Full table: results.parquet / results.csv (one row per point, grid order); per-point "
              "records: points/<key>.json.", ""]
    p = out / "report.md"
    p.write_text("\n".join(lines))
    return p


def _checks_text(df, study) -> list[str]:
    """The constraint checks that ran (the table's ok_ columns), one sentence each (metrics.CHECKS)."""
    from .metrics import check_sentences
    sent = check_sentences(study.constraints, [c for c in df.columns if c.startswith("ok_")])
    if not sent:
        return ["Constraints: no point ran, no check to report.", ""]
    return ["Constraints checked (a feasible point passes all of them):", ""] + [f"- {x}" for x in sent] + [""]


def _life_text(study) -> list[str]:
    """The cycle-life method and the curve file the study used, its points with their sources."""
    from .cycle_life import CURVE_FILE, load_curve
    path = Path(study.base.get("cycle_life", CURVE_FILE))
    pts = load_curve(path)
    lines = [f"Cycle life: rainflow-counted SOC cycles (ASTM E1049) and Miner's rule against the DoD / "
             f"cycle-life curve of `{path.name}` (log-log interpolation):", ""]
    lines += [f"- {100 * d:g} % DoD: {n:,.0f} cycles ({src})" for d, n, src in pts]
    thesis = [(d, n) for d, n, src in pts if src.lower().startswith("thesis")]
    for d, n in thesis:
        lines.append(f"- calibration by construction: the point at {100 * d:g} % DoD is the thesis' own statement, "
                     f"so a design whose deepest cycle is {100 * d:g} % DoD reproduces the thesis' {n:,.0f} cycles "
                     "because the curve was made to; that agreement is not a validation of the life estimate.")
    lines += ["", f"A run of N crossings counts as crossings_per_day / N runs of the operating day "
              f"(crossings_per_day = {study.base['crossings_per_day']}"
              + ("; a crossings axis makes each point's schedule its day" if "crossings" in study.axes else "")
              + "); no calendar ageing.", ""]
    return lines


def _sets_text(df, study, ok, err) -> list[str]:
    axes = list(study.axes)
    show = axes + ["min_soc", "soc_end", "dod_max", "e_crossing_kwh", "e_day_kwh", "shore_day_total_kwh",
                   "p_charger_max_kw", "p_conv_max_kw", "life_years", "feasible"]
    show = [c for c in show if c in df]
    feas = ok[ok["feasible"]] if "feasible" in ok else ok.iloc[0:0]
    lines = [f"## Feasible set ({len(feas)} of {len(df)})", ""]
    lines += _md_table(feas, show) if len(feas) else ["No point meets all constraints.", ""]
    front = pareto(df)
    lines += [f"## Pareto front ({len(front)} points)", "",
              "Feasible points not dominated in " + ", ".join(OBJECTIVE_TEXT[c] for c, _ in OBJECTIVES) + ".", ""]
    lines += _md_table(df[df["index"].isin(front)], show) if front else ["(empty)", ""]
    infeas = ok[~ok["feasible"]] if "feasible" in ok else ok.iloc[0:0]
    if len(infeas):
        lines += ["## Infeasible points", ""]
        checks = [c for c in df.columns if c.startswith("ok_")]
        for _, r in infeas.iterrows():
            failed = [c[3:] for c in checks if r[c] is not None and r[c] == r[c] and not bool(r[c])]
            lines.append(f"- #{int(r['index'])} " + ", ".join(f"{a}={_fmt(r[a])}" for a in axes)
                         + ": fails " + ", ".join(failed))
        lines.append("")
    if len(err):
        lines += ["## Failed points", ""]
        for _, r in err.iterrows():
            lines.append(f"- #{int(r['index'])} " + ", ".join(f"{a}={_fmt(r[a])}" for a in axes)
                         + f": {r['error']}")
        lines.append("")
    return lines


def _optimum_text(optimum: list[dict], out: Path) -> list[str]:
    import pandas as pd
    pd.DataFrame(optimum).to_csv(out / "optimum.csv", index=False, float_format="%.9g")
    lines = ["## Smallest battery (--optimize)", "",
             "Bisection over battery.n_parallel for each combination of the other axes, assuming a "
             "bigger pack never breaks a constraint a smaller one meets (optimum.csv).", ""]
    cols = [c for c in optimum[0] if c != "key"] if optimum else []
    lines += ["| " + " | ".join(cols) + " |", "|---" * len(cols) + "|"]
    lines += ["| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |" for r in optimum] + [""]
    return lines


def _md_table(df, cols) -> list[str]:
    out = ["| # | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for _, r in df.iterrows():
        out.append(f"| {int(r['index'])} | " + " | ".join(_fmt(r[c]) for c in cols) + " |")
    return out + [""]
