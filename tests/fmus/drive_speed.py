"""A drive speed controller as a co-simulation FMU (built with pythonfmu by tests/unit/rt/test_fmu.py): the
bench's own controllers.drive.DriveController behind FMI 2.0 variables, so a run with this FMU as
DRV1_CTRL must give what the built-in node gives. Outputs are the Drv1_Cmd signals by name (the DBC's
values: Enable 0/1, Mode 1 STANDBY / 2 CURRENT); the inputs need a map (their names are not signals) - the four inputs of the drive's contract
(rt/contract/wiring.py drive)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class DriveSpeed(Fmi2Slave):
    author = "beips-hil test suite"
    description = "speed PI + MTPA of controllers.drive behind FMI 2.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from controllers.drive import MODE_OFF, MODE_SPEED, DriveController, DriveCtrlIn
        from rt.base.params import resolve
        self._ctrl = DriveController(resolve(None).ctrl_drive)
        self._In, self._speed, self._off = DriveCtrlIn, MODE_SPEED, MODE_OFF
        self.speed_ref_rpm = 0.0
        self.speed_rpm = 0.0
        self.v_dc = 750.0
        self.torque_nm = 0.0
        self.IdRef = 0.0
        self.IqRef = 0.0
        self.Enable = 0
        self.Mode = 1
        for name in ("speed_ref_rpm", "speed_rpm", "v_dc", "torque_nm"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in ("IdRef", "IqRef"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        for name in ("Enable", "Mode"):
            self.register_variable(Integer(name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete))

    def do_step(self, current_time, step_size):
        out = self._ctrl.step(step_size, self._In(speed_ref_rpm=self.speed_ref_rpm, speed_rpm=self.speed_rpm,
                                                  v_dc=self.v_dc, enable=True, mode=self._speed,
                                                  torque_nm=self.torque_nm))
        on = bool(out.enable)
        self.IdRef = out.id_ref if on else 0.0
        self.IqRef = out.iq_ref if on else 0.0
        self.Enable = int(on)
        self.Mode = 2 if on and out.mode != self._off else 1
        return True
