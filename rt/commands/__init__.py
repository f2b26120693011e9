"""Subcommands of `beips` (see rt/cli.py for the contract)."""
