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
    ("[battery]\nn_parallel = -3\n", r"n_parallel: -3 outside the allowed range \[1, 200\]"),
    ("[battery]\nn_parallel = 1e308\n", r"n_parallel: 1e\+308 outside the allowed range \[1, 200\] \(assumption"),
    ("[battery]\nn_parallel = 1" + "0" * 400 + "\n", r"n_parallel: 1000.*\.\.\. is not a finite number"),
    ("[converter]\np_rated = 1e300\n", r"p_rated: 1e\+300 outside the allowed range \[3000, 3e\+07\]"),
    ("[converter]\neff_eta = [0.9, 1.2, 0.9]\n", r"eff_eta: 1.2 outside the allowed range \[0.5, 1\]"),
    ("[environment]\ncurrent_speed = -1\n", r"current_speed: -1 outside the allowed range \[0, 5\]"),
    ("[thruster]\nkt_poly = [1, 2]\n", r"kt_poly: give 8 lists of finite numbers"),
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


@pytest.mark.slow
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


# ------------------------------------------------------------------------------------- the ranges schema

def _number_parameters():
    p = load("klitsa")
    for sec in p.sections():
        for key, v in getattr(p, sec).as_dict().items():
            if not isinstance(v, (bool, str)):
                yield f"{sec}.{key}", v


def test_every_number_parameter_has_a_range_with_a_source():
    """plant/params/ranges.toml covers the set: an entry or its rule for every number parameter, each
    entry naming a parameter that exists, with min < max and a source."""
    from plant.params import _ranges, value_range
    params = dict(_number_parameters())
    for key, ref in params.items():
        r = value_range(key, ref)
        assert r is not None and r.source.strip(), key
    explicit, factor, why = _ranges()
    assert factor > 1 and why.startswith("assumption")
    for key, r in explicit.items():
        assert key in params, f"ranges.toml lists {key}, which klitsa.toml does not have"
        assert r.lo < r.hi and r.source.strip(), key


def test_the_klitsa_set_lies_inside_its_ranges(tmp_path):
    """The reference set passes the check of a full vessel file (validation of the schema against the
    thesis values: a range that excluded one of them would be wrong)."""
    from rt.base.params import check_vessel
    assert check_vessel(load("klitsa")).name == "M.V. Klitsa"


@pytest.mark.parametrize("edit,match", [
    (lambda t: "[meta]\nname = \"x\"\n", r"a vessel file \(\[meta\] name\) gives every parameter, but it lacks \[battery\]"),
    (lambda t: t.replace("n_parallel = { value = 20,", "n_parallel = { value = 1e308,"),
     r"\[battery\] n_parallel: 1e\+308 outside the allowed range"),
    (lambda t: t.replace("temp_c = { value = 40.0,", "temp_c = { value = \"hot\","), r"temp_c: 'hot' is not a finite"),
])
def test_a_bad_vessel_file_is_refused(tmp_path, edit, match):
    from plant.params import PARAM_DIR
    f = tmp_path / "vessel.toml"
    f.write_text(edit((PARAM_DIR / "klitsa.toml").read_text()))
    with pytest.raises(ParameterError, match=match):
        resolve(str(f))
