"""The telemetry observer: decodes every frame on a bus with the DBC files and streams signals and
physical views to Rerun (a recording file, a viewer or a web server on 127.0.0.1).

May import: rt.timing, rt.frames, rt.bus, dbc. Not rt.nodes (a sibling).
"""
