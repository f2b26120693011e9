"""Design studies: `beips sweep STUDY.toml` - a grid of parameter overlays on the Klitsa set, each design
point an offline run (rt/offline/runner.py), evaluated on a Dask cluster, with per-point metrics, constraint
checks, a rainflow / Miner cycle-life estimate and a report.

Modules: study (parse and validate a study file, expand the grid), schedule (a day built from a
single-crossing profile), metrics (per-point metrics and constraints), cycle_life (the sourced LTO
DoD / cycle-life curve in lto_cycle_life.toml), cluster (Dask client, resumable point store), report
(tables, figures, report.md).

Layer: part of rt.run; imports plant, controllers, rt.offline.runner and below (never rt.cli). Dask,
rainflow, pandas, pyarrow and matplotlib (the `studies` / `plot` extras) are imported inside functions.
"""
