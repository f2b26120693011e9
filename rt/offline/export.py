"""A recorded run as decoded ASAM MDF4: every DBC signal as a channel with its unit, for tools that plot
signals directly (asammdf's GUI, CANape). `beips export --mdf OUT.mf4 RUN_DIR`.

    n = export_mdf("runs/x", "decoded.mf4")     # signals written

The run's bus log is read from `can.mf4` (recorded with `--formats ...,mf4`) or else from `can.blf` /
`can.log` (python-can's readers), and decoded by asammdf with both DBC files merged into one. Needs the
`mdf` extra (asammdf).
"""
from __future__ import annotations

import tempfile
from pathlib import Path


class ExportError(ValueError):
    """The run directory has no readable CAN log, or asammdf is missing."""


def _bus_log(run_dir: Path, tmp: Path) -> Path:
    """An MDF4 bus logging file of the run: its can.mf4, or one converted from can.blf / can.log."""
    if (run_dir / "can.mf4").exists():
        return run_dir / "can.mf4"
    import can
    from can.io import MF4Writer
    src = next((run_dir / n for n in ("can.blf", "can.log") if (run_dir / n).exists()), None)
    if src is None:
        raise ExportError(f"{run_dir}: no can.mf4, can.blf or can.log (is it a record directory?)")
    out = tmp / "can.mf4"
    w = MF4Writer(out)
    try:
        for msg in can.LogReader(str(src)):
            w.on_message_received(msg)
    finally:
        w.stop()
    return out


def export_mdf(run_dir: str | Path, out: str | Path) -> int:
    """Write the decoded signals of the run in `run_dir` to the MDF4 file `out`; the number of signals."""
    try:
        from asammdf import MDF
    except ImportError:
        raise ExportError("decoded MDF4 needs asammdf: pip install -e '.[mdf]'") from None
    from rt.frames.database import load_database
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ExportError(f"{run_dir}: not a directory")
    with tempfile.TemporaryDirectory(prefix="beips_mdf_") as td:
        tmp = Path(td)
        dbc = tmp / "merged.dbc"
        dbc.write_text(load_database().as_dbc_string())
        decoded = MDF(str(_bus_log(run_dir, tmp))).extract_bus_logging({"CAN": [(str(dbc), 0)]})
        decoded.save(str(out), overwrite=True)
        n = sum(1 for g in decoded.groups for ch in g.channels[1:])
        decoded.close()
    return n
