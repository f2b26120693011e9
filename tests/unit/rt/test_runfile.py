"""`beips run --config FILE.toml` (rt/cli/runfile.py): a file's options become the run's configuration
as if typed, paths relative to the file, the command line wins, bad files are refused with one line."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from rt.cli import _with_config_file, build_parser
from rt.base.check import ConfigError
from rt.config.processes import RunConfig

REPO = Path(__file__).resolve().parents[3]


def _config(tmp_path: Path, text: str, *cli: str) -> RunConfig:
    f = tmp_path / "bench.toml"
    f.write_text(text)
    parser = build_parser()
    argv = ["run", "--config", str(f), *cli]
    return RunConfig.from_args(_with_config_file(parser, argv, parser.parse_args(argv)))


def test_the_files_options_paths_relative_to_it_and_the_command_line_wins(tmp_path):
    (tmp_path / "sub").mkdir()
    cfg = _config(tmp_path, 'profile = "LP2"\nsoc0 = 0.9\nexternal = ["DRV1_CTRL"]\nrestart = true\n'
                            'telemetry = false\nack-timeout = 12\nrecord = "sub/r"\n', "--soc0", "0.8")
    assert (cfg.profile, cfg.soc0, cfg.external, cfg.restart, cfg.telemetry, cfg.ack_timeout) == (
        "LP2", 0.8, ("DRV1_CTRL",), True, False, 12.0)
    assert Path(cfg.record) == tmp_path / "sub" / "r"
    assert cfg.config_file == str(tmp_path / "bench.toml")


@pytest.mark.parametrize("text, says", [
    ("soc = 0.9\n", "unknown key 'soc' - did you mean 'soc0'?"),
    ("restart = 1\n", "restart is a flag: give true or false"),
    ("profile = [\"LP1\", \"LP2\"]\n", "profile takes one value, not a list"),
    ("soc0 = \n", "not valid TOML syntax"),
])
def test_a_bad_file_is_refused_naming_the_key(tmp_path, text, says):
    with pytest.raises(ConfigError, match=r"--config .*bench\.toml: .*" + re.escape(says)):
        _config(tmp_path, text)


@pytest.mark.subprocess
def test_bad_values_in_the_file_exit_2_with_one_line(tmp_path):
    f = tmp_path / "bench.toml"
    for text, says in (("soc0 = 1.5\n", "--soc0"), ("mode = \"fast\"\n", "invalid choice"),
                       ("params = \"nope.toml\"\n", "nope.toml")):
        f.write_text(text)
        r = subprocess.run([sys.executable, "-m", "rt.cli", "run", "--config", str(f)], capture_output=True,
                           text=True, timeout=120, cwd=tmp_path)
        assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, (text, r.stderr)
    r = subprocess.run([sys.executable, "-m", "rt.cli", "run", "--config", str(tmp_path / "none.toml")],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and "cannot read it" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_the_shipped_example_is_a_valid_run(tmp_path):
    cfg = _config(tmp_path, (REPO / "examples" / "bench.toml").read_text().replace(
        '"two_strings.toml"', f'"{REPO / "examples" / "two_strings.toml"}"').replace(
        '"drive1_trip.toml"', f'"{REPO / "examples" / "drive1_trip.toml"}"'))
    assert cfg.params.endswith("two_strings.toml") and cfg.faults.endswith("drive1_trip.toml")
    cfg.validate()
