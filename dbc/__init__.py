"""The CAN databases. The .dbc files in this folder are the single source of truth for frames.

Found relative to this package, so they work from any current directory and from an installed wheel.
"""
from pathlib import Path

DBC_DIR = Path(__file__).resolve().parent
DAQ = DBC_DIR / "klitsa_daq.dbc"   # thesis Appendix A layout
HIL = DBC_DIR / "beips_hil.dbc"    # BEIPS HIL extension


def paths() -> list[Path]:
    """Both database files, DAQ first."""
    return [DAQ, HIL]
