"""Parameter sets: every leaf has a source; malformed files are rejected naming file and key."""
import pytest

from plant.params import ParameterError, load


def test_every_parameter_has_a_source():
    p = load("klitsa")
    n = 0
    for name in p.sections():
        sec = getattr(p, name)
        for key in sec.as_dict():
            assert sec.sources[key].strip(), f"{name}.{key} has no source"
            n += 1
    assert n > 0


def test_missing_source_is_rejected(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[battery]\nR0 = { value = 0.05 }\n')
    with pytest.raises(ParameterError, match=r"bad.toml: \[battery\] R0: missing 'source'"):
        load(f)


def test_bare_number_is_rejected(tmp_path):
    f = tmp_path / "bare.toml"
    f.write_text('[drive]\nLd = 2.4e-4\n')
    with pytest.raises(ParameterError, match=r"bare.toml: \[drive\] Ld: expected an inline table"):
        load(f)


def test_syntax_error_names_file(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text('[drive\nLd = 1\n')
    with pytest.raises(ParameterError, match="broken.toml"):
        load(f)


def test_unknown_vessel_lists_known():
    with pytest.raises(ParameterError, match="known vessels: .*klitsa"):
        load("no_such_ship")


def test_override_marks_source():
    p = load("klitsa")
    sec = next(s for s in p.sections() if getattr(p, s).as_dict())
    key = next(iter(getattr(p, sec).as_dict()))
    original = getattr(p, sec).get(key)
    q = p.replace(**{f"{sec}.{key}": 123.0})
    assert getattr(q, sec).get(key) == 123.0
    assert q.source(f"{sec}.{key}") == "override"
    assert getattr(p, sec).get(key) == original  # the original set is untouched
