"""The counters of a controller node (`ControllerNode.stats`, `node_stats` in its summary): steps, frames
taken and dropped, clock and join events, sender-identity drops."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class NodeStats:
    steps: int = 0                 # controller steps executed (valid or safe)
    valid_steps: int = 0
    fault_steps: int = 0           # steps with an input missing (safe output, Fault in the ack)
    acks: int = 0
    cmd_frames: int = 0
    clock_frames: int = 0          # SimClock frames processed
    clock_repeats: int = 0         # SimClock with the same step index again (ignored)
    clock_gaps: int = 0            # SimClock step index not previous + 1: not stepped (see on_clock)
    clock_resyncs: int = 0         # the clock followed again at a new step index (plant restarted)
    rx_frames: int = 0             # input frames taken from the bus
    rejected: int = 0              # input frames decoded but not used (stale counter, NaN, out of range)
    dropped: int = 0               # input frames the codec refused (CRC, DLC, ...)
    ignored: int = 0               # frames of messages this node does not read
    tx_errors: int = 0
    compute_errors: int = 0        # controller/encode raised: safe output sent instead
    overruns: int = 0              # real-time steps that missed their deadline
    invalid_inputs: dict[str, int] = field(default_factory=dict)   # message -> steps it was missing/implausible
    implausible: dict[str, dict[str, int]] = field(default_factory=dict)   # message -> rule -> violations
    redundant_frames: int = 0      # accepted frames of optional (plausibility partner) messages
    hellos: int = 0                # join announcements sent (rt/timing/join.py)
    syncs: int = 0                 # Plant_Sync frames received
    re_acks: int = 0               # acknowledges sent again because Plant_Sync named them missing
    spoofed: int = 0               # frames dropped: their bus named a sender that may not send them
    own_id_frames: int = 0         # frames received with one of this node's own identifiers (spoofed)

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["invalid_inputs"] = dict(self.invalid_inputs)
        d["implausible"] = {m: dict(c) for m, c in self.implausible.items()}
        return d
