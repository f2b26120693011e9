"""The installed pytest plugin `beips` (rt/bench/pytest_plugin.py): a test directory of the user's own,
outside this repository and without a conftest.py, gets the `bench` fixture; importing the plugin pulls
in neither Zenoh nor Rerun."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

USER_TEST = '''
def test_the_bench_fixture_is_there(bench, request):
    assert callable(bench)
    assert request.config.pluginmanager.has_plugin("beips")
'''


def _env():
    env = dict(os.environ, CI="true")
    for k in ("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "PYTEST_PLUGINS", "PYTEST_ADDOPTS", "PYTHONPATH"):
        env.pop(k, None)
    return env


def test_a_users_own_test_directory_gets_the_bench_fixture(tmp_path):
    assert ROOT not in tmp_path.parents
    (tmp_path / "test_mine.py").write_text(USER_TEST)
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)],
                       cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "1 passed" in r.stdout, r.stdout + r.stderr


def test_importing_the_plugin_is_cheap(tmp_path):
    code = ("import sys, rt.bench.pytest_plugin\n"
            "print(sorted(m for m in ('zenoh', 'rerun', 'can', 'cantools', 'rt.bench.testbench') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr
