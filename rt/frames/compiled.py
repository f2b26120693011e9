"""Per-message pack and unpack functions, compiled from a message's layout (rt/frames/layout.py): the codec's
fast path for the frames every step sends and receives.

    pack = packer(info)       # pack(signals, counter) -> payload bytes (CRC byte 0), or raises Slow
    unpack = unpacker(info)   # unpack(x) -> (values, in_range): x the payload as a little-endian int

A packer takes exactly the message's user signals as in-range numbers; anything else (a label, NaN, a value
to clamp or refuse) raises `Slow`, and the codec's general path handles it with its events. An unpacker
returns every signal's physical value and whether all raw values lie in their valid range (when not, the
codec's general path reports which). Each function is the layout's loop written out for one message - the
same expressions (`round((v - offset) / scale)`, `r * scale + offset`) with the layout's constants, so a
compiled and a general encode or decode give the same bits and the same values (tests/unit/rt/test_codec.py).
The source is generated from the DBC's layout only: names become indices, numbers are bound as constants.
"""
from __future__ import annotations

from rt.frames.layout import MessageLayout


class Slow(Exception):
    """The compiled path does not take these signals: use the codec's general path."""


def _lines_pack(info: MessageLayout, env: dict) -> list[str]:
    src = ["def pack(sig, counter):", "    x = 0"]
    for i, (name, start, mask, _sign, s) in enumerate(info.user_fields):
        env[f"N{i}"] = name
        env.update({f"LO{i}": s.lo - s.tol, f"HI{i}": s.hi + s.tol, f"OF{i}": s.offset, f"SC{i}": s.scale,
                    f"RL{i}": s.raw_lo, f"RH{i}": s.raw_hi})
        src += [f"    v = sig[N{i}]",
                "    t = type(v)",
                f"    if not ((t is float or t is int) and LO{i} <= v <= HI{i}):",
                "        raise Slow",
                f"    r = round((v - OF{i}) / SC{i})",
                f"    if r < RL{i}:", f"        r = RL{i}", f"    elif r > RH{i}:", f"        r = RH{i}",
                f"    x |= (r & {mask}) << {start}"]
    if info.counter is not None:
        start, mask = info.counter_field
        src.append(f"    x |= (counter & {mask}) << {start}")
    src.append(f"    return x.to_bytes({info.length}, 'little')")
    return src


def _lines_unpack(info: MessageLayout, env: dict) -> list[str]:
    src = ["def unpack(x):", "    ok = True"]
    out = []
    for i, (name, start, mask, sign, s) in enumerate(info.all_fields):
        env[f"N{i}"] = name
        env.update({f"OF{i}": s.offset, f"SC{i}": s.scale, f"RL{i}": s.raw_lo, f"RH{i}": s.raw_hi})
        src.append(f"    r = (x >> {start}) & {mask}")
        if sign:
            src += [f"    if r & {sign}:", f"        r -= {mask + 1}"]
        src += [f"    if r < RL{i} or r > RH{i}:", "        ok = False"]
        src.append(f"    v{i} = r" if s.integral else f"    v{i} = r * SC{i} + OF{i}")
        out.append(f"N{i}: v{i}")
    src.append("    return {" + ", ".join(out) + "}, ok")
    return src


def _compile(lines: list[str], env: dict, name: str, what: str):
    code = compile("\n".join(lines) + "\n", f"<rt.frames.compiled {what} {name}>", "exec")
    exec(code, env)     # noqa: S102 - source generated from the DBC layout above, no user text in it
    return env[what]


def packer(info: MessageLayout):
    """The compiled pack function of an integer-layout message (None if it has none)."""
    if info.user_fields is None:
        return None
    env = {"Slow": Slow}
    return _compile(_lines_pack(info, env), env, info.name, "pack")


def unpacker(info: MessageLayout):
    """The compiled unpack function of an integer-layout message (None if it has none)."""
    if info.all_fields is None:
        return None
    env: dict = {}
    return _compile(_lines_unpack(info, env), env, info.name, "unpack")
