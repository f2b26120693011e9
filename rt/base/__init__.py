"""The bottom room: what every room uses to take input from a user and to show long work - the checks of
values and their one-line errors with the one did-you-mean (`check`), the bounded loaders of input files
(`files`), the parameter set a `--params` names (`params`) and the progress bar (`progress`).

May import: plant, controllers (pure); nothing of rt.
"""
