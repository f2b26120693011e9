"""`beips sweep STUDY.toml`: a design study - a grid of parameter overlays run offline on Dask."""
from __future__ import annotations

import sys

HELP = "design sweep: a grid of parameter overlays run offline on a Dask cluster, with a report"
DESCRIPTION = """\
Run a design study: the study file names a base scenario (a load profile or a replayed DAQ log, optionally
a day schedule built from one crossing) and the parameters to vary (battery strings / modules, charger
power, converter rating, hotel load, berth time, crossings per day, damping model). Every point of the
grid is one offline run; per point it reports min SOC, deepest depth of discharge, energy per crossing and
per day, shore energy, peak powers, converter utilisation, constraint checks and a rainflow / Miner cycle
life estimate. Results: results.parquet, results.csv, figures/ and report.md (feasible set, Pareto front)
in the output directory. The points run on a local Dask cluster on 127.0.0.1 (one worker per core) or on
an existing one (--scheduler). Finished points are stored in OUT/points/ and skipped on a rerun. See
docs/studies.md.

examples:
  beips sweep examples/study.toml
  beips sweep examples/study.toml --workers 2 --record runs/study
  beips sweep examples/study.toml --scheduler tcp://10.0.0.5:8786
  beips sweep examples/study.toml --dry-run
  beips sweep examples/study.toml --optimize
"""


def add_arguments(p) -> None:
    p.add_argument("study", metavar="STUDY.toml", help="the study file (docs/studies.md)")
    p.add_argument("--record", "--out", dest="record", default=None, metavar="DIR",
                   help="results directory (default: the study's [study] out, else STUDY-results next to it; --out is the same)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="address of a running Dask scheduler (default: start a local cluster on 127.0.0.1)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--dashboard", action="store_true", help="local cluster: Dask dashboard on 127.0.0.1")
    p.add_argument("--optimize", action="store_true",
                   help="instead of the whole grid: the smallest battery.n_parallel meeting the constraints for "
                        "each combination of the other axes (bisection over the strings axis' range)")
    p.add_argument("--retry-failed", action="store_true", help="rerun the points stored as failed")
    p.add_argument("--dry-run", action="store_true", help="validate the study and list its points, run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _check_scheduler(addr: str) -> str:
    from rt.base.check import ConfigError
    if "://" not in addr:
        addr = "tcp://" + addr
    scheme, _, rest = addr.partition("://")
    host, _, port = rest.rpartition(":")
    if scheme not in ("tcp", "tls", "ws", "wss", "inproc") or not host or not port.isdigit() \
            or not 0 < int(port) < 65536:
        raise ConfigError(f"--scheduler: '{addr}' is not an address like tcp://HOST:8786")
    return addr


def run(args) -> int:
    from rt.offline.studies import cluster
    study = _load(args)
    if isinstance(study, int):
        return study
    todo_all = [(i, study.key(pt), pt) for i, pt in enumerate(study.points)]
    done = cluster.load_done(study.out, retry_failed=args.retry_failed)
    todo = [t for t in todo_all if t[1] not in done]
    print(f"beips sweep: {study.name}: {len(study.points)} points, {len(study.points) - len(todo)} already "
          f"done, {len(todo)} to run -> {study.out}", file=sys.stderr)
    if args.optimize:
        from rt.offline.studies.optimize import SIZE_AXIS, search_range
        lo, hi = search_range(study)
        print(f"beips sweep: --optimize: bisection over {SIZE_AXIS} in [{lo}, {hi}] for each combination "
              "of the other axes", file=sys.stderr)
    if args.dry_run:
        for i, key, pt in todo_all:
            state = done.get(key, {}).get("status", "todo")
            print(f"{i:4d} {key} {state:5s} " + " ".join(f"{k}={v}" for k, v in pt.items()))
        return 0
    study.out.mkdir(parents=True, exist_ok=True)
    errors, optimum = 0, None
    if todo or args.optimize:
        got = _execute(args, study, todo)
        if isinstance(got, int):
            return got
        errors, optimum = got
    return _write_results(args, study, errors, optimum)


def _load(args):
    """The study, or the exit status 2 after a one-line message."""
    from rt.base.check import ConfigError, check_number, check_record_dir
    from rt.offline.studies.study import StudyError, load_study
    try:
        if args.workers is not None:
            check_number(args.workers, "--workers", 1, 256)
        if args.scheduler is not None:
            args.scheduler = _check_scheduler(args.scheduler)
        if args.scheduler and args.workers:
            raise ConfigError("--workers applies to the local cluster; the --scheduler cluster has its own")
        check_record_dir(args.record)
        return load_study(args.study, out=args.record)
    except (ConfigError, StudyError) as exc:
        print(f"beips sweep: {exc}", file=sys.stderr)
        return 2


def _execute(args, study, todo):
    """Run the points (or the --optimize search) on the cluster: (errors, optimum) or an exit status."""
    from rt.offline.studies import cluster
    try:
        client, lc = cluster.open_client(args.scheduler, args.workers, args.dashboard)
    except OSError as exc:
        print(f"beips sweep: cannot reach the Dask scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return 2
    try:
        if args.optimize:
            from rt.offline.studies.optimize import optimize
            return 0, optimize(study, client, cluster.run_points,
                               lambda out: cluster.load_done(out, retry_failed=args.retry_failed),
                               progress=not args.no_progress)
        return cluster.run_points(study, todo, client, progress=not args.no_progress), None
    except KeyboardInterrupt:
        print("beips sweep: interrupted; finished points are stored, rerun to continue", file=sys.stderr)
        return 130
    finally:
        client.close()
        if lc is not None:
            lc.close()


def _write_results(args, study, errors: int, optimum) -> int:
    from rt.offline.studies import cluster, report
    done = cluster.load_done(study.out)
    df = report.table(study, done, report.searched_points(study, done) if args.optimize else None)
    pq, csv = report.write_tables(df, study.out)
    try:
        figs = report.figures(df, study, study.out)
    except ImportError:
        figs = []
    md = report.report_md(df, study, study.out, figs, optimum)
    n_ok = int((df["status"] == "ok").sum())
    n_feas = int(df["feasible"].sum()) if "feasible" in df else 0
    print(f"{n_ok}/{len(df)} points ok, {errors} failed in this run, {n_feas} feasible; "
          f"Pareto front {len(report.pareto(df))} points")
    if optimum is not None:
        for row in optimum:
            print("smallest battery: " + ", ".join(f"{k}={v}" for k, v in row.items()
                                                    if k in study.axes or k in ("n_parallel_min", "note") and v))
    print(f"written: {csv}, {pq.name}, {md.name}" + (f", figures/ ({len(figs)})" if figs else "")
          + (", optimum.csv" if optimum is not None else ""))
    return 0 if int(df["status"].isin(["error", "missing"]).sum()) == 0 else 1
