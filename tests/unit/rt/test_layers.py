"""The layout as layers: every import of every module below rt/ (and of plant/, controllers/, dbc/) runs
down the layers of rt/__init__.py, never up or sideways; modules stay small unless they say why.

Read from the source with `ast`, imports inside functions included, so a lazy import cannot hide a
back edge."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]

# rank of each room; a module may import its own room and rooms of a strictly lower rank
RT_LAYERS = {
    "rt.cli": 6,
    "rt.run": 5,
    "rt.nodes": 4,
    "rt.telemetry": 4,
    "rt.timing": 3,
    "rt.frames": 2,
    "rt.bus": 1,
}
PURE = ("plant", "controllers", "dbc")       # below rt: import no rt module
MAX_LINES = 450
# modules being split into smaller ones (this list only shrinks)
SPLIT_PENDING: set[str] = set()
SIZE_REASON = "size:"                       # a docstring line starting so says why a module is longer


def _modules() -> list[Path]:
    out = []
    for top in ("rt", *PURE):
        out += sorted((REPO / top).rglob("*.py"))
    return out


def _name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, me: str | None = None) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), str(path))
    me = _name(path) if me is None else me
    pkg = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod in ("rt", *RT_LAYERS):          # `from rt.nodes import faults`: the names are modules
                out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, mod))
    return out


def _room(mod: str) -> str | None:
    for room in RT_LAYERS:
        if mod == room or mod.startswith(room + "."):
            return room
    return None


def test_every_rt_module_is_in_a_room():
    loose = [_name(p) for p in (REPO / "rt").rglob("*.py")
             if _name(p) != "rt" and _room(_name(p)) is None]
    assert not loose, f"modules of rt/ outside the layers of rt/__init__.py: {loose}"


def test_imports_run_down_the_layers():
    bad = []
    for path in _modules():
        me = _name(path)
        mine = _room(me)
        for line, mod in _imports(path):
            top = mod.split(".")[0]
            where = f"{path.relative_to(REPO)}:{line} imports {mod}"
            if me.split(".")[0] in PURE:
                if top == "rt":
                    bad.append(f"{where} (plant, controllers and dbc never import rt)")
                continue
            if top != "rt" or mine is None:
                continue
            theirs = _room(mod)
            if theirs is None:
                bad.append(f"{where} (not a module of a room)")
            elif theirs != mine and RT_LAYERS[theirs] >= RT_LAYERS[mine]:
                bad.append(f"{where} ({mine} may not import {theirs})")
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_a_back_edge_would_be_seen(tmp_path):
    """The checker itself: a lazy import of a higher room inside a function is an import."""
    src = "def f():\n    from rt.run.launcher import run\n    from rt.frames import codec\n"
    p = tmp_path / "m.py"
    p.write_text(src)
    mods = [m for _, m in _imports(p, "rt.nodes.m")]
    assert "rt.run.launcher" in mods and "rt.frames.codec" in mods
    assert RT_LAYERS[_room("rt.run.launcher")] > RT_LAYERS["rt.nodes"]


@pytest.mark.parametrize("top", ["rt"])
def test_modules_stay_small_or_say_why(top):
    big = []
    for path in sorted((REPO / top).rglob("*.py")):
        n = len(path.read_text().splitlines())
        if n <= MAX_LINES or str(path.relative_to(REPO)) in SPLIT_PENDING:
            continue
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        if not any(line.strip().lower().startswith(SIZE_REASON) for line in doc.splitlines()):
            big.append(f"{path.relative_to(REPO)}: {n} lines")
    assert not big, f"modules over {MAX_LINES} lines without a 'Size: ...' line in their docstring: {big}"
