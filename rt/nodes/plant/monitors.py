"""Plant-side monitors, run after every physics step:
  * protection trips (plant/protection.py): counted into the node's `faults["protection_trips"]`, each
    trip or recovery cause into its fault log;
  * a stuck azimuth servo: the azimuth error exceeds `az_stuck_deg` and the thruster has not moved for
    `az_stuck_s` (counted in `faults["azimuth_stuck"]`, flagged until it follows again).
"""
from __future__ import annotations

from dataclasses import dataclass

from rt.nodes.plant.commands import wrap180

FAULT_LOG_MAX = 5000        # protection causes beyond this many fault-log entries are only counted


@dataclass(slots=True)
class _Servo:
    last: float | None = None      # the azimuth at the previous step [deg]
    still_s: float = 0.0           # how long it has not moved with an error over the threshold
    stuck: bool = False


class PlantMonitors:
    def __init__(self, cfg, *, faults: dict, log: list):
        self.cfg = cfg
        self.faults = faults
        self.log = log
        self.faults.update({"azimuth_stuck": 0, "protection_trips": 0})
        self._servo = (_Servo(), _Servo())
        self._trips_seen = 0
        self._causes_seen = 0

    def check(self, t: float, out, azimuth_ref_deg) -> None:
        """After the step to sim time t: `out` the plant outputs, `azimuth_ref_deg` the references."""
        self._protection(out.protection)
        self._azimuth(t, out.ship.azimuth_deg, azimuth_ref_deg)

    def _protection(self, pr) -> None:
        if pr is None:
            return
        n = sum(pr.trips.values())
        if n != self._trips_seen:
            self.faults["protection_trips"] += n - self._trips_seen
            self._trips_seen = n
        new = pr.n_causes - self._causes_seen
        if new > 0:
            for tt, text in pr.causes[-min(new, len(pr.causes)):]:
                if len(self.log) < FAULT_LOG_MAX:
                    self.log.append(f"t={tt:.2f} protection: {text}")
            self._causes_seen = pr.n_causes

    def _azimuth(self, t: float, az_act, az_ref) -> None:
        cfg = self.cfg
        for j, m in enumerate(self._servo):
            err = abs(wrap180(az_ref[j] - az_act[j]))
            moving = m.last is not None and abs(wrap180(az_act[j] - m.last)) > 1e-6
            m.last = az_act[j]
            m.still_s = m.still_s + cfg.dt if (err > cfg.az_stuck_deg and not moving) else 0.0
            if m.still_s >= cfg.az_stuck_s and not m.stuck:
                m.stuck = True
                self.faults["azimuth_stuck"] += 1
                self.log.append(f"t={t:.2f} thruster {j + 1} azimuth stuck at {az_act[j]:.1f} deg "
                                f"(reference {az_ref[j]:.1f} deg)")
            elif m.still_s == 0.0 and m.stuck and err <= cfg.az_stuck_deg:
                m.stuck = False
                self.log.append(f"t={t:.2f} thruster {j + 1} azimuth following again")

    def azimuth_stuck_flags(self) -> tuple[bool, bool]:
        return (self._servo[0].stuck, self._servo[1].stuck)


def protection_summary(pr) -> dict:
    """The protection state for the run summary (plant/protection.py ProtectionOut; {} without one)."""
    if pr is None:
        return {}
    return {"trips": dict(pr.trips), "battery_open": pr.battery_trip, "converters_tripped": pr.conv_trip,
            "drives_tripped": list(pr.drive_trip), "charger_tripped": pr.charger_trip}
