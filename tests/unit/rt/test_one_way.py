"""One way of doing each thing: the did-you-mean, the loading of input files and the progress bar are written
once (rt/base), the thesis' reference tables exist once (plant/reference/thesis.toml), the controller <->
plant wiring once (rt/contract/wiring.py). These read the source tree for a second copy."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
CODE = ("rt", "plant", "controllers", "tools", "examples")


def _files(suffixes=(".py",), tops=CODE) -> list[Path]:
    return [p for top in tops for p in sorted((REPO / top).rglob("*")) if p.suffix in suffixes and p.is_file()
            and "__pycache__" not in p.parts]


def _where(pattern: str, files) -> list[str]:
    rx = re.compile(pattern)
    return [f"{p.relative_to(REPO)}:{i}" for p in files for i, line in enumerate(p.read_text().splitlines(), 1)
            if rx.search(line)]


@pytest.mark.parametrize("what,pattern,home", [
    ("did-you-mean", r"get_close_matches\(", "rt/base/check.py"),
    ("progress bar", r"\btqdm\b", "rt/base/progress.py"),
    ("TOML loading", r"\btomllib\.loads?\(", "rt/base/files.py"),
])
def test_written_once_in_rt(what, pattern, home):
    """rt/ and tools/ use the one in rt/base; plant/ and controllers/ (pure, below rt) read only their own
    package data (plant/params, plant/reference)."""
    hits = [h for h in _where(pattern, _files(tops=("rt", "tools", "examples"))) if not h.startswith(home + ":")]
    assert not hits, f"a second {what} (use {home}): {hits}"


def test_pure_packages_load_only_their_own_data():
    hits = _where(r"\btomllib\.loads?\(", _files(tops=("plant", "controllers")))
    assert all(h.startswith(("plant/params/__init__.py", "plant/reference/__init__.py")) for h in hits), hits
    assert not _where(r"get_close_matches\(|\btqdm\b", _files(tops=("plant", "controllers")))


TABLE34_ROWS = [(72.5, 7.1, 20.6), (71.8, 4.8, 8.3), (78.1, 6.6, 19.4), (108.4, 4.6, 15.6), (100.5, 2.6, 6.2),
                (100.8, 3.9, 14.5), (100.8, 10.1, 5.1), (93.5, 8.1, 2.4), (93.9, 10.6, 5.5)]


@pytest.mark.parametrize("row", TABLE34_ROWS)
def test_table34_exists_once(row):
    """Each row of Table 34 is written in one data file; code, tests and generated records read it."""
    pattern = r"\b" + r"\s*,\s*".join(re.escape(f"{v}") for v in row) + r"\b"
    files = _files((".py", ".json", ".toml", ".csv"), tops=(*CODE, "tests"))
    hits = [h for h in _where(pattern, files) if not h.endswith(__file__.rpartition("/")[2] + ":" + h.rpartition(":")[2])
            and not h.startswith("tests/unit/rt/test_one_way.py")]
    assert len(hits) == 1 and hits[0].startswith("plant/reference/thesis.toml"), hits


@pytest.mark.parametrize("values", [("3.69", "3.77", "4.15"), ("10.03", "10.81", "14.59"), ("894.0", "647.0", "246.0")])
def test_other_thesis_tables_exist_once(values):
    """Table 13 (CFD hull resistance) and Table 31 (berth times): written in the reference file only (the
    profiles' recipe keeps its berth times as the recipe's own inputs)."""
    pattern = r"\s*[,=]?\s*\w*\s*=?\s*".join(re.escape(v) for v in values)
    files = _files((".py", ".json", ".toml"), tops=(*CODE, "tests"))
    hits = [h for h in _where(pattern, files) if not h.startswith("tests/unit/rt/test_one_way.py")]
    assert [h.split(":")[0] for h in hits] == ["plant/reference/thesis.toml"], hits


def test_charge_mode_names_once():
    hits = _where(r'"OFF",\s*\d?\s*:?\s*"CC"|: "OFF", [^\n]*"CC"', _files())
    assert [h.split(":")[0] for h in hits] == ["controllers/charge.py"], hits
