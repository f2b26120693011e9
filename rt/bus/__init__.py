"""Transports: bus URLs opened as python-can buses, the `zenoh` python-can interface, the bus-to-bus
gateway and the CAN log recorder (BLF and candump).

May import: nothing of rt above it; python-can and Eclipse Zenoh.
"""
