"""`beips validate`: every model check against its thesis source, written up as a report."""
from __future__ import annotations

import sys
from pathlib import Path

HELP = "run every model check against its thesis source and write report.md + figures"
DESCRIPTION = """\
Run every model check of the plant and the built-in controllers against its source - the thesis' tables,
equations and statements, physics, independent computations - and write report.md with one table per
model, the LP1-LP3 energies against both Table 34 columns (the thesis' revised-damping model and the
experiment, with the thesis' own model error beside ours), and PNG figures (needs matplotlib, the [plot]
extra). Every row names its source and whether it is validated, calibrated (the model or the load
profile was tuned to it), an identity (physics the model must satisfy) or a documented choice.
docs/validation.md explains the report.

Exit status 0 when every row with a tolerance is inside it, 1 otherwise, 2 for bad options.

examples:
  beips validate                      # full report in runs/validate (a few CPU minutes)
  beips validate --quick --record /tmp/val
"""


def add_arguments(p) -> None:
    p.add_argument("--record", "--out", dest="record", default="runs/validate", metavar="DIR",
                   help="output directory (default runs/validate; --out is the same)")
    p.add_argument("--quick", action="store_true",
                   help="the fast variant for CI: load profiles at a 50 ms plant step, shorter step-size check, "
                        "no low-J / rapid-charge variants")


def run(args) -> int:
    from rt.offline.validate import run_validation
    out = Path(args.record)
    if out.exists() and not out.is_dir():
        print(f"beips validate: --record {out} is not a directory", file=sys.stderr)
        return 2
    rep = run_validation(out, quick=args.quick)
    rows = rep.rows
    counts = {}
    for r in rows:
        counts[r.status] = counts.get(r.status, 0) + 1
    print(f"{len(rows)} checks (" + ", ".join(f"{v} {k}" for k, v in counts.items()) + f") in {rep.wall_s:.0f} s")
    for r in rep.failed:
        print(f"OUTSIDE: [{r.group}] {r.check}: model {r.model}, reference {r.reference} ({r.source})")
    if rep.figure_error:
        print(f"beips validate: figures skipped ({rep.figure_error}); install the [plot] extra", file=sys.stderr)
    print(f"written to {out / 'report.md'}" + (f" and {len(rep.figures)} figures" if rep.figures else ""))
    return 1 if rep.failed else 0
