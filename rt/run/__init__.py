"""Orchestration: the launcher (`beips run`), process supervision, the pytest-facing test bench, the
offline runner, run summaries and plots; `replay/` (a logged DAQ day through the model) and `studies/`
(design sweeps on Dask) build on the offline runner.

May import: rt.nodes, rt.telemetry, rt.timing, rt.frames, rt.bus, plant, controllers, dbc.
"""
