"""The calibration's files: the overlay (calibration.toml, `--params` format, every value with its source),
the replays of every log before and after (the same chain as `beips replay`, so the overlay reproduces the
reported numbers there), calibration.json (everything) and report.md (what an engineer signs)."""
from __future__ import annotations

import json
import math
from pathlib import Path

from rt.offline.replay.analysis import PHASES


def write_all(rec: dict, days, cx, p, settings: dict, out_dir, *, replays: bool, gps_offset_s) -> dict:
    out = Path(out_dir) if out_dir is not None else None
    keep = [e for e in rec["estimates"] if e["identifiable"]]
    rec["overlay_changes"] = sorted(k for e in keep for k in e["parameters"])
    after = p.replace(**{k: v["value"] for e in keep for k, v in e["parameters"].items()}) if keep else p
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        ov = out / "calibration.toml"
        ov.write_text(overlay_text(rec, p, keep, None))
        from rt.base.params import resolve
        after = resolve(ov)
        rec["overlay"] = str(ov)
    if replays:
        rec["errors"] = {"before": _replays(days, cx, p, settings, gps_offset_s),
                         "after": _replays(days, cx, after, settings, gps_offset_s)}
    if out is not None:
        (out / "calibration.toml").write_text(overlay_text(rec, p, keep, rec.get("errors")))
        rec["replay_commands"] = [replay_command(d, out / "calibration.toml", settings, gps_offset_s) for d in days]
        (out / "calibration.json").write_text(json.dumps(rec, indent=2, default=_json) + "\n")
        (out / "report.md").write_text(markdown(rec))
    return rec


def _json(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def replay_command(day, overlay: Path, settings: dict, gps_offset_s) -> str:
    cmd = [f"beips replay {day.log}"]
    if day.gps:
        cmd.append(f"--gps {day.gps}")
        if settings["dynamics"] != "prescribed":
            cmd.append("--vessel-dynamics")
        if gps_offset_s is not None:
            cmd.append(f"--gps-offset {gps_offset_s:g}")
    cmd += [f"--params {overlay}", f"--damping {settings['damping']}", f"--dt {settings['dt']:g}"]
    if settings["fast"]:
        cmd.append("--fast")
    return " ".join(cmd)


def _replays(days, cx, params, settings: dict, gps_offset_s) -> dict:
    """Every log through `beips replay`'s chain with `params`: eq. 7-2 and eq. 7-1 per crossing and phase,
    and summed over the fit and the hold-out crossings."""
    from rt.offline.replay import run_replay
    by = {(c.day, c.number): c for c in cx}
    rows = []
    for d, day in enumerate(days):
        r = run_replay(day.log, day.gps, dt=settings["dt"], damping=settings["damping"], params=params,
                       dynamics=settings["dynamics"], figures=False, gps_offset_s=gps_offset_s, fast=settings["fast"])
        for row in r.summary["comparison"]["crossings"]:
            c = by.get((d, row["crossing"]))
            if c is not None:
                rows.append({"index": c.index, "set": "hold-out" if c.holdout else "fit",
                             **{ph: row[ph] for ph in PHASES if ph in row}})
    sets = {s: _set_errors([r for r in rows if r["set"] == s]) for s in ("fit", "hold-out")}
    return {"crossings": sorted(rows, key=lambda r: r["index"]), "sets": sets}


def _set_errors(rows) -> dict:
    out = {}
    for ph in PHASES:
        got = [r[ph] for r in rows if ph in r]
        if not got:
            continue
        e_log = sum(g["logged_kwh"] for g in got)
        e_mod = sum(g["predicted_kwh"] for g in got)
        inst = []
        for j in (0, 1):
            n = sum(g["instantaneous"][j]["samples"] for g in got)
            m = sum(g["instantaneous"][j]["mean"] * g["instantaneous"][j]["samples"] for g in got if g["instantaneous"][j]["samples"])
            inst.append(None if n == 0 else m / n)
        out[ph] = {"logged_kwh": round(e_log, 3), "predicted_kwh": round(e_mod, 3),
                   "eq7_2": None if e_log <= 0 else abs(e_log - e_mod) / e_log, "eq7_1_mean": inst}
    if not out:
        return out                                  # no crossing in this set (no hold-out with one fold)
    tot_l = sum(v["logged_kwh"] for v in out.values())
    tot_m = sum(v["predicted_kwh"] for v in out.values())
    out["all"] = {"logged_kwh": round(tot_l, 3), "predicted_kwh": round(tot_m, 3),
                  "eq7_2": None if tot_l <= 0 else abs(tot_l - tot_m) / tot_l}
    return out


def _pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f} %"


def _source(rec: dict, e: dict, errors) -> str:
    logs = ", ".join(f"{Path(lg['file']).name} ({lg['date']})" for lg in rec["logs"])
    fit = [c["index"] for c in rec["crossings"] if c["set"] == "fit"]
    hold = [c["index"] for c in rec["crossings"] if c["set"] == "hold-out"]
    rq = rec["request"]
    s = (f"calibrated from {logs}: crossings {', '.join(map(str, fit))} fitted"
         + (f", {', '.join(map(str, hold))} held out (fold {rq['fold']} of {rq['folds']})" if hold else ", none held out")
         + f"; {rq['damping']} damping, {rq['dynamics']}; multiplier {e['multiplier']:.4g}"
         + (f" +- {e['tolerance']:.2g} (95 % interval + closure bias)" if e.get("tolerance") is not None else ""))
    if errors:
        b, a = errors["before"]["sets"], errors["after"]["sets"]
        which = "hold-out" if hold else "fit"
        parts = [f"{ph} {_pct(b[which][ph]['eq7_2'])} -> {_pct(a[which][ph]['eq7_2'])}"
                 for ph in PHASES if ph in b.get(which, {}) and ph in a.get(which, {})]
        s += f"; {which} eq. 7-2 error " + ", ".join(parts)
    return s


def overlay_text(rec: dict, p, keep, errors) -> str:
    """The overlay in `--params` format: the base overlay's own changes, then the calibrated values."""
    lines = ["# Parameter overlay written by `beips calibrate` (docs/calibration.md): use it with --params in",
             "# beips run, sim, replay and sweep. Only the identifiable estimates are here; see report.md.", ""]
    secs: dict = {}
    for key, ch in p.changes.items():
        secs.setdefault(key.partition(".")[0], {})[key.partition(".")[2]] = (ch["value"], "", ch["source"])
    for e in keep:
        src = _source(rec, e, errors)
        for key, v in e["parameters"].items():
            secs.setdefault(key.partition(".")[0], {})[key.partition(".")[2]] = (v["value"], v["unit"], src)
    for sec, items in secs.items():
        lines.append(f"[{sec}]")
        for k, (v, unit, src) in items.items():
            val = "[" + ", ".join(repr(float(x)) for x in v) + "]" if isinstance(v, list) else (
                repr(float(v)) if isinstance(v, (int, float)) and not isinstance(v, bool) else json.dumps(v))
            lines.append(f"{k} = {{ value = {val}, unit = {json.dumps(unit)}, source = {json.dumps(src)} }}")
        lines.append("")
    return "\n".join(lines)


def markdown(rec: dict) -> str:
    rq = rec["request"]
    lines = ["# Calibration", "",
             f"Groups {', '.join(rq['groups'])}; {rq['damping']} damping; {rq['dynamics']} "
             + ("(the logged speed compared)" if rq["speed_residuals"] else "(the speed not compared)")
             + f"; plant step {rq['dt']:g} s" + (" with the fast step policy" if rq["fast"] else "")
             + f"; parameters {rq['params']}" + (f" + {rq['params_file']}" if rq["params_file"] else "") + ".", ""]
    lines += _logs_md(rec) + _estimates_md(rec) + _errors_md(rec)
    if rec.get("overlay"):
        lines += ["## Overlay", "", f"`{rec['overlay']}` (`--params` format) changes "
                  + (", ".join(f"`{k}`" for k in rec["overlay_changes"]) or "nothing (no identifiable estimate)")
                  + ". The after column above is `beips replay` with it:", ""]
        lines += [f"    {c}" for c in rec.get("replay_commands", [])] + [""]
    return "\n".join(lines) + "\n"


def _logs_md(rec: dict) -> list[str]:
    lines = ["## Data", "", "| crossing | log | number | fold | set | duration (s) | acceleration (s) |",
             "|---:|---|---:|---:|---|---:|---:|"]
    lines += [f"| {c['index']} | {c['log']} | {c['number']} | {c['fold']} | {c['set']} | {c['duration_s']:.0f} | "
              f"{c['acceleration_s']:.0f} |" for c in rec["crossings"]]
    notes = [f"{Path(lg['file']).name}: {n}" for lg in rec["logs"] for n in lg["notes"]]
    lines += [""] + [f"- {n}" for n in notes] + ([""] if notes else [])
    return lines


def _estimates_md(rec: dict) -> list[str]:
    lines = ["## Estimates", "",
             "Multipliers of the parameter set's values. Tolerance = the 95 % interval (noise, from the Jacobian) "
             "+ |closure bias| (what the replay chain itself does to the estimate: the fitted model logged and "
             "fitted again).", "",
             "| knob | parameters: base -> calibrated | multiplier | 95 % interval | closure bias | tolerance | "
             "identifiable | learnt from |", "|---|---|---:|---:|---:|---:|---|---|"]
    for e in rec["estimates"]:
        par = "; ".join(f"{k} {_v(v['base'])} -> {_v(v['value'])} {v['unit']}".strip() for k, v in e["parameters"].items())
        ci = "-" if e["ci95_multiplier"] is None else f"+-{e['ci95_multiplier']:.3g}"
        cb = "-" if e.get("closure_bias") is None else f"{e['closure_bias']:+.3g}"
        tol = "-" if e.get("tolerance") is None else f"+-{e['tolerance']:.3g} ({100 * e['tolerance'] / e['multiplier']:.1f} %)"
        ident = "yes" if e["identifiable"] else f"**no**: {e['why']}"
        lines.append(f"| {e['knob']} | {par} | {e['multiplier']:.4g} | {ci} | {cb} | {tol} | {ident} | {e['learnt_from']} |")
    lines.append("")
    cor = rec.get("correlation")
    if cor and len(cor["knobs"]) > 1 and cor["matrix"]:
        lines += ["Correlations of the estimates:", "", "| | " + " | ".join(cor["knobs"]) + " |",
                  "|---" * (len(cor["knobs"]) + 1) + "|"]
        lines += [f"| {k} | " + " | ".join(f"{x:+.2f}" for x in row) + " |" for k, row in zip(cor["knobs"], cor["matrix"])]
        lines.append("")
    if rec.get("fit"):
        f = rec["fit"]
        lines += [f"Fit: {f['status']} ({f['message']}); cost {f['cost_before']:.4g} -> {f['cost_after']:.4g} in "
                  f"{f['evaluations']} objective evaluations, {f['wall_s']:.0f} s; residual lag-1 autocorrelation "
                  f"{f['residual_lag1_autocorrelation']:.2f} (the intervals are widened for it).", ""]
    lines += [f"- warning: {w}" for w in rec["warnings"]] + ([""] if rec["warnings"] else [])
    return lines


def _v(x) -> str:
    if isinstance(x, list):
        return "[" + ", ".join(f"{float(v):.5g}" for v in x) + "]"
    return f"{float(x):.5g}"


def _errors_md(rec: dict) -> list[str]:
    if not rec.get("errors"):
        return []
    b, a = rec["errors"]["before"], rec["errors"]["after"]
    lines = ["## Errors before -> after (thesis eq. 7-2 energy, eq. 7-1 mean instantaneous, per motor)", "",
             "| set | phase | logged (kWh) | predicted before -> after (kWh) | eq. 7-2 | eq. 7-1 motor 1 | eq. 7-1 motor 2 |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for s in ("fit", "hold-out"):
        for ph in PHASES + ("all",):
            x, y = b["sets"][s].get(ph), a["sets"][s].get(ph)
            if not x or not y:
                continue
            m = [f"{_pct(x['eq7_1_mean'][j])} -> {_pct(y['eq7_1_mean'][j])}" if "eq7_1_mean" in x else "-" for j in (0, 1)]
            lines.append(f"| {s} | {ph} | {x['logged_kwh']:.2f} | {x['predicted_kwh']:.2f} -> {y['predicted_kwh']:.2f} | "
                         f"{_pct(x['eq7_2'])} -> {_pct(y['eq7_2'])} | {m[0]} | {m[1]} |")
    lines += ["", "Per crossing, before -> after: eq. 7-2; eq. 7-1 mean of motor 1 / motor 2:", "",
              "| crossing | set | " + " | ".join(PHASES) + " |", "|---:|---|" + "---|" * len(PHASES)]
    for rb, ra in zip(b["crossings"], a["crossings"]):
        cells = [f"{_pct(_e(rb[ph]))} -> {_pct(_e(ra[ph]))}; {_i(rb[ph])} -> {_i(ra[ph])}" if ph in rb and ph in ra
                 else "-" for ph in PHASES]
        lines.append(f"| {rb['index']} | {rb['set']} | " + " | ".join(cells) + " |")
    return lines + [""]


def _e(row) -> float | None:
    return None if row["logged_kwh"] <= 0 else abs(row["logged_kwh"] - row["predicted_kwh"]) / row["logged_kwh"]


def _i(row) -> str:
    return " / ".join(_pct(m["mean"]) for m in row["instantaneous"])
