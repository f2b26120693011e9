"""`beips fmu export`: the plant as an FMI 2.0 co-simulation FMU (pythonfmu), inputs the controllers'
command signals, outputs the plant's status signals and the run's energies (rt/fmi/plant_core.py).

    path = export_plant("klitsa_plant.fmu", profile="LP1", soc0=0.9, params="mine.toml")
"""
from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

from rt.base.check import ConfigError
from rt.base.files import check_profile

from rt.config.processes import check_params_on_can


def export_plant(out: str | Path, *, profile: str = "LP1", soc0: float = 1.0, params: str | None = None) -> Path:
    """Build the plant FMU at `out`; ConfigError (one line) for a bad option or a missing extra."""
    try:
        from pythonfmu.builder import FmuBuilder
    except ImportError:
        raise ConfigError("the plant FMU needs pythonfmu: pip install -e '.[fmi]' (make test installs it)") from None
    check_profile(profile)
    check_params_on_can(params)        # its inputs and outputs are the DBC's signals
    if not 0.0 < soc0 <= 1.0:
        raise ConfigError(f"--soc0 {soc0} outside (0, 1]")
    out = Path(out)
    if out.suffix != ".fmu":
        raise ConfigError(f"--out {out}: an FMU file name ends in .fmu")
    with tempfile.TemporaryDirectory(prefix="beips_fmu_export_") as td:
        tmp = Path(td)
        files = [tmp / "beips_plant.json"]
        cfg = {"profile": str(Path(profile).resolve()) if Path(profile).is_file() else profile, "soc0": soc0,
               "params": None}
        if params:
            shutil.copyfile(params, tmp / "overlay.toml")
            files.append(tmp / "overlay.toml")
            cfg["params"] = "overlay.toml"
        files[0].write_text(json.dumps(cfg))
        script = Path(__file__).with_name("slave.py")
        built = Path(FmuBuilder.build_FMU(str(script), dest=str(tmp), project_files=[str(f) for f in files]))
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(built), str(out))
    return out
