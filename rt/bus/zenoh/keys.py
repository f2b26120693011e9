"""The Zenoh key layout of a channel, and the bus options that choose keys (tag, accept_from, stream,
lane). Pure: strings only.

    <prefix>/<channel>/frames[/<tag>]     the frame stream (a bus publishes on its tag's key)
    <prefix>/<channel>/log                the batched log stream (`ZenohBus.publish_log`)
    <prefix>/<channel>/lane/<period ms>   a sender's lane (`ZenohBus.flush_lane`)
    <prefix>/<channel>/members/<sender>   liveliness token of each open bus (sender id, 16 hex digits)
    <prefix>/<channel>/timing/<node>      where a node's time goes (`ZenohBus.publish_timing`; no frames)

What the options mean for users: docs/zenoh.md.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

KEY_PREFIX = "beips/can"
STREAMS = ("frames", "log")
_TAG_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


def as_list(v: Any) -> list[str]:
    """An option given as a list or a comma-separated string, as a list of strings."""
    if v is None:
        return []
    if isinstance(v, str):
        return [e.strip() for e in v.split(",") if e.strip()]
    return [str(e) for e in v]


def source_tag(key: str) -> str | None:
    """The sender's tag of a frame-stream sample key (`.../frames/<tag>`); None for an untagged sender,
    the log stream and lanes (their keys do not name the sender)."""
    head, sep, tag = key.rpartition("/frames/")
    return tag if sep and "/" not in tag else None


def lane_key(prefix: str, channel: str, period_ms: int) -> str:
    return f"{prefix}/{channel}/lane/{int(period_ms)}"


def timing_key(prefix: str, channel: str, node: str = "*") -> str:
    """The key of node `node`'s timing reports ('*': every node's, to subscribe)."""
    if node != "*" and not _TAG_RE.match(node):
        raise ValueError(f"bad node name {node!r} for a timing key: use letters, digits, '_', '-', '.'")
    return f"{prefix}/{channel}/timing/{node}"


@dataclass(frozen=True, slots=True)
class Keys:
    """The keys one bus uses."""
    tag: str | None
    accept_from: tuple[str, ...] | None
    stream: str
    lane: int | None
    publish: str                 # where this bus's frames go
    receive: tuple[str, ...]     # what it subscribes to
    log: str
    members: str


def channel_keys(prefix: str, channel: str, tag: Any = None, accept_from: Any = None,
                 stream: str = "frames", lane: Any = None) -> Keys:
    """Validate the key options of a bus (ValueError) and give its keys."""
    base = f"{prefix}/{channel}"
    tag = None if tag in (None, "") else str(tag)
    accept = tuple(as_list(accept_from)) or None
    for t in ((tag,) if tag else ()) + (accept or ()):
        if not _TAG_RE.match(t):
            raise ValueError(f"bad zenoh source tag {t!r}: use letters, digits, '_', '-', '.'")
    receive = [f"{base}/frames/{t}" for t in accept] if accept else [f"{base}/frames/**"]  # '**': untagged too
    if stream not in STREAMS:
        raise ValueError(f"bad zenoh stream {stream!r}: use 'frames' or 'log'")
    if stream == "log":
        if accept or tag:
            raise ValueError("a stream='log' bus is receive-only: no tag/accept_from")
        receive = [f"{base}/log"]
    period = None
    if lane not in (None, ""):
        try:
            period = int(lane)
        except (TypeError, ValueError):
            raise ValueError(f"bad zenoh lane {lane!r}: a period in ms (a positive integer)") from None
        if period <= 0 or str(lane).strip() != str(period):
            raise ValueError(f"bad zenoh lane {lane!r}: a period in ms (a positive integer)")
        if accept or stream == "log":
            raise ValueError("a zenoh lane= bus receives one sender's lane: no accept_from/stream=log")
        receive = [lane_key(prefix, channel, period)]
    return Keys(tag=tag, accept_from=accept, stream=stream, lane=period,
                publish=f"{base}/frames/{tag}" if tag else f"{base}/frames", receive=tuple(receive),
                log=f"{base}/log", members=f"{base}/members")
