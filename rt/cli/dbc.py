"""`beips dbc`: list the messages of both CAN databases, their signals or bus load; export them as one."""
from __future__ import annotations

HELP = "show the CAN databases (messages, or bus load at 500 kbit/s)"
DESCRIPTION = """\
Show the messages of dbc/klitsa_daq.dbc (thesis Appendix A) and dbc/beips_hil.dbc (HIL extension).

  --summary            (default) one line per message: ID, name, DLC, cycle time, sender, receivers,
                       signal count
  --signals [MESSAGE]  one line per signal (of MESSAGE, or of every message): name, unit, range, scale,
                       offset, start bit and length, sender, receivers
  --bus-load           per-message and total bus load from the DBC cycle times, with worst-case
                       bit-stuffed 11-bit frame lengths 47 + 8*DLC + floor((34 + 8*DLC - 1)/4) bits
  --export FILE.dbc    both files as ONE database, for tools that take one (cantools decode / monitor,
                       canmatrix, Vector tools): `cantools decode merged.dbc < can.log`
  --json               the listing as JSON
"""


def add_arguments(parser) -> None:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--summary", action="store_true", help="list the messages (default)")
    g.add_argument("--bus-load", action="store_true", help="bus load per message and in total")
    g.add_argument("--signals", nargs="?", const="", default=None, metavar="MESSAGE",
                   help="list the signals (of MESSAGE, or of every message)")
    g.add_argument("--export", metavar="FILE", help="write both databases as one DBC file")
    parser.add_argument("--bitrate", type=int, default=None,
                        help="bit/s for --bus-load (default: the DBC's Baudrate attribute, 500000)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _file_of(db_by_file: dict, name: str) -> str:
    for fname, names in db_by_file.items():
        if name in names:
            return fname
    return "?"


def _bus_load(db, bitrate: int, by_file: dict, as_json: bool) -> int:
    """`beips dbc --bus-load`: every message's share of the bus at `bitrate`, per file and in all."""
    import json

    from rt.frames import database
    load = database.bus_load(db, bitrate)
    if as_json:
        d = load.as_dict()
        for row in d["messages"]:
            row["file"] = _file_of(by_file, row["name"])
        d["per_file_percent"] = {f: round(100.0 * sum(m.load for m in load.messages if m.name in names), 6)
                                 for f, names in by_file.items()}
        print(json.dumps(d, indent=2))
        return 0
    print(f"{'ID':>5}  {'message':<18} {'DLC':>3} {'cycle ms':>8} {'bits':>5} {'bit/s':>8} {'load %':>7}")
    for m in load.messages:
        cyc = "-" if m.cycle_s is None else f"{m.cycle_s * 1000:g}"
        print(f"0x{m.frame_id:03X}  {m.name:<18} {m.dlc:>3} {cyc:>8} {m.bits:>5} {m.bits_per_s:>8.0f} "
              f"{100 * m.load:>7.2f}")
    for f, names in by_file.items():
        part = sum(m.load for m in load.messages if m.name in names)
        print(f"{'':5}  {f:<18} {'':>3} {'':>8} {'':>5} {'':>8} {100 * part:>7.2f}")
    print(f"{'':5}  {'TOTAL':<18} {'':>3} {'':>8} {'':>5} {load.bits_per_s:>8.0f} {100 * load.total:>7.2f}"
          f"   of {bitrate} bit/s (worst-case bit stuffing)")
    return 0


def run(args) -> int:
    import json

    import cantools

    import sys

    import dbc as dbcpkg
    from rt.frames import database

    if args.bitrate is not None and not 10_000 <= args.bitrate <= 8_000_000:
        print(f"beips dbc: --bitrate {args.bitrate}: give the bus bit rate in bit/s, 10000..8000000 "
              f"(e.g. 500000)", file=sys.stderr)
        return 2
    db = database.load_database()
    by_file = {p.name: {m.name for m in cantools.database.load_file(str(p)).messages} for p in dbcpkg.paths()}
    msgs = sorted(db.messages, key=lambda m: m.frame_id)

    if args.export:
        return _export(db, args.export)
    if args.signals is not None:
        return _signals(db, msgs, args.signals, args.json)
    if args.bus_load:
        return _bus_load(db, args.bitrate or database.database_bitrate(db) or database.DEFAULT_BITRATE, by_file,
                         args.json)
    rows = []
    for m in msgs:
        ct = database.cycle_time_s(m)
        rows.append({
            "frame_id": m.frame_id, "id": f"0x{m.frame_id:03X}", "name": m.name, "dlc": m.length,
            "cycle_ms": None if ct is None else ct * 1000.0, "senders": database.senders(m),
            "receivers": database.receivers(m), "signals": len(m.signals),
            "signal_names": [s.name for s in m.signals], "file": _file_of(by_file, m.name),
        })
    if args.json:
        print(json.dumps({"messages": rows, "nodes": [n.name for n in db.nodes]}, indent=2))
        return 0
    print(f"{'ID':>5}  {'message':<18} {'DLC':>3} {'cycle':>6}  {'sender':<11} {'sig':>3}  receivers")
    for r in rows:
        cyc = "-" if r["cycle_ms"] is None else f"{r['cycle_ms']:g}ms"
        print(f"{r['id']:>5}  {r['name']:<18} {r['dlc']:>3} {cyc:>6}  {','.join(r['senders']):<11} "
              f"{r['signals']:>3}  {','.join(r['receivers'])}")
    print(f"{len(rows)} messages in {', '.join(by_file)}")
    return 0


def _export(db, path: str) -> int:
    """Both databases as one DBC file (cantools writes it; the test reads it back with cantools and
    canmatrix)."""
    import sys
    from pathlib import Path
    try:
        Path(path).write_text(db.as_dbc_string())
    except OSError as exc:
        print(f"beips dbc: --export {path!r}: cannot write it ({exc.strerror})", file=sys.stderr)
        return 2
    print(f"wrote {path}: {len(db.messages)} messages, {len(db.nodes)} nodes")
    return 0


def _signals(db, msgs, only: str, as_json: bool) -> int:
    import json
    import sys

    from rt.base.check import shown, suggest
    from rt.frames import database
    if only:
        names = [m.name for m in msgs]
        if only not in names:
            print(f"beips dbc: no message {shown(only)}{suggest(only, names)}", file=sys.stderr)
            return 2
        msgs = [m for m in msgs if m.name == only]
    rows = [{"message": m.name, "id": f"0x{m.frame_id:03X}", "signal": s.name, "unit": s.unit or "",
             "minimum": s.minimum, "maximum": s.maximum, "scale": s.scale, "offset": s.offset, "start": s.start,
             "length": s.length, "signed": s.is_signed, "sender": ",".join(database.senders(m)),
             "receivers": ",".join(s.receivers), "choices": {int(k): str(v) for k, v in (s.choices or {}).items()}}
            for m in msgs for s in m.signals]
    if as_json:
        print(json.dumps({"signals": rows}, indent=2))
        return 0
    print(f"{'message':<18} {'signal':<18} {'unit':<6} {'range':>22} {'scale':>8} {'offset':>7} {'bits':>7}  "
          f"{'sender':<11} receivers")
    for r in rows:
        rng = f"{r['minimum']:g}..{r['maximum']:g}" if r["minimum"] is not None else "-"
        print(f"{r['message']:<18} {r['signal']:<18} {r['unit']:<6} {rng:>22} {r['scale']:>8g} {r['offset']:>7g} "
              f"{r['start']:>3}|{r['length']:<3}  {r['sender']:<11} {r['receivers']}")
    print(f"{len(rows)} signals in {len(msgs)} message(s)")
    return 0
