"""The GPS track logged beside the DAQ (thesis Appendix A Table 8: the C5 logger's GPS, 2 Hz, not on CAN).

    trk = read_track("gps.nmea")          # NMEA 0183 RMC sentences (pynmeagps), or
    trk = read_track("gps.csv")           # CSV: a time column and a speed column (below)
    trk.t, trk.speed_m_s, trk.surge_u_m_s (signed or None), trk.absolute (True: epoch seconds)

CSV columns: time as `t_s` (seconds from the log's first frame) or `unix_time_s` (epoch seconds, matched to
the log's timestamps); speed as `speed_m_s` (over ground) or `sog_knots`; optionally `surge_u_m_s`, the
signed body surge speed (> 0 toward Brentwood Bay, as the plant's hull model has it). NMEA: RMC sentences
with status A; a sentence that does not parse, fails its checksum or has status V is counted and skipped.

    write_nmea(path, t_epoch, lat, lon, sog_m_s, cog_deg)     # e.g. a bench run's track for a replay test
"""
from __future__ import annotations

import csv
import datetime as _dt
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

KNOT_M_S = 1852.0 / 3600.0        # international knot: 1852 m per hour (exact)
NMEA_SUFFIXES = (".nmea", ".nme", ".gps", ".txt")


class GpsError(ValueError):
    """The track cannot be used; the message names the file and why."""


@dataclass
class Track:
    path: Path
    t: np.ndarray                     # [s]: epoch seconds if absolute, else seconds from the log's first frame
    speed_m_s: np.ndarray             # speed over ground (>= 0)
    surge_u_m_s: np.ndarray | None    # signed surge if the file gives it
    absolute: bool
    bad: dict = field(default_factory=dict)   # reason -> count of skipped lines/sentences

    def health(self) -> dict:
        return {"file": str(self.path), "fixes": int(len(self.t)), "skipped": dict(self.bad),
                "time_base": "epoch (UTC)" if self.absolute else "seconds from the log's first frame"}


def read_track(path: str | Path) -> Track:
    path = Path(path)
    if not path.is_file():
        raise GpsError(f"{path}: no such file")
    if path.suffix.lower() == ".csv":
        trk = _read_csv(path)
    elif path.suffix.lower() in NMEA_SUFFIXES:
        trk = _read_nmea(path)
    else:
        raise GpsError(f"{path}: unknown track format '{path.suffix}' (NMEA 0183: {', '.join(NMEA_SUFFIXES)}; "
                       "or .csv)")
    if len(trk.t) < 2:
        raise GpsError(f"{path}: fewer than two usable fixes" + (f" (skipped: {trk.bad})" if trk.bad else ""))
    order = np.argsort(trk.t, kind="stable")
    if np.any(np.diff(trk.t) < 0):
        trk.bad["out_of_order"] = int(np.sum(np.diff(trk.t) < 0))
    trk.t, trk.speed_m_s = trk.t[order], trk.speed_m_s[order]
    if trk.surge_u_m_s is not None:
        trk.surge_u_m_s = trk.surge_u_m_s[order]
    return trk


def _read_csv(path: Path) -> Track:
    with path.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise GpsError(f"{path}: empty")
    head = [h.strip() for h in rows[0]]
    tcol = "unix_time_s" if "unix_time_s" in head else "t_s" if "t_s" in head else None
    vcol = "speed_m_s" if "speed_m_s" in head else "sog_knots" if "sog_knots" in head else None
    if tcol is None or vcol is None:
        raise GpsError(f"{path}: the header needs a time column (t_s or unix_time_s) and a speed column "
                       f"(speed_m_s or sog_knots); it has {', '.join(head)}")
    it, iv = head.index(tcol), head.index(vcol)
    iu = head.index("surge_u_m_s") if "surge_u_m_s" in head else None
    t, v, u, bad = [], [], [], {}
    for r in rows[1:]:
        try:
            vals = (float(r[it]), float(r[iv]), float(r[iu]) if iu is not None else 0.0)
        except (ValueError, IndexError):
            bad["unparsable"] = bad.get("unparsable", 0) + 1
            continue
        if not all(math.isfinite(x) for x in vals) or vals[1] < 0:
            bad["invalid"] = bad.get("invalid", 0) + 1
            continue
        t.append(vals[0])
        v.append(vals[1] * (KNOT_M_S if vcol == "sog_knots" else 1.0))
        u.append(vals[2])
    return Track(path, np.array(t), np.array(v), np.array(u) if iu is not None else None,
                 tcol == "unix_time_s", bad)


def _read_nmea(path: Path) -> Track:
    from pynmeagps import NMEAReader
    t, v, bad = [], [], {}
    with path.open("rb") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                msg = NMEAReader.parse(line)    # checks the checksum
            except Exception:          # noqa: BLE001 - pynmeagps raises its own errors for bad sentences
                msg = None
            if msg is None:
                bad["unparsable"] = bad.get("unparsable", 0) + 1
                continue
            if getattr(msg, "msgID", "") != "RMC":
                continue
            if getattr(msg, "status", "") != "A" or not isinstance(msg.time, _dt.time) \
                    or not isinstance(msg.date, _dt.date) or msg.spd in ("", None):
                bad["no_fix"] = bad.get("no_fix", 0) + 1
                continue
            stamp = _dt.datetime.combine(msg.date, msg.time, tzinfo=_dt.timezone.utc).timestamp()
            t.append(stamp)
            v.append(float(msg.spd) * KNOT_M_S)
    return Track(path, np.array(t), np.array(v), None, True, bad)


def write_nmea(path: str | Path, t_epoch, lat, lon, sog_m_s, cog_deg) -> Path:
    """RMC sentences, one per fix (pynmeagps builds and checksums them)."""
    from pynmeagps import GET, NMEAMessage
    path = Path(path)
    with path.open("wb") as fh:
        for te, la, lo, s, c in zip(t_epoch, lat, lon, sog_m_s, cog_deg):
            d = _dt.datetime.fromtimestamp(float(te), tz=_dt.timezone.utc)
            m = NMEAMessage("GP", "RMC", GET, time=d.time(), date=d.date(), status="A", lat=float(la),
                            NS="N" if la >= 0 else "S", lon=float(lo), EW="E" if lo >= 0 else "W",
                            spd=round(float(s) / KNOT_M_S, 3), cog=round(float(c) % 360.0, 1), posMode="A")
            fh.write(m.serialize())
    return path


# Where the bench's local north/east frame sits on the globe for a written track: near the Mill Bay berth
# of the Brentwood Bay - Mill Bay route (assumption: position only dresses the track; the replay uses speed).
ORIGIN_LAT_LON = (48.6497, -123.5530)
EARTH_RADIUS_M = 6371008.8          # mean Earth radius (IUGG)
GPS_RATE_HZ = 2.0                   # thesis Appendix A Table 8: the C5 logs GPS at 2 Hz


def bench_track(log_path: str | Path, out_path: str | Path) -> Path:
    """A GPS track (NMEA RMC at 2 Hz) from a bench recording's Vessel_Status frames: speed over ground =
    |SpeedThroughWater| (calm water, no current), course = heading, or heading + 180 deg going astern."""
    import can

    from rt.frames.database import default_database
    msg = default_database().get_message_by_name("Vessel_Status")
    t_last, rows = -1.0, []
    for m in can.LogReader(str(log_path)):
        if m.arbitration_id != msg.frame_id or m.is_extended_id or m.timestamp < t_last + 1.0 / GPS_RATE_HZ - 1e-6:
            continue
        v = msg.decode(bytes(m.data), decode_choices=False)
        t_last = m.timestamp
        rows.append((m.timestamp, v["SpeedThroughWater"], v["Heading"], v["PosNorth"], v["PosEast"]))
    if not rows:
        raise GpsError(f"{log_path}: no Vessel_Status frames (not a bench recording?)")
    t, u, hdg, n, e = (np.array(c, dtype=float) for c in zip(*rows))
    lat0, lon0 = ORIGIN_LAT_LON
    lat = lat0 + np.degrees(n / EARTH_RADIUS_M)
    lon = lon0 + np.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    cog = np.where(u >= 0, hdg, hdg + 180.0)
    return write_nmea(out_path, t, lat, lon, np.abs(u), cog)
