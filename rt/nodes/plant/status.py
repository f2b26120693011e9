"""Status encoding: the signals of every message the plant node sends, one function per message name
(`STATUS`), as rt/telemetry derives its views on the receiving side. Frame IDs, scales and cycle times
stay in the DBC; the codec encodes the dicts.

Each function takes the plant node and reads its plant outputs (`plant.out`), inputs (`inp`), profile
sample (`sample`), command supervisor (`commands`), codec counters, fault counters, step count and step
timing. The rest-bus messages of the thesis DAQ are here too: the engines become the two motors, the
thruster messages the azimuth state, the electrical power the hotel load, the wind the scenario's.
"""
from __future__ import annotations

from rt.nodes.plant.commands import helm_signals, shore_signals, wrap180

PHASE_ENUM = {"berth": 0, "manoeuvring": 1, "transit": 2, "layover": 0}   # Vessel_Status.Phase VAL_
NM_TO_FTLB = 0.737562149


def _drive_status(j: int):
    cmd = f"Drv{j + 1}_Cmd"

    def f(n) -> dict:
        o = n.plant.out
        d, pr = o.drives[j], o.protection
        fault = bool(d.fault & 3) or (pr is not None and pr.drive_trip[j]) or bool(n.inp.drive_phase_fault[j])
        return {"Speed": o.ship.motor_speed_rpm[j], "Torque": d.torque, "Id": d.id, "Iq": d.iq, "Idc": d.i_dc,
                "Fault": int(fault), "CmdTimeout": int(n.commands.cmds[cmd].timed_out)}
    return f


def _dcbus(n) -> dict:
    g = n.plant.out.grid
    return {"Vdc": g.v_bus, "ConvPower": g.p_conv / 1e3, "ConvActive": g.n_active,
            "Conv1Mode": g.conv1.mode, "Conv2Mode": g.conv2.mode, "LoadPower": g.p_load / 1e3}


def _batt(n) -> dict:
    b = n.plant.out.battery
    return {"Vbatt": b.v_term, "Ibatt": b.current, "SOC": b.soc, "Temp": b.temp_c}


def _batt_limits(n) -> dict:
    o = n.plant.out
    b = o.battery
    return {"IChgMax": b.i_max_charge, "IDisMax": b.i_max_discharge, "VMax": b.v_max, "VMin": b.v_min,
            "ContactorState": 3 if (o.protection is not None and o.protection.battery_trip)
            else (2 if b.contactor_closed else 0)}


def _conv_status(j: int):
    def f(n) -> dict:
        g = n.plant.out.grid
        c = g.conv1 if j == 0 else g.conv2
        return {"Power": c.p_out / 1e3, "ILow": c.i_in, "Mode": c.mode}
    return f


def _chg(n) -> dict:
    o = n.plant.out
    ch = o.charger
    return {"ShoreConnected": int(ch.connected), "ContactorClosed": int(ch.contactor_closed),
            "Fault": int(ch.fault or (o.protection is not None and o.protection.charger_trip)),
            "Mode": n.commands.chg_mode, "IOut": ch.i_out, "VOut": ch.v_out, "ShorePower": ch.p_out / 1e3}


def _vessel(n) -> dict:
    sh = n.plant.out.ship
    return {"SpeedThroughWater": sh.u, "Heading": sh.heading_deg % 360.0, "PosNorth": sh.north,
            "PosEast": sh.east, "Phase": PHASE_ENUM.get(n.sample.phase, 3)}


def _thr(n) -> dict:
    sh, clutch = n.plant.out.ship, n.inp.clutch
    return {"Az1Act": wrap180(sh.azimuth_deg[0]), "Az2Act": wrap180(sh.azimuth_deg[1]),
            "Clutch1Engaged": int(clutch[0]), "Clutch2Engaged": int(clutch[1]),
            "Thrust1": sh.thrust[0] / 1e3, "Thrust2": sh.thrust[1] / 1e3}


def _hotel(n) -> dict:
    o = n.plant.out
    return {"AcLoad": o.hotel_ac_w / 1e3, "IslandIdc": o.islanding.i_dc}


def _timing(n) -> dict:
    """ExecMax: the maximum since the previous Plant_Timing frame (the run maximum is in the summary). In
    lockstep the frame carries no wall-clock figures (zeros), so that the bus traffic - and the recorded
    log - is deterministic; the measured timing is in the run summary."""
    ex = n.exec_time
    win = ex.take_window()
    if n.cfg.mode == "lockstep":
        return {"StepCount": n.k & 0xFFFFFF, "ExecLast": 0, "ExecMax": 0, "Overruns": 0}
    return {"StepCount": n.k & 0xFFFFFF, "ExecLast": ex.last_us, "ExecMax": max(win, ex.last_us),
            "Overruns": ex.overruns & 0xFFF}


def _plant_faults(n) -> dict:
    st = n.codec.stats
    return {"Timeouts": n.faults["timeouts"] & 0xFFF, "CrcErrors": st.bad_crc & 0xFFF,
            "CounterErrors": st.counter_errors & 0xFFF, "DlcErrors": st.wrong_dlc & 0xFFF,
            "UnknownIds": st.unknown_id & 0xFFF, "Spoofed": n.faults["spoofed"] & 0xF}


def _eng(j: int):
    p = f"Eng{j + 1}_"

    def f(n) -> dict:
        # DAQ percentages of the drive ratings: power of thesis Table 25/27, speed range of Table 25
        o, dp = n.plant.out, n.params.drive
        d = o.drives[j]
        return {p + "Speed": max(o.ship.motor_speed_rpm[j], 0.0),
                p + "Load": max(d.p_mech, 0.0) / float(dp.P_max) * 100.0,
                p + "Trq": max(d.torque, 0.0) * NM_TO_FTLB,
                p + "Throt": max(n.sample.speed_ref_rpm[j], 0.0) / float(dp.n_max_rpm) * 100.0}
    return f


def _thrust(j: int):
    def f(n) -> dict:
        # percentages of the motor speed range (thesis Table 25) and of the propeller speed (ch. 3.3.1.1)
        sh, s = n.plant.out.ship, n.sample
        return {"Thrst_Pos_Ref": s.azimuth_ref_deg[j] % 360.0, "Thrst_Pos_Act": sh.azimuth_deg[j] % 360.0,
                "Thrst_Per": max(s.speed_ref_rpm[j], 0.0) / float(n.params.drive.n_max_rpm) * 100.0,
                "Prop_Spd": abs(sh.prop_speed_rpm[j]) / float(n.params.drivetrain.n_prop_max_rpm) * 100.0,
                "Clutch_Ena": int(n.inp.clutch[j])}
    return f


STATUS = {
    "Drv1_Status": _drive_status(0), "Drv2_Status": _drive_status(1),
    "DcBus_Status": _dcbus, "Batt_Status": _batt, "Batt_Limits": _batt_limits,
    "Conv1_Status": _conv_status(0), "Conv2_Status": _conv_status(1),
    "Chg_Status": _chg, "Vessel_Status": _vessel, "Thr_Status": _thr, "Hotel_Status": _hotel,
    "Plant_Timing": _timing, "Plant_Faults": _plant_faults,
    # the built-in HELM node (sent unless HELM is external)
    "Helm_Cmd": lambda n: helm_signals(n.sample, n.commands.helm_override),
    "Helm_ShoreCmd": lambda n: shore_signals(n.sample, n.commands.helm_override),
    # rest-bus: the thesis DAQ messages
    "Eng1_Signals": _eng(0), "Eng2_Signals": _eng(1),
    "Thrust1_Signals": _thrust(0), "Thrust2_Signals": _thrust(1),
    "ElecPower_Signals": lambda n: {"Elec_Pwr_Act": n.plant.out.hotel_ac_w / 1e3},
    "Wind_Signals": lambda n: {"Wind_Spd_Act": 0.0, "Wind_Dir_Act": 0.0},    # calm (the scenario has no wind)
}
