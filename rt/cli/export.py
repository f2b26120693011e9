"""`beips export`: a recorded run in another format."""
from __future__ import annotations

HELP = "export a recorded run: decoded ASAM MDF4 (every DBC signal with its unit)"
DESCRIPTION = """\
Export a run's record directory (`beips run --record DIR`, `beips plant --record DIR`) for other tools.

  --mdf OUT.mf4   decoded ASAM MDF4: every DBC signal of both databases as a channel with its unit, decoded
                  by asammdf from the run's can.mf4 (or can.blf / can.log); needs the mdf extra

examples:
  beips export --mdf decoded.mf4 runs/make-run
"""


def add_arguments(p) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="the record directory of a run")
    p.add_argument("--mdf", required=True, metavar="OUT.mf4", help="write the decoded signals as MDF4 here")


def run(args) -> int:
    import sys

    from rt.offline.export import ExportError, export_mdf
    try:
        n = export_mdf(args.run_dir, args.mdf)
    except (ExportError, OSError) as exc:
        print(f"beips export: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.mdf}: {n} signals decoded from {args.run_dir}")
    return 0
