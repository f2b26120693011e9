"""One co-simulation instance of an FMU (fmpy): every variable type through its own FMI call, arrays,
parameters before initialization, and `doStep` with early return and the FMU's wish to terminate.

    inst = Instance(read_fmu("x.fmu"), "DRV1_CTRL")
    inst.set(var, 3.0); inst.set(array_var, [1.0, 2.0])      # Float32 -> fmi3SetFloat32, Int16 -> fmi3SetInt16, ...
    inst.initialize(parameters={var: value})                   # set, then Initialization Mode, then Step Mode
    r = inst.step(0.01)                                         # StepResult(time, terminated, event_needed)
    inst.get(var)
    inst.close()

FMI 2.0: Real/Integer/Enumeration/Boolean/String through fmi2Set/GetReal/Integer/Boolean/String; a doStep
that returns fmi2Discard with fmi2Terminated set is the FMU's end. FMI 3.0: Float32, Float64, Int8..UInt64,
Boolean, String, Binary (bytes), Enumeration (through the Int64 calls, as FMI 3.0 specifies) and Clock.
"""
from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass

from rt.fmi.model import FLOAT_TYPES, INT_RANGE, Fmu, FmuError, Variable, fmpy_module

_FMI3_CALL = {"Float32": "Float32", "Float64": "Float64", "Int8": "Int8", "UInt8": "UInt8", "Int16": "Int16",
              "UInt16": "UInt16", "Int32": "Int32", "UInt32": "UInt32", "Int64": "Int64", "UInt64": "UInt64",
              "Boolean": "Boolean", "String": "String", "Binary": "Binary", "Enumeration": "Int64",
              "Clock": "Clock"}
_FMI2_CALL = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
              "String": "String"}
MAX_EARLY_RETURNS = 10_000          # doStep calls for one communication step at most (a stuck FMU)


@dataclass(slots=True)
class StepResult:
    time: float                     # the time the FMU reached
    terminated: bool = False        # the FMU asked to end the simulation
    event_needed: bool = False      # FMI 3.0: eventHandlingNeeded at the end of the step
    early_returns: int = 0


def coerce(var: Variable, value):
    """`value` as the Python value of `var`'s type (ints rounded and held within the type's range)."""
    if var.is_array:
        vals = list(value) if isinstance(value, (list, tuple)) else [value] * var.size
        if len(vals) != var.size:
            raise FmuError(f"{var.name}: an array of {var.size} values, not {len(vals)}")
        return [_scalar(var.type, v, var.name) for v in vals]
    return _scalar(var.type, value, var.name)


def _scalar(typ: str, v, name: str):
    if typ in FLOAT_TYPES:
        return float(v)
    if typ in ("Boolean", "Clock"):
        return bool(v.lower() in ("true", "1") if isinstance(v, str) else v)
    if typ in INT_RANGE:
        lo, hi = INT_RANGE[typ]
        n = int(v) if isinstance(v, int) else int(round(float(v)))     # exact for 64-bit integers
        return min(max(n, lo), hi)
    if typ == "String":
        return str(v)
    if typ == "Binary":
        return bytes.fromhex(v) if isinstance(v, str) else bytes(v)
    raise FmuError(f"{name}: a {typ} variable cannot be set")


class Instance:
    """`fmu` instantiated for co-simulation as `name`; `event_mode`: FMI 3.0 Event Mode used (clocks)."""

    def __init__(self, fmu: Fmu, name: str, *, event_mode: bool = False, early_return: bool = True,
                 logger=None):
        fmpy = fmpy_module()
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave
        self.fmu, self.name = fmu, name
        self.v3 = fmu.version == "3.0"
        self.event_mode = bool(event_mode and self.v3)
        self.t = 0.0
        self.terminated = False
        self._dir = tempfile.mkdtemp(prefix="beips_fmu_")
        self._slave = None
        try:
            fmpy.extract(str(fmu.path), self._dir)
            cs = fmu.cs
            cls = FMU3Slave if self.v3 else FMU2Slave
            slave = cls(guid=fmu.md.guid, unzipDirectory=self._dir, modelIdentifier=cs.modelIdentifier,
                        instanceName=name)
            if self.v3:
                kw = {} if logger is None else {"logMessage": logger}
                slave.instantiate(eventModeUsed=self.event_mode, earlyReturnAllowed=early_return, **kw)
            else:
                slave.instantiate()
            self._slave = slave
        except FmuError:
            self.close()
            raise
        except Exception as exc:        # noqa: BLE001 - a library that does not load: one line
            self.close()
            raise FmuError(f"{fmu.path.name}: cannot instantiate ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None

    # -- values -----------------------------------------------------------------------------------------
    def _call(self, op: str, var: Variable):
        table = _FMI3_CALL if self.v3 else _FMI2_CALL
        kind = table.get(var.type)
        if kind is None:
            raise FmuError(f"{var.name}: FMI {self.fmu.version} {var.type} variables are not supported")
        return getattr(self._slave, f"{op}{kind}")

    def set(self, var: Variable, value) -> None:
        v = coerce(var, value)
        vals = v if isinstance(v, list) else [v]
        self._call("set", var)([var.vr], vals)

    def get(self, var: Variable):
        fn = self._call("get", var)
        vals = fn([var.vr]) if var.type == "Clock" else fn([var.vr], var.size) if self.v3 else fn([var.vr])
        if var.type == "String":                   # fmpy's FMI 2.0 getString gives bytes
            vals = [x.decode("utf-8", "replace") if isinstance(x, bytes) else x for x in vals]
        return list(vals) if var.is_array else vals[0]

    # -- life cycle -------------------------------------------------------------------------------------
    def initialize(self, parameters: dict | None = None, start_time: float = 0.0) -> None:
        """Set the parameters (Variable -> value), then Initialization Mode at `start_time` and out of it;
        FMI 3.0 without Event Mode then is in Step Mode (with it: in Event Mode, `enter_step_mode`).
        FmuError (one line) if the FMU refuses."""
        try:
            self._initialize(parameters, start_time)
        except FmuError:
            raise
        except Exception as exc:        # noqa: BLE001 - an FMI call that failed: its status, one line
            raise FmuError(f"{self.fmu.path.name}: initialization failed ({(str(exc).splitlines() or [type(exc).__name__])[0]}; "
                           f"the FMU's log above says why)") from None

    def _initialize(self, parameters: dict | None, start_time: float) -> None:
        s = self._slave
        for var, value in (parameters or {}).items():
            self.set(var, value)
        self.t = float(start_time)
        if self.v3:
            s.enterInitializationMode(startTime=self.t)
            for var, value in (parameters or {}).items():
                if var.variability == "tunable":
                    self.set(var, value)
            s.exitInitializationMode()
        else:
            s.setupExperiment(startTime=self.t)
            s.enterInitializationMode()
            s.exitInitializationMode()

    def step(self, h: float) -> StepResult:
        """Advance by `h` from the current time: doStep again from where an early return left off (FMI
        3.0), until the step is done or the FMU asks to terminate."""
        target = self.t + h
        r = StepResult(self.t)
        if self.terminated:
            r.terminated = True
            return r
        if not self.v3:
            return self._step2(h, r)
        while True:
            event, term, early, last = self._slave.doStep(currentCommunicationPoint=self.t,
                                                          communicationStepSize=target - self.t)
            r.event_needed = r.event_needed or bool(event)
            if term:
                self.terminated = r.terminated = True
                self.t = float(last) if early else target
                r.time = self.t
                return r
            if not early or last >= target - 1e-12 * max(1.0, abs(target)):
                self.t = target
                r.time = target
                return r
            r.early_returns += 1
            self.t = float(last)
            if self.event_mode and event:
                r.time = self.t           # the caller handles the event, then steps on
                return r
            if r.early_returns >= MAX_EARLY_RETURNS:
                raise FmuError(f"{self.fmu.path.name}: {MAX_EARLY_RETURNS} early returns within one step at t={self.t:g}")

    def _step2(self, h: float, r: StepResult) -> StepResult:
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import fmi2Terminated
        try:
            self._slave.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        except FMICallException as exc:
            if exc.status != 2:           # fmi2Discard: the FMU may have terminated
                raise
            try:
                ended = bool(self._slave.getBooleanStatus(fmi2Terminated))
            except Exception:   # noqa: BLE001 - an FMU without the status call: a discarded step ends it
                ended = True
            if not ended:
                raise
            self.terminated = r.terminated = True
            try:
                from fmpy.fmi2 import fmi2LastSuccessfulTime
                self.t = r.time = float(self._slave.getRealStatus(fmi2LastSuccessfulTime))
            except Exception:   # noqa: BLE001 - optional in FMI 2.0
                pass
            return r
        self.t += h
        r.time = self.t
        return r

    # -- FMI 3.0 event mode (clocks) --------------------------------------------------------------------
    def enter_event_mode(self) -> None:
        self._slave.enterEventMode()

    def update_discrete_states(self) -> tuple[bool, bool]:
        """fmi3UpdateDiscreteStates until nothing more changes: (terminate requested, next event time or None)."""
        next_t = None
        for _ in range(1000):
            need, term, _nom, _val, defined, t_next = self._slave.updateDiscreteStates()
            next_t = t_next if defined else None
            if term:
                self.terminated = True
                return True, next_t
            if not need:
                break
        return False, next_t

    def enter_step_mode(self) -> None:
        self._slave.enterStepMode()

    def interval(self, clock: Variable) -> tuple[float | None, int]:
        """(interval, qualifier) of a time-based clock (fmi3GetIntervalDecimal): qualifier 0 not yet known
        (interval None), 1 unchanged (the value is not given), 2 changed."""
        from ctypes import c_double, c_int, c_uint32
        vrs, vals, quals = (c_uint32 * 1)(clock.vr), (c_double * 1)(), (c_int * 1)()
        self._slave.getIntervalDecimal(vrs, vals, quals)
        q = int(quals[0])
        return (float(vals[0]) if q == 2 else None), q

    def close(self) -> None:
        s, self._slave = self._slave, None
        if s is not None:
            try:
                s.terminate()
            except Exception:   # noqa: BLE001 - a broken FMU must not stop the node's shutdown
                pass
            try:
                s.freeInstance()
            except Exception:   # noqa: BLE001
                pass
        if self._dir:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None
