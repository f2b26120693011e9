"""The write-up of `beips validate` (rt/offline/validate.py): `report.md` with one table per model and the
Table 34 comparison, and the figures (matplotlib, the [plot] extra; imported only by `figures`)."""
from __future__ import annotations

from pathlib import Path

STATUS_TEXT = {
    "validated": "compared with data the model was not fitted to",
    "calibrated": "the model or the load profile was tuned to this reference: agreement by construction",
    "identity": "physics or numerics the model must satisfy (closed form, Coulomb count, energy balance)",
    "choice": "a documented modelling decision where the thesis is silent or inconsistent",
    "plausibility": "a sanity check against a thesis figure: its tolerance is a judgement, not a source",
}


def _cell(x) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def _result(r) -> str:
    return "-" if r.ok is None else ("ok" if r.ok else "**OUTSIDE**")


def write_markdown(rep) -> Path:
    rows = rep.rows
    counts = {k: sum(1 for r in rows if r.status == k) for k in STATUS_TEXT}
    mode = ("quick: load profiles at a 50 ms plant step (within 1 % of 10 ms), 10 / 2 ms step-size excerpt"
            if rep.quick else "full: load profiles at the 10 ms plant step, 10 / 1 ms step-size excerpt, low-J and "
            "rapid-charge variants")
    L = ["# Plant validation report", "",
         f"Written by `beips validate` ({mode}). Each row compares a model result with its source: a thesis table, "
         "equation or statement, physics, or an independent computation made by the check itself (never the model's "
         "own output). Every tolerance names where it comes from; a row whose tolerance is a judgement is a "
         "plausibility check. What the statuses mean and how to read the report: docs/validation.md.", "",
         "| status | rows | meaning |", "|---|---|---|"]
    L += [f"| {k} | {counts[k]} | {v} |" for k, v in STATUS_TEXT.items()]
    L += ["", f"{len(rows)} rows, {len(rep.failed)} outside their tolerance"
          + (": " + "; ".join(f"{r.group}: {r.check}" for r in rep.failed) if rep.failed else "") + ".", ""]
    fig = {f.stem: f.name for f in rep.figures}
    if getattr(rep, "figure_error", ""):
        L += [f"Figures not written: {rep.figure_error} (install the [plot] extra).", ""]
    order = {"battery": "battery", "drive": "drive", "thruster": "thruster", "hull": "hull",
             "Table 34 (LP1-LP3)": "table34"}
    for k, sec in enumerate(rep.sections, 1):
        L += [f"## {k}. {sec.name}", ""]
        if sec.name == "Table 34 (LP1-LP3)":
            L += _table34(rep.table34)
        L += ["| check | model | reference | source | status | result | tolerance | note |",
              "|---|---|---|---|---|---|---|---|"]
        for r in sec.rows:
            L.append("| " + " | ".join(_cell(x) for x in (r.check, r.model, r.reference, r.source, r.status,
                                                             _result(r), r.tol or "-", r.note)) + " |")
        stem = order.get(sec.name)
        if stem in fig:
            L += ["", f"![{sec.name}]({fig[stem]})"]
        L.append("")
    L += [f"Run time {rep.wall_s:.0f} s."]
    path = Path(rep.out_dir) / "report.md"
    path.write_text("\n".join(L) + "\n")
    return path


def _table34(rows) -> list[str]:
    L = ["Total propulsive motor energy, both drives (kWh). The transit and manoeuvring rows are **calibrated**: the "
         "profiles' transit rpm and ramp-down were tuned to the thesis' revised-damping model (tools/make_profiles.py), "
         "so their agreement with that column is by construction and their error against the experiment is, by "
         "construction, close to the thesis model's own. The berth rows are not tuned here. Bar: the thesis' mean "
         "relative load error of Table 32 / ch. 7.4.1.", "",
         "| profile | phase | model | thesis model (revised) | model vs thesis model | experiment | model vs experiment "
         "| thesis model vs experiment | bar | status |", "|---|---|---|---|---|---|---|---|---|---|"]
    for d in rows:
        L.append(f"| {d['lp']} | {d['phase']} | {d['model']:.2f} | {d['revised']} | {100 * d['err_rev']:+.1f} % | "
                 f"{d['experiment']} | {100 * d['err_exp']:+.1f} % | {100 * d['thesis_err']:.1f} % | "
                 f"{100 * d['bar']:.0f} % | {d['status']} |")
    return L + [""]


def figures(rep) -> list[Path]:
    """PNG figures of the sections that carry figure data."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(rep.out_dir)
    secs = {s.name: s for s in rep.sections}
    files = []

    def save(fig, name):
        f = out / name
        fig.tight_layout()
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)

    save(_battery_fig(plt, secs["battery"].figure), "battery.png")
    save(_drive_fig(plt, secs["drive"].figure), "drive.png")
    save(_thruster_fig(plt, secs["thruster"].figure), "thruster.png")
    save(_hull_fig(plt, secs["hull"].figure), "hull.png")
    save(_table34_fig(plt, rep.table34), "table34.png")
    return files


def _battery_fig(plt, b):
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a1.plot(b["t"], b["soc"], label="model (Table 15 pack)")
    a1.plot([3000.0], [0.17], "rv", label="thesis: 17 % after 1C (Fig. 90)")
    a1.axhline(0.92, color="r", ls=":", lw=0.8, label="thesis: 92 % at the 5C cut-off")
    a1.set_ylabel("SOC")
    a1.legend(fontsize=8)
    a2.plot(b["t"], b["v"])
    a2.axhline(630.0, color="k", ls="--", lw=0.8)
    a2.set_ylabel("terminal voltage [V]")
    a2.set_xlabel("time [s] (1C discharge, rest, ideal 5C charge to 630 V)")
    return fig



def _drive_fig(plt, d):
    fig, ax = plt.subplots(figsize=(9, 5))
    ax.plot(d["speed"], d["tmax"], label="peak envelope (I_peak)")
    ax.plot(d["speed"], d["tmax_c"], label="continuous envelope (I_cont)")
    ax.axhline(d["T_peak"], color="grey", ls=":", lw=0.8)
    ax.axhline(d["T_cont"], color="grey", ls=":", lw=0.8)
    ns = [n for n in d["speed"] if n > 400]
    ax.plot(ns, [250e3 / (n * 3.14159265 / 30) for n in ns], "k--", lw=0.8, label="250 kW")
    for k, (T, a, b_, r, o) in enumerate(d["fw"]):
        ax.plot([a], [T], "o", mfc="none", color="C3", label="FW onset, closed form 433 V" if k == 0 else None)
        ax.plot([r], [T], "x", color="C3", label="... with 0.95 margin and Rs" if k == 0 else None)
        ax.plot([o], [T], "s", mfc="none", color="C2", label="... in the MTPA table" if k == 0 else None)
    ax.set_xlim(0, 3000)
    ax.set_ylim(0, 3800)
    ax.set_xlabel("motor speed [rpm]")
    ax.set_ylabel("torque [N m]")
    ax.legend(fontsize=8)
    return fig



def _thruster_fig(plt, t):
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    a1.plot(t["J"], t["kt_poly"], label="Ka4-70/19A polynomial (total)")
    a1.plot(t["J"], t["kt_prop"], "--", label="polynomial, propeller only (KT - KTn)")
    a1.plot(t["J"], t["kt_t5"], ":", label="low_j_source = table5")
    a1.plot(t["J5"], t["kt5_30"], "ks", label="Table 5 CFD, 30 deg")
    a1.plot([x[0] for x in t["data"]], [x[1] for x in t["data"]], "r^", label="Table 13 data (alpha 0)")
    a1.set_xlabel("J")
    a1.set_ylabel("KT")
    a1.set_xlim(0, 1.0)
    a1.set_ylim(0, 0.6)
    a1.legend(fontsize=7)
    a2.plot(t["J"], t["kq_poly"], label="polynomial")
    a2.plot(t["J"], t["kq_t5"], ":", label="table5")
    a2.plot(t["J5"], t["kq5_30"], "ks", label="Table 5 CFD, 30 deg")
    a2.set_xlabel("J")
    a2.set_ylabel("KQ")
    a2.set_xlim(0, 1.0)
    a2.legend(fontsize=7)
    return fig



def _hull_fig(plt, h):
    from rt.offline.checks import CFD_R_KN, CFD_U
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(h["u"], h["r"], label="model (eq. 4-2)")
    ax.plot(CFD_U, CFD_R_KN, "ko", label="CFD (Table 13)")
    ax.set_xlabel("ship speed [m/s]")
    ax.set_ylabel("resistance [kN]")
    ax.legend()
    return fig



def _table34_fig(plt, rows):
    fig, axs = plt.subplots(1, 3, figsize=(12, 4))
    for k, ph in enumerate(("transit", "manoeuvring", "berth")):
        rr = [r for r in rows if r["phase"] == ph]
        x = range(len(rr))
        ax = axs[k]
        ax.bar([i - 0.27 for i in x], [r["model"] for r in rr], 0.27, label="model")
        ax.bar(list(x), [r["revised"] for r in rr], 0.27, label="thesis model (revised)")
        ax.bar([i + 0.27 for i in x], [r["experiment"] for r in rr], 0.27, label="experiment")
        ax.set_xticks(list(x))
        ax.set_xticklabels([r["lp"] for r in rr])
        ax.set_title(f"{ph} ({rr[0]['status']})" if rr else ph, fontsize=9)
        ax.set_ylabel("kWh")
    axs[0].legend(fontsize=7)
    return fig
