"""``python -m agents.cli ...``: the ``skyrelay`` command."""

import sys

from agents.cli import main

sys.exit(main())
