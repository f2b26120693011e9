"""The plant node: the Klitsa plant behind the bus (`node`), its command supervision (`commands`), the
signals of every message it sends (`status`), its monitors, live parameters, frame sinks (`fanout`), its
side of the lockstep protocol (`lockstep`) and its report. See rt/nodes/plant/node.py.
"""
