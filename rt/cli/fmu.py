"""`beips fmu info`: what a co-simulation FMU offers, to write the map of `beips ctrl fmu`."""
from __future__ import annotations

import json
import sys

HELP = "list an FMU's variables (for `beips ctrl fmu --map`), or export the plant as a native FMU"
DESCRIPTION = """\
Read an FMU's modelDescription.xml (with fmpy, the fmi extra) and list its FMI version, whether it offers
co-simulation (a controller node needs it), its fixed step if any, and every variable with causality,
type, unit and start value: the inputs are what `beips ctrl fmu` feeds from received signals, the outputs
what it encodes into the node's command (docs/ecu.md "An FMU as the ECU").

`beips fmu export` builds the plant as a native co-simulation FMU, FMI 3.0 (with an FMI-LS-BUS CAN
terminal) or 2.0: a C binary (compiled here with gcc, no Python linked) that starts the plant process of
this installation (tool coupling) - inputs the controllers' command signals ("Drv1_Cmd.IqRef", ...),
outputs the plant's status signals as the bus carries them and the run's energies ("Energy.transit_kWh",
...), with the DBC's units, value tables and descriptions. The profile, initial SOC and parameter overlay
are fixed at export. The FMU runs where this beips-hil is installed (docs/fmi.md).

examples:
  beips fmu info drive_speed.fmu
  beips fmu info drive_speed.fmu --json
  beips fmu export --out klitsa_plant.fmu --profile LP1 --soc0 0.9 --params mine.toml
  beips fmu export --out klitsa_plant2.fmu --fmi 2
"""


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="op", metavar="OP", required=True)
    i = sub.add_parser("info", help="list the FMU's variables")
    i.add_argument("file", metavar="FILE.fmu")
    i.add_argument("--json", action="store_true", help="print it as JSON")
    e = sub.add_parser("export", help="package the plant as a co-simulation FMU")
    e.add_argument("--out", required=True, metavar="FILE.fmu")
    e.add_argument("--profile", default="LP1", help="load profile the plant FMU runs (default LP1)")
    e.add_argument("--soc0", type=float, default=1.0, help="initial state of charge, 0..1 (default 1.0)")
    e.add_argument("--params", default=None, metavar="FILE.toml", help="parameter overlay (docs/parameters.md)")
    e.add_argument("--fmi", type=int, choices=(2, 3), default=3,
                   help="FMI version: 3 (default; with an FMI-LS-BUS CAN terminal) or 2")
    s = sub.add_parser("serve", help="the plant process of an exported plant FMU (the FMU starts it)")
    s.add_argument("--config", required=True, metavar="beips_plant.json", help="the FMU's resources/beips_plant.json")


def run(args) -> int:
    if args.op == "serve":
        from rt.fmi.plant_server import serve
        return serve(args.config)
    if args.op == "export":
        from rt.fmi.export import export_plant
        path = export_plant(args.out, profile=args.profile, soc0=args.soc0, params=args.params, fmi=args.fmi)  # ConfigError: exit 2
        print(f"wrote {path}")
        return 0
    from rt.fmi.importer import FmuError, info
    try:
        d = info(args.file)
    except FmuError as exc:
        print(f"beips fmu: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(d, indent=2, default=str))
        return 0
    kinds = [k for k, on in (("co-simulation", d["co_simulation"]), ("model exchange", d["model_exchange"])) if on]
    print(f"{d['file']}: {d['model']}, FMI {d['fmi_version']}, {' + '.join(kinds) or 'no interface'}"
          + (f", fixed internal step {d['fixed_internal_step']:g} s" if d["fixed_internal_step"] else "")
          + (f", suggested step {d['step_size']:g} s" if d["step_size"] else "")
          + (f", LS-BUS CAN terminal {', '.join(d['bus_terminals'])}" if d["bus_terminals"] else ""))
    rows = [v for v in d["variables"] if v["causality"] in ("input", "output", "parameter")]
    for v in rows:
        name = v["name"] + (f"[{v['size']}]" if "size" in v else "")
        print(f"  {v['causality']:<9} {v['type']:<11} {name:<24} {v['unit'] or '-':<6} "
              f"start {v['start'] if v['start'] is not None else '-'}")
    print(f"{len(rows)} of {len(d['variables'])} variables (inputs, outputs, parameters)")
    return 0
