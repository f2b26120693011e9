"""Shared fixtures: a short stitched load profile. The `bench` fixture is the installed pytest plugin
`beips` (rt/bench/pytest_plugin.py)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("CI", "true")   # rerun analytics off

from hypothesis import settings  # noqa: E402

# inside tools/vcan-vm (TCG emulation, ~20x slower) hypothesis' per-example deadline is meaningless
settings.register_profile("vcan-vm", deadline=None)
if os.environ.get("VCAN_VM") == "1":
    settings.load_profile("vcan-vm")


def pytest_addoption(parser):
    parser.addoption("--run-long", action="store_true",
                     help="also run the tests marked long (whole-crossing scenarios, minutes each; make test-long)")


LANES = ("unit", "integration")           # a test's directory under tests/ is its lane (its marker)


def pytest_collection_modifyitems(config, items):
    """Markers from where a test lives: tests/unit -> unit, tests/integration -> integration; a SocketCAN
    test (marker socketcan, or the VM's own test) -> vm. The long scenarios are skipped unless --run-long."""
    root = Path(__file__).resolve().parent
    for item in items:
        try:
            lane = Path(str(item.fspath)).resolve().relative_to(root).parts[0]
        except ValueError:
            lane = None
        if lane in LANES:
            item.add_marker(getattr(pytest.mark, lane))
        if "socketcan" in item.keywords or Path(str(item.fspath)).name == "test_vcan_vm.py":
            item.add_marker(pytest.mark.vm)
    if config.getoption("--run-long"):
        return
    skip = pytest.mark.skip(reason="a long scenario: run with --run-long (make test-long)")
    for item in items:
        if "long" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(autouse=True)
def _unit_processes_are_marked(request, monkeypatch):
    """The unit lane runs in this process: a test under tests/unit that starts a process (a `beips` command
    line, a node, a router) is marked `subprocess` so that `make test-fast` can leave it out; an unmarked
    one that tries fails here."""
    if "unit" not in request.keywords or request.node.get_closest_marker("subprocess") is not None:
        return
    import subprocess

    def refuse(self, *args, **kwargs):
        raise AssertionError(f"{request.node.nodeid} starts a process: mark it @pytest.mark.subprocess")
    monkeypatch.setattr(subprocess.Popen, "__init__", refuse)


def write_short_profile(path: Path, segments=((0.0, 160.0), (1560.0, 1760.0))) -> Path:
    """A short profile stitched from LP1, sampled every second: the ramp-up into transit (the second
    converter cuts in at about 71 s and out at about 138 s) and the end of manoeuvring with the berth
    rapid charge (shore connected about 77 s into the second segment; from SOC 0.8 the CC phase reaches
    the 630 V cut-off after about a minute)."""
    from plant.profiles import load_profile
    prof = load_profile("LP1")
    cols = ["t_s", "phase", "speed_ref_rpm_1", "speed_ref_rpm_2", "azimuth_ref_deg_1", "azimuth_ref_deg_2",
            "ship_speed_m_s", "surge_u_m_s", "route_s_m", "hotel_kw", "clutch_1", "clutch_2",
            "berth_restraint", "shore_connected", "charge_request", "crossing"]
    out = [",".join(cols)]
    t_new = 0.0
    for a, b in segments:
        t = a
        while t <= b + 1e-9:
            s = prof.sample(t)
            out.append(",".join(str(v) for v in (
                f"{t_new:.1f}", s.phase, f"{s.speed_ref_rpm[0]:.2f}", f"{s.speed_ref_rpm[1]:.2f}",
                f"{s.azimuth_ref_deg[0]:.2f}", f"{s.azimuth_ref_deg[1]:.2f}", f"{s.ship_speed_m_s:.4f}",
                f"{s.surge_u_m_s:.4f}", f"{s.route_s_m:.1f}", f"{s.hotel_kw:.3f}", int(s.clutch[0]),
                int(s.clutch[1]), int(s.berth), int(s.shore_connected), s.charge_request, s.crossing)))
            t += 1.0
            t_new += 1.0
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.fixture(scope="session")
def short_profile(tmp_path_factory) -> Path:
    return write_short_profile(tmp_path_factory.mktemp("profiles") / "short.csv")



_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """The suite instantiates pythonfmu-built FMUs in this process (tests/unit/rt/test_fmu.py,
    test_plant_fmu.py). Their libraries' exit-time destructors free the embedded interpreter state twice
    (NTNU-IHB/PythonFMU#229) and glibc may then abort the finished test run. Everything is reported by
    now: leave with the session's status without running the libraries' destructors (the same way
    `beips ctrl fmu` leaves, rt/cli/ctrl.py)."""
    import sys
    if _EXIT_STATUS and any(m.startswith("pythonfmu") for m in sys.modules):
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        os._exit(_EXIT_STATUS[-1])
