"""Offline runner: the plant and the built-in controllers in one process, as fast as the CPU allows.

The controllers run at the periods of their command messages in the DBC (Conv_Cmd, Chg_Cmd,
Drv1_Cmd/Drv2_Cmd cycle times) and see the plant outputs of the step they run on; their commands act
from that step on - the same causality as the lockstep bench (rt/timing/lockstep.py), without the bus.

Fast day (`fast=True`, `beips sim --fast`): the step policy is multirate in time. The plant and the
controllers take macro steps of `fast_dt` (default FAST_DT = 0.15 s) through the steady stretches, and
fall back to `dt` around every event of the profile (a change of phase, clutch, berth restraint, shore
connection, charge request or crossing: from the event on for FAST_REFINE_S), while the charge controller
closes or opens the charger contactors, and while a CC charge is within FAST_CC_BAND_V of its voltage
limit (so the cut-off or the switch to CV falls on the dt grid). Every component is the same model: the
machine current loops, the DC bus, the battery RC branches and the charger lag are advanced exactly for
any step (plant/pmsm.py, plant/dcbus.py, plant/battery.py, plant/charger.py), the shaft and hull are
semi-implicit; the controllers run when their DBC period is due and integrate over the time since their
last run. Steps are counted in ticks of `dt`, so phase edges and records stay on the same grid. What
bounds the macro step is the explicit coupling of the drive speed loop (controllers/drive.py,
kp h / J_design) with the shaft: LP1 matches the 10 ms run to 2e-4 up to 0.2 s, loses 4 % of the
manoeuvring energy at 0.25 s and diverges at 0.3 s; 0.15 s keeps a margin of 1.7 to that edge.
tools/bench.py row `day_fast` measures the day both ways with their per-crossing differences
(docs/fast-day.md); tests/unit/rt/test_offline_fast.py checks a short stretch.
"""
from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path

from controllers.charge import CHARGE_FULL, CHARGE_RAPID, MODE_NAMES, ST_CC, ST_CV, ST_CLOSING, ST_OPENING, ChargeController
from controllers.drive import DriveController
from controllers.load_sharing import LoadSharingController
from plant.hull import DEFAULT_DYNAMICS
from plant.klitsa import KlitsaPlant, PlantIn
from rt.base.params import resolve
from plant.profiles import load_profile
from rt.base.progress import progress as _progress
from rt.contract import wiring
from rt.summary.accounting import PhaseAccumulator, accumulate, build_summary

CHARGE_CHOICES = {"profile": None, "rapid": CHARGE_RAPID, "full": CHARGE_FULL}   # OfflineSim(charge=...)
FAST_DT = 0.15         # s, macro step of the fast policy (fast=True) through steady stretches
FAST_REFINE_S = 2.0    # s at dt after each profile event (discrete column or phase change)
FAST_CC_BAND_V = 1.0   # V: dt steps while a CC charge is this close to its voltage limit (the cut-off / CV switch)
_EVENT_COLUMNS = ("clutch_1", "clutch_2", "berth_restraint", "shore_connected", "charge_request", "crossing")

SERIES_COLUMNS = (
    "t_s", "phase", "speed_ref_rpm_1", "speed_ref_rpm_2", "speed_rpm_1", "speed_rpm_2", "torque_nm_1",
    "torque_nm_2", "p_shaft_kw_1", "p_shaft_kw_2", "p_dc_kw_1", "p_dc_kw_2", "azimuth_ref_deg_1",
    "azimuth_ref_deg_2", "azimuth_deg_1", "azimuth_deg_2", "ship_speed_m_s", "north_m", "east_m", "v_bus",
    "converters_active", "p_conv_kw", "soc", "v_batt", "i_batt", "charger_i_out", "charge_mode",
    "hotel_kw", "eff_motor_1", "eff_motor_2",
)


def controller_periods() -> dict[str, float]:
    """Controller periods [s] from the DBC cycle times of their command messages."""
    from rt.frames import database
    db = database.default_database()
    return {"converter": database.cycle_time_s(db.get_message_by_name("Conv_Cmd")),
            "charger": database.cycle_time_s(db.get_message_by_name("Chg_Cmd")),
            "drive": database.cycle_time_s(db.get_message_by_name("Drv1_Cmd"))}


class RunTally:
    """Integrals of every plant step a study needs besides the summary's accounting (rt.summary): battery
    discharge energy per crossing, time with the charger delivering current, converter |power| - exact
    for any step policy (fast or not) and any record interval."""
    __slots__ = ("discharge_J", "charging_s", "conv_abs_J", "time_s")

    def __init__(self):
        self.discharge_J: dict = {}      # crossing -> battery terminal energy while discharging [J]
        self.charging_s = 0.0            # time with charger output current > 0 [s]
        self.conv_abs_J = 0.0            # integral of |converter bus-side power| [J]
        self.time_s = 0.0

    def add(self, dt: float, o, crossing) -> None:
        p = o.battery.p_terminal
        if p > 0.0:
            d = self.discharge_J
            d[crossing] = d.get(crossing, 0.0) + p * dt
        if o.charger.i_out > 0.0:
            self.charging_s += dt
        pc = o.grid.p_conv
        self.conv_abs_J += (pc if pc > 0.0 else -pc) * dt
        self.time_s += dt

    def as_dict(self) -> dict:
        return {"battery_discharge_kwh": {str(int(c)): round(v / 3.6e6, 6) for c, v in sorted(self.discharge_J.items())},
                "charging_s": round(self.charging_s, 3), "converter_abs_energy_kwh": round(self.conv_abs_J / 3.6e6, 6),
                "time_s": round(self.time_s, 3)}


@dataclass
class SimResult:
    summary: dict
    series: dict
    wall_s: float
    steps: int


class OfflineSim:
    """Plant + controllers in-process. `dynamics`: 'prescribed' (the profile's speed drives the hull,
    the thesis' validation set), '1dof' or '3dof' (vessel dynamics). `charge`: 'profile' (the profile's
    charge_request column: 1 rapid, 2 full), or 'rapid' / 'full' for every berth charge of the run.
    `fast`: the multirate step policy of the module docstring (macro step `fast_dt`, `dt` around events);
    `step()` then takes one policy step (dt or fast_dt) - `run()` is the way to drive it."""

    def __init__(self, profile: str = "LP1", *, dt: float = 0.01, dynamics: str = DEFAULT_DYNAMICS,
                 damping: str = "revised", params=None, soc0: float = 1.0, record_every_s: float = 0.1,
                 charge: str = "profile", fast: bool = False, fast_dt: float = FAST_DT):
        if charge not in CHARGE_CHOICES:
            raise ValueError(f"charge '{charge}' unknown; choose one of {', '.join(CHARGE_CHOICES)}")
        self.charge_override = CHARGE_CHOICES[charge]
        self.params = p = params if params is not None and not isinstance(params, str) else resolve(params)
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        self.profile_name = self.profile.name
        self.dt = float(dt)
        self.dynamics = dynamics
        self.damping = damping
        self.plant = KlitsaPlant(p, dynamics=dynamics, damping=damping, soc0=soc0)
        self.conv_ctrl = LoadSharingController(p.ctrl_converter, n_converters=self.plant.grid.n)
        self.chg_ctrl = ChargeController(p.ctrl_charge, p.battery)
        self.drv_ctrl = (DriveController(p.ctrl_drive), DriveController(p.ctrl_drive))
        per = controller_periods()
        self._every = {k: max(1, int(round(v / self.dt))) for k, v in per.items()}
        self._cdt = {k: self._every[k] * self.dt for k in per}
        self.record_every = max(1, int(round(record_every_s / self.dt)))
        self.inp = PlantIn()
        # the contract of each controller (rt/contract/wiring.py): plant outputs -> controller -> plant inputs
        self._w_drv = (wiring.drive(1), wiring.drive(2))
        self._drv_to_plant = wiring.to_plant_of(self._w_drv)                # both drives' commands at once
        self._w_conv = wiring.converter(self.plant.grid.n)
        self._w_chg = wiring.charger()
        self._dci = tuple(w.make_input(**w.fixed) for w in self._w_drv)     # refilled every step
        self.acc = PhaseAccumulator()
        self.tally = RunTally()
        self._series = {c: [] for c in SERIES_COLUMNS}
        self._last_mode = None
        self._last_state = None
        self._chg_out = None
        self.charge_ends = []          # how each CC/CV charge ended (summary 'charge_ends')
        s0 = self.profile.sample(0.0)
        self.plant.reset_ship(motor_speed_rpm=s0.speed_ref_rpm, azimuth_deg=s0.azimuth_ref_deg,
                              clutch=s0.clutch, u=s0.surge_u_m_s, berth=s0.berth)
        self.k = 0                     # steps taken (ticks of dt)
        self.fast = bool(fast)
        self.plant.prepare(self.dt)
        self.steps = 0                 # plant steps taken (= k unless fast)
        self._due = {k: 0 for k in per}
        self._last = {k: None for k in per}
        if self.fast:
            self.fast_m = max(1, int(round(float(fast_dt) / self.dt)))     # ticks per macro step
            self.fast_dt = self.fast_m * self.dt
            self.plant.prepare(self.fast_dt)
            self._refine_until = self._event_ticks()
            self._ev_i = 0
        self._n_end = 1 << 62          # tick count run() stops at (the fast policy does not step past it)

    def _event_ticks(self) -> list[tuple[int, int]]:
        """Tick windows [start, end) refined to dt: FAST_REFINE_S from each profile event on."""
        prof = self.profile
        cols = [prof.columns[c] for c in _EVENT_COLUMNS if c in prof.columns]
        n_ref = int(round(FAST_REFINE_S / self.dt))
        out = []
        for i in range(1, len(prof.t)):
            if prof.phase[i] != prof.phase[i - 1] or any(c[i] != c[i - 1] for c in cols):
                k0 = int(math.floor((prof.t[i] - prof.t[0]) / self.dt + 1e-9))
                k0 -= k0 % self.fast_m                      # window starts on the macro grid
                k1 = k0 + n_ref
                k1 += (-k1) % self.fast_m
                if out and k0 <= out[-1][1]:
                    out[-1] = (out[-1][0], max(out[-1][1], k1))
                else:
                    out.append((k0, k1))
        return out

    def _fast_ticks(self) -> int:
        """Ticks of the next step of the fast policy: dt inside an event window, while the charge controller
        is closing the contactors or in CV, or off the macro grid; else fast_dt."""
        k, m = self.k, self.fast_m
        if k % m:
            return 1
        ev = self._refine_until
        i = self._ev_i
        while i < len(ev) and ev[i][1] <= k:
            i += 1
        self._ev_i = i
        if i < len(ev) and ev[i][0] <= k:
            return 1
        if k + m > self._n_end:
            return 1
        st = self._last_state
        if st == ST_CLOSING or st == ST_OPENING:
            return 1
        if st == ST_CC and self.plant.out.battery.v_term > self.chg_ctrl.v_limit - FAST_CC_BAND_V:
            return 1
        return m

    # -- controllers -------------------------------------------------------------------------------
    def _due_dt(self, name: str, k: int) -> float:
        """Controller step [s] if `name` is due at tick k (its DBC period has passed), else 0. It integrates
        over the time since its last run (= its period at a fixed dt; more after a macro step). Between
        macro steps it runs on the ticks of its period grid, the ticks it runs on at a fixed dt."""
        if k < self._due[name]:
            return 0.0
        last = self._last[name]
        self._last[name] = k
        e = self._every[name]
        self._due[name] = k + e - k % e                 # next tick on the period grid (as at a fixed dt)
        return self._cdt[name] if last is None else (k - last) * self.dt

    def _controllers(self, k: int, s, out) -> None:
        """Each controller due at tick k: its input from the plant outputs and the profile, its commands
        into the plant inputs - by its contract (rt/contract/wiring.py), as the bus nodes do."""
        inp = self.inp
        cdt = self._due_dt("drive", k)
        if cdt:
            (c1, c2), (w1, w2), (i1, i2) = self.drv_ctrl, self._w_drv, self._dci
            self._drv_to_plant(inp, c1.step(cdt, w1.from_plant(out, s, i1)), c2.step(cdt, w2.from_plant(out, s, i2)))
        cdt = self._due_dt("charger", k)
        if cdt:
            w = self._w_chg
            ci = w.from_plant(out, s)
            if self.charge_override:                   # `charge=`: as a helm override of ChargeModeReq
                ci.charge_mode = self.charge_override
            co = self.chg_ctrl.step(cdt, ci)
            w.to_plant(inp, co)
            self._chg_out = co
            if co.mode != self._last_mode:
                self.acc.charge_modes.append((round(out.t, 2), MODE_NAMES.get(co.mode, str(co.mode))))
                self._last_mode = co.mode
            if self._last_state in (ST_CC, ST_CV) and co.state not in (ST_CC, ST_CV):
                self._charge_end(out, co, s.charge_request)
            self._last_state = co.state
        cdt = self._due_dt("converter", k)
        if cdt:
            lo = self.conv_ctrl.step(cdt, self._w_conv.from_plant(out, s))
            self.acc.switches = lo.switch_count
            self._w_conv.to_plant(inp, lo)

    def _charge_end(self, out, co, req) -> None:
        """Record how a charge left CC/CV: thesis ch. 5.2.4 end criteria or the end of the berth."""
        last = "CV" if self._last_state == ST_CV else "CC"
        if co.fault:
            kind, why = "fault", "fault"
        elif co.charge_complete:
            kind, why = "complete", f"complete: |I| < {self.chg_ctrl.i_cutoff:g} A in CV (full charge, ch. 5.2.4)"
        elif req > 0:
            kind, why = "cut_off", f"cut-off at {self.chg_ctrl.v_limit:g} V (rapid charge, ch. 5.2.4)"
        else:
            kind, why = "withdrawn", "request withdrawn (shore connection ends with the berth)"
        b = out.battery
        self.charge_ends.append({"t_s": round(out.t, 2), "from": last, "end": why, "kind": kind,
                                 "charge_current_A": round(-b.current, 1), "soc": round(b.soc, 5)})

    # -- one step ----------------------------------------------------------------------------------
    def step(self) -> None:
        """One plant step: dt, or with `fast` the policy's step (dt or fast_dt)."""
        k = self.k
        m = self._fast_ticks() if self.fast else 1
        dt = self.dt if m == 1 else self.fast_dt
        plant = self.plant
        out = plant.out
        s = self.profile.sample(k * self.dt)
        self._controllers(k, s, out)
        apply_scenario(self.inp, s)
        ocv0 = out.battery.energy_ocv_J
        o = plant.step(dt, self.inp)
        accumulate(self.acc, s.phase, dt, o, ocv0, s.crossing)
        self.tally.add(dt, o, s.crossing)
        if (-k) % self.record_every < m:              # a record tick lies in [k, k + m)
            self._record(s, o)
        self.k = k + m
        self.steps += 1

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
        k_start, s_start = self.k, self.steps
        self._n_end = n
        bar = _progress(t_end, desc=f"{self.profile_name} dt={self.dt*1e3:g}ms", enabled=progress)
        t0 = time.perf_counter()
        chunk = max(1, int(round(10.0 / self.dt)))
        if self.fast:
            chunk = max(1, chunk // self.fast_m)
        step = self.step
        while self.k < n:
            for _ in range(chunk):
                step()
                if self.k >= n:
                    break
            bar.to((self.k - k_start) * self.dt)
        wall = time.perf_counter() - t0
        bar.close()
        return SimResult(self.summary(wall), self._series, wall, self.steps - s_start)

    def summary(self, wall: float = 0.0) -> dict:
        """The run summary of the steps taken so far (rt.summary.accounting.build_summary + runner extras)."""
        resid, ref = self.plant.energy_residual()
        o = self.plant.out
        pr = o.protection
        t_sim = self.k * self.dt
        return build_summary(self.acc, profile=self.profile_name, dt=self.dt, damping=self.damping,
                             dynamics=self.dynamics, profile_phase_s=self.profile.phase_durations(), extra={
                                 "wall_time_s": round(wall, 2),
                                 "params": {"set": self.params.name, "changed": dict(self.params.changes),
                                            "overlay": None if self.params.overlay_path is None
                                            else str(self.params.overlay_path)},
                                 "real_time_factor": round(t_sim / wall, 1) if wall > 0 else None,
                                 "sim_time_s": round(t_sim, 3),
                                 "energy_balance_rel_error": resid / ref,
                                 "step_policy": {"fast": self.fast, "dt_s": self.dt,
                                                 "fast_dt_s": self.fast_dt if self.fast else None,
                                                 "plant_steps": self.steps},
                                 "charge_ends": self.charge_ends,
                                 "tally": self.tally.as_dict(),
                                 "protection": {"trips": dict(pr.trips), "causes": list(pr.causes[-10:]),
                                                "battery_soc_clamps": o.battery.soc_clamps}})


def apply_scenario(inp: PlantIn, s) -> None:
    """Put the scenario part of a profile sample (helm and environment) into the plant inputs."""
    inp.azimuth_ref_deg = s.azimuth_ref_deg
    inp.clutch = s.clutch
    inp.shore_connected = s.shore_connected
    inp.hotel_ac_w = s.hotel_kw * 1e3
    inp.prescribed_speed = s.surge_u_m_s
    inp.berth = s.berth


def write_series(series: dict, path: str | Path) -> Path:
    path = Path(path)
    cols = list(series)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for row in zip(*(series[c] for c in cols)):
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in row])
    return path
