"""The layout as layers: every import of every module below rt/ (and of plant/, controllers/, dbc/) runs
down the layers of rt/__init__.py, never up or sideways; no room has a cycle inside.

Read from the source with `ast`, imports inside functions included, so a lazy import cannot hide a
back edge."""
from __future__ import annotations

import ast
from pathlib import Path


REPO = Path(__file__).resolve().parents[3]

# rank of each room; a module may import its own room and rooms of a strictly lower rank
RT_LAYERS = {
    "rt.cli": 9,
    "rt.bench": 8,
    "rt.offline": 8,
    "rt.fmi": 7,
    "rt.nodes": 6,
    "rt.telemetry": 6,
    "rt.config": 5,
    "rt.contract": 4,
    "rt.faults": 4,
    "rt.control": 4,
    "rt.summary": 4,
    "rt.timing": 3,
    "rt.frames": 2,
    "rt.bus": 1,
    "rt.base": 0,
}
PURE = ("plant", "controllers", "dbc")       # below rt: import no rt module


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
            if mod in ("rt", *RT_LAYERS):          # `from rt import faults`: the names are modules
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
    src = "def f():\n    from rt.bench.launcher import run\n    from rt.frames import codec\n"
    p = tmp_path / "m.py"
    p.write_text(src)
    mods = [m for _, m in _imports(p, "rt.nodes.m")]
    assert "rt.bench.launcher" in mods and "rt.frames.codec" in mods
    assert RT_LAYERS[_room("rt.bench.launcher")] > RT_LAYERS["rt.nodes"]


def _graph() -> dict[str, set[str]]:
    """module -> the modules of this tree it imports (a `from pkg import name` of a submodule counted as
    that submodule)."""
    names = {_name(p) for p in _modules()}
    out = {}
    for path in _modules():
        me = _name(path)
        deps = set()
        for _, mod in _imports(path):
            while mod and mod not in names:
                mod = mod.rpartition(".")[0]
            if mod and mod != me and not me.startswith(mod + ".") and mod not in ("rt",):
                deps.add(mod)
        out[me] = deps
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, comps = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return comps


def test_no_circle_of_imports_anywhere():
    """Not between rooms (the ranks see to that) and not inside one: a package whose modules import each
    other in a circle reads as one module cut in pieces. Package __init__ modules re-exporting their
    submodules are left out (importing a submodule runs its package's __init__ first)."""
    graph = {m: {d for d in deps if not _is_package(d)} for m, deps in _graph().items() if not _is_package(m)}
    circles = _cycles(graph)
    assert not circles, "import circles: " + "; ".join(" <-> ".join(c) for c in circles)


def _is_package(mod: str) -> bool:
    return (REPO / mod.replace(".", "/") / "__init__.py").exists()


def test_a_circle_would_be_seen():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


MAX_FUNCTION_LINES = 60
LENGTH_REASON = "length:"                  # a docstring line starting so says why a function is longer


def _long_functions() -> list[str]:
    """Functions (and methods) of plant/, controllers/ and rt/ over MAX_FUNCTION_LINES lines whose docstring
    does not say why: a line starting with 'Length:'. A nested function counts in its parent's lines."""
    out = []
    for top in ("plant", "controllers", "rt"):
        for path in sorted((REPO / top).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            for node in ast.walk(tree):
                if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                n = node.end_lineno - node.lineno + 1
                if n <= MAX_FUNCTION_LINES:
                    continue
                doc = ast.get_docstring(node) or ""
                if not any(line.strip().lower().startswith(LENGTH_REASON) for line in doc.splitlines()):
                    out.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name}: {n} lines")
    return out


def test_functions_are_short_or_say_why():
    """A function longer than a screen does more than one thing, or says in a 'Length: ...' docstring line
    why it reads best whole (a table of options, the evaluation order of one physics step)."""
    long = _long_functions()
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines without a 'Length:' line:\n" + "\n".join(long)
