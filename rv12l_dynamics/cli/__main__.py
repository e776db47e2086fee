"""`python -m rv12l_dynamics.cli`: the same as the `rv12l` command."""

import sys

from rv12l_dynamics.entry_points import rv12l

sys.exit(rv12l())
