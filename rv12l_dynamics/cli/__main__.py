"""`python -m rv12l_dynamics.cli`: the same as the `rv12l` command."""

import sys

from rv12l_dynamics.cli import main

sys.exit(main())
