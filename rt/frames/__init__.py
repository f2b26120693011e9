"""Frames and signals: access to the DBC database (`database`), the codec (`codec`: encode/decode with
range checks, every bad frame counted; its per-message `layout` and its `results`) and the end-to-end
protection of commands (`e2e`: alive counter, CRC-8/SAE-J1850).

May import: rt.bus, dbc.
"""
