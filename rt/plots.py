"""PNG figures of a run, of the kind the thesis shows (figures 111-115): power per drive with the phases
shaded and the Table 34 phase energies annotated, motor speed reference vs actual, ship speed, SOC and
battery current, bus voltage and converters active, component efficiencies. Needs matplotlib."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

PHASE_COLOURS = {"transit": "#dbe9f6", "manoeuvring": "#fde2c8", "berth": "#dff0d8", "layover": "#eeeeee"}


def _shade(ax, t, phase):
    start = 0
    for i in range(1, len(phase) + 1):
        if i == len(phase) or phase[i] != phase[start]:
            ax.axvspan(t[start], t[min(i, len(t) - 1)], color=PHASE_COLOURS.get(phase[start], "#ffffff"), lw=0)
            start = i


def plot_run(series: dict, summary: dict, out_dir) -> list[Path]:
    out = Path(out_dir)
    t = np.asarray(series["t_s"])
    ph = series["phase"]
    files = []

    fig, ax = plt.subplots(figsize=(11, 4))
    _shade(ax, t, ph)
    ax.plot(t, series["p_shaft_kw_1"], lw=0.8, label="drive 1")
    ax.plot(t, series["p_shaft_kw_2"], lw=0.8, label="drive 2")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("motor shaft power [kW]")
    t34 = (summary.get("table34") or {}).get("model_revised", {})
    txt = "  ".join(f"{p}: {summary['energy_kwh'][p]:.1f} kWh"
                    + (f" (thesis {t34[p]['thesis_kwh']:.1f})" if p in t34 else "") for p in summary["energy_kwh"])
    ax.set_title(f"{summary['profile']}: propulsive power per drive   {txt}", fontsize=9)
    ax.legend(loc="upper right")
    files.append(_save(fig, out / "power.png"))

    fig, axs = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for j, a in enumerate(axs):
        _shade(a, t, ph)
        a.plot(t, series[f"speed_ref_rpm_{j+1}"], "k--", lw=0.8, label="reference")
        a.plot(t, series[f"speed_rpm_{j+1}"], lw=0.8, label="actual")
        a.set_ylabel(f"motor {j+1} speed [rpm]")
        a.legend(loc="upper right")
    axs[-1].set_xlabel("time [s]")
    files.append(_save(fig, out / "speed.png"))

    fig, axs = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    _shade(axs[0], t, ph)
    axs[0].plot(t, series["ship_speed_m_s"], lw=0.8)
    axs[0].set_ylabel("ship speed [m/s]")
    _shade(axs[1], t, ph)
    axs[1].plot(t, series["soc"], lw=0.8)
    axs[1].set_ylabel("SOC [-]")
    a2 = axs[1].twinx()
    a2.plot(t, series["i_batt"], "r", lw=0.5)
    a2.set_ylabel("battery current [A]", color="r")
    _shade(axs[2], t, ph)
    axs[2].plot(t, series["v_bus"], lw=0.8)
    axs[2].set_ylabel("DC bus [V]")
    a3 = axs[2].twinx()
    a3.step(t, series["converters_active"], "g", lw=0.8, where="post")
    a3.set_ylabel("converters active", color="g")
    a3.set_ylim(-0.2, 2.5)
    axs[-1].set_xlabel("time [s]")
    files.append(_save(fig, out / "ship_battery_bus.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    eff = summary["efficiency"]
    phases = list(eff)
    comps = ("motors", "converters", "battery", "dcac")
    w = 0.2
    for i, c in enumerate(comps):
        ax.bar(np.arange(len(phases)) + i * w, [eff[p][c] or 0 for p in phases], w, label=c)
    ax.set_xticks(np.arange(len(phases)) + 1.5 * w, phases)
    ax.set_ylim(0.7, 1.0)
    ax.set_ylabel("efficiency")
    ax.legend()
    files.append(_save(fig, out / "efficiency.png"))
    return files


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
