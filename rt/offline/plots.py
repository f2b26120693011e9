"""PNG figures of a run, of the kind the thesis shows (figures 111-115): the power flow of the DC bus
(battery, shore, drives, hotel, losses), power per drive with the Table 34 phase energies, motor speed
reference vs actual, ship speed, SOC and battery current, bus voltage and converters active, component
efficiencies. Every figure has a title, units on its axes and the phases shaded and named in a legend;
axes are readable (no offset notation, limits that a single spike does not flatten). Needs matplotlib.

    files = plot_run(series, summary, out_dir)          # the PNGs written
    fig = power_flow_figure(series, summary)            # one figure, to show or test
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

PHASE_COLOURS = {"transit": "#dbe9f6", "manoeuvring": "#fde2c8", "berth": "#dff0d8", "layover": "#eeeeee"}


def _shade(ax, t, phase) -> None:
    """Shade each phase and add it to the axis' legend handles (once per phase)."""
    start, seen = 0, set()
    for i in range(1, len(phase) + 1):
        if i == len(phase) or phase[i] != phase[start]:
            ph = phase[start]
            ax.axvspan(t[start], t[min(i, len(t) - 1)], color=PHASE_COLOURS.get(ph, "#ffffff"), lw=0,
                       label=None if ph in seen else f"_phase_{ph}")
            seen.add(ph)
            start = i
    ax._beips_phases = [p for p in PHASE_COLOURS if p in seen]      # noqa: SLF001 - for _legend


def _legend(ax, loc="upper right") -> None:
    """The axis' lines plus a patch per phase shaded on it."""
    handles, labels = ax.get_legend_handles_labels()
    keep = [(h, lab) for h, lab in zip(handles, labels) if not lab.startswith("_")]
    for ph in getattr(ax, "_beips_phases", []):
        keep.append((Patch(color=PHASE_COLOURS[ph]), ph))
    if keep:
        ax.legend(*zip(*keep), loc=loc, fontsize=8, ncol=2)


def _readable(ax, values=None, *, floor: float | None = None, pad: float = 0.1) -> None:
    """Plain tick labels (no '+7.5e2' offset) and, given the data, limits from its 0.5..99.5 % range, so
    that a short spike does not flatten the rest (a spike beyond them is clipped, and said in the label)."""
    ax.ticklabel_format(axis="y", style="plain", useOffset=False)
    if values is None:
        return
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return
    lo, hi = np.percentile(v, [0.5, 99.5])
    if floor is not None and hi - lo < floor:         # a flat signal: a span of `floor` around it
        mid = 0.5 * (hi + lo)
        lo, hi = mid - floor / 2, mid + floor / 2
    span = hi - lo or 1.0
    ax.set_ylim(lo - pad * span, hi + pad * span)
    if v.min() < lo - pad * span or v.max() > hi + pad * span:
        ax.set_ylabel(ax.get_ylabel() + f"\n(clipped: {v.min():.0f} .. {v.max():.0f})", fontsize=8)


def power_flow_figure(series: dict, summary: dict):
    """The DC bus' power flow [kW]: battery (+ = discharge), shore charger, the drives, the hotel load, and
    the losses (what the sources give that the loads do not take)."""
    t = np.asarray(series["t_s"])
    v = np.asarray(series["v_batt"], dtype=float)
    p_batt = v * np.asarray(series["i_batt"], dtype=float) / 1e3
    p_shore = v * np.asarray(series["charger_i_out"], dtype=float) / 1e3
    p_drives = np.asarray(series["p_dc_kw_1"], dtype=float) + np.asarray(series["p_dc_kw_2"], dtype=float)
    p_hotel = np.asarray(series["hotel_kw"], dtype=float)
    p_loss = p_batt + p_shore - p_drives - p_hotel
    fig, ax = plt.subplots(figsize=(11, 4.5))
    _shade(ax, t, series["phase"])
    for y, lab in ((p_batt, "battery (+ discharge)"), (p_shore, "shore charger"), (p_drives, "drives (DC)"),
                   (p_hotel, "hotel"), (p_loss, "losses")):
        ax.plot(t, y, lw=0.8, label=lab)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("power [kW]")
    ax.set_title(f"{summary['profile']}: power flow of the DC bus", fontsize=10)
    _readable(ax)
    _legend(ax)
    return fig


def power_figure(series: dict, summary: dict):
    t = np.asarray(series["t_s"])
    fig, ax = plt.subplots(figsize=(11, 4))
    _shade(ax, t, series["phase"])
    ax.plot(t, series["p_shaft_kw_1"], lw=0.8, label="drive 1")
    ax.plot(t, series["p_shaft_kw_2"], lw=0.8, label="drive 2")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("motor shaft power [kW]")
    t34 = (summary.get("table34") or {}).get("model_revised", {})
    txt = "  ".join(f"{p}: {summary['energy_kwh'][p]:.1f} kWh"
                    + (f" (thesis {t34[p]['thesis_kwh']:.1f})" if p in t34 else "") for p in summary["energy_kwh"])
    ax.set_title(f"{summary['profile']}: propulsive power per drive   {txt}", fontsize=9)
    _readable(ax)
    _legend(ax)
    return fig


def speed_figure(series: dict, summary: dict):
    t = np.asarray(series["t_s"])
    fig, axs = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for j, a in enumerate(axs):
        _shade(a, t, series["phase"])
        a.plot(t, series[f"speed_ref_rpm_{j+1}"], "k--", lw=0.8, label="reference")
        a.plot(t, series[f"speed_rpm_{j+1}"], lw=0.8, label="actual")
        a.set_ylabel(f"motor {j+1} speed [rpm]")
        _readable(a)
        _legend(a)
    axs[0].set_title(f"{summary['profile']}: motor speed, reference and actual", fontsize=10)
    axs[-1].set_xlabel("time [s]")
    return fig


def ship_battery_bus_figure(series: dict, summary: dict):
    t = np.asarray(series["t_s"])
    ph = series["phase"]
    fig, axs = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    _shade(axs[0], t, ph)
    axs[0].plot(t, series["ship_speed_m_s"], lw=0.8, label="ship speed")
    axs[0].set_ylabel("ship speed [m/s]")
    axs[0].set_title(f"{summary['profile']}: ship, battery and DC bus", fontsize=10)
    _readable(axs[0])
    _legend(axs[0])
    _shade(axs[1], t, ph)
    axs[1].plot(t, 100.0 * np.asarray(series["soc"], dtype=float), lw=0.8, label="SOC")
    axs[1].set_ylabel("SOC [%]")
    _readable(axs[1])
    a2 = axs[1].twinx()
    a2.plot(t, series["i_batt"], "r", lw=0.5)
    a2.set_ylabel("battery current [A] (+ discharge)", color="r")
    _readable(a2, series["i_batt"], floor=100.0)
    _shade(axs[2], t, ph)
    axs[2].plot(t, series["v_bus"], lw=0.8, label="DC bus")
    axs[2].set_ylabel("DC bus [V]")
    _readable(axs[2], series["v_bus"], floor=20.0)
    a3 = axs[2].twinx()
    a3.step(t, series["converters_active"], "g", lw=0.8, where="post")
    a3.set_ylabel("converters active", color="g")
    a3.set_ylim(-0.2, 2.5)
    _readable(a3)
    axs[-1].set_xlabel("time [s]")
    return fig


def efficiency_figure(series: dict, summary: dict):
    fig, ax = plt.subplots(figsize=(8, 4))
    eff = summary["efficiency"]
    phases = list(eff)
    comps = ("motors", "converters", "battery_charge", "battery_discharge", "dcac")
    w = 0.16
    for i, c in enumerate(comps):
        ax.bar(np.arange(len(phases)) + i * w, [eff[p].get(c) or 0 for p in phases], w, label=c.replace("_", " "))
    ax.set_xticks(np.arange(len(phases)) + 2 * w, phases)
    ax.set_ylim(0.7, 1.0)
    ax.set_ylabel("efficiency [-]")
    _readable(ax)
    ax.set_title(f"{summary['profile']}: component efficiency per phase", fontsize=10)
    ax.legend(fontsize=8)
    return fig


FIGURES = (("power_flow.png", power_flow_figure), ("power.png", power_figure), ("speed.png", speed_figure),
           ("ship_battery_bus.png", ship_battery_bus_figure), ("efficiency.png", efficiency_figure))


def plot_run(series: dict, summary: dict, out_dir) -> list[Path]:
    out = Path(out_dir)
    return [_save(make(series, summary), out / name) for name, make in FIGURES]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
