"""Study files of `beips sweep`: parse, validate (one clear message per error) and expand the grid.

    [study]   name, out (results directory, relative to the study file), days_per_year
    [base]    profile | log (+ gps), start, until, dt, fast, fast_dt, dynamics, damping, soc0, charge, hotel_kw, params,
              record_s, crossings_per_day, cycle_life; [base.schedule] crossings, berth_s (a day built
              from a single-crossing profile, rt/offline/studies/schedule.py)
    [axes]    "battery.n_parallel" = [16, 20, 24] | { start, stop, num } | { start, stop, step };
              parameter axes are any numeric parameter of the set; special axes: damping, hotel_kw,
              berth_s, crossings, soc0, charge
    [constraints]  soc_min, soc_max, life_years_min, soc_end_min (the last two optional)

Points are the Cartesian product of the axes in file order (the last axis varies fastest); each point has
a key (hash of the resolved base, the point's effective settings and the input files' contents) that names
its result in the store. The effective settings are what the point runs with - a parameter value equal to
the base set's, or a special axis at the base's value, is the same point as one without that axis, and
gets the same key.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from plant.drivetrain import DAMPING_MODELS as DAMPING
from plant.profiles import RANGES
from rt.base.check import check_choice, check_keys, check_number, shown, suggest
from rt.base.files import load_toml

SCHEMA = 2                 # bump when a point's result would change for the same key
DYNAMICS = ("prescribed", "1dof", "3dof")
CHARGE = ("profile", "rapid", "full")
SPECIAL_AXES = {"damping": "gearbox/PTO damping model (OfflineSim argument): 'revised' or 'linear'",
                "hotel_kw": "constant AC hotel load [kW] replacing the profile's hotel_kw column",
                "berth_s": "berth time per crossing [s] of the day schedule",
                "crossings": "crossings per day of the day schedule",
                "soc0": "initial state of charge (0..1]",
                "charge": "berth charges: 'profile', 'rapid' or 'full' (OfflineSim argument)"}
BASE_KEYS = ("profile", "log", "gps", "start", "until", "dt", "fast", "fast_dt", "dynamics", "damping", "soc0",
             "charge", "hotel_kw", "params", "record_s", "crossings_per_day", "cycle_life", "schedule")
SCHEDULE_KEYS = ("crossings", "berth_s")
STUDY_KEYS = ("name", "out", "days_per_year")
CONSTRAINT_KEYS = ("soc_min", "soc_max", "life_years_min", "soc_end_min")
TOP_KEYS = ("study", "base", "axes", "constraints")
MAX_POINTS = 100000
HOTEL_KW_MAX = RANGES["hotel_kw"][1]    # a constant hotel load: the profile column's range (plant/profiles)
BERTH_S_MAX = 86400.0                   # a berth time of at most a day


class StudyError(ValueError):
    """A study file is malformed; the message names the file and the key."""


@dataclass
class Study:
    path: Path
    name: str
    out: Path
    base: dict
    axes: dict[str, list]
    constraints: dict
    days_per_year: float
    points: list[dict] = field(default_factory=list)
    fingerprint: str = ""          # digest of the files the scenario reads (inputs(base))
    base_values: dict = field(default_factory=dict)   # parameter axis -> the base set's value

    def key(self, point: dict) -> str:
        return point_key(self.base, effective_point(self.base, point, self.base_values), self.fingerprint)


def effective_point(base: dict, point: dict, base_values: dict) -> dict:
    """What a point runs with: the parameter changes that differ from the base set, and every special
    setting at its effective value (the point's, else the base's) - so that an axis repeating the base
    value does not make a new point."""
    changes = {k: v for k, v in point.items() if "." in k and not _same(v, base_values.get(k))}
    eff = {"params": changes, "damping": point.get("damping", base["damping"]),
           "charge": point.get("charge", base["charge"]), "soc0": float(point.get("soc0", base["soc0"])),
           "hotel_kw": point.get("hotel_kw", base.get("hotel_kw"))}
    if "schedule" in base:
        sch = base["schedule"]
        eff["crossings"] = int(point.get("crossings", sch.get("crossings", base["crossings_per_day"])))
        # a crossings axis makes the schedule the operating day (metrics.scenario)
        eff["day_crossings"] = eff["crossings"] if "crossings" in point else base["crossings_per_day"]
        b = point.get("berth_s", sch.get("berth_s"))
        eff["berth_s"] = None if b is None else float(b)
    return eff


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)) or not isinstance(b, (int, float)):
        return a == b
    return float(a) == float(b)


def point_key(base: dict, point: dict, fingerprint: str = "") -> str:
    blob = json.dumps({"schema": SCHEMA, "base": base, "point": point, "files": fingerprint},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def inputs(base: dict) -> list[Path]:
    """The files a point's result depends on besides the code: profile or log (+ GPS), the parameter
    set and overlay, the cycle-life curve."""
    from plant.params import PARAM_DIR
    from plant.profiles import PROFILE_DIR
    from .cycle_life import CURVE_FILE
    files = [PARAM_DIR / "klitsa.toml", Path(base.get("cycle_life", CURVE_FILE))]
    if "log" in base:
        files += [Path(base["log"])] + ([Path(base["gps"])] if "gps" in base else [])
    else:
        prof = base["profile"]
        files.append(Path(prof) if prof.endswith(".csv") else PROFILE_DIR / f"{prof}.csv")
    if "params" in base:
        files.append(Path(base["params"]))
    return files


def model_files() -> list[Path]:
    """The code and data a point's result depends on: the physics, the control laws, the frame periods the
    offline runner takes from the DBC, the runner, the controller contract, the accounting, the replay and the study metrics."""
    import controllers
    import dbc
    import plant
    import rt.offline
    roots = [Path(plant.__file__).parent, Path(controllers.__file__).parent]
    files = [f for r in roots for f in r.rglob("*") if f.is_file() and f.suffix in (".py", ".toml", ".csv", ".json", ".npz")]
    here = Path(rt.offline.__file__).parent.parent
    files += [*sorted((here / "offline").glob("*.py")), *sorted((here / "contract").glob("*.py")),
              *sorted((here / "summary").glob("*.py")), *sorted((here / "offline" / "replay").glob("*.py")),
              *sorted((here / "offline" / "studies").glob("*.py")), *sorted(Path(dbc.__file__).parent.glob("*.dbc"))]
    return sorted(set(files))


def fingerprint(base: dict) -> str:
    h = hashlib.sha256()
    for f in model_files():
        h.update(str(f.name).encode())
        h.update(hashlib.sha256(f.read_bytes()).digest())
    for f in inputs(base):
        h.update(f.name.encode())
        h.update(hashlib.sha256(f.read_bytes()).digest() if f.exists() else b"missing")
    return h.hexdigest()[:16]


def _unknown(where: str, keys, known) -> None:
    check_keys(keys, known, where, error=StudyError)


def _num(where: str, v, lo=None, hi=None, lo_open=False, integer=False) -> float:
    check_number(v, f"{where}:", lo, hi, lo_open=lo_open, integer=integer, error=StudyError)
    return int(v) if integer else float(v)


def _choice(where: str, v, choices) -> str:
    return check_choice(v, f"{where}:", choices, error=StudyError)


def expand_values(where: str, spec) -> list:
    """A list as given, or {start, stop, num} (inclusive linspace) or {start, stop, step} (inclusive)."""
    if isinstance(spec, list):
        if not spec:
            raise StudyError(f"{where}: empty list")
        return list(spec)
    if isinstance(spec, dict):
        _unknown(where, spec, ("start", "stop", "num", "step"))
        if "start" not in spec or "stop" not in spec or ("num" in spec) == ("step" in spec):
            raise StudyError(f"{where}: a range needs start, stop and one of num or step")
        a, b = _num(f"{where}.start", spec["start"]), _num(f"{where}.stop", spec["stop"])
        if "num" in spec:
            n = _num(f"{where}.num", spec["num"], 1, MAX_POINTS, integer=True)
            vals = [a] if n == 1 else [a + (b - a) * i / (n - 1) for i in range(n)]
        else:
            s = _num(f"{where}.step", spec["step"], 0, lo_open=True)
            if b < a:
                raise StudyError(f"{where}: stop {b:g} below start {a:g}")
            n = int(math.floor((b - a) / s + 1e-9)) + 1
            if n > MAX_POINTS:
                raise StudyError(f"{where}: {n} values (more than {MAX_POINTS})")
            vals = [a + i * s for i in range(n)]
        ints = all(isinstance(spec[k], int) and not isinstance(spec[k], bool)
                   for k in ("start", "stop", "step") if k in spec)
        return [int(round(v)) if ints and float(round(v, 9)).is_integer() else round(v, 12) for v in vals]
    return [spec]


def _check_axis_value(where: str, axis: str, v, pset):
    if axis == "damping":
        return _choice(where, v, DAMPING)
    if axis == "charge":
        return _choice(where, v, CHARGE)
    if axis == "hotel_kw":
        return _num(where, v, 0.0, HOTEL_KW_MAX)
    if axis == "berth_s":
        return _num(where, v, 0.0, BERTH_S_MAX, lo_open=True)
    if axis == "crossings":
        return _num(where, v, 1, 100, integer=True)
    if axis == "soc0":
        return _num(where, v, 0.0, 1.0, lo_open=True)
    from plant.params import ParameterError
    from rt.base.params import check_value
    sec, _, key = axis.partition(".")
    base = getattr(pset, sec).get(key)
    if isinstance(base, bool) or not isinstance(base, (int, float)):
        raise StudyError(f"{where}: parameter {axis} is not a number (only numeric parameters can be axes)")
    try:
        check_value(where, base, v, key=axis)
    except ParameterError as exc:
        raise StudyError(str(exc)) from None
    return int(v) if isinstance(base, int) else float(v)


def _param_keys(pset) -> list[str]:
    return [f"{s}.{k}" for s in pset.sections() for k in getattr(pset, s).as_dict()]


def load_study(path: str | Path, out: str | Path | None = None) -> Study:
    """Parse and validate a study file; StudyError (one line) on any problem."""
    path = Path(path)
    fn = path.name
    data = load_toml(path, fn, StudyError)
    _unknown(fn, data, TOP_KEYS)
    for t in TOP_KEYS:
        if t in data and not isinstance(data[t], dict):
            raise StudyError(f"{fn}: '{t}' must be a [table]")
    st = data.get("study", {})
    _unknown(f"{fn}: [study]", st, STUDY_KEYS)
    name = str(st.get("name", path.stem))
    days_per_year = _num(f"{fn}: [study] days_per_year", st.get("days_per_year", 365), 1, 366)
    outdir = Path(out) if out is not None else (path.parent / str(st.get("out", f"{path.stem}-results")))
    base = _base(fn, path.parent, data.get("base", {}))
    from plant.params import ParameterError
    from rt.base.params import resolve
    try:
        pset = resolve(base.get("params"))
    except ParameterError as exc:
        raise StudyError(f"{fn}: [base] params: {exc}") from None
    axes = _axes(fn, data.get("axes", {}), pset)
    if ("berth_s" in axes or "crossings" in axes) and "schedule" not in base:
        base["schedule"] = {}
    if "schedule" in base:
        _check_schedule_base(fn, base)
    n = math.prod(len(v) for v in axes.values())
    if n > MAX_POINTS:
        raise StudyError(f"{fn}: {n} design points (more than {MAX_POINTS})")
    constraints = _constraints(fn, data.get("constraints", {}), pset)
    study = Study(path, name, outdir, base, axes, constraints, days_per_year, fingerprint=fingerprint(base))
    study.base_values = {a: getattr(pset, a.partition(".")[0]).get(a.partition(".")[2]) for a in axes if "." in a}
    names = list(axes)
    study.points = [dict(zip(names, combo)) for combo in itertools.product(*(axes[a] for a in names))]
    return study


def _axes(fn: str, axes_in: dict, pset) -> dict[str, list]:
    """The [axes] table checked and expanded: axis -> its values."""
    if not axes_in:
        raise StudyError(f"{fn}: [axes] is missing or empty: name at least one parameter to vary")
    known = list(SPECIAL_AXES) + _param_keys(pset)
    items = []
    for axis, spec in axes_in.items():       # unquoted dotted keys (battery.n_parallel = ...) nest in TOML
        if isinstance(spec, dict) and axis in pset.sections():
            items += [(f"{axis}.{k}", v) for k, v in spec.items()]
        else:
            items.append((axis, spec))
    axes = {}
    for axis, spec in items:
        where = f"{fn}: [axes] {axis}"
        if axis not in known:
            raise StudyError(f"{where}: unknown axis{suggest(axis, known, 0.5)} (parameter axes are dotted keys of "
                             f"plant/params/klitsa.toml; special axes: {', '.join(SPECIAL_AXES)})")
        vals = [_check_axis_value(f"{where}[{i}]", axis, v, pset)
                for i, v in enumerate(expand_values(where, spec))]
        if len(set(map(repr, vals))) != len(vals):
            raise StudyError(f"{where}: repeated values {shown(vals, 120)}")
        axes[axis] = vals
    return axes


def _constraints(fn: str, con: dict, pset) -> dict:
    _unknown(f"{fn}: [constraints]", con, CONSTRAINT_KEYS)
    prot = pset.protection
    constraints = {"soc_min": _num(f"{fn}: [constraints] soc_min", con.get("soc_min", prot.batt_soc_min), 0, 1),
                   "soc_max": _num(f"{fn}: [constraints] soc_max", con.get("soc_max", prot.batt_soc_max), 0, 1),
                   "life_years_min": (None if "life_years_min" not in con else
                                      _num(f"{fn}: [constraints] life_years_min", con["life_years_min"], 0)),
                   "soc_end_min": (None if "soc_end_min" not in con else
                                   _num(f"{fn}: [constraints] soc_end_min", con["soc_end_min"], 0, 1))}
    if constraints["soc_min"] >= constraints["soc_max"]:
        raise StudyError(f"{fn}: [constraints] soc_min must be below soc_max")
    return constraints


def _base(fn: str, root: Path, b: dict) -> dict:
    """The [base] table checked, paths resolved against the study file's folder."""
    where = f"{fn}: [base]"
    _unknown(where, b, BASE_KEYS)
    out: dict = _base_source(where, root, b)
    out["start"] = _num(f"{where} start", b.get("start", 0.0), 0.0)
    if "until" in b:
        out["until"] = _num(f"{where} until", b["until"], 0.0, lo_open=True)
    out["dt"] = _num(f"{where} dt", b.get("dt", 0.05), 1e-4, 0.1)
    _base_fast(where, b, out)
    # a replayed log without a GPS track has no speed over ground: the hull computes it (as beips replay)
    dyn0 = "1dof" if "log" in out and "gps" not in out else "prescribed"
    out["dynamics"] = _choice(f"{where} dynamics", b.get("dynamics", dyn0), DYNAMICS)
    out["damping"] = _choice(f"{where} damping", b.get("damping", "revised"), DAMPING)
    out["charge"] = _choice(f"{where} charge", b.get("charge", "profile"), CHARGE)
    out["soc0"] = _num(f"{where} soc0", b.get("soc0", 1.0), 0.0, 1.0, lo_open=True)
    if "hotel_kw" in b:
        out["hotel_kw"] = _num(f"{where} hotel_kw", b["hotel_kw"], 0.0, HOTEL_KW_MAX)
    out["record_s"] = _num(f"{where} record_s", b.get("record_s", 1.0), out["dt"], 60.0)
    out["crossings_per_day"] = _num(f"{where} crossings_per_day", b.get("crossings_per_day", 18), 1, 100,
                                    integer=True)
    for key in ("params", "cycle_life"):
        if key in b:
            p = (root / str(b[key])).resolve()
            if not p.exists():
                raise StudyError(f"{where} {key}: no such file {p}")
            out[key] = str(p)
    if "cycle_life" in out:
        from .cycle_life import load_curve
        try:
            load_curve(out["cycle_life"])
        except ValueError as exc:
            raise StudyError(f"{where} cycle_life: {exc}") from None
    if "schedule" in b:
        out["schedule"] = _base_schedule(where, b["schedule"])
    return out


def _base_source(where: str, root: Path, b: dict) -> dict:
    """profile (a name or a CSV) or log (+ gps): what the base scenario is made of."""
    out: dict = {}
    if "log" in b:
        if "profile" in b:
            raise StudyError(f"{where}: give either profile or log, not both")
        out["log"] = str((root / str(b["log"])).resolve())
        if not Path(out["log"]).exists():
            raise StudyError(f"{where} log: no such file {out['log']}")
        try:
            from rt.offline.replay import load_replay_profile  # noqa: F401  (called per point, lazily)
        except ImportError as exc:
            raise StudyError(f"{where} log: replaying a DAQ log needs rt.offline.replay.load_replay_profile, "
                             f"not available here ({exc})") from None
        if "gps" in b:
            out["gps"] = str((root / str(b["gps"])).resolve())
            if not Path(out["gps"]).exists():
                raise StudyError(f"{where} gps: no such file {out['gps']}")
        return out
    if "gps" in b:
        raise StudyError(f"{where}: gps needs log (a replayed DAQ log)")
    prof = str(b.get("profile", "LP1"))
    if prof.endswith(".csv"):
        prof = str((root / prof).resolve())
        from rt.base.check import ConfigError
        from rt.base.files import load_profile
        try:
            load_profile(prof, f"{where} profile")          # bounded, every value in its range
        except ConfigError as exc:
            raise StudyError(str(exc)) from None
    else:
        from plant.profiles import available
        if prof not in available():
            raise StudyError(f"{where} profile: no profile {shown(prof)}{suggest(prof, available(), 0.5)} "
                             f"(available: {', '.join(available())}, or a CSV path)")
    out["profile"] = prof
    return out


def _base_fast(where: str, b: dict, out: dict) -> None:
    if "fast" in b:
        if not isinstance(b["fast"], bool):
            raise StudyError(f"{where} fast: {shown(b['fast'])} must be true or false")
        if b["fast"]:
            out["fast"] = True
    if "fast_dt" in b:
        if not out.get("fast"):
            raise StudyError(f"{where} fast_dt: applies only with fast = true")
        out["fast_dt"] = _num(f"{where} fast_dt", b["fast_dt"], out["dt"], 0.2)
        if abs(out["fast_dt"] / out["dt"] - round(out["fast_dt"] / out["dt"])) > 1e-9:
            raise StudyError(f"{where} fast_dt: {out['fast_dt']:g} s must be a multiple of dt {out['dt']:g} s")


def _base_schedule(where: str, s) -> dict:
    if not isinstance(s, dict):
        raise StudyError(f"{where}: schedule must be a table [base.schedule]")
    _unknown(f"{where}.schedule", s, SCHEDULE_KEYS)
    out = {}
    if "crossings" in s:
        out["crossings"] = _num(f"{where}.schedule crossings", s["crossings"], 1, 100, integer=True)
    if "berth_s" in s:
        out["berth_s"] = _num(f"{where}.schedule berth_s", s["berth_s"], 0.0, BERTH_S_MAX, lo_open=True)
    return out


def _check_schedule_base(fn: str, base: dict) -> None:
    if "log" in base:
        raise StudyError(f"{fn}: a day schedule (berth_s, crossings) needs a single-crossing profile as "
                         "the base, not a replayed log")
    from plant.profiles import load_profile
    prof = load_profile(base["profile"])
    if max(prof.columns["crossing"]) > 1:
        raise StudyError(f"{fn}: profile '{base['profile']}' already is a day of "
                         f"{int(max(prof.columns['crossing']))} crossings; a day schedule (berth_s, "
                         "crossings) is built from a single-crossing profile such as LP1")
    if "berth" not in prof.phase:
        raise StudyError(f"{fn}: profile '{base['profile']}' has no berth phase to build a schedule from")
