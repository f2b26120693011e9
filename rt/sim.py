"""Offline runner: the plant and the built-in controllers in one process, as fast as the CPU allows.

The controllers run at the periods of their command messages in the DBC (Conv_Cmd, Chg_Cmd,
Drv1_Cmd/Drv2_Cmd cycle times) and see the plant outputs of the step they run on; their commands act
from that step on - the same causality as the lockstep bench (rt/lockstep.py), without the bus.
"""
from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from controllers.charge import ChargeController, ChargeIn
from controllers.drive import DriveController, DriveCtrlIn
from controllers.load_sharing import LoadSharingController, LoadSharingIn
from plant.klitsa import KlitsaPlant, PlantIn
from plant.params import load
from plant.profiles import load_profile
from rt.summary import PhaseAccumulator, build_summary

CHARGE_MODE_NAMES = {0: "OFF", 1: "CC", 2: "CV", 3: "COMPLETE", 4: "FAULT"}  # controllers/charge.py MODE_*

SERIES_COLUMNS = (
    "t_s", "phase", "speed_ref_rpm_1", "speed_ref_rpm_2", "speed_rpm_1", "speed_rpm_2", "torque_nm_1",
    "torque_nm_2", "p_shaft_kw_1", "p_shaft_kw_2", "p_dc_kw_1", "p_dc_kw_2", "azimuth_ref_deg_1",
    "azimuth_ref_deg_2", "azimuth_deg_1", "azimuth_deg_2", "ship_speed_m_s", "north_m", "east_m", "v_bus",
    "converters_active", "p_conv_kw", "soc", "v_batt", "i_batt", "charger_i_out", "charge_mode",
    "hotel_kw", "eff_motor_1", "eff_motor_2",
)


def controller_periods() -> dict[str, float]:
    """Controller periods [s] from the DBC cycle times of their command messages."""
    from rt import dbcutil
    db = dbcutil.default_database()
    return {"converter": dbcutil.cycle_time_s(db.get_message_by_name("Conv_Cmd")),
            "charger": dbcutil.cycle_time_s(db.get_message_by_name("Chg_Cmd")),
            "drive": dbcutil.cycle_time_s(db.get_message_by_name("Drv1_Cmd"))}


@dataclass
class SimResult:
    summary: dict
    series: dict
    wall_s: float
    steps: int


class OfflineSim:
    """Plant + controllers in-process. `dynamics`: 'prescribed' (the profile's speed drives the hull,
    the thesis' validation set), '1dof' or '3dof' (vessel dynamics)."""

    def __init__(self, profile: str = "LP1", *, dt: float = 0.01, dynamics: str = "prescribed",
                 damping: str = "revised", params=None, soc0: float = 1.0, record_every_s: float = 0.1):
        self.params = p = params or load("klitsa")
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        self.profile_name = self.profile.name
        self.dt = float(dt)
        self.dynamics = dynamics
        self.damping = damping
        self.plant = KlitsaPlant(p, dynamics=dynamics, damping=damping, soc0=soc0)
        self.conv_ctrl = LoadSharingController(p.ctrl_converter)
        self.chg_ctrl = ChargeController(p.ctrl_charge)
        self.drv_ctrl = (DriveController(p.ctrl_drive), DriveController(p.ctrl_drive))
        per = controller_periods()
        self._every = {k: max(1, int(round(v / self.dt))) for k, v in per.items()}
        self._cdt = {k: self._every[k] * self.dt for k in per}
        self.record_every = max(1, int(round(record_every_s / self.dt)))
        self.inp = PlantIn()
        self.acc = PhaseAccumulator()
        self._series = {c: [] for c in SERIES_COLUMNS}
        self._last_mode = None
        self._chg_out = None
        s0 = self.profile.sample(0.0)
        self.plant.reset_ship(motor_speed_rpm=s0.speed_ref_rpm, azimuth_deg=s0.azimuth_ref_deg,
                              clutch=s0.clutch, u=s0.surge_u_m_s)
        self.k = 0

    # -- controllers -------------------------------------------------------------------------------
    def _controllers(self, k: int, s, out) -> None:
        inp = self.inp
        b, g, c = out.battery, out.grid, out.charger
        if k % self._every["drive"] == 0:
            iq, idr, en = list(inp.iq_ref), list(inp.id_ref), list(inp.drive_enable)
            for j in (0, 1):
                ci = DriveCtrlIn(speed_ref_rpm=s.speed_ref_rpm[j], speed_rpm=out.ship.motor_speed_rpm[j],
                                 v_dc=g.v_bus, enable=True)
                co = self.drv_ctrl[j].step(self._cdt["drive"], ci)
                idr[j], iq[j], en[j] = co.id_ref, co.iq_ref, co.enable
            inp.id_ref, inp.iq_ref, inp.drive_enable = tuple(idr), tuple(iq), tuple(en)
        if k % self._every["charger"] == 0:
            co = self.chg_ctrl.step(self._cdt["charger"], ChargeIn(
                shore_connected=c.connected, request=s.charge_request > 0,
                charge_mode=s.charge_request if s.charge_request > 0 else 1, v_batt=b.v_term,
                i_batt=b.current, contactor_closed=c.contactor_closed, i_avail=c.i_avail))
            inp.charger_contactor_req, inp.charger_i_ref, inp.charger_v_limit = co.contactor_req, co.i_ref, co.v_limit
            self._chg_out = co
            if co.mode != self._last_mode:
                self.acc.charge_modes.append((round(out.t, 2), CHARGE_MODE_NAMES.get(co.mode, str(co.mode))))
                self._last_mode = co.mode
        if k % self._every["converter"] == 0:
            p_meas = out.drives[0].p_dc + out.drives[1].p_dc + out.islanding.p_dc
            lo = self.conv_ctrl.step(self._cdt["converter"], LoadSharingIn(
                p_meas=p_meas, v_batt=b.v_term, i_batt_max_discharge=b.i_max_discharge,
                i_batt_max_charge=b.i_max_charge, i_charger=c.i_out,
                fault1=g.conv1.mode == 3, fault2=g.conv2.mode == 3, run=True))
            self.acc.switches = lo.switch_count
            inp.conv_enable = (lo.enable1, lo.enable2)
            inp.v_set, inp.i_lim_discharge, inp.i_lim_charge = lo.v_set, lo.i_lim_discharge, lo.i_lim_charge

    # -- one step ----------------------------------------------------------------------------------
    def step(self) -> None:
        k = self.k
        dt = self.dt
        plant = self.plant
        out = plant.out
        s = self.profile.sample(k * dt)
        self._controllers(k, s, out)
        apply_scenario(self.inp, s)
        ocv0 = out.battery.energy_ocv_J
        o = plant.step(dt, self.inp)
        accumulate(self.acc, s.phase, dt, o, ocv0)
        if k % self.record_every == 0:
            self._record(s, o)
        self.k = k + 1

    def _record(self, s, o) -> None:
        d0, d1 = o.drives
        sh = o.ship
        row = (round(o.t, 4), s.phase, s.speed_ref_rpm[0], s.speed_ref_rpm[1], sh.motor_speed_rpm[0],
               sh.motor_speed_rpm[1], d0.torque, d1.torque, d0.p_mech / 1e3, d1.p_mech / 1e3, d0.p_dc / 1e3,
               d1.p_dc / 1e3, s.azimuth_ref_deg[0], s.azimuth_ref_deg[1], sh.azimuth_deg[0], sh.azimuth_deg[1],
               sh.u, sh.north, sh.east, o.grid.v_bus, o.grid.n_active, o.grid.p_conv / 1e3, o.battery.soc,
               o.battery.v_term, o.battery.current, o.charger.i_out,
               self._chg_out.mode if self._chg_out else 0, o.hotel_ac_w / 1e3, d0.efficiency, d1.efficiency)
        self.acc.v_bus.append(o.grid.v_bus)
        for c, v in zip(SERIES_COLUMNS, row):
            self._series[c].append(v)

    def run(self, t_end: float | None = None, *, progress: bool = True) -> SimResult:
        t_end = self.profile.duration if t_end is None else float(t_end)
        n = int(math.floor(t_end / self.dt + 1e-9))
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=round(t_end), unit="sim-s", desc=f"{self.profile_name} dt={self.dt*1e3:g}ms",
                       file=sys.stderr, dynamic_ncols=True, mininterval=0.5)
        t0 = time.perf_counter()
        chunk = max(1, int(round(10.0 / self.dt)))
        done = 0
        while done < n:
            m = min(chunk, n - done)
            for _ in range(m):
                self.step()
            done += m
            if bar is not None:
                bar.update(round(done * self.dt) - bar.n)
        wall = time.perf_counter() - t0
        if bar is not None:
            bar.close()
        resid, ref = self.plant.energy_residual()
        summary = build_summary(self.acc, profile=self.profile_name, dt=self.dt, damping=self.damping,
                                dynamics=self.dynamics, extra={
                                    "wall_time_s": round(wall, 2),
                                    "real_time_factor": round(t_end / wall, 1) if wall > 0 else None,
                                    "sim_time_s": round(n * self.dt, 3),
                                    "energy_balance_rel_error": resid / ref})
        return SimResult(summary, self._series, wall, n)


def apply_scenario(inp: PlantIn, s) -> None:
    """Put the scenario part of a profile sample (helm and environment) into the plant inputs."""
    inp.azimuth_ref_deg = s.azimuth_ref_deg
    inp.clutch = s.clutch
    inp.shore_connected = s.shore_connected
    inp.hotel_ac_w = s.hotel_kw * 1e3
    inp.prescribed_speed = s.surge_u_m_s
    inp.berth = s.berth


def accumulate(acc: PhaseAccumulator, phase: str, dt: float, o, ocv0: float) -> None:
    """Feed one plant step's outputs to the per-phase energy accumulator."""
    d0, d1 = o.drives
    acc.add(phase, dt, p_shaft=(d0.p_mech, d1.p_mech), p_dc=(d0.p_dc, d1.p_dc),
            p_batt=o.battery.p_terminal, p_ocv=(o.battery.energy_ocv_J - ocv0) / dt if dt > 0 else 0.0,
            p_conv_in=o.grid.p_batt_side, p_conv_out=o.grid.p_conv, p_hotel=o.hotel_ac_w,
            p_charge=o.charger.p_out, soc=o.battery.soc, v_bus=o.grid.v_bus)


def write_series(series: dict, path: str | Path) -> Path:
    path = Path(path)
    cols = list(series)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for row in zip(*(series[c] for c in cols)):
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in row])
    return path
