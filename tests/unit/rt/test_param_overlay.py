"""Parameter overlays (`--params FILE.toml`, rt/base/params.py): refused when wrong, and a changed design
changes the result as physics says."""
from __future__ import annotations

import pytest

from plant.params import ParameterError, load
from rt.base.params import overlay, resolve
from rt.offline.runner import OfflineSim


def _write(tmp_path, text: str):
    p = tmp_path / "overlay.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text,match", [
    ("[battery]\nn_paralel = 30\n", r"\[battery\] n_paralel: no such parameter .* did you mean 'n_parallel'"),
    ("[battry]\nn_parallel = 30\n", r"no section \[battry\] .* did you mean \[battery\]"),
    ("[battery]\nn_parallel = -3\n", r"n_parallel: -3 outside the allowed range > 0"),
    ("[battery]\nn_parallel = 2.5\n", r"must be a whole number"),
    ("[battery]\nn_parallel = \"many\"\n", r"not a finite number"),
    ("[battery]\nn_parallel = nan\n", r"not a finite number"),
    ("[battery\n", r"overlay.toml"),
])
def test_a_bad_overlay_is_refused_naming_file_and_key(tmp_path, text, match):
    with pytest.raises(ParameterError, match=match):
        overlay(load("klitsa"), _write(tmp_path, text))


def test_the_overlay_changes_only_what_it_names_with_its_source(tmp_path):
    base = load("klitsa")
    q = resolve(str(_write(tmp_path, '[battery]\nn_parallel = { value = 30, source = "design: 30 strings" }\n'
                                     '[hotel]\n')))
    assert q.battery.n_parallel == 30 and q.source("battery.n_parallel") == "design: 30 strings"
    assert q.battery.n_series == base.battery.n_series and q.drive.Ld == base.drive.Ld
    assert q.changes == {"battery.n_parallel": {"value": 30, "base": 20, "source": "design: 30 strings"}}


def test_more_parallel_strings_less_soc_drop(tmp_path):
    """Coulomb counting (the SOC state of the thesis ch. 2.2.1 battery model): the same load on 30 strings instead of 20 (Table 19) draws the same
    charge from a 1.5x larger capacity, so the SOC drops by 20/30 as much (the lower pack resistance lowers
    the current a little: within 3 %). Validation against an independent computation, not the model."""
    drops = []
    for n in (20, 30):
        ov = _write(tmp_path, f"[battery]\nn_parallel = {n}\n")
        s = OfflineSim("LP1", params=resolve(str(ov)), record_every_s=10.0).run(300.0, progress=False).summary
        drops.append(s["soc"]["start"] - s["soc"]["end"])
    assert drops[1] / drops[0] == pytest.approx(20 / 30, rel=0.03)
