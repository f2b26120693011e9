"""The controller nodes: a controller behind the bus as an ECU (`node`: one adapter of rt/contract on a
bus, lockstep or real time), its counters (`stats`) and the physical plausibility of its inputs
(`plausibility`, rules in plausibility.toml).
"""
