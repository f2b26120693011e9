#!/usr/bin/env python3
"""Generate the pages of docs/ that are built from the code or from measurements, and check them.

    .venv/bin/python tools/gen_docs.py                      # write docs/cli.md from rt.cli.build_parser()
    .venv/bin/python tools/gen_docs.py --bench bench.json   # also docs/benchmarks.md (+ its source JSON)
    .venv/bin/python tools/gen_docs.py --check              # exit 1 if a generated page is out of date

docs/cli.md is the `beips` reference: every command's description, usage and options, read from the
argparse parsers (`rt.cli.build_parser()`), nested subcommands (`beips fault inject`) included.

docs/architecture.md holds the controller <-> plant contract between the markers `<!-- contract -->` and
`<!-- /contract -->`: one table per controller of rt/contract/wiring.py (controller field, the DBC signal,
the plant output or input, the note), the plant side shown as the expression the table gives.

docs/ecu.md, the guide for an ECU of your own, holds three generated regions: `<!-- ecu-signals -->` (per
node: the messages it needs, their cycle times and when they count as missing, the signals the built-in
controller reads; what it sends), `<!-- ecu-safe -->` (the safe commands of rt/contract/wiring.py, with the
parameter set's set-points) and `<!-- ecu-plausibility -->` (the rules of rt/nodes/ctrl/plausibility.toml
with their limits computed from plant/params/klitsa.toml).

docs/benchmarks.md is one table from a `tools/bench.py --json FILE` run: the rows that run printed
(figure | ours | baseline | ratio), with the machine, the date and the load averages of that run. The
JSON is copied to docs/benchmarks.json, so that --check can rebuild the page from it.

Both are rendered at a fixed width (COLUMNS=100), so the output does not depend on the terminal.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

DOCS = ROOT / "docs"
CLI_PAGE = DOCS / "cli.md"
BENCH_PAGE = DOCS / "benchmarks.md"
BENCH_JSON = DOCS / "benchmarks.json"
ARCH_PAGE = DOCS / "architecture.md"
ECU_PAGE = DOCS / "ecu.md"
WIDTH = "100"
REGENERATE = ".venv/bin/python tools/gen_docs.py"


# --------------------------------------------------------------------------------------------------
# CLI reference
def _cell(text: str) -> str:
    """One markdown table cell: a single line, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _subparsers(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """(name, one-line help, parser) of each subcommand, in declaration order."""
    out = []
    for action in parser._actions:                               # noqa: SLF001 - argparse has no public walk
        if isinstance(action, argparse._SubParsersAction):         # noqa: SLF001
            helps = {a.dest: a.help or "" for a in action._choices_actions}   # noqa: SLF001
            out += [(name, helps.get(name, ""), p) for name, p in action.choices.items()]
    return out


def _flags(action: argparse.Action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    if action.nargs == 0:
        return ", ".join(f"`{s}`" for s in action.option_strings)
    metavar = action.metavar or (action.dest.upper() if not action.choices else None)
    if action.choices and not action.metavar:
        metavar = "{" + ",".join(map(str, action.choices)) + "}"
    if action.nargs in ("*", "+"):
        metavar = f"{metavar} ..." if action.nargs == "+" else f"[{metavar} ...]"
    return ", ".join(f"`{s} {metavar}`" for s in action.option_strings)


def _default(action: argparse.Action) -> str:
    d = action.default
    if action.nargs == 0 or d is None or d is argparse.SUPPRESS or d == [] or d == ():
        return ""
    return f"`{d}`"


def _options_table(parser: argparse.ArgumentParser) -> list[str]:
    fmt = parser._get_formatter()                                 # noqa: SLF001 - expands %(default)s
    rows = []
    for action in parser._actions:                                # noqa: SLF001
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):   # noqa: SLF001
            continue
        if action.help is argparse.SUPPRESS:
            continue
        text = fmt._expand_help(action) if action.help else ""   # noqa: SLF001
        if action.choices and action.metavar and not all(str(c) in text for c in action.choices):
            text = (text + " " if text else "") + "(one of: " + ", ".join(map(str, action.choices)) + ")"
        if action.required and action.option_strings:
            text = "required. " + text
        rows.append(f"| {_flags(action)} | {_cell(_default(action))} | {_cell(text)} |")
    if not rows:
        return []
    return ["| option | default | description |", "|---|---|---|", *rows]


def _anchor(title: str) -> str:
    return "".join(c for c in title.lower().replace(" ", "-") if c.isalnum() or c == "-")


def _command_section(title: str, parser: argparse.ArgumentParser, level: int, summary: str = "") -> list[str]:
    out = [f"{'#' * level} {title}", ""]
    desc = (parser.description or "").strip("\n")
    if desc:
        out += ["```text", desc.rstrip(), "```", ""]
    elif summary:
        out += [summary[:1].upper() + summary[1:] + ".", ""]
    out += ["```text", parser.format_usage().strip(), "```", ""]
    table = _options_table(parser)
    if table:
        out += [*table, ""]
    subs = _subparsers(parser)
    if subs:
        out += ["| subcommand | what it does |", "|---|---|"]
        out += [f"| [`{title} {name}`](#{_anchor(f'{title} {name}')}) | {_cell(h)} |" for name, h, _ in subs]
        out.append("")
    for name, summary, sub in subs:
        out += _command_section(f"{title} {name}", sub, level + 1, summary)
    return out


def render_cli() -> str:
    """docs/cli.md as it should read for the current parsers."""
    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH
    try:
        from rt.cli import build_parser
        parser = build_parser()
        commands = _subparsers(parser)
        out = ["# Command-line reference", "",
               f"<!-- Generated by tools/gen_docs.py from rt.cli.build_parser(); do not edit. "
               f"Regenerate: {REGENERATE} -->", "",
               (parser.description or "").strip(), "",
               "`beips --help` lists the commands and `beips COMMAND --help` prints the section of this page "
               "for that command. Bad options exit with status 2 and a one-line message.", "",
               "| command | what it does |", "|---|---|"]
        out += [f"| [`beips {name}`](#{_anchor('beips ' + name)}) | {_cell(h)} |" for name, h, _ in commands]
        out.append("")
        for name, _help, sub in commands:
            out += _command_section(f"beips {name}", sub, 2)
        return "\n".join(out).rstrip() + "\n"
    finally:
        if saved is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = saved


# --------------------------------------------------------------------------------------------------
# benchmarks
def _bench_rows(doc: dict) -> list[tuple[str, str, str, str]]:
    """The rows the run printed (its `table`); from its raw results if an older file has no table."""
    if doc.get("table"):
        return [(r["figure"], r["ours"], r["baseline"], r["ratio"]) for r in doc["table"]]
    sys.path.insert(0, str(ROOT / "tools"))
    import bench                                                   # tools/bench.py
    return bench.build_rows(doc.get("results", {}))


def _loadavg(v) -> str:
    return " / ".join(f"{x:.2f}" for x in v) if v else "?"


def render_benchmarks(doc: dict) -> str:
    """docs/benchmarks.md for one `tools/bench.py --json` document."""
    m = doc.get("machine", {})
    mode = doc.get("mode", "?")
    command = {"full": "tools/bench.py --json bench.json", "quick": "tools/bench.py --quick --json bench.json",
               "smoke": "tools/bench.py --smoke --json bench.json"}.get(mode, "tools/bench.py --json bench.json")
    budget = (doc.get("config") or {}).get("budget")
    if (doc.get("against") or {}).get("revision"):
        command += f" --against {doc['against']['revision']}"
    rows = _bench_rows(doc)
    out = ["# Benchmarks", "",
           "<!-- Generated by tools/gen_docs.py --bench from a tools/bench.py --json run; do not edit. -->", "",
           "Every performance figure of the bench next to its baseline, measured in one run of "
           "`tools/bench.py` on one machine (ratio = ours / baseline). Figures depend on the machine and on "
           "what else runs on it: compare rows of one run, not runs of different machines.", ""]
    if mode == "smoke":
        out += ["> **Placeholder.** This table comes from a `--smoke` run (every figure measured for about a "
                "second): it shows the rows, not representative values. Regenerate it from a real run "
                "(below).", ""]
    elif mode == "quick":
        out += ["A `--quick` run: shortened durations, as each row says (the first seconds of LP1, short "
                "real-time windows; a run longer than the budget stops there and is extrapolated), no full "
                "day, no VM. A full run measures every row at full length.", ""]
    la = m.get("loadavg_start") or [0.0]
    if m.get("cores") and max(la[0], (m.get("loadavg_end") or [0.0])[0]) > m["cores"]:
        out += ["> The machine was busy during this run (load average above its core count): the figures are "
                "slower and noisier than on a quiet machine.", ""]
    out += ["## The run", "",
            "| | |", "|---|---|",
            f"| date | {_cell(m.get('date_utc', '?'))} |",
            f"| command | `{command}`" + (f" (budget {budget:g} s)" if isinstance(budget, (int, float)) else "")
            + " |",
            f"| machine | {_cell(m.get('cpu_model', '?'))}, {m.get('cores', '?')} cores"
            + (f" ({m['affinity']} usable)" if m.get("affinity") not in (None, m.get("cores")) else "")
            + (f", {m['mem_gib']:g} GiB" if m.get("mem_gib") else "") + " |",
            f"| system | {_cell(m.get('platform', '?'))}, {m.get('implementation', 'Python')} "
            f"{m.get('python', '?')} |",
            f"| load average (1/5/15 min) | start {_loadavg(m.get('loadavg_start'))}, end "
            f"{_loadavg(m.get('loadavg_end'))} |",
            f"| duration | {m.get('total_wall_s', 0):.0f} s |", "",
            "## Figures", "",
            "| figure | ours | baseline | ratio |", "|---|---|---|---|"]
    out += [f"| {_cell(a)} | {_cell(b)} | {_cell(c)} | {_cell(d)} |" for a, b, c, d in rows]
    out += ["", "A row reading `n/a` could not be measured on that machine (or its phase was not run); its ratio "
            "column gives the reason.", ""]
    against = doc.get("against") or {}
    if against.get("table_markdown"):
        out += ["## Before and after", "",
                f"The same phases with the code of `{_cell(against.get('revision', '?'))}`, each run right after "
                "ours in this run (ratio = ours / that revision's):", "",
                against["table_markdown"].strip(), ""]
    out += ["## Baselines", "",
            "- step cost: the 150 us median budget of the electrical plant plus two drives, and the step period;",
            "- offline: real time (the profile's duration);",
            "- real-time loop: a naive `work(); time.sleep(dt)` loop doing the same busy work (the plant's "
            "measured 1 ms step median);",
            "- plant real time: the targets p99 wake-up lateness < 200 us and < 0.1 % overruns (they need an "
            "isolated core; a shared or virtual machine's scheduling stalls dominate these rows);",
            "- lockstep: the 15x real-time target, the in-process `virtual` bus (the transport floor), and the "
            "variants measured in the same run (source tags, the charger's lane, receive mode, priority);",
            "- frame round trip: raw Zenoh pub/sub with the same 36-byte payload; vcan: the zenoh interface "
            "in the same VM;",
            "- telemetry: the offered load (5x the nominal rates of both DBC files); bus load: the 40 % budget.",
            "", "What each phase measures is described in `tools/bench.py --help`.", "",
            "## Regenerate", "",
            "```",
            ".venv/bin/python tools/bench.py --json bench.json          # full run (about 25 min on 2 cores)",
            ".venv/bin/python tools/bench.py --quick --json bench.json  # shortened, about 2-4 min",
            ".venv/bin/python tools/gen_docs.py --bench bench.json      # this page + docs/benchmarks.json",
            "```", "",
            "Run it on a quiet machine (`uptime` near 0) and commit both files.", ""]
    return "\n".join(out)


# --------------------------------------------------------------------------------------------------
# the controller <-> plant contract (rt/contract/wiring.py)
def _expression(fn) -> str:
    """The source of a lambda's body (`o.grid.p_load`), or a named function's name."""
    import inspect
    if fn is None:
        return "-"
    if hasattr(fn, "src"):                                   # a row written as an expression (rt.contract.wiring)
        return f"`{fn.src}`"
    code = fn.__code__
    if fn.__name__ != "<lambda>":
        return f"`{fn.__name__}(...)`"
    pos = [p for p in code.co_positions() if p[0] is not None and p[2] is not None and (p[2], p[3]) != (0, 0)]
    lines, first = inspect.getsourcelines(code)
    l0, l1 = min(p[0] for p in pos), max(p[1] for p in pos)
    if l0 != l1:
        return f"`{fn.__name__}`"
    line = lines[l0 - first]
    text = line.encode()[min(p[2] for p in pos if p[0] == l0):max(p[3] for p in pos if p[1] == l1)].decode()
    import re
    for name, cell in zip(code.co_freevars, fn.__closure__ or ()):     # the drive's index, a converter's
        if isinstance(cell.cell_contents, int) and not isinstance(cell.cell_contents, bool):
            text = re.sub(rf"\b{name}\b", str(cell.cell_contents), text)
    return f"`{text.strip()}`"


def render_contract() -> str:
    from rt.contract.wiring import CONTRACTS
    out = []
    for node, c in CONTRACTS.items():
        out += [f"**{node}** ({c.make_input.__module__}.{c.make_input.__name__} -> {', '.join(c.commands)})", "",
                "| controller | DBC signal | plant (offline: `o` = PlantOut, `s` = profile sample) | note |",
                "|---|---|---|---|"]
        out += [f"| `{r.field}` | {', '.join(f'`{s}`' for s in r.signals)} | {_expression(r.plant)} | {_cell(r.note)} |"
                for r in c.inputs]
        fixed = ", ".join(f"`{k} = {v!r}`" for k, v in c.fixed.items())
        if fixed:
            out.append(f"| {fixed} | - | - | on every valid step |")
        out += [f"| {_expression(r.ctrl)} | `{r.signal}` | "
                f"{'sets ' + (_setter(r.plant)) if r.plant else 'a report only'} | {_cell(r.note)} |" for r in c.outputs]
        safe = "; ".join(f"{m}: " + ", ".join(f"{k} = {v:g}" for k, v in s.items()) for m, s in _safe(c).items())
        out += ["", f"Safe output: {'the last valid command, once there is one; before that ' if c.hold_last else ''}"
                f"{safe}" + (f"; the controller is stepped with {c.safe_input}" if c.safe_input else "") + ".", ""]
    return "\n".join(out)


def _setter(fn) -> str:
    """What a plant-input setter of the contract sets (the field it names, or its docstring)."""
    if fn.__doc__:
        return fn.__doc__.strip()
    if hasattr(fn, "sets"):                                  # (field, tuple index or None, conversion)
        name, j, _conv = fn.sets
        return f"`PlantIn.{name}`" + ("" if j is None else f"[{j}]")
    cells = [getattr(c, "cell_contents", None) for c in (fn.__closure__ or ())]
    names = [c for c in cells if isinstance(c, str)]
    idx = [c for c in cells if isinstance(c, int) and not isinstance(c, bool)]
    if names:
        return f"`PlantIn.{names[0]}`" + (f"[{idx[0]}]" if idx else "")
    return f"`{fn.__name__}`"


def _safe(c):
    from rt.base.params import resolve
    return c.safe(resolve(None))


# --------------------------------------------------------------------------------------------------
# docs/ecu.md: each node's messages, the safe commands, the plausibility rules
def _db():
    from rt.frames.database import default_database
    return default_database()


def _ms(msg) -> str:
    return f"{msg.cycle_time:g} ms" if msg.cycle_time else "event"


def render_ecu_signals() -> str:
    """Per controller node: the input messages of its contract (each missing once older than three of its
    own cycle times), the signals the built-in controller reads from them, and the frames it sends."""
    from rt.contract.wiring import CONTRACTS
    from rt.timing import join, lockstep
    db = _db()
    out = []
    for node, c in CONTRACTS.items():
        period = lockstep.controller_period_ms(node)
        out += [f"**{node}** steps every {period} ms (the cycle time of {', '.join(f'`{m}`' for m in c.commands)}).",
                "", "| it needs | id | cycle | missing after | signals the built-in controller reads |",
                "|---|---|---|---|---|"]
        for m in c.messages:
            msg = db.get_message_by_name(m)
            reads = "; ".join(f"{', '.join(f'`{s.partition(chr(46))[2]}`' for s in r.signals if s.startswith(m + '.'))}"
                              f" -> `{r.field}`" + (f" ({_cell(r.note)})" if r.note else "")
                              for r in c.inputs if any(s.startswith(m + ".") for s in r.signals))
            e2e = " Counter and CRC: check them." if any(s.name == "CRC" for s in msg.signals) else ""
            out.append(f"| `{m}` | 0x{msg.frame_id:03X} | {_ms(msg)} | {3 * msg.cycle_time:g} ms | {reads}.{e2e} |")
        out += ["", "| it sends | id | when | signals |", "|---|---|---|---|"]
        for m in c.commands:
            msg = db.get_message_by_name(m)
            sigs = ", ".join(f"`{s.name}`" for s in msg.signals if s.name not in ("Counter", "CRC"))
            out.append(f"| `{m}` | 0x{msg.frame_id:03X} | every {_ms(msg)} | {sigs}; `Counter`, `CRC` |")
        ack = db.get_message_by_name(lockstep.ACK_MESSAGE[node])
        hello = db.get_message_by_name(join.HELLO_MESSAGE[node])
        out += [f"| `{ack.name}` | 0x{ack.frame_id:03X} | after each command | `StepIndex`, `Fault`, `Overrun`; "
                "`Counter`, `CRC` |",
                f"| `{hello.name}` | 0x{hello.frame_id:03X} | every {join.HELLO_PERIOD_S:g} s until joined | "
                "`Protocol`, `SwMajor`, `SwMinor`, `DbcHash` |", ""]
    return "\n".join(out)


def _value(msg, signal: str, v) -> str:
    """A signal value with its unit or its DBC value label: `750 V`, `1 (STANDBY)`."""
    sig = msg.get_signal_by_name(signal)
    label = (sig.choices or {}).get(int(v)) if float(v) == int(v) else None
    if label is not None:
        return f"{v:g} ({label})"
    return f"{v:g} {sig.unit}".rstrip()


def render_ecu_safe() -> str:
    """The safe command of each node (rt/contract/wiring.py with the Klitsa set-points)."""
    from rt.contract.wiring import CONTRACTS
    db = _db()
    out = ["| node | safe command | once a valid command was sent | the controller meanwhile |",
           "|---|---|---|---|"]
    for node, c in CONTRACTS.items():
        cmd = "; ".join(f"`{m}`: " + ", ".join(f"`{k}` = {_value(db.get_message_by_name(m), k, v)}"
                                                for k, v in s.items()) for m, s in _safe(c).items())
        after = "the last valid command again (next counter)" if c.hold_last else "the same"
        ctrl = (("stepped with " + ", ".join(f"`{k}` = {v!r}" for k, v in c.safe_input.items()))
                if c.safe_input else "not stepped (its state is kept)")
        out.append(f"| `{node}` | {cmd} | {after} | {ctrl} |")
    return "\n".join(out) + "\n"


def _check(r) -> str:
    """What a plausibility rule checks, with its limits' values (rt/nodes/ctrl/plausibility.py)."""
    lim = {k: f"{v:.4g} {'' if u in ('1', '-') else u}".strip() for k, (v, u, _src) in r.limits.items()}
    x = f"`{r.signal}`"
    if r.kind == "rate":
        dy = f" + {lim['gain']} x d`{r.comp}`" if r.comp else ""
        tol = f" + {lim['gain_tol']} x abs(d`{r.comp}`)" if r.comp else ""
        text = (f"between two samples dt apart (dt at least the cycle time): abs(d{x}{dy}) <= {lim['max_rate']} x dt"
                f" + {lim['quant']}{tol}")
        if r.relax:
            text += (f"; {lim['relax_extra']} more within {lim['relax_s']} after `{'.'.join(r.relax)}` = "
                     f"{r.relax_value:g}")
        return text
    if r.kind == "pair":
        scaled = x if (r.scale, r.offset) == (1.0, 0.0) else f"{r.scale:g} x {x} + {r.offset:g}"
        if r.clamp_min is not None:
            scaled = f"max({scaled}, {r.clamp_min:g})"
        rel = f" + {lim['rel_tol']} x abs(y)" if "rel_tol" in r.limits and r.rel_tol else ""
        when = f", while `{r.partner}.{r.cond}` = {r.cond_value:g}" if r.cond else ""
        return (f"y = `{r.partner}.{r.psignal}`: abs({scaled} - y) <= {lim['tol']}{rel}, the smallest difference "
                f"of the {x} samples within {lim['skew_s']} of each y sample{when}")
    text = (f"not unchanged (bit for bit) over {lim['min_samples']} while `{r.partner}.{r.psignal}` moved by more "
            f"than {lim['threshold']}")
    if r.relax:
        text += f"; not judged within {lim['relax_s']} after `{'.'.join(r.relax)}` = {r.relax_value:g}"
    return text


def render_ecu_plausibility() -> str:
    """The plausibility rules of the built-in controllers, their limits computed as the nodes compute them."""
    from rt.contract.wiring import CONTRACTS
    from rt.nodes.ctrl.plausibility import DEFAULT_RULES, load_rules
    rules, recover_s = load_rules()
    out = [f"A message with a violation counts as invalid (safe command, `Fault` = 1) until {recover_s:g} s have "
           f"passed without one. A partner message the node does not need (`Eng1_Signals`, the DAQ rest-bus) is "
           f"read when it arrives; without it its rules do not run. Rules from `{DEFAULT_RULES.name}`, limits "
           f"computed from the Klitsa parameter set:", "",
           "| message | rule | checks | used by |", "|---|---|---|---|"]
    for r in rules:
        users = ", ".join(f"`{n}`" for n, c in CONTRACTS.items() if r.message in c.messages)
        out.append(f"| `{r.message}` | {r.kind} `{r.signal}` | {_cell(_check(r))} | {users or '-'} |")
    return "\n".join(out) + "\n"


def _spliced(page: Path, marker: str, body: str, text: str | None = None) -> str:
    """The text of `page` (or `text`) with the region between `<!-- marker -->` and `<!-- /marker -->`
    replaced."""
    text = page.read_text() if text is None else text
    a, b = f"<!-- {marker} -->", f"<!-- /{marker} -->"
    if a not in text or b not in text:
        raise SystemExit(f"gen_docs: {_rel(page)} has no {a} ... {b} region")
    head, rest = text.split(a, 1)
    return head + a + "\n" + body.rstrip() + "\n" + b + rest.split(b, 1)[1]


def _expected(bench_json: Path | None) -> dict[Path, str]:
    ecu = ECU_PAGE.read_text()
    for marker, fn in (("ecu-signals", render_ecu_signals), ("ecu-safe", render_ecu_safe),
                       ("ecu-plausibility", render_ecu_plausibility)):
        ecu = _spliced(ECU_PAGE, marker, fn(), ecu)
    pages = {CLI_PAGE: render_cli(), ARCH_PAGE: _spliced(ARCH_PAGE, "contract", render_contract()), ECU_PAGE: ecu}
    src = bench_json or (BENCH_JSON if BENCH_JSON.exists() else None)
    if src is not None:
        pages[BENCH_PAGE] = render_benchmarks(json.loads(src.read_text()))
    return pages


def _rel(path: Path) -> str:
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def stale_pages() -> list[Path]:
    """The generated pages whose text differs from what the generator gives now."""
    return [p for p, text in _expected(None).items() if not p.exists() or p.read_text() != text]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="do not write; exit 1 if a generated page is out of date")
    ap.add_argument("--bench", metavar="FILE.json", type=Path,
                    help="a `tools/bench.py --json` output: render docs/benchmarks.md from it")
    args = ap.parse_args(argv)
    if args.check:
        if args.bench:
            ap.error("--check compares with docs/benchmarks.json; give --bench only when writing")
        stale = stale_pages()
        for p in stale:
            print(f"{_rel(p)} is out of date: run {REGENERATE}", file=sys.stderr)
        if not stale:
            print("generated docs are up to date")
        return 1 if stale else 0
    if args.bench is not None:
        try:
            doc = json.loads(args.bench.read_text())
        except (OSError, ValueError) as exc:
            print(f"gen_docs: --bench {args.bench}: {exc}", file=sys.stderr)
            return 2
        if not isinstance(doc, dict) or not (doc.get("table") or doc.get("results")):
            print(f"gen_docs: --bench {args.bench}: not a tools/bench.py --json output (no table)", file=sys.stderr)
            return 2
        DOCS.mkdir(exist_ok=True)
        BENCH_JSON.write_text(json.dumps(doc, indent=1) + "\n")
    DOCS.mkdir(exist_ok=True)
    for page, text in _expected(BENCH_JSON if args.bench else None).items():
        if not page.exists() or page.read_text() != text:
            page.write_text(text)
            print(f"wrote {_rel(page)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
