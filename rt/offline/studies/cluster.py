"""Run a study's points on Dask distributed, resumable.

Store: OUT/points/<key>.json, one file per finished point (ok or error), written atomically by the client
as each point completes; a rerun skips every key already stored (`retry_failed` reruns the errors).
Each record carries the SHA-256 `digest` of its own content, its key included (`record_digest`), checked
on load (`load_done`): a record that is torn, edited, not an object, stored under another point's key,
or too big or deep to read is not used - its point is computed again and the record counted in the
report (`Done.bad`).
Cluster: a LocalCluster on 127.0.0.1 (one single-threaded worker process per core, no dashboard unless
asked, then on 127.0.0.1) or an existing scheduler address (`tcp://HOST:8786`).
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Callable

MAX_RECORD_BYTES = 4 * 1024 * 1024         # a point record (metrics and a short traceback) is a few KB


class Done(dict):
    """key -> record of the points stored and verified; `bad`: [(file name, why)] of the records that
    failed their check (their points are computed again)."""

    def __init__(self):
        super().__init__()
        self.bad: list[tuple[str, str]] = []


def store_dir(out: Path) -> Path:
    return Path(out) / "points"


def record_digest(rec: dict) -> str:
    """The SHA-256 of a record's content without its `digest` (canonical JSON: sorted keys)."""
    body = {k: v for k, v in rec.items() if k != "digest"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":"), default=str).encode()).hexdigest()


def check_record(rec, key: str, key_of: Callable[[dict], str] | None = None) -> str | None:
    """Why the record stored under `key` cannot be used, or None. `key_of`: the study's point -> key, to
    check that the record's point is the one its key names."""
    if not isinstance(rec, dict):
        return f"not a record but {type(rec).__name__}"
    if "digest" not in rec:
        return "no digest"
    if rec.get("key") != key:
        return f"the record of key {str(rec.get('key'))[:20]!r}, not of {key!r}"
    if rec["digest"] != record_digest(rec):
        return "its digest does not match its content (edited or damaged)"
    if rec.get("status") not in ("ok", "error") or (rec["status"] == "ok" and not isinstance(rec.get("metrics"), dict)):
        return "no status and metrics"
    if key_of is not None and isinstance(rec.get("point"), dict) and key_of(rec["point"]) != key:
        return "its point is not the one its key names"
    return None


def load_done(out: Path, retry_failed: bool = False, key_of: Callable[[dict], str] | None = None) -> Done:
    """The verified records of the store (`check_record`); the others are counted in `bad`."""
    from rt.base.files import load_json
    done = Done()
    d = store_dir(out)
    if not d.is_dir():
        return done
    for f in sorted(d.glob("*.json")):
        try:
            rec = load_json(f, f.name, max_bytes=MAX_RECORD_BYTES, constants=True)
        except ValueError as exc:             # torn (a killed run), not a file, too big or deep, not UTF-8
            done.bad.append((f.name, str(exc).removeprefix(f"{f.name}: ")[:120]))
            continue
        why = check_record(rec, f.stem, key_of)
        if why is not None:
            done.bad.append((f.name, why))
            continue
        if retry_failed and rec.get("status") != "ok":
            continue
        done[f.stem] = rec
    return done


def save_point(out: Path, key: str, rec: dict) -> None:
    """Store `rec` as the record of `key`, with its digest (written atomically)."""
    d = store_dir(out)
    d.mkdir(parents=True, exist_ok=True)
    rec = {**rec, "key": key}
    rec["digest"] = record_digest(rec)
    tmp = d / f".{key}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(rec, sort_keys=True, indent=1, default=str))
    os.replace(tmp, d / f"{key}.json")


def open_client(scheduler: str | None, workers: int | None, dashboard: bool = False):
    """(client, cluster-or-None)."""
    import logging

    from dask.distributed import Client, LocalCluster
    for name in ("distributed", "distributed.scheduler", "distributed.nanny", "distributed.core",
                 "distributed.worker", "distributed.http.proxy"):
        logging.getLogger(name).setLevel(logging.ERROR)
    if scheduler:
        return Client(scheduler, timeout="20s"), None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(host="127.0.0.1", n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0" if dashboard else None, silence_logs=40)
    return Client(cluster), cluster


def run_points(study, todo: list[tuple[int, str, dict]], client, *, progress: bool = True) -> int:
    """Submit the points still to do, store each as it completes; returns the number of failed points.
    A point whose task the cluster lost (a worker died, the scheduler went away) is not stored - a rerun
    computes it - and is reported on stderr."""
    from dask.distributed import as_completed
    from .metrics import run_point
    from rt.base.progress import progress as _progress
    search = any(idx < 0 for idx, _, _ in todo)            # --optimize rounds: points off the grid
    total = len(todo) if search else len(study.points)
    bar = _progress(total, unit="pt", initial=total - len(todo), desc=study.name, enabled=progress)
    futs = {}
    for idx, key, point in todo:
        f = client.submit(run_point, study.base, point, study.constraints, study.days_per_year,
                          key=f"point-{key}", pure=False, retries=0)
        futs[f] = (idx, key, point)
    errors = lost = 0
    for f in as_completed(list(futs)):
        idx, key, point = futs[f]
        try:
            rec = f.result()
        except Exception as exc:           # the cluster lost it (the point's own errors come back as records)
            lost += 1
            if lost == 1:
                print(f"beips sweep: the cluster lost a point ({type(exc).__name__}: {exc}); "
                      "lost points are not stored, rerun to compute them", file=sys.stderr)
            bar.add(1)
            continue
        rec = {"key": key, "index": idx, "point": point, **rec}
        if rec["status"] != "ok":
            errors += 1
        save_point(study.out, key, rec)
        bar.add(1)
        if errors:
            bar.note(f"errors={errors}")
    bar.close()
    if lost:
        print(f"beips sweep: {lost} point(s) lost by the cluster; rerun to compute them", file=sys.stderr)
    return errors + lost
