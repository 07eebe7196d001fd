"""`python -m swarmd.cli COMMAND ...` is `swarm COMMAND ...` (for hosts without the console script)."""

import sys

from swarmd.cli.main import main

sys.exit(main())
