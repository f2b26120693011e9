"""The generated pages of docs/ (tools/gen_docs.py) match the code and the measurements they come from:
docs/cli.md the argparse parsers of `beips`, docs/benchmarks.md the tools/bench.py JSON next to it."""
from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
REGENERATE = ".venv/bin/python tools/gen_docs.py"


@pytest.fixture(scope="module")
def gen():
    spec = importlib.util.spec_from_file_location("gen_docs", REPO / "tools" / "gen_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _walk(parser: argparse.ArgumentParser, prog: str):
    """(prog, parser) of every command and nested subcommand, read from argparse independently of the
    generator's own walk."""
    yield prog, parser
    for action in parser._actions:                                # noqa: SLF001
        if isinstance(action, argparse._SubParsersAction):         # noqa: SLF001
            for name, sub in action.choices.items():
                yield from _walk(sub, f"{prog} {name}")


def test_cli_page_is_current(gen):
    page = REPO / "docs" / "cli.md"
    assert page.exists(), f"docs/cli.md is missing: run {REGENERATE}"
    assert page.read_text() == gen.render_cli(), f"docs/cli.md is out of date: run {REGENERATE}"


def test_cli_page_lists_every_command_and_option(gen):
    from rt.cli import build_parser
    text = gen.render_cli()
    for prog, parser in _walk(build_parser(), "beips"):
        if prog == "beips":
            continue
        assert f"# {prog}\n" in text, f"{prog} has no section"
        for action in parser._actions:                            # noqa: SLF001
            if action.help is argparse.SUPPRESS or isinstance(action, argparse._HelpAction):   # noqa: SLF001
                continue
            for flag in action.option_strings:
                assert f"`{flag}" in text, f"{prog} {flag} is not documented"


def test_cli_page_does_not_depend_on_the_terminal(gen, monkeypatch):
    monkeypatch.setenv("COLUMNS", "40")
    narrow = gen.render_cli()
    monkeypatch.setenv("COLUMNS", "250")
    assert gen.render_cli() == narrow


def _bench_doc(mode="quick"):
    return {"version": 1, "mode": mode, "config": {"budget": 25.0},
            "machine": {"cpu_model": "Test CPU 9000", "cores": 4, "affinity": 2, "python": "3.11.7",
                        "implementation": "CPython", "platform": "Linux-x", "mem_gib": 7.5,
                        "date_utc": "2030-01-02 03:04 UTC", "loadavg_start": [0.1, 0.2, 0.3],
                        "loadavg_end": [1.0, 2.0, 3.0], "total_wall_s": 123.4},
            "table": [{"figure": "bus load of the DBC set at 500 kbit/s [%]", "ours": "30.4",
                       "baseline": "40 (budget)", "ratio": "0.76"},
                      {"figure": "a | piped figure", "ours": "n/a", "baseline": "n/a", "ratio": "no VM here"}]}


def test_benchmark_page_shows_machine_date_and_rows(gen):
    text = gen.render_benchmarks(_bench_doc())
    assert "2030-01-02 03:04 UTC" in text
    assert "Test CPU 9000, 4 cores (2 usable), 7.5 GiB" in text
    assert "start 0.10 / 0.20 / 0.30, end 1.00 / 2.00 / 3.00" in text
    assert "| bus load of the DBC set at 500 kbit/s [%] | 30.4 | 40 (budget) | 0.76 |" in text
    assert "| a \\| piped figure | n/a | n/a | no VM here |" in text
    assert "tools/bench.py --quick --json" in text
    assert "Placeholder" not in text
    assert "was busy" not in text                    # load 0.1 on 4 cores
    busy = _bench_doc()
    busy["machine"]["loadavg_start"] = [6.0, 5.0, 4.0]
    assert "was busy" in gen.render_benchmarks(busy)
    assert "Placeholder" in gen.render_benchmarks(_bench_doc("smoke"))


def test_benchmark_page_is_current(gen):
    src, page = REPO / "docs" / "benchmarks.json", REPO / "docs" / "benchmarks.md"
    if not src.exists():
        pytest.skip("no docs/benchmarks.json")
    assert page.exists() and page.read_text() == gen.render_benchmarks(json.loads(src.read_text())), (
        f"docs/benchmarks.md does not match docs/benchmarks.json: run {REGENERATE} --bench docs/benchmarks.json")


def test_check_reports_a_stale_page(gen, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(gen, "CLI_PAGE", tmp_path / "cli.md")
    monkeypatch.setattr(gen, "BENCH_JSON", tmp_path / "none.json")
    (tmp_path / "cli.md").write_text("# stale\n")
    assert gen.main(["--check"]) == 1
    assert REGENERATE in capsys.readouterr().err
    assert gen.main([]) == 0
    assert gen.main(["--check"]) == 0


def _fenced_blocks(text: str):
    """(info string, body) of every fenced code block of a markdown text."""
    out, info, body = [], None, []
    for line in text.splitlines():
        if line.startswith("```"):
            if info is None:
                info, body = line[3:].strip(), []
            else:
                out.append((info, "\n".join(body)))
                info = None
        elif info is not None:
            body.append(line)
    return out


def test_readme_commands_parse():
    """Every `beips` command line in the README's code blocks is accepted by the real parser (the
    options exist, the values have the right types and choices)."""
    import shlex

    from rt.cli import build_parser
    seen = 0
    for info, body in _fenced_blocks((REPO / "README.md").read_text()):
        for line in body.splitlines():
            words = shlex.split(line.split(" #", 1)[0])
            if not words or words[0] not in ("beips", ".venv/bin/beips") or "--help" in words:
                continue
            seen += 1
            try:
                build_parser().parse_args(words[1:])
            except SystemExit as exc:
                pytest.fail(f"README: {line.strip()!r} is refused by the parser (exit {exc.code})")
    assert seen >= 3


def test_readme_python_compiles():
    blocks = [body for info, body in _fenced_blocks((REPO / "README.md").read_text()) if info == "python"]
    assert blocks
    for body in blocks:
        compile(body, "README.md", "exec")


# ------------------------------------------------------------------------------------------------ docs/ecu.md
def test_ecu_page_is_current(gen):
    page = REPO / "docs" / "ecu.md"
    assert page.read_text() == gen._expected(None)[gen.ECU_PAGE], f"docs/ecu.md is out of date: run {REGENERATE}"


def _ecu_section(node: str) -> str:
    """The generated part of docs/ecu.md section 5 about `node` (up to the next node's heading)."""
    text = (REPO / "docs" / "ecu.md").read_text()
    text = text[text.index("<!-- ecu-signals -->"):text.index("<!-- /ecu-signals -->")]
    part = text[text.index(f"**{node}**"):]
    nxt = part.find("**", len(node) + 4)
    return part[:nxt] if nxt > 0 else part


def _nodes():
    from rt.contract import registry
    return registry.builtin()


def test_ecu_safe_table_is_what_each_node_sends():
    """Independent of the generator: a built-in node stepped before any input arrived sends its safe command
    with Fault = 1; its row in docs/ecu.md section 6 names every value it sent."""
    import cantools

    import dbc
    from rt.nodes.ctrl.node import ControllerNode
    db = cantools.database.load_file(str(dbc.HIL))
    text = (REPO / "docs" / "ecu.md").read_text()
    table = text[text.index("<!-- ecu-safe -->"):text.index("<!-- /ecu-safe -->")]
    for spec in _nodes():
        row = next(ln for ln in table.splitlines() if ln.startswith(f"| `{spec.node}` |"))
        node = ControllerNode(spec.make_adapter(), plausibility=False)
        frames = node.step(0.0, 0)
        *cmds, ack = frames
        assert db.get_message_by_frame_id(ack.arbitration_id).decode(ack.data, decode_choices=False)["Fault"] == 1
        for f in cmds:
            msg = db.get_message_by_frame_id(f.arbitration_id)
            for sig, v in msg.decode(f.data, decode_choices=False).items():
                if sig not in ("Counter", "CRC"):
                    assert f"`{sig}` = {v:g}" in row, (spec.node, sig, v, row)


def test_ecu_input_timeouts_are_what_each_node_does():
    """Section 5's 'missing after' column against a built-in node: every input received once at t = 0 is
    still there at that age and missing 1 ms later - for each input its own cycle times, not the node's."""
    import re

    from rt.frames.codec import Codec
    from rt.nodes.ctrl.node import ControllerNode
    for spec in _nodes():
        rows = re.findall(r"^\| `(\w+)` \| 0x[0-9A-F]+ \| [\d.]+ ms \| ([\d.]+) ms \|", _ecu_section(spec.node), re.M)
        node = ControllerNode(spec.make_adapter(), plausibility=False)
        assert sorted(m for m, _ in rows) == sorted(node.inputs), spec.node
        codec = Codec()
        frames = []
        for m, _ in rows:
            sigs = {s.name: s.minimum or 0 for s in codec.db.get_message_by_name(m).signals
                    if s.name not in ("Counter", "CRC")}
            frames.append(codec.encode(m, sigs, clamp=True))
        node.apply(frames, now=0.0)
        for m, age_ms in rows:
            age = float(age_ms) / 1000.0
            assert m not in node.invalid_inputs(age), (spec.node, m, age)
            assert m in node.invalid_inputs(age + 0.001), (spec.node, m, age)


def test_ecu_page_points_into_no_python_source():
    """An ECU author reads docs/ecu.md and the DBC, not the bench's Python: no pointer into rt/ or
    controllers/ (tests and examples are named as such)."""
    import re
    text = (REPO / "docs" / "ecu.md").read_text()
    assert not re.findall(r"(?<![\w/])(?:rt|controllers|plant)/[\w/]+\.py", text)
