"""The CC/CV charge controller as a co-simulation FMU (built with pythonfmu by tests/unit/rt/test_fmu.py):
the bench's own controllers.charge.ChargeController behind its contract (rt/contract/wiring.py) and FMI 2.0 variables named
like the DBC signals, so `beips ctrl fmu --node CHG_CTRL` maps them by name, without a map file."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

INPUTS = {"Batt_Status": ("Vbatt", "Ibatt"), "Chg_Status": ("ShoreConnected", "ContactorClosed"),
          "Helm_ShoreCmd": ("ShoreConnReq", "ChargeModeReq")}


class ChargeCCCV(Fmi2Slave):
    author = "beips-hil test suite"
    description = "CC/CV shore charging of controllers.charge behind FMI 2.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from rt.contract import registry
        self._adapter = registry.by_node("CHG_CTRL").make_adapter()
        for sigs in INPUTS.values():
            for name in sigs:
                setattr(self, name, 0.0)
                self.register_variable(Real(name, causality=Fmi2Causality.input))
        self.IRef = self.VLim = 0.0
        self.ContactorReq = self.ChargeComplete = self.Mode = 0
        for name in ("IRef", "VLim"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        for name in ("ContactorReq", "ChargeComplete", "Mode"):
            self.register_variable(Integer(name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete))

    def do_step(self, current_time, step_size):
        v = {msg: {s: getattr(self, s) for s in sigs} for msg, sigs in INPUTS.items()}
        out = self._adapter.compute(step_size, v)["Chg_Cmd"]
        for sig, value in out.items():
            setattr(self, sig, value)
        return True
