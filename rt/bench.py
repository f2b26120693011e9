"""A pytest-facing test API for the bench.

The plant runs in the test's own process (so the test can step it, stop on a condition, override the helm
and read every frame), the built-in controllers run as separate OS processes on the bus, exactly as in
`beips run`; a test may swap a built-in controller for its own controller object (run in-process on its
own bus connection) or leave a node to an external ECU.

    from rt.bench import Bench
    with Bench(profile="LP1", soc0=0.9) as bench:           # lockstep over a private Zenoh bench
        bench.run_until(60.0)                                # sim seconds
        bench.override_helm(Drv1SpeedRef=900, Drv2SpeedRef=900)
        bench.run_until(condition=lambda b: b.plant.out.ship.motor_speed_rpm[0] > 880, timeout_s=120)
        t, v = bench.signal("DcBus_Status", "Vdc")           # decoded from the frames on the bus
        assert abs(v[t > 5] - 750).max() < 15
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from rt import lockstep
from rt.busurl import open_bus
from rt.launcher import CONTROLLER_ARGS, bus_urls
from rt.plant_node import PlantNode, PlantNodeConfig
from rt.procs import Supervisor, beips_argv, describe_exit

ADAPTERS = {"CONV_CTRL": ("ConverterAdapter", {}), "CHG_CTRL": ("ChargerAdapter", {}),
            "DRV1_CTRL": ("DriveAdapter", {"drive": 1}), "DRV2_CTRL": ("DriveAdapter", {"drive": 2})}


class Bench:
    def __init__(self, profile: str = "LP1", *, mode: str = "lockstep", bus: str | None = None,
                 external: tuple = (), controllers: dict | None = None, dt: float = 0.01, soc0: float = 1.0,
                 record_dir: str | Path | None = None, ack_timeout_s: float = 20.0, speed: float = 1.0,
                 dynamics: str = "prescribed", damping: str = "revised"):
        self.swapped = dict(controllers or {})
        unknown = set(self.swapped) - set(ADAPTERS)
        if unknown:
            raise ValueError(f"cannot swap {sorted(unknown)}; controller nodes are {sorted(ADAPTERS)}")
        self.external = tuple(external)
        self.plant_url, self.node_url = bus_urls(bus)
        self.cfg = PlantNodeConfig(profile=profile, dt=dt, mode=mode, speed=speed, external=self.external,
                                   dynamics=dynamics, damping=damping, soc0=soc0, ack_timeout_s=ack_timeout_s,
                                   record_dir=str(record_dir) if record_dir else None, progress=False)
        self.sup = Supervisor()
        self.frames: list[tuple[float, object]] = []
        self._threads: list[threading.Thread] = []
        self._nodes = []
        self.bus = None
        self.plant: PlantNode | None = None
        self._db = None

    # -- life cycle ----------------------------------------------------------------------------------
    def start(self) -> "Bench":
        self.bus = open_bus(self.plant_url)
        self.plant = PlantNode(self.bus, self.cfg)
        self.plant.tap = lambda t, m: self.frames.append((t, m))
        for node, a in CONTROLLER_ARGS.items():
            if node in self.external:
                continue
            if node in self.swapped:
                self._start_inprocess(node, self.swapped[node])
            else:
                self.sup.start(node, beips_argv("ctrl", *a, "--bus", self.node_url, "--mode", self.cfg.mode,
                                                "--speed", str(self.cfg.speed), "--quiet", "--start-timeout", "120"))
        return self

    def _start_inprocess(self, node: str, controller) -> None:
        from rt import ctrl_node, dbcutil
        cls_name, kw = ADAPTERS[node]
        adapter = getattr(ctrl_node, cls_name)(controller, dbcutil.default_database(), **kw)
        bus = open_bus(self.node_url)
        cn = ctrl_node.ControllerNode(adapter, bus)
        self._nodes.append((cn, bus))
        th = threading.Thread(target=cn.run_lockstep, kwargs={"idle_timeout": 60.0, "start_timeout": 120.0},
                              name=f"bench-{node}", daemon=True)
        th.start()
        self._threads.append(th)

    def stop(self) -> dict:
        """Stop everything; returns the plant summary."""
        summary = self.plant.summary() if self.plant else {}
        self.sup.stop_all()
        for cn, _ in self._nodes:
            cn.stop()
        for th in self._threads:
            th.join(5.0)
        for _, bus in self._nodes:
            bus.shutdown()
        if self.plant:
            self.plant.close()
        if self.bus:
            self.bus.shutdown()
            self.bus = None
        return summary

    def __enter__(self) -> "Bench":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- running -------------------------------------------------------------------------------------
    def run_until(self, t: float | None = None, *, condition=None, timeout_s: float | None = None) -> float:
        """Advance to sim time `t`, or until `condition(bench)` is true (checked every step), or until
        `timeout_s` of wall time. Raises if a controller process died. Returns the sim time reached."""
        t_end = t if t is not None else self.plant.profile.duration
        deadline = None if timeout_s is None else time.monotonic() + timeout_s

        def cond():
            if condition is not None and condition(self):
                return True
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"bench: condition not met within {timeout_s} s (sim time {self.plant.t:.2f} s)")
            for p in self.sup.poll():
                raise RuntimeError(f"bench: controller {p.name} died ({describe_exit(p.returncode)})")
            return False
        self.plant.run(until=t_end, condition=cond)
        return self.plant.t

    def override_helm(self, **signals) -> None:
        """Override Helm_Cmd / Helm_ShoreCmd signals (e.g. Drv1SpeedRef=900, ShoreConnReq=1) from now on;
        `override_helm()` with no arguments returns to the profile."""
        if not signals:
            self.plant.helm_override.clear()
        self.plant.helm_override.update(signals)

    # -- reading -------------------------------------------------------------------------------------
    def signal(self, message: str, signal: str) -> tuple[np.ndarray, np.ndarray]:
        """(sim time, value) arrays of one signal, decoded from every frame of `message` seen so far."""
        if self._db is None:
            from rt import dbcutil
            self._db = dbcutil.default_database()
        m = self._db.get_message_by_name(message)
        ts, vs = [], []
        for t, f in self.frames:
            if f.arbitration_id == m.frame_id and not f.is_extended_id:
                try:
                    d = m.decode(bytes(f.data), decode_choices=False)
                except Exception:  # noqa: BLE001 - malformed frames are the codec's business
                    continue
                ts.append(t)
                vs.append(float(d[signal]))
        return np.asarray(ts), np.asarray(vs)

    @property
    def t(self) -> float:
        return self.plant.t

    def summary(self) -> dict:
        return self.plant.summary()


def lockstep_nodes() -> tuple[str, ...]:
    return lockstep.CONTROLLER_NODES
