"""The exported plant FMU's slave class (pythonfmu, FMI 2.0 co-simulation): rt.fmi.plant_core.PlantCore
behind FMI variables. `beips fmu export` builds it with the run's settings in its resources
(beips_plant.json: profile, soc0, the parameter overlay's file name). The FMU runs wherever a Python with
beips-hil and pythonfmu is installed (pythonfmu FMUs call into that interpreter)."""
from __future__ import annotations

import json
from pathlib import Path

from pythonfmu import Fmi2Causality, Fmi2Slave, Real

CONFIG = "beips_plant.json"


class KlitsaPlantFMU(Fmi2Slave):
    author = "beips-hil"
    description = "M.V. Klitsa BEIPS plant (ship, thrusters, drives, battery, converters, charger) behind its CAN signals"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from rt.fmi.plant_core import PlantCore
        res = Path(self.resources) if self.resources else Path(".")
        cfg = json.loads((res / CONFIG).read_text()) if (res / CONFIG).exists() else {}
        params = cfg.get("params")
        self.core = PlantCore(profile=cfg.get("profile", "LP1"), soc0=float(cfg.get("soc0", 1.0)),
                              params=str(res / params) if params else None)
        for name in self.core.inputs:
            self.register_variable(Real(name, causality=Fmi2Causality.input, start=0.0,
                                        getter=lambda n=name: self.core.commands[n.split(".")[0]][n.split(".")[1]],
                                        setter=lambda v, n=name: self.core.set(n, v)))
        for name in self.core.outputs:
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        getter=lambda n=name: self.core.outputs[n]))

    def do_step(self, current_time, step_size):
        self.core.advance(step_size)
        return True

    def terminate(self):
        self.core.close()
