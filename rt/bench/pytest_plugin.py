"""The `bench` pytest fixture, for any test directory: installing beips-hil registers this module as the
pytest plugin `beips` (entry point `pytest11`, pyproject.toml), so a test only asks for the fixture:

    def test_second_converter_cuts_in(bench):
        b = bench(profile="LP1", soc0=0.9)            # rt.bench.testbench.Bench(**kw).start()
        b.run_until(60.0)

`bench(**kw)` starts a lockstep bench (rt/bench/testbench.py; the keywords of `Bench`) recording into a
directory under the test's tmp_path unless `record_dir` is given; every bench it started is stopped at
teardown. Importing this module imports pytest only (the bench, Zenoh and the plant at the first call),
so the plugin costs nothing to a test session that does not use it. `pytest -p no:beips` turns it off.
"""
from __future__ import annotations

import pytest


@pytest.fixture
def bench(tmp_path):
    """A lockstep bench factory: `b = bench(profile=..., soc0=...)`; stopped at teardown."""
    from rt.bench.testbench import Bench
    made = []

    def make(**kw):
        kw.setdefault("record_dir", tmp_path / f"bench{len(made)}")
        b = Bench(**kw).start()
        made.append(b)
        return b
    yield make
    for b in made:
        b.stop()
