"""Run a study's points on Dask distributed, resumable.

Store: OUT/points/<key>.json, one file per finished point (ok or error), written atomically by the client
as each point completes; a rerun skips every key already stored (`retry_failed` reruns the errors).
Cluster: a LocalCluster on 127.0.0.1 (one single-threaded worker process per core, no dashboard unless
asked, then on 127.0.0.1) or an existing scheduler address (`tcp://HOST:8786`).
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path


def store_dir(out: Path) -> Path:
    return Path(out) / "points"


def load_done(out: Path, retry_failed: bool = False) -> dict[str, dict]:
    done = {}
    d = store_dir(out)
    if not d.is_dir():
        return done
    for f in sorted(d.glob("*.json")):
        try:
            rec = json.loads(f.read_text())
        except (OSError, ValueError):
            continue                       # a torn file from a killed run: recompute
        if retry_failed and rec.get("status") != "ok":
            continue
        done[f.stem] = rec
    return done


def save_point(out: Path, key: str, rec: dict) -> None:
    d = store_dir(out)
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".{key}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(rec, sort_keys=True, indent=1))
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
