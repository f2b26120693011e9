"""Sender identity (docs/security.md "Who may send what"): why a received frame cannot be from whom it
claims. A frame with one of the node's own identifiers is someone else's, on any bus; where the bus names
the sender (a Zenoh source tag, `frame.source`), a frame of another node must come from the node the DBC
names as its sender (or from one of `also`, e.g. the plant process for a controller)."""
from __future__ import annotations

from collections.abc import Iterable


class SenderCheck:
    """db: the cantools database; me: the DBC node names this node sends as; also: senders accepted for
    every message besides the DBC's; tags_required: an untagged frame of another node is refused too (on a
    bus where every node publishes under its DBC name)."""

    __slots__ = ("own_ids", "_may", "tags_required")

    def __init__(self, db, me: Iterable[str], *, also: Iterable[str] = (), tags_required: bool = False):
        me, also = frozenset(me), frozenset(also)
        self.own_ids = frozenset(m.frame_id for m in db.messages if me.intersection(m.senders))
        self._may = {m.frame_id: also.union(m.senders) for m in db.messages
                     if m.senders and not me.intersection(m.senders)}
        self.tags_required = tags_required

    def why(self, msg) -> str | None:
        """Why frame `msg` cannot be from whom it claims (None: it can)."""
        fid = msg.arbitration_id
        if fid in self.own_ids:
            return "carries one of this node's own identifiers"
        may = self._may.get(fid)
        if may is None:
            return None
        src = getattr(msg, "source", None)
        if src is not None and src not in may:
            return f"comes from {src}, the DBC's sender is {'/'.join(sorted(may))}"
        if src is None and self.tags_required:
            return f"comes from an untagged sender; on this bus {'/'.join(sorted(may))} publishes under its name"
        return None
