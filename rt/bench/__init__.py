"""The bench: the processes of a run and their supervision - the launcher (`beips run`), the supervisor,
the pytest-facing test bench (`testbench`, the `bench` fixture of `pytest_plugin`), the in-process bench,
the multi-host lab and the crash record of a plant that wrote no summary.

May import: rt.fmi, rt.nodes, rt.telemetry, rt.config and every room below; plant, controllers, dbc.
Not rt.offline (a sibling).
"""
