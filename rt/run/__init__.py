"""Orchestration: the launcher (`beips run`), process supervision, the pytest-facing test bench, the
offline runner, run summaries and plots.

May import: rt.nodes, rt.telemetry, rt.timing, rt.frames, rt.bus, plant, controllers, dbc.
"""
