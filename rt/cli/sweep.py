"""`beips sweep` (placeholder: replaced by its implementation)."""
from __future__ import annotations

import sys

HELP = "sweep (not available yet)"


def add_arguments(p) -> None:
    pass


def run(args) -> int:
    print("beips sweep: not available yet", file=sys.stderr)
    return 2
