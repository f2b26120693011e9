"""Time: the fixed-step real-time loop, the lockstep protocol (due steps, acknowledges) and the
real-time process knobs (SCHED_FIFO, CPU affinity, mlockall, garbage-collector control).

May import: rt.frames, rt.bus, dbc.
"""
