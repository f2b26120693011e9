"""Default Rerun blueprint for the telemetry node: one screen for a powertrain engineer, raw CAN, timing.

Tab "Powertrain" (3 x 4 grid of views, left to right, top to bottom):
    power flow [kW]   | battery V / I    | SOC & temperature | DC bus V, ref, converters active
    drive speed & ref | drive torque     | d/q currents+refs | thruster azimuth ref vs act
    vessel track (2D) | vessel speed     | plant timing      | faults & events (text log)
Tab "Raw CAN": one time series view per message of the DBC files (`/can/<Message>`).
Tab "Where the time goes": per node the share of its wall time per kind, and CPU s per simulated minute.

The time panel starts on the `sim_time` timeline.
"""
from __future__ import annotations

#: entity paths the powertrain tab shows (the telemetry node logs all of them)
POWER = ("battery", "conv1", "conv2", "drive1", "drive2", "hotel", "charger", "losses")


def _time_use_tab(rrb, ts):
    """Where each node's time goes (rt/telemetry/timing.py): per node the share of its wall time per kind,
    and every node's CPU seconds per simulated minute."""
    from rt.contract import registry
    from rt.telemetry.timing import OWN_NAME
    nodes = ["PLANT", *(s.node for s in registry.builtin()), OWN_NAME]
    views = [rrb.TimeSeriesView(name=f"{n}: share of wall time", origin=f"/timing/{n}/share") for n in nodes]
    views.append(ts("CPU s per simulated minute", *(f"/timing/{n}/cpu_s_per_sim_min" for n in nodes)))
    return rrb.Grid(*views, grid_columns=4, name="Where the time goes")


def default_blueprint(db=None, *, raw_can: bool = True):
    """The blueprint (rerun.blueprint.Blueprint). `db`: cantools database for the raw CAN tab."""
    import rerun.blueprint as rrb

    everything = rrb.VisibleTimeRange(
        "sim_time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())
    everything_wall = rrb.VisibleTimeRange(
        "wall_time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())

    def ts(name, *paths, origin="/"):
        return rrb.TimeSeriesView(name=name, origin=origin, contents=[f"+ {p}" for p in paths])

    power = ts("Power flow [kW]", *(f"/power/{p}" for p in POWER))
    battery = ts("Battery V / I", "/battery/voltage", "/battery/current")
    soc = ts("SOC [%] / temperature [degC]", "/battery/soc", "/battery/temperature")
    dcbus = ts("DC bus", "/dcbus/voltage", "/dcbus/voltage_ref", "/dcbus/converters_active")
    speed = ts("Drive speed [rpm]", "/drive1/speed_rpm", "/drive2/speed_rpm", "/drive1/speed_ref_rpm",
               "/drive2/speed_ref_rpm")
    torque = ts("Drive torque [Nm]", "/drive1/torque", "/drive2/torque")
    dq = ts("d/q currents [A]", "/drive1/id", "/drive1/iq", "/drive2/id", "/drive2/iq",
            "/drive1/id_ref", "/drive1/iq_ref", "/drive2/id_ref", "/drive2/iq_ref")
    azimuth = ts("Thruster azimuth [deg]", "/thruster1/azimuth_ref", "/thruster1/azimuth_act",
                 "/thruster2/azimuth_ref", "/thruster2/azimuth_act")
    track = rrb.Spatial2DView(name="Track (x east, y north) [m]", origin="/vessel",
                              contents=["+ /vessel/track", "+ /vessel/position"],
                              time_ranges=[everything, everything_wall])
    vessel = ts("Vessel speed [m/s] / phase / thrust [kN]", "/vessel/speed", "/vessel/phase",
                "/thruster1/thrust", "/thruster2/thrust")
    timing = ts("Plant timing", "/timing/exec_last_us", "/timing/exec_max_us", "/timing/overruns",
                "/timing/lag_ms")
    faults = rrb.TextLogView(name="Faults & events", origin="/log")

    overview = rrb.Grid(power, battery, soc, dcbus, speed, torque, dq, azimuth, track, vessel, timing,
                        faults, grid_columns=4, name="Powertrain")
    tabs = [overview]
    if raw_can:
        if db is None:
            from rt.frames.database import default_database
            db = default_database()
        views = [rrb.TimeSeriesView(name=m.name, origin=f"/can/{m.name}")
                 for m in sorted(db.messages, key=lambda m: m.frame_id)]
        views.append(ts("Node stats", "/stats/frames", "/stats/decoded", "/stats/errors"))
        tabs.append(rrb.Grid(*views, grid_columns=6, name="Raw CAN"))
    tabs.append(_time_use_tab(rrb, ts))
    root = rrb.Tabs(*tabs, active_tab=0) if len(tabs) > 1 else overview
    return rrb.Blueprint(
        root,
        rrb.TimePanel(timeline="sim_time"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_views=False,
        auto_layout=False,
    )
