"""`beips dbc`: list the messages of both CAN databases, or their bus load."""
from __future__ import annotations

HELP = "show the CAN databases (messages, or bus load at 500 kbit/s)"
DESCRIPTION = """\
Show the messages of dbc/klitsa_daq.dbc (thesis Appendix A) and dbc/beips_hil.dbc (HIL extension).

  --summary   (default) one line per message: ID, name, DLC, cycle time, sender, receivers, signal count
  --bus-load  per-message and total bus load from the DBC cycle times, with worst-case bit-stuffed
              11-bit frame lengths 47 + 8*DLC + floor((34 + 8*DLC - 1)/4) bits
  --json      the same as JSON
"""


def add_arguments(parser) -> None:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--summary", action="store_true", help="list the messages (default)")
    g.add_argument("--bus-load", action="store_true", help="bus load per message and in total")
    parser.add_argument("--bitrate", type=int, default=None,
                        help="bit/s for --bus-load (default: the DBC's Baudrate attribute, 500000)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _file_of(db_by_file: dict, name: str) -> str:
    for fname, names in db_by_file.items():
        if name in names:
            return fname
    return "?"


def run(args) -> int:
    import json

    import cantools

    import dbc as dbcpkg
    from rt import dbcutil

    db = dbcutil.load_database()
    by_file = {p.name: {m.name for m in cantools.database.load_file(str(p)).messages} for p in dbcpkg.paths()}
    msgs = sorted(db.messages, key=lambda m: m.frame_id)

    if args.bus_load:
        bitrate = args.bitrate or dbcutil.database_bitrate(db) or dbcutil.DEFAULT_BITRATE
        load = dbcutil.bus_load(db, bitrate)
        if args.json:
            d = load.as_dict()
            for row in d["messages"]:
                row["file"] = _file_of(by_file, row["name"])
            d["per_file_percent"] = {
                f: round(100.0 * sum(m.load for m in load.messages if m.name in names), 6)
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

    rows = []
    for m in msgs:
        ct = dbcutil.cycle_time_s(m)
        rows.append({
            "frame_id": m.frame_id, "id": f"0x{m.frame_id:03X}", "name": m.name, "dlc": m.length,
            "cycle_ms": None if ct is None else ct * 1000.0, "senders": dbcutil.senders(m),
            "receivers": dbcutil.receivers(m), "signals": len(m.signals),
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
