"""Build the suite's C FMUs with the system compiler: the Reference FMUs (tests/fmi/reference, FMI 2.0 and
3.0) and the suite's own models on the Reference FMUs' framework (tests/fmi/c). One gcc call per FMU,
the archive laid out as the FMI standard says (modelDescription.xml, binaries/<platform>/<id>.so, and
icons/terminalsAndIcons.xml where the model has one).

    path = build("Feedthrough", 3, tmp_path)            # -> tmp_path/Feedthrough3.fmu
"""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REFERENCE = HERE / "reference"
OWN = HERE / "c"
LSBUS = HERE / "lsbus"
PLATFORM = {2: "linux64", 3: "x86_64-linux"}


def compiler() -> str | None:
    return shutil.which("gcc") or shutil.which("cc")


def model_dir(name: str) -> Path:
    for root in (REFERENCE, OWN):
        if (root / name / "config.h").exists():
            return root / name
    raise FileNotFoundError(f"no model {name!r} under {REFERENCE} or {OWN}")


def build(name: str, version: int, out_dir: Path, *, xml: Path | None = None) -> Path:
    """Compile model `name` for FMI `version` (2 or 3) into `out_dir`/<name><version>.fmu."""
    src = model_dir(name)
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler (gcc or cc) on PATH")
    work = Path(out_dir) / f"{name}{version}"
    lib = work / "binaries" / PLATFORM[version] / f"{name}.so"
    lib.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, "-shared", "-fPIC", "-O1", "-std=gnu11", "-fvisibility=hidden", f"-DFMI_VERSION={version}",
           "-DDISABLE_PREFIX", f"-I{REFERENCE / 'include'}", f"-I{src}", f"-I{LSBUS}",
           str(REFERENCE / "src" / f"fmi{version}Functions.c"), str(REFERENCE / "src" / "cosimulation.c"),
           str(src / "model.c"), "-o", str(lib), "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(f"building {name} (FMI {version}) failed:\n{r.stderr[-3000:]}")
    fmu = Path(out_dir) / f"{name}{version}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(xml or src / f"FMI{version}.xml", "modelDescription.xml")
        z.write(lib, f"binaries/{PLATFORM[version]}/{name}.so")
        icons = src / "terminalsAndIcons.xml"
        if version == 3 and icons.exists():
            z.write(icons, "icons/terminalsAndIcons.xml")
    return fmu
