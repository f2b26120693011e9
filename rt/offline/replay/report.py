"""The replay's files: summary.json (everything), report.md (the tables a reader wants), figures (PNG)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rt.offline.replay.analysis import PHASES, on_grid


def write_all(out: Path, summary: dict, series: dict, info, *, figures: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "summary.json"]
    figs: list[Path] = []
    if figures:
        try:
            figs = _figures(out, series, info)
        except ImportError as exc:
            summary["replay"]["notes"].append(f"no figures: {exc} (install the plot extra)")
    summary["figures"] = [f.name for f in figs]
    files[0].write_text(json.dumps(summary, indent=2, default=_json) + "\n")
    md = out / "report.md"
    md.write_text(markdown(summary))
    return files + [md] + figs


def _json(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _counts(d: dict, words: bool = False) -> str:
    """{'Eng1_Trq': 10} -> 'Eng1_Trq 10'; words: {'no_fix': 1} -> 'no fix 1' ('-' if empty)."""
    return ", ".join(f"{str(k).replace('_', ' ') if words else k} {v}" for k, v in d.items()) or "-"


def markdown(s: dict) -> str:
    """report.md: the run, the log's health (every defect counted), phases, the thesis' error metrics, the
    battery-electric day."""
    log, rp = s["log"], s["replay"]
    lines = [f"# Replay of {Path(log['file']).name}", "",
             f"{log['duration_s']:.0f} s of DAQ data; plant step {rp['dt_s'] * 1e3:g} ms"
             + (" (fast step policy)" if rp.get("fast") else "") + ", "
             f"{'prescribed speed from the GPS track (no vessel dynamics)' if rp['dynamics'] == 'prescribed' else 'vessel dynamics (' + rp['dynamics'] + ', no GPS track)'}, "
             f"{rp['damping']} damping, parameters {rp['params']['set']}"
             + (f" with {len(rp['params']['changed'])} changes" if rp["params"]["changed"] else "") + ".", ""]
    lines += _health_md(s) + _phases_md(s) + _errors_md(s["comparison"]) + _battery_md(s["battery_electric"])
    if s.get("figures"):
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in s["figures"]]
    return "\n".join(lines) + "\n"


def _health_md(s: dict) -> list[str]:
    log, rp = s["log"], s["replay"]
    lines = ["## Log health", "",
             "| message | frames | wrong DLC | out of order | stray | gaps (total s, longest s) | invalid values | "
             "out of range (clamped) |", "|---|---:|---:|---:|---:|---:|---|---|"]
    for name, h in log["messages"].items():
        lines.append(f"| {name} | {h['frames']} | {h['wrong_dlc']} | {h['out_of_order']} | {h.get('stray', 0)} | "
                     f"{h['gaps']} ({h['gap_s']:.1f}, {h['longest_gap_s']:.1f}) | {_counts(h['invalid_values'])} | "
                     f"{_counts(h['out_of_range'])} |")
    ids = ", ".join(f"{k} x{v}" for k, v in log.get("other_ids", {}).items())
    lines += ["", f"Frames of other layouts (skipped): {log['other_layout_frames']}" + (f" ({ids})" if ids else "")
              + f"; error/remote frames: {log['error_or_remote_frames']}; stray timestamps dropped: "
              f"{log.get('stray_frames', 0)}; time base: {log.get('time_base', '-')}."]
    segs = rp.get("segments") or []
    if len(segs) > 1:
        lines.append("Segments (the logger was off between them; replayed one after the other, the gaps left out): "
                     + "; ".join(f"log {g['log_t0'] - segs[0]['log_t0']:.1f}..{g['log_t1'] - segs[0]['log_t0']:.1f} s "
                                 f"-> replay {g['t0_s']:.1f}..{g['t1_s']:.1f} s" for g in segs) + ".")
    if s.get("gps"):
        g = s["gps"]
        lines.append(f"GPS track: {g['fixes']} fixes ({g['time_base']}); skipped: {_counts(g['skipped'], words=True)}"
                     + (f"; shifted by {rp['gps_offset_s']:+g} s" if rp.get("gps_offset_s") is not None else "") + ".")
    lines += [f"- {n}" for n in log["notes"] + rp["notes"]]
    return lines


def _phases_md(s: dict) -> list[str]:
    lines = ["", "## Phases detected", "", "| crossing | phase | start (s) | end (s) |", "|---:|---|---:|---:|"]
    return lines + [f"| {p['crossing']} | {p['phase']} | {p['start_s']:.1f} | {p['end_s']:.1f} |" for p in s["phases"]]


def _errors_md(cmp: dict) -> list[str]:
    lines = ["", "## Propulsive motor energy per phase (thesis Table 34 form, eq. 7-2)", "",
             "| phase | time (s) | logged (kWh) | predicted (kWh) | error | motor 1 error | motor 2 error |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for ph in PHASES:
        e = cmp["energy"].get(ph)
        if e:
            lines.append(f"| {ph} | {e['time_s']:.0f} | {e['logged_kwh']:.2f} | {e['predicted_kwh']:.2f} | "
                         f"{_pct(e['rel_error'])} | {_pct(e['per_motor'][0]['rel_error'])} | "
                         f"{_pct(e['per_motor'][1]['rel_error'])} |")
    if len(cmp["crossings"]) > 1:
        lines += ["", "Per crossing (logged / predicted kWh):", "", "| crossing | " + " | ".join(PHASES) + " |",
                  "|---:|" + "---:|" * len(PHASES)]
        for row in cmp["crossings"]:
            cells = [f"{row[ph]['logged_kwh']:.2f} / {row[ph]['predicted_kwh']:.2f}" if ph in row else "-"
                     for ph in PHASES]
            lines.append(f"| {row['crossing']} | " + " | ".join(cells) + " |")
    st = cmp["settings"]
    lines += ["", "## Instantaneous relative error (thesis eq. 7-1, Table 32 form)", "",
              f"Samples every {st['grid_s']:g} s; left out: the first {st['skip_start_s']:g} s and samples with "
              f"logged power under {st['min_power_kw']:g} kW.", "",
              "| phase | motor 1 mean | motor 1 max | motor 2 mean | motor 2 max | samples used (motor 1 / motor 2) |",
              "|---|---:|---:|---:|---:|---:|"]
    for ph in PHASES:
        r = cmp["instantaneous"].get(ph)
        if r:
            lines.append(f"| {ph} | {_pct(r[0]['mean'])} | {_pct(r[0]['max'])} | {_pct(r[1]['mean'])} | "
                         f"{_pct(r[1]['max'])} | {r[0]['samples']} / {r[1]['samples']} |")
    return lines


def _battery_md(be: dict) -> list[str]:
    soc, pk = be["soc"], be["peak_kw"]
    return ["", "## The same day battery-electric", "",
            f"- SOC {soc['start']:.3f} -> {soc['end']:.3f}, minimum {soc['min']:.3f} "
            f"(depth of discharge {soc['depth_of_discharge']:.3f})",
            f"- energy from shore {be['charge_energy_kwh']:.1f} kWh",
            f"- peak powers: battery {pk['battery_discharge']:.0f} kW out / {pk['battery_charge']:.0f} kW in, "
            f"charger {pk['charger']:.0f} kW, converters {pk['converters']:.0f} kW, drives (DC) {pk['drives_dc']:.0f} kW"]


def _figures(out: Path, series: dict, info) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    g = info.grid
    t = g["t_s"]
    colours = {"transit": "#dde8f5", "manoeuvring": "#f9e3c8", "berth": "#e2f0d9"}
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    for j, ax in enumerate(axes[:2]):
        _shade(ax, info.phases, colours)
        ax.plot(t, g[f"p_exp_kw_{j + 1}"], lw=0.8, color="k", label="logged (engine torque x speed)")
        ax.plot(t, on_grid(series, f"p_shaft_kw_{j + 1}", t), lw=0.8, color="tab:red", label="predicted (motor shaft)")
        ax.set_ylabel(f"motor {j + 1} power [kW]")
        ax.legend(loc="upper right", fontsize=8)
    ax = axes[2]
    _shade(ax, info.phases, colours)
    ax.plot(np.asarray(series["t_s"]), 100 * np.asarray(series["soc"]), color="tab:green")
    ax.set_ylabel("battery SOC [%]")
    ax.set_xlabel("time from the log's first DAQ frame [s]")
    for ph, c in colours.items():
        axes[0].plot([], [], color=c, lw=8, label=ph)
    axes[0].legend(loc="upper right", fontsize=8, ncol=2)
    fig.tight_layout()
    f = out / "replay_power.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return [f]


def _shade(ax, phases, colours) -> None:
    for ph, a, b, _ in phases:
        ax.axvspan(a, b, color=colours.get(ph, "#eeeeee"), lw=0)
