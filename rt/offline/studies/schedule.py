"""Scenario profiles of a design point: a day built from one crossing, a constant hotel load, a window.

A day of `crossings` crossings is built from a single-crossing profile (LP1..LP3 or a CSV of the same
layout): its sailing part (push-back to arrival) followed by a berth of `berth_s` seconds, repeated, with
every second crossing mirrored for the way back - the double-ended ferry sails the other way with the
thrusters' roles exchanged: columns _1 and _2 swapped, azimuths turned by 180 deg (made continuous with
the previous berth), the signed surge speed negated and the route distance measured from the other end.
This is the pairing of the thesis profiles (LP1's arrival configuration is LP3's departure one, tools/
make_profiles.py), without the day's layover (the day's full-charge layover is not modelled here).

The berth of length B keeps the profile's shore timing: the connection `head` seconds after arrival
(profile's shore_connected edge), the release `tail` seconds before departure; in between the profile's
connected berth is replayed and, if B is longer, its last connected state held.
"""
from __future__ import annotations

from plant.profiles import CONTINUOUS, DISCRETE, Profile


class ScheduleError(ValueError):
    pass


def _rows(prof: Profile, times) -> list[dict]:
    out = []
    for t in times:
        s = prof.sample(t)
        i = prof._index(t)
        r = {"phase": s.phase}
        for c in CONTINUOUS:
            col = prof.columns[c]
            j = min(i + 1, len(col) - 1)
            f = 0.0 if j == i or t <= prof.t[0] else (t - prof.t[i]) / (prof.t[j] - prof.t[i])
            r[c] = col[i] + f * (col[j] - col[i])       # unwrapped (azimuths not taken mod 360)
        for c in DISCRETE:
            r[c] = prof.columns[c][i]
        out.append(r)
    return out


def _mirror(rows: list[dict], route_len: float) -> list[dict]:
    out = []
    for r in rows:
        m = dict(r)
        for a in ("speed_ref_rpm", "azimuth_ref_deg", "clutch"):
            m[f"{a}_1"], m[f"{a}_2"] = r[f"{a}_2"], r[f"{a}_1"]
        m["azimuth_ref_deg_1"] += 180.0
        m["azimuth_ref_deg_2"] += 180.0
        m["surge_u_m_s"] = -r["surge_u_m_s"]
        m["route_s_m"] = route_len - r["route_s_m"]
        out.append(m)
    return out


def _make(name: str, t: list[float], rows: list[dict]) -> Profile:
    cols = {c: [float(r[c]) for r in rows] for c in CONTINUOUS + DISCRETE}
    return Profile(name, list(t), [r["phase"] for r in rows], cols)


def berth_layout(prof: Profile) -> tuple[float, float, float, float]:
    """(arrival, shore connect, shore release, end) times of the single-crossing profile's berth."""
    try:
        ib = next(i for i, p in enumerate(prof.phase) if p in ("berth", "layover"))
    except StopIteration:
        raise ScheduleError(f"profile '{prof.name}' has no berth phase") from None
    t_arr = prof.t[ib]
    sc = [i for i in range(ib, len(prof.t)) if prof.columns["shore_connected"][i] >= 0.5]
    t_end = prof.t[-1]
    if not sc:
        return t_arr, t_end, t_end, t_end
    t_on = prof.t[sc[0]]
    t_off = prof.t[sc[-1] + 1] if sc[-1] + 1 < len(prof.t) else t_end
    return t_arr, t_on, t_off, t_end


def build_day(prof: Profile, crossings: int, berth_s: float | None = None) -> Profile:
    """`crossings` crossings of `prof` (alternately mirrored), each with a berth of berth_s seconds
    (default: the profile's own berth)."""
    if max(prof.columns["crossing"]) > 1:
        raise ScheduleError(f"profile '{prof.name}' already holds several crossings")
    t_arr, t_on, t_off, t_end = berth_layout(prof)
    head, tail, mid = t_on - t_arr, t_end - t_off, t_off - t_on
    B = (t_end - t_arr) if berth_s is None else float(berth_s)
    if B < head + tail + 1.0:
        raise ScheduleError(f"berth_s {B:g} s is shorter than the profile's shore connect + release time "
                            f"({head:g} s + {tail:g} s) plus 1 s of charging")
    sail_t = [t for t in prof.t if t < t_arr]
    sail = _rows(prof, sail_t)
    taus = [float(k) for k in range(int(B))]

    def src(tau: float) -> float:
        if tau <= head:
            return t_arr + tau
        if tau >= B - tail:
            return t_end - (B - tau)
        return min(t_on + (tau - head), t_off - 1e-6)
    berth = _rows(prof, [src(x) for x in taus])
    route_len = max(prof.columns["route_s_m"])
    t_all: list[float] = []
    rows_all: list[dict] = []
    offset = 0.0
    for k in range(crossings):
        seg = [dict(r) for r in sail + berth]
        seg_t = [x - prof.t[0] for x in sail_t] + [t_arr - prof.t[0] + x for x in taus]
        if k % 2:
            seg = _mirror(seg, route_len)
        if rows_all:                      # azimuths continuous (unwrapped) across the joint
            for c in ("azimuth_ref_deg_1", "azimuth_ref_deg_2"):
                turn = 360.0 * round((rows_all[-1][c] - seg[0][c]) / 360.0)
                for r in seg:
                    r[c] += turn
        for r in seg:
            r["crossing"] = k + 1
        t_all += [offset + x for x in seg_t]
        rows_all += seg
        offset += seg_t[-1] + 1.0
    last = dict(rows_all[-1])
    last["shore_connected"], last["charge_request"] = 0.0, 0.0
    t_all.append(offset)
    rows_all.append(last)
    return _make(f"{prof.name}x{crossings}b{B:g}", t_all, rows_all)


def with_hotel(prof: Profile, hotel_kw: float) -> Profile:
    cols = {c: list(v) for c, v in prof.columns.items()}
    cols["hotel_kw"] = [float(hotel_kw)] * len(prof.t)
    return Profile(f"{prof.name}-hotel{hotel_kw:g}", list(prof.t), list(prof.phase), cols, prof.path)


def window(prof: Profile, start: float) -> Profile:
    """The profile from `start` on, its time shifted to begin at 0."""
    if start <= prof.t[0]:
        return prof
    if start >= prof.t[-1]:
        raise ScheduleError(f"start {start:g} s is at or after the profile's end ({prof.t[-1]:g} s)")
    ts = [start] + [t for t in prof.t if t > start]
    rows = _rows(prof, ts)
    return _make(f"{prof.name}@{start:g}", [t - start for t in ts], rows)
