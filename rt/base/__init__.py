"""The bottom room: what every room uses to take input from a user, to show long work and to write a run's
record - the checks of values and their one-line errors with the one did-you-mean (`check`), the bounded
loaders of input files (`files`), the parameter set a `--params` names (`params`), the progress bar
(`progress`) and writing the record under storage faults (`storage`: one-line errors, whole-piece files,
reserved summaries, the record directory).

May import: plant, controllers (pure); nothing of rt.
"""
