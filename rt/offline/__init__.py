"""The offline world: the plant and the built-in controllers in one process without a bus - the runner
(`runner`, `beips sim`, normal and fast), its plots, the validation against the thesis (`checks`,
`validate`, `validate_report`), the replay of logged days (`replay/`), the calibration of the uncertain
sub-models to logged days (`calibrate/`), design studies (`studies/`) and the export of a record's CAN log
to MDF4 (`export`).

May import: rt.contract, rt.summary, rt.frames, rt.base and the rooms below them; plant, controllers, dbc.
Not rt.bench (a sibling) nor the bus nodes.
"""
