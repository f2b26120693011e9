"""The whole M.V. Klitsa plant: the BEIPS (battery, shore charger, two DC/DC converters on the 750 V bus,
two PMSM drives, islanding converter + hotel load) coupled to the ship (two azimuth thrusters, two
drivetrains, hull). Pure computation: `KlitsaPlant.step(dt, PlantIn) -> PlantOut`.

Electrical topology (thesis ch. 5.1, Figure 60): the battery and the shore charger share the low-voltage
node; the DC/DC converters (plant/dcdc.py) move power between that node and the 750 V DC bus
(plant/dcbus.py) that feeds the two drives (plant/pmsm.py) and the islanding converter (plant/hotel.py).

Order of evaluation within one step (explicit coupling through the previous step's states, so each
component is advanced exactly once; all coupling variables are slow compared with the step):
  1. drives: machine currents advance with the bus voltage and shaft speed at the start of the step,
     giving electromagnetic torque and DC-side power;
  2. islanding converter: DC-side power of the hotel load;
  3. DC grid: converters + bus capacitor, with the battery voltage at the start of the step, giving the
     battery-side current demand of the converters;
  4. shore charger: output current into the battery node (carrying the load while connected);
  5. battery: advances with the net current (demand - charger);
  6. ship: thrusters, drivetrains and hull advance with the motor torques.

Energy bookkeeping (`PlantOut.energy`, J, cumulative): every source, sink, loss and storage change,
so a test can close the balance of the whole plant (`energy_residual()`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from plant.battery import Battery, BatteryIn, BatteryOut
from plant.charger import ChargerIn, ChargerOut, ShoreCharger
from plant.dcbus import DCGrid, DCGridIn, DCGridOut
from plant.hull import DEFAULT_DYNAMICS
from plant.hotel import IslandingConverter, IslandingIn, IslandingOut
from plant.params import ParameterSet, load
from plant.pmsm import DriveIn, DriveOut, PMSMDrive
from plant.protection import Protection, ProtectionIn, ProtectionOut
from plant.ship import Ship, ShipIn, ShipOut


@dataclass(slots=True)
class PlantIn:
    # drive commands (Drv1_Cmd / Drv2_Cmd)
    id_ref: tuple = (0.0, 0.0)            # A
    iq_ref: tuple = (0.0, 0.0)            # A
    drive_enable: tuple = (False, False)
    # converter command (Conv_Cmd)
    conv_enable: tuple = (True, False)    # converter 1 first (as many as converter.n_converters)
    v_set: float = 750.0                  # V
    i_lim_discharge: float = 3000.0       # A, battery-side limit for both converters together
    i_lim_charge: float = 7000.0          # A
    # charger command (Chg_Cmd)
    charger_contactor_req: bool = False
    charger_i_ref: float = 0.0            # A, battery charge-current reference
    charger_v_limit: float = 630.0        # V
    # helm (Helm_Cmd / Helm_ShoreCmd)
    azimuth_ref_deg: tuple = (0.0, 0.0)
    clutch: tuple = (True, True)
    shore_connected: bool = False
    # scenario
    hotel_ac_w: float = 11.6e3            # W, AC hotel load (PARAMETERS.md section 7 mean)
    prescribed_speed: float | None = None  # m/s, used when the ship runs in 'prescribed' mode
    berth: bool = False
    # faults / protections
    battery_contactor: bool = True
    conv_fault: tuple = (False, False)    # converter 1 first
    drive_phase_fault: tuple = (False, False)   # injected inverter phase fault: the drive trips (rt/faults/)
    azimuth_stuck: tuple = (False, False)       # injected azimuth servo fault: the thruster holds its angle


@dataclass(slots=True)
class PlantEnergy:
    """Cumulative energies [J]. Signs: battery_out + charger_out = everything else."""
    battery_out: float = 0.0       # battery terminal energy delivered (+ out)
    charger_out: float = 0.0       # shore charger energy delivered into the battery node
    drive_dc: list = field(default_factory=lambda: [0.0, 0.0])     # drive DC input energy
    motor_shaft: list = field(default_factory=lambda: [0.0, 0.0])  # electromagnetic torque x speed
    drive_loss: list = field(default_factory=lambda: [0.0, 0.0])   # copper + iron + inverter
    drive_stored: list = field(default_factory=lambda: [0.0, 0.0]) # magnetic energy change
    hotel_ac: float = 0.0
    islanding_loss: float = 0.0
    converter_loss: float = 0.0
    bus_stored: float = 0.0        # DC-link capacitor energy change
    bus_unserved: float = 0.0      # load the bus could not serve (converter limits)
    bus_chopper: float = 0.0       # surplus burnt by the bus clamp
    battery_loss: float = 0.0


@dataclass(slots=True)
class PlantOut:
    t: float
    battery: BatteryOut
    charger: ChargerOut
    grid: DCGridOut
    drives: tuple          # (DriveOut, DriveOut)
    islanding: IslandingOut
    ship: ShipOut
    energy: PlantEnergy
    hotel_ac_w: float
    protection: ProtectionOut | None = None   # physical protections (plant/protection.py)


class KlitsaPlant:
    """The M.V. Klitsa plant. `dynamics`: 'prescribed' (the default, plant.hull.DEFAULT_DYNAMICS: the load
    profile's speed drives the hull), '1dof' or '3dof' (the hull integrated); `damping`: 'revised' or 'linear'."""

    def __init__(self, params: ParameterSet | None = None, *, dynamics: str = DEFAULT_DYNAMICS,
                 damping: str = "revised", soc0: float = 1.0):
        self.params = p = params or load("klitsa")
        self.battery = Battery(p.battery, soc0=soc0)
        self.charger = ShoreCharger(p.charger)
        self.grid = DCGrid(p.converter, p.dcbus)
        self.islanding = IslandingConverter(p.hotel)
        self.drives = (PMSMDrive(p.drive), PMSMDrive(p.drive))
        self.ship = Ship(p, dynamics=dynamics, damping=damping)
        self.protection = Protection(p.protection, p.battery)
        self._pin = ProtectionIn()
        self._az_hold = [None, None]
        self.t = 0.0
        self.energy = PlantEnergy()
        self._gin = DCGridIn()
        self._din = (DriveIn(), DriveIn())
        self._iin = IslandingIn()
        self._cin = ChargerIn()
        self._bin = BatteryIn()
        self._sin = ShipIn()
        b0 = self.battery.step(0.0, BatteryIn(0.0, True))
        self.out = PlantOut(0.0, b0, self.charger.step(0.0, ChargerIn(v_batt=b0.v_term)), self.grid.out,
                            (DriveOut(), DriveOut()), IslandingOut(), self.ship.out, self.energy, 0.0,
                            self.protection.out)

    def lose_battery_strings(self, n_lost: int) -> None:
        """Fault hook: `n_lost` parallel battery strings drop out (capacity and current limits scale by
        the remaining fraction, e.g. 19/20 for one string)."""
        self.battery.set_parallel_strings(self.battery.np - int(n_lost))

    def reset_ship(self, *, motor_speed_rpm=(0.0, 0.0), azimuth_deg=(0.0, 0.0), clutch=(True, True),
                   u: float = 0.0, berth: bool = False, drives_running: bool = True) -> None:
        """Start the mechanical side in a given state (e.g. motors at idle, as at push-back); the
        outputs the controllers see at step 0 reflect it. With `drives_running` the drives of the shafts
        that turn start in the steady state that holds them at speed (the shaft load torque, thesis
        ch. 7: the motors run at idle with the clutch in before push-back), so DrvN_Status shows that
        torque from step 0 and a controller can take over bumplessly (controllers/drive.py flying start).
        A shaft whose steady state would need more than the inverter's voltage starts with the drive off.
        `berth`: the ship is held at the dock (no inflow to the propellers)."""
        self.ship.reset(motor_speed_rpm=motor_speed_rpm, azimuth_deg=azimuth_deg, clutch=clutch, u=u)
        w = tuple(n * math.pi / 30.0 for n in motor_speed_rpm)
        so = ShipOut(motor_speed_rad_s=w, motor_speed_rpm=tuple(motor_speed_rpm),
                     prop_speed_rpm=tuple(n / self.ship.drives[k].N for k, n in enumerate(motor_speed_rpm)),
                     azimuth_deg=tuple(azimuth_deg), u=u, heading_deg=self.ship.out.heading_deg)
        douts = [DriveOut(), DriveOut()]
        if drives_running:
            t_load = self.ship.shaft_load_torque(berth)
            for k in (0, 1):
                self.drives[k].reset()
                if w[k] > 0.0:
                    douts[k] = self.drives[k].set_operating_point(t_load[k], w[k], self.grid.v_bus)
        self.ship.out = so
        self.out.ship = so
        self.out.drives = (douts[0], douts[1])

    def prepare(self, dt: float) -> None:
        """Precompute everything a step of dt needs that is not cheap (the drives' transition tables, the DC
        bus's exact step): a run calls it before its first step, so no step computes a matrix exponential."""
        self.grid.prepare(dt)
        for d in self.drives:
            d.prepare(dt)

    def step(self, dt: float, inp: PlantIn) -> PlantOut:
        """One step in the order of the module docstring, each component advanced once with the previous
        step's coupling variables; the latched protection trips of the previous step act on this one."""
        prev = self.out
        v_bus = self.grid.v_bus
        pr = self.protection.out
        douts = self._step_drives(dt, inp, v_bus, pr)                  # 1.
        io = self._step_islanding(dt, inp, v_bus)                      # 2.
        go = self._step_grid(dt, inp, douts, io, prev, pr)             # 3.
        co, bo = self._step_battery_node(dt, inp, go, prev, pr)        # 4., 5.
        so = self._step_ship(dt, inp, douts)                           # 6.
        po = self._step_protection(dt, inp, bo, go, co, so)            # 7.
        self.t += dt
        out = self.out = PlantOut(self.t, bo, co, go, (douts[0], douts[1]), io, so, self.energy, inp.hotel_ac_w, po)
        return out

    def _step_drives(self, dt: float, inp: PlantIn, v_bus: float, pr) -> list:
        """1. The drives: machine currents with the bus voltage and shaft speed at the start of the step."""
        e = self.energy
        omega = self.ship.out.motor_speed_rad_s
        douts = []
        for k in (0, 1):
            di = self._din[k]
            di.id_ref = inp.id_ref[k]
            di.iq_ref = inp.iq_ref[k]
            di.enable = bool(inp.drive_enable[k]) and not pr.drive_trip[k] and not inp.drive_phase_fault[k]
            di.v_dc = v_bus
            di.omega_m = omega[k]
            d = self.drives[k].step(dt, di)
            douts.append(d)
            e.drive_dc[k] += d.p_dc * dt
            e.motor_shaft[k] += d.p_mech * dt
            e.drive_loss[k] += (d.p_copper + d.p_iron + d.p_inverter) * dt
            e.drive_stored[k] += d.p_stored * dt
        return douts

    def _step_islanding(self, dt: float, inp: PlantIn, v_bus: float) -> IslandingOut:
        """2. The hotel load through the islanding converter."""
        ii = self._iin
        ii.p_ac = inp.hotel_ac_w
        ii.v_bus = v_bus
        io = self.islanding.step(dt, ii)
        self.energy.hotel_ac += max(inp.hotel_ac_w, 0.0) * dt
        self.energy.islanding_loss += io.p_loss * dt
        return io

    def _step_grid(self, dt: float, inp: PlantIn, douts, io, prev: PlantOut, pr) -> DCGridOut:
        """3. The DC grid: the converters and the bus capacitor, with the battery voltage at the start."""
        e = self.energy
        gi = self._gin
        gi.enable = inp.conv_enable
        # converter i+1's injected fault (DCGrid: missing entries healthy); a protection trip stops them all
        gi.fault = (True,) * self.grid.n if pr.conv_trip else inp.conv_fault
        gi.v_set = inp.v_set
        gi.p_drive1, gi.p_drive2 = douts[0].p_dc, douts[1].p_dc
        gi.p_hotel_dc = io.p_dc
        gi.v_batt = prev.battery.v_term if prev.battery.contactor_closed else 0.0
        gi.i_lim_discharge = inp.i_lim_discharge
        gi.i_lim_charge = inp.i_lim_charge
        go = self.grid.step(dt, gi)
        e.converter_loss += go.p_loss * dt
        e.bus_stored += go.dW
        e.bus_unserved += go.p_unserved * dt
        e.bus_chopper += go.p_chopper * dt
        return go

    def _step_battery_node(self, dt: float, inp: PlantIn, go: DCGridOut, prev: PlantOut, pr):
        """4. The shore charger into the battery node (it carries the load while connected), 5. the battery
        with the net current. The node: battery + charger deliver exactly what the converters draw."""
        e = self.energy
        ci = self._cin
        ci.shore_connected = bool(inp.shore_connected)
        ci.contactor_req = bool(inp.charger_contactor_req) and not pr.charger_trip
        ci.i_ref = inp.charger_i_ref
        ci.v_limit = inp.charger_v_limit
        ci.i_load = go.i_batt_side
        pb = prev.battery
        ci.v_batt = pb.v_term
        ci.v_th = pb.v_oc - pb.v1 - pb.v2
        ci.r_th = pb.r0 if pb.contactor_closed else 0.0
        co = self.charger.step(dt, ci)
        bi = self._bin
        bi.current = go.i_batt_side - co.i_out
        bi.contactor_cmd = bool(inp.battery_contactor) and not pr.battery_trip
        e0_out, e0_loss = pb.energy_out_J, pb.energy_loss_J
        bo = self.battery.step(dt, bi)
        e.battery_out += bo.energy_out_J - e0_out
        e.battery_loss += bo.energy_loss_J - e0_loss
        e.charger_out += co.i_out * bo.v_term * dt
        return co, bo

    def _step_ship(self, dt: float, inp: PlantIn, douts) -> ShipOut:
        """6. The ship: thrusters, drivetrains and hull with the motor torques (a stuck azimuth servo holds
        the angle it had when it stuck)."""
        si = self._sin
        si.motor_torque = (douts[0].torque, douts[1].torque)
        az = inp.azimuth_ref_deg
        if inp.azimuth_stuck[0] or inp.azimuth_stuck[1]:
            az = list(az)
            for k in (0, 1):
                if inp.azimuth_stuck[k]:
                    if self._az_hold[k] is None:
                        self._az_hold[k] = self.ship.out.azimuth_deg[k]
                    az[k] = self._az_hold[k]
                else:
                    self._az_hold[k] = None
            az = (az[0], az[1])
        else:
            self._az_hold = [None, None]
        si.azimuth_ref_deg = az
        si.clutch = inp.clutch
        si.prescribed_speed = inp.prescribed_speed
        si.berth = inp.berth
        return self.ship.step(dt, si)

    def _step_protection(self, dt: float, inp: PlantIn, bo, go, co, so) -> ProtectionOut:
        """7. The physical protections (plant/protection.py), acting from the next step on."""
        pi = self._pin
        pi.v_batt, pi.i_batt, pi.batt_closed, pi.soc = bo.v_term, bo.current, bo.contactor_closed, bo.soc
        pi.v_bus = go.v_bus
        pi.speed_rpm = so.motor_speed_rpm
        pi.i_charger = co.i_out
        pi.charger_req = bool(inp.charger_contactor_req)
        return self.protection.step(dt, pi)

    def energy_residual(self) -> tuple[float, float]:
        """(residual J, reference J) of the electrical energy balance of the whole plant:
        battery + charger = drive DC inputs + hotel + islanding and converter losses + bus storage
        + unserved (negative) + chopper; and each drive: DC input = shaft + losses + stored."""
        e = self.energy
        src = e.battery_out + e.charger_out
        sink = (sum(e.drive_dc) + e.hotel_ac + e.islanding_loss + e.converter_loss + e.bus_stored
                - e.bus_unserved + e.bus_chopper)
        ref = max(abs(src), abs(sink), 1.0)
        return src - sink, ref
