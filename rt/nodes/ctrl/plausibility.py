"""Receive-side plausibility supervision of status signals: detects stuck, offset and noise faults that
the codec cannot see (CRC, alive counter and range are all fine when a sensor is stuck or drifts).

Pure and deterministic: no I/O after construction, no clock - every sample carries its own time stamp
(sim time in lockstep, the node clock in real time). Rules come from `rt/nodes/ctrl/plausibility.toml`, every limit
with its source (thesis table/eq., the plant parameter it derives from, or "assumption: why"); derived
limits are computed from plant/params/klitsa.toml at load time (`DERIVED` below), not copied.

Rule kinds (x = the supervised signal, y = a second signal):

    rate    |dx + gain * dy| <= max_rate * dt + quant + gain_tol * |dy|    (+ relax_extra while a relax
            condition was seen within relax_s, e.g. a clutch lock after the clutch was disengaged)
            dx, dy between consecutive samples of the message, y in the same message (optional). Catches
            noise and the onset step of an offset (a constant offset is invisible to a rate check).
    pair    analytical redundancy: scale * x + offset (optionally clamped below) must agree with y of
            another message within tol + rel_tol * |y|. Evaluated at each y sample against the x samples
            within +-skew_s of it (the smallest error counts, so the two messages' phase does not matter),
            optionally only while a condition signal of y's message has a value. Catches offset, noise and
            stuck once the truth moves away.
    stuck   x bit-identical (the decoded value is a function of the raw bits) for >= min_samples samples
            while y changed by more than threshold since the first y sample of that run - not while a
            relax condition was seen within relax_s (a held value is the physics then, e.g. Vbatt in CV).

A violation flags the rule's `message` (the one the controller uses; with two disagreeing sources the
monitor cannot tell which is wrong, so it distrusts the controlling one: fail-safe). A flagged message
is implausible until no rule on it has fired for `recover_s` (the stated hysteresis). Partner messages
that are not required inputs of a node are optional: if they never arrive the rule does not run.

    mon = PlausibilityMonitor.for_inputs(("Helm_Cmd", "Drv1_Status", "DcBus_Status"))
    mon.extra_messages            -> ("Eng1_Signals",)   subscribe to these too (not required inputs)
    mon.observe("Drv1_Status", signals, t)             -> number of rules that fired on this sample
    mon.implausible(t)            -> ["Drv1_Status"]     messages to treat as invalid at t
    mon.counts                    -> {"Drv1_Status": {"pair:Speed~Eng1_Signals.Eng1_Speed": 3}}
"""
from __future__ import annotations

import math
from collections import deque
from pathlib import Path

DEFAULT_RULES = Path(__file__).with_name("plausibility.toml")
from rt.nodes.ctrl.plausibility_limits import DERIVED
_EPS = 1e-7


# ------------------------------------------------------------------------------------------ rules
class RuleError(ValueError):
    """A malformed rule file; the message names the file and the rule."""


class _Rule:
    """Base: `message` is the supervised (flagged) message; `watch` lists (message, handler)."""
    kind = ""
    __slots__ = ("id", "message", "signal", "fired", "limits")

    def messages(self) -> tuple[str, ...]:
        raise NotImplementedError


class RateRule(_Rule):
    kind = "rate"
    __slots__ = ("max_rate", "quant", "comp", "gain", "gain_tol", "relax", "relax_value", "relax_s",
                 "relax_extra", "min_dt", "_x", "_y", "_t", "_relax_t")

    def __init__(self, message, signal, max_rate, quant, comp=None, gain=0.0, gain_tol=0.0,
                 relax=None, relax_value=0.0, relax_s=0.0, relax_extra=0.0, min_dt=0.0):
        self.message, self.signal = message, signal
        # the sender samples the signal once per cycle: two frames that arrive closer together than that
        # (bunched by the transport or the scheduler in real time) are still one cycle apart at the source
        self.min_dt = float(min_dt)
        self.max_rate, self.quant = float(max_rate), float(quant)
        self.comp, self.gain, self.gain_tol = comp, float(gain), float(gain_tol)
        self.relax = relax                  # (message, signal) or None
        self.relax_value, self.relax_s, self.relax_extra = float(relax_value), float(relax_s), float(relax_extra)
        self.id = f"rate:{signal}" + (f"+{comp}" if comp else "")
        self._x = self._y = self._t = None
        self._relax_t = -math.inf

    def messages(self):
        return (self.message,) + ((self.relax[0],) if self.relax else ())

    def on(self, name, s, t):
        if self.relax is not None and name == self.relax[0]:
            v = s.get(self.relax[1])
            if v is not None and v == self.relax_value:
                self._relax_t = t
            if name != self.message:
                return None
        x = s.get(self.signal)
        if x is None:
            return None
        y = s.get(self.comp, 0.0) if self.comp else 0.0
        px, py, pt = self._x, self._y, self._t
        self._x, self._y, self._t = x, y, t
        if px is None:
            return None
        dt = t - pt
        if dt < self.min_dt:
            dt = self.min_dt
        dy = y - py
        lim = self.max_rate * dt + self.quant + self.gain_tol * abs(dy)
        if t - self._relax_t <= self.relax_s + _EPS:
            lim += self.relax_extra
        r = (x - px) + self.gain * dy
        if abs(r) > lim:
            return f"step {r:+.4g} > {lim:.4g} in {dt * 1e3:.0f} ms"
        return None


class _PartnerRule(_Rule):
    """A rule on a signal and a partner signal of another message (pair, stuck)."""
    __slots__ = ()

    def messages(self):
        return (self.message, self.partner)


class PairRule(_PartnerRule):
    kind = "pair"
    __slots__ = ("partner", "psignal", "scale", "offset", "clamp_min", "tol", "rel_tol", "skew_s",
                 "cond", "cond_value", "_hist", "_pend")

    def __init__(self, message, signal, partner, psignal, tol, rel_tol=0.0, skew_s=0.0, scale=1.0,
                 offset=0.0, clamp_min=None, cond=None, cond_value=1.0):
        self.message, self.signal, self.partner, self.psignal = message, signal, partner, psignal
        self.tol, self.rel_tol, self.skew_s = float(tol), float(rel_tol), float(skew_s)
        self.scale, self.offset = float(scale), float(offset)
        self.clamp_min = None if clamp_min is None else float(clamp_min)
        self.cond, self.cond_value = cond, float(cond_value)     # signal of the partner message
        self.id = f"pair:{signal}~{partner}.{psignal}"
        self._hist: deque = deque(maxlen=6)
        self._pend = None

    def on(self, name, s, t):
        if name == self.message:
            x = s.get(self.signal)
            if x is None:
                return None
            x = x * self.scale + self.offset
            if self.clamp_min is not None and x < self.clamp_min:
                x = self.clamp_min
            self._hist.append((t, x))
        if name == self.partner:
            y = s.get(self.psignal)
            if y is None or (self.cond is not None and s.get(self.cond) != self.cond_value):
                self._pend = None
            else:
                self._pend = (t, y)
        p, h = self._pend, self._hist
        if p is None or not h or h[-1][0] < p[0] - _EPS:
            return None                     # wait for the x sample of the same instant
        self._pend = None
        tp, y = p
        w = self.skew_s + _EPS
        err = min((abs(x - y) for tx, x in h if abs(tx - tp) <= w), default=None)
        if err is None:
            return None                     # no x sample near that y sample (lost): cannot judge
        lim = self.tol + self.rel_tol * abs(y)
        if err > lim:
            return f"|{self.signal} - {self.psignal}| = {err:.4g} > {lim:.4g}"
        return None


class StuckRule(_PartnerRule):
    kind = "stuck"
    __slots__ = ("partner", "psignal", "min_samples", "threshold", "relax", "relax_value", "relax_s",
                 "_x", "_n", "_t0", "_ref", "_relax_t")

    def __init__(self, message, signal, partner, psignal, min_samples, threshold, relax=None, relax_value=0.0,
                 relax_s=0.0):
        self.message, self.signal, self.partner, self.psignal = message, signal, partner, psignal
        self.min_samples, self.threshold = int(min_samples), float(threshold)
        # (message, signal) whose value relax_value, seen within relax_s, makes a held value expected
        # (e.g. the charger in CV holds the battery terminal voltage while the current decays)
        self.relax, self.relax_value, self.relax_s = relax, float(relax_value), float(relax_s)
        self.id = f"stuck:{signal}~{psignal}"
        self._x = None
        self._n = 0
        self._t0 = -math.inf
        self._ref = None
        self._relax_t = -math.inf

    def messages(self):
        return (self.message, self.partner) + ((self.relax[0],) if self.relax else ())

    def on(self, name, s, t):
        if self.relax is not None and name == self.relax[0]:
            v = s.get(self.relax[1])
            if v is not None and v == self.relax_value:
                self._relax_t = t
        if name == self.message:
            x = s.get(self.signal)
            if x is None:
                return None
            if x == self._x:
                self._n += 1
            else:
                self._x, self._n, self._t0, self._ref = x, 1, t, None
        if name != self.partner:
            return None
        y = s.get(self.psignal)
        if y is None or t < self._t0 - _EPS:
            return None
        if self._ref is None:
            self._ref = y
            return None
        if t - self._relax_t <= self.relax_s + _EPS:
            self._ref = y                   # a held value is expected now: judge only what follows
            return None
        if self._n >= self.min_samples and abs(y - self._ref) > self.threshold:
            return f"{self.signal} = {self._x:.6g} for {self._n} samples while {self.psignal} moved {y - self._ref:+.4g}"
        return None


# ------------------------------------------------------------------------------------------ loading
def _limit(spec, key, p, where, default=None):
    """A limit `{ value | derive, unit, source }` -> (float, unit, source)."""
    v = spec.get(key)
    if v is None:
        if default is not None:
            return default, "", "default"
        raise RuleError(f"{where}: missing '{key}'")
    if not isinstance(v, dict) or "source" not in v or ("value" in v) == ("derive" in v):
        raise RuleError(f"{where}: '{key}' must be {{ value = ... | derive = ..., unit = ..., source = ... }}")
    if "derive" in v:
        fn = DERIVED.get(v["derive"])
        if fn is None:
            raise RuleError(f"{where}: '{key}': unknown derivation {v['derive']!r}; known: {', '.join(DERIVED)}")
        val = float(fn(p)) * float(v.get("factor", 1.0))
    else:
        val = float(v["value"])
    if not math.isfinite(val):
        raise RuleError(f"{where}: '{key}' is not finite")
    return val, v.get("unit", ""), v["source"]


def _ref(s, where):
    """'Message.Signal' -> (message, signal)."""
    if not isinstance(s, str) or s.count(".") != 1:
        raise RuleError(f"{where}: expected 'Message.Signal', got {s!r}")
    return tuple(s.split("."))


def _cycle_s(message: str) -> float:
    """DBC cycle time of a message in s (0 if it has none)."""
    from rt.frames import database
    m = database.default_database().get_message_by_name(message)
    return (m.cycle_time or 0) / 1000.0


def load_rules(path: str | Path | None = None, params=None):
    """(rules, recover_s) from a rule file (each rule keeps its limits with value, unit and source)."""
    path = Path(path) if path is not None else DEFAULT_RULES
    if params is None or isinstance(params, str):
        from plant.params import load
        params = load(params or "klitsa")
    from rt.base.files import load_toml
    data = load_toml(path, str(path), RuleError)
    recover_s, _, _ = _limit(data, "recover_s", params, str(path))
    rules = []
    for i, r in enumerate(data.get("rule", [])):
        where = f"{path}: rule {i + 1} ({r.get('kind')} {r.get('signal')})"
        kind = r.get("kind")
        msg, sig = _ref(r.get("signal"), where)
        lim = {}

        def L(key, default=None):
            v = _limit(r, key, params, where, default)
            lim[key] = v
            return v[0]
        if kind == "rate":
            comp = r.get("comp")
            if comp is not None:
                cm, comp = _ref(comp, where)
                if cm != msg:
                    raise RuleError(f"{where}: comp must be a signal of {msg}")
            relax = _ref(r["relax"], where) if "relax" in r else None
            rule = RateRule(msg, sig, L("max_rate"), L("quant"), comp=comp,
                            gain=L("gain", 0.0) if comp else 0.0, gain_tol=L("gain_tol", 0.0) if comp else 0.0,
                            relax=relax, relax_value=float(r.get("relax_value", 0)),
                            relax_s=L("relax_s", 0.0) if relax else 0.0,
                            relax_extra=L("relax_extra", 0.0) if relax else 0.0,
                            min_dt=_cycle_s(msg))
        elif kind == "pair":
            pm, ps = _ref(r.get("partner"), where)
            cond = r.get("when")
            if cond is not None:
                cm, cond = _ref(cond, where)
                if cm != pm:
                    raise RuleError(f"{where}: 'when' must be a signal of the partner {pm}")
            rule = PairRule(msg, sig, pm, ps, L("tol"), rel_tol=L("rel_tol", 0.0), skew_s=L("skew_s"),
                            scale=float(r.get("scale", 1.0)), offset=float(r.get("offset", 0.0)),
                            clamp_min=r.get("clamp_min"), cond=cond, cond_value=float(r.get("when_value", 1)))
        elif kind == "stuck":
            pm, ps = _ref(r.get("partner"), where)
            relax = _ref(r["relax"], where) if "relax" in r else None
            rule = StuckRule(msg, sig, pm, ps, int(L("min_samples")), L("threshold"), relax=relax,
                             relax_value=float(r.get("relax_value", 0)), relax_s=L("relax_s", 0.0) if relax else 0.0)
        else:
            raise RuleError(f"{where}: unknown kind {kind!r} (rate, pair, stuck)")
        rule.limits = lim
        rules.append(rule)
    return rules, recover_s


# ------------------------------------------------------------------------------------------ monitor
class PlausibilityMonitor:
    """Runs rules on decoded samples; see the module docstring."""

    def __init__(self, rules, recover_s: float, required: tuple[str, ...] | None = None):
        self.rules = list(rules)
        self.recover_s = float(recover_s)
        self._by_msg: dict[str, list] = {}
        for r in self.rules:
            for m in r.messages():
                lst = self._by_msg.setdefault(m, [])
                if r not in lst:
                    lst.append(r)
        req = set(required or ())
        self.extra_messages = tuple(sorted({m for m in self._by_msg if m not in req})) if required is not None else ()
        self.counts: dict[str, dict[str, int]] = {}
        self.detections = 0
        self.events: deque = deque(maxlen=50)       # (t, message, rule id, detail)
        self._bad: dict[str, float] = {}            # message -> time of its last violation

    @classmethod
    def for_inputs(cls, inputs, path=None, params=None) -> "PlausibilityMonitor":
        """The rules of `path` (default rt/nodes/ctrl/plausibility.toml) whose supervised message is one of `inputs`."""
        rules, recover_s = load_rules(path, params)
        inputs = tuple(inputs)
        return cls([r for r in rules if r.message in inputs], recover_s, required=inputs)

    @property
    def messages(self) -> tuple[str, ...]:
        return tuple(self._by_msg)

    def observe(self, name: str, signals: dict, t: float) -> int:
        """One accepted sample of message `name` at time t; returns how many rules fired."""
        rules = self._by_msg.get(name)
        if not rules:
            return 0
        n = 0
        for r in rules:
            why = r.on(name, signals, t)
            if why is not None:
                n += 1
                m = r.message
                c = self.counts.get(m)
                if c is None:
                    c = self.counts[m] = {}
                c[r.id] = c.get(r.id, 0) + 1
                self._bad[m] = t
                self.detections += 1
                self.events.append((round(t, 4), m, r.id, why))
        return n

    def implausible(self, t: float) -> list[str]:
        """Messages with a violation within the last recover_s at time t."""
        if not self._bad:
            return []
        lim = self.recover_s - _EPS
        return [m for m, tb in self._bad.items() if t - tb < lim]

    def summary(self) -> dict:
        return {"recover_s": self.recover_s, "detections": self.detections,
                "counts": {m: dict(c) for m, c in self.counts.items()},
                "events": [list(e) for e in self.events]}

    def provenance(self) -> list[dict]:
        return [{"id": r.id, "message": r.message, "limits": {k: {"value": v, "unit": u, "source": s}
                                                               for k, (v, u, s) in r.limits.items()}}
                for r in self.rules]
