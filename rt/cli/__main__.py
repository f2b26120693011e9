"""`python -m rt.cli ...` runs the `beips` command line (what the launcher uses to start nodes)."""
import sys

from rt.cli import main

sys.exit(main())
