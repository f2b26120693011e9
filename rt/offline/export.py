"""A recorded run as decoded ASAM MDF4: every DBC signal as a channel with its unit and value table, for
tools that plot signals directly (asammdf's GUI, CANape). `beips export --mdf OUT.mf4 RUN_DIR`.

    n = export_mdf("runs/x", "decoded.mf4")     # signals written

The run's bus log is read from `can.mf4` (recorded with `--formats ...,mf4`) or else from `can.blf` /
`can.log` (python-can's readers; the MDF4 made of it starts at the log's first frame), and decoded by
asammdf with both DBC files merged into one. Time 0 is the run's start: the first frame of the CAN log (in
lockstep sim time 0 at the log's epoch, in real time the plant's first burst), the file's start time its
date. Each channel is named `Message.Signal` (each message's time axis `Message.time`), so every name is
unique: `MDF("decoded.mf4").get("Drv1_Status.Speed")`. Needs the `mdf` extra (asammdf).
"""
from __future__ import annotations

import tempfile
from pathlib import Path


class ExportError(ValueError):
    """The run directory has no readable CAN log, or asammdf is missing."""


def _bus_log(run_dir: Path, tmp: Path) -> Path:
    """An MDF4 bus logging file of the run: its can.mf4, or one converted from can.blf / can.log whose time 0
    is the log's first frame."""
    if (run_dir / "can.mf4").exists():
        return run_dir / "can.mf4"
    import can

    from rt.bus.recorder import RunMF4Writer
    src = next((run_dir / n for n in ("can.blf", "can.log") if (run_dir / n).exists()), None)
    if src is None:
        raise ExportError(f"{run_dir}: no can.mf4, can.blf or can.log (is it a record directory?)")
    out = tmp / "can.mf4"
    w = RunMF4Writer(out)
    try:
        for msg in can.LogReader(str(src)):
            w.on_message_received(msg)
    except Exception as exc:  # noqa: BLE001 - a log python-can cannot read: one line
        raise ExportError(f"{src}: cannot read it ({type(exc).__name__}: {exc})") from None
    finally:
        w.stop()
    return out


def _name_channels(decoded) -> int:
    """Every decoded channel named `Message.Signal` (asammdf names them by the bare signal, which repeats
    across messages), each group's time axis `Message.time`; the number of signal channels."""
    n = 0
    for g in decoded.groups:
        message = None
        for ch in g.channels[1:]:
            full = [d for d in ch.display_names if "." in d and not d.startswith("CAN")]
            if full:
                ch.name = full[0]
                message = full[0].split(".", 1)[0]
                n += 1
        if message is not None:
            g.channels[0].name = f"{message}.time"
    return n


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
        raw = MDF(str(_bus_log(run_dir, tmp)))
        try:
            decoded = raw.extract_bus_logging({"CAN": [(str(dbc), 0)]}, ignore_value2text_conversion=False)
        finally:
            raw.close()
        n = _name_channels(decoded)
        decoded.save(str(out), overwrite=True)
        decoded.close()
    return n
