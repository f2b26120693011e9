"""The run summary: the energy accounting of a run, integrated every plant step and built into the summary
next to the thesis' reference tables (`accounting`), and the summary on the terminal and on disk
(`render`). Shared by the plant node, the offline runner, the launcher and the plant FMU.

May import: rt.base, plant, dbc.
"""
