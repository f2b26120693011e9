"""rt/telemetry/node.py without a bus: EventTail (the side file's new lines into the recording, bounded
against files that are not a side file) and the flush rate."""
from __future__ import annotations

import json
import os

from types import SimpleNamespace

from rt.telemetry.node import FAST_FLUSH_S, FAST_FRAMES_PER_S, EventTail, TelemetryNode


class _Log:
    def __init__(self):
        self.events = []

    def log_event_at(self, key, level, text, t, wall):
        self.events.append((t, text))


def test_new_lines_land_once_a_partial_line_waits_for_its_end(tmp_path):
    p, lg = tmp_path / "can.events.jsonl", _Log()
    tail = EventTail(p)
    assert tail.feed(lg) == 0                            # not there yet: looked for again later
    p.write_text(json.dumps({"t": 1.5, "kind": "helm", "set": {"Drv1SpeedRef": 900}}) + "\n" + '{"t": 2')
    tail.feed(lg)
    with open(p, "a") as f:
        f.write(', "kind": "param", "key": "hotel.p", "value": 3, "old": 2}\nnot json\n')
    tail.feed(lg)
    assert [t for t, _ in lg.events] == [1.5, 2.0] and "helm set Drv1SpeedRef=900" in lg.events[0][1]
    assert tail.bad == 1


def test_a_fifo_is_never_opened_and_an_endless_line_is_dropped(tmp_path):
    fifo, lg = tmp_path / "fifo.jsonl", _Log()
    os.mkfifo(fifo)
    assert EventTail(fifo).feed(lg) == 0                 # returns: opening a FIFO would block the node
    big = tmp_path / "big.jsonl"
    big.write_bytes(b"x" * (3 * EventTail.READ_BYTES))  # no newline in 3 MiB
    tail = EventTail(big)
    for _ in range(3):
        tail.feed(lg)
    assert tail.pos == 3 * EventTail.READ_BYTES and len(tail._part) <= EventTail.MAX_LINE and tail.bad >= 1


def test_batches_grow_to_one_a_second_only_while_frames_come_fast():
    """Frames at the real-time rate of the bench (~1200/s): the --flush-hz period; at 10x: FAST_FLUSH_S."""
    stats = SimpleNamespace(frames=0)
    node = SimpleNamespace(logger=SimpleNamespace(stats=stats), _last_flush=(0.0, 0))
    wait = TelemetryNode._flush_wait
    stats.frames = 300                                    # 0.25 s at 1200 frames/s
    assert wait(node, 0.25, 0.25) == 0.25
    stats.frames += 3000                                  # 0.25 s at 12000 frames/s
    assert wait(node, 0.5, 0.25) == FAST_FLUSH_S
    stats.frames += int(FAST_FRAMES_PER_S * 0.5)          # back below the threshold
    assert wait(node, 1.5, 0.25) == 0.25
