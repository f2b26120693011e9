"""`beips fmu export`: the plant as a native co-simulation FMU (FMI 2.0 or 3.0) that any FMI host loads.

    path = export_plant("klitsa_plant.fmu", profile="LP1", soc0=0.9, params="mine.toml", fmi=3)

The FMU's binary is plain C (rt/fmi/native: no Python linked), compiled here with the system C compiler
against the FMI headers fmpy ships; it starts the plant process `<python> -m rt.cli fmu serve` (tool
coupling, needsExecutionTool="true") with the Python that exported it (resources/python.txt; the
environment variable BEIPS_PYTHON overrides it) and exchanges one request and one answer with it per
communication step (rt/fmi/plant_server.py). Variables, units, value tables and descriptions come from the
DBC files (rt/fmi/plant_model.py); FMI 3.0 adds an FMI-LS-BUS CAN terminal (the plant's frames out, the
controllers' frames in). The profile, initial SOC and parameter overlay are fixed at export
(resources/beips_plant.json).
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path

from rt.base.check import ConfigError
from rt.base.files import check_profile
from rt.config.processes import check_params_on_can
from rt.fmi.model import platform_dir
from rt.fmi.plant_model import MODEL_IDENTIFIER, lsbus_manifest, model_description, table_hash, terminals_xml, variables

NATIVE = Path(__file__).with_name("native")


def fmi_headers() -> Path:
    """The FMI 2.0/3.0 C headers (fmpy's c-code directory); ConfigError without fmpy."""
    try:
        import fmpy
    except ImportError:
        raise ConfigError("the plant FMU is built against fmpy's FMI headers: pip install -e '.[fmi]'") from None
    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi3Functions.h").exists():
        raise ConfigError(f"fmpy at {d.parent} ships no FMI headers (c-code/fmi3Functions.h): update fmpy")
    return d


def compile_binary(out: Path, fmi: int, token: str) -> None:
    """Compile the native plant FMU's shared library for FMI `fmi` into `out` (ConfigError if it fails)."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise ConfigError("the plant FMU is compiled at export: install a C compiler (gcc), e.g. apt-get install gcc")
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, "-shared", "-fPIC", "-O2", "-std=gnu11", "-fvisibility=hidden", "-Wall",
           f'-DPLANT_TOKEN="{token}"', f"-I{fmi_headers()}", f"-I{NATIVE}",
           str(NATIVE / "plant_link.c"), str(NATIVE / f"fmi{fmi}_plant.c"), "-o", str(out), "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        first = next((ln for ln in r.stderr.splitlines() if "error" in ln), (r.stderr.strip().splitlines() or ["?"])[-1])
        raise ConfigError(f"compiling the plant FMU failed: {first.strip()}")


def export_plant(out: str | Path, *, profile: str = "LP1", soc0: float = 1.0, params: str | None = None,
                 fmi: int = 3) -> Path:
    """Build the plant FMU at `out`; ConfigError (one line) for a bad option, a missing compiler or extra."""
    from plant.profiles import load_profile
    check_profile(profile)
    check_params_on_can(params)        # its inputs and outputs are the DBC's signals
    if not 0.0 < soc0 <= 1.0:
        raise ConfigError(f"--soc0 {soc0} outside (0, 1]")
    if fmi not in (2, 3):
        raise ConfigError(f"--fmi {fmi}: 2 or 3")
    out = Path(out)
    if out.suffix != ".fmu":
        raise ConfigError(f"--out {out}: an FMU file name ends in .fmu")
    from rt.timing.lockstep import DEFAULT_PLANT_DT_MS
    step = DEFAULT_PLANT_DT_MS / 1000.0
    table = variables()
    token = "{" + str(uuid.uuid4()) + "}"
    stop = float(load_profile(profile).duration)
    with tempfile.TemporaryDirectory(prefix="beips_fmu_export_") as td:
        root = Path(td)
        compile_binary(root / "binaries" / platform_dir(f"{fmi}.0") / f"{MODEL_IDENTIFIER}.so", fmi, token)
        res = root / "resources"
        res.mkdir()
        cfg = {"profile": profile, "soc0": soc0, "params": None, "table": table_hash(table)}
        if Path(profile).is_file():
            shutil.copyfile(profile, res / "profile.csv")
            cfg["profile"] = "profile.csv"
        if params:
            shutil.copyfile(params, res / "overlay.toml")
            cfg["params"] = "overlay.toml"
        (res / "beips_plant.json").write_text(json.dumps(cfg, indent=1))
        (res / "python.txt").write_text(sys.executable + "\n")
        (root / "modelDescription.xml").write_text(model_description(table, version=fmi, step=step, stop=stop,
                                                                     guid=token, lsbus=fmi == 3))
        if fmi == 3:
            (root / "icons").mkdir()
            (root / "icons" / "terminalsAndIcons.xml").write_text(terminals_xml())
            ls = root / "extra" / "org.fmi-standard.fmi-ls-bus"
            ls.mkdir(parents=True)
            (ls / "fmi-ls-manifest.xml").write_text(lsbus_manifest())
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
            for f in sorted(root.rglob("*")):
                if f.is_file():
                    z.write(f, f.relative_to(root).as_posix())
    return out
